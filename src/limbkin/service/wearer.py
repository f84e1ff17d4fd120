"""One wearer's path through the hub: parse a sample message, put samples in ``seq``
order, carry missing ones, estimate, and remember enough to restart.

Sample messages are JSON objects of equal-length arrays: ``seq`` (integers, the device's
sample counter), ``time`` (device seconds) and one array per channel of the layout, named
as in a recording CSV (``acc21_x``, ..., ``gyr2``); ``null`` in a channel is a missing
reading (carried, flagged).  Anything else — bad JSON, an unknown or missing channel,
unequal lengths, a non-integer seq or one outside 0 .. 2^53 - 1, a non-finite number — is
a :class:`MessageError` naming what is wrong; the service reports it and goes on.

Ordering: a sample whose ``seq`` was already accepted (or is older than the next one due)
is a duplicate and ignored.  Samples are held back until the next ``seq`` arrives; once
``reorder_window`` later samples are waiting for one that has not come, it is given up:
carried as a missing sample (its time interpolated between its neighbours) and so flagged.
A hole of more than :data:`MAX_CARRIED` samples is not carried (a device counter that
jumped would otherwise make the service feed millions of empty samples): the stream goes on
from the next sample that came, and the jump is reported.
The first message received sets where the stream starts.

Falling behind (the hub's ``fallback_method``): :meth:`WearerPipeline.switch` continues
the wearer with a cheaper online method and :meth:`WearerPipeline.switch_back` returns to
its own; every answer given while switched, and every answer a lagged method still owed at
the switch (given with less than its lag of future), carries ``fallback``
(:class:`~limbkin.health.stream.Answer`'s flag).  The new estimator starts from the last answer given: from its
state (mean, covariance and time: the next sample is predicted from it) where the method
takes one (:meth:`~limbkin.estimators.kalman.EKF.set_state`: ``c-ekf``, ``ekf``), else from
a prior centred on its mean (the method's ``x0``); with no answer given yet, from the
prior, as any stream starts.  The screening's runs and the health checks' window (the
previous answer, the NIS terms) carry across a switch, so the checks see one stream.
"""
from __future__ import annotations

import json
import math
import pickle

import numpy as np

from .. import api
from ..errors import InputError
from ..estimators.results import Estimate
from ..model.limb import LimbModel
from .config import WearerConfig


#: the largest sample counter accepted: JSON's exactly representable integers
SEQ_MAX = 2**53 - 1
#: the most missing samples carried across one hole in ``seq`` (10 minutes at 50 Hz); a
#: longer jump is a counter reset or corruption, reported and not carried
MAX_CARRIED = 30_000


class MessageError(ValueError):
    """A malformed sample message (the text says what is wrong)."""


def parse_samples(payload: bytes, channels) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(seq (n,) int64, time (n,), Z (n, m)) of a sample message (module doc)."""
    try:
        msg = json.loads(payload, parse_constant=lambda c: (_ for _ in ()).throw(
            MessageError(f"non-finite number {c} (use null for a missing reading)")))
    except MessageError:
        raise
    except (ValueError, UnicodeDecodeError) as e:
        raise MessageError(f"not valid JSON ({e})") from None
    if not isinstance(msg, dict):
        raise MessageError("expected a JSON object of arrays (seq, time and the channels)")
    need = ["seq", "time", *channels]
    for k in need:
        if k not in msg:
            raise MessageError(f"key '{k}' missing (expected {', '.join(need)})")
    extra = [k for k in msg if k not in need]
    if extra:
        raise MessageError(f"unknown key '{extra[0]}' (expected {', '.join(need)})")
    n = None
    for k in need:
        v = msg[k]
        if not isinstance(v, list):
            raise MessageError(f"key '{k}': expected an array")
        if n is None:
            n = len(v)
        elif len(v) != n:
            raise MessageError(f"key '{k}': {len(v)} values, 'seq' has {n}: arrays must have equal lengths")
    if n == 0:
        raise MessageError("no samples (empty arrays)")
    if not all(isinstance(s, int) and not isinstance(s, bool) for s in msg["seq"]):
        raise MessageError("key 'seq': expected integers (the device's sample counter)")
    bad = [s for s in msg["seq"] if not 0 <= s <= SEQ_MAX]
    if bad:
        raise MessageError(f"key 'seq': {bad[0]} is outside 0 .. 2^53 - 1 (the device's sample counter)")
    seq = np.array(msg["seq"], np.int64)

    def numbers(k, allow_null):
        out = np.empty(n)
        for i, v in enumerate(msg[k]):
            if v is None and allow_null:
                out[i] = np.nan
            elif isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
                out[i] = v
            else:
                raise MessageError(f"key '{k}', sample {i}: expected a finite number, got {v!r}")
        return out

    t = numbers("time", False)
    Z = np.column_stack([numbers(c, True) for c in channels])
    return seq, t, Z


class WearerPipeline:
    """The stream of one wearer (module doc): :meth:`receive` samples, get the answers
    that became final as (seq, Answer) pairs; :meth:`snapshot` / :meth:`restore` for
    checkpoints."""

    def __init__(self, cfg: WearerConfig):
        self.cfg = cfg
        self.model = LimbModel.load(cfg.layout)
        self.channels = self.model.channels
        self.stream = api.stream(self.model, cfg.mode, method=cfg.method, transition=cfg.transition,
                                 seed=cfg.seed)
        self.own = (self.stream.make, self.stream.kind)    # the wearer's method, to switch back to
        self.transition = api.choose(self.model, cfg.mode, cfg.method, cfg.transition)[1]
        self.next_seq = None        # the next seq to feed
        self.buffer = {}            # seq -> (time, z): accepted, not yet fed
        self.fed = []               # seqs fed, awaiting their answers (oldest first)
        self.last_time = None
        self.notes = []             # problems met while feeding (reported on the status topic)
        self._defaults()
        if cfg.fallback_method is not None:
            self.fallback_maker(cfg.fallback_method)      # a bad one fails before anything starts

    def _defaults(self):
        """The falling-behind state of a fresh pipeline (also what a checkpoint written
        before it existed restores to)."""
        self.switched = False       # answering with a fallback method now
        self.switches = 0           # switches to a fallback so far
        self.fallback_since = None  # the first seq fed to the fallback of the current switch
        self.last_answer = None     # the Estimate of the last answer given

    def __setstate__(self, state):
        self._defaults()
        self.__dict__.update(state)
        if "own" not in state:       # a checkpoint from before the fallback existed
            self.own = (self.stream.make, self.stream.kind)
            self.transition = api.choose(self.model, self.cfg.mode, self.cfg.method, self.cfg.transition)[1]
        self.__dict__.pop("method", None)

    @property
    def method(self) -> str:
        """The method answering now (the fallback's while switched)."""
        return self.stream.make.method

    def fallback_maker(self, method: str):
        """The maker of ``method`` as this wearer's fallback: an online method other than
        the wearer's own that takes its transition, on the same model.  An InputError
        naming the key ``fallback_method`` otherwise."""
        try:
            name, _ = api.choose(self.model, "online", method, self.transition)
        except InputError as e:
            raise InputError(f"key 'fallback_method': {e}") from None
        if name == self.own[0].method:
            raise InputError(f"key 'fallback_method': '{name}' is the wearer's own method; name a "
                             f"cheaper online one (limbkin methods)")
        return api.MethodMaker(name, self.stream.model, None, {})

    def switch(self, method: str) -> list[tuple]:
        """Continue with the online ``method`` (a cheaper one: the service is behind);
        returns the (seq, answer) pairs that became final by the switch (a lagged method's
        owed answers), flagged ``fallback``.  Module doc."""
        out = self._swap(self.fallback_maker(method), "online")
        self.switched = True
        self.switches += 1
        self.fallback_since = self.next_seq     # None before the first sample: set when fed
        return out

    def switch_back(self) -> list[tuple]:
        """Return to the wearer's own method (caught up); module doc."""
        out = self._swap(*self.own)
        self.switched = False
        self.fallback_since = None
        return out

    def _swap(self, make, kind):
        """The stream continued by ``make`` (an estimator of ``kind``) from the last answer
        (:meth:`~limbkin.health.stream.GuardedStream.continue_with`); returns the answers
        the estimator it replaces still owed, flagged."""
        out = self._pair(self.stream.continue_with(make, kind, self.last_answer), True)
        if out:
            self.last_answer = out[-1][1].estimate
        return out
    def _pair(self, answers, fallback):
        """(seq, answer) pairs of the stream's answers, oldest first, flagged ``fallback``
        when it is set."""
        return [(self.fed.pop(0), a.as_fallback() if fallback else a) for a in answers]

    def accept(self, seq, t, Z) -> list[tuple]:
        """The samples that are new (not duplicates, not older than the next seq due),
        as [(seq, time, z)], now held in the buffer; the rest are dropped as duplicates."""
        rows = []
        for s, ti, z in zip(seq.tolist(), t.tolist(), Z):
            if (self.next_seq is not None and s < self.next_seq) or s in self.buffer:
                continue
            self.buffer[s] = (ti, z)
            rows.append((s, ti, z))
        return rows

    def release(self, final: bool = False) -> list[tuple]:
        """Feed the buffer's samples in seq order; (seq, Answer) pairs that became final."""
        out = []
        while self.buffer:
            if self.next_seq is None:
                self.next_seq = min(self.buffer)
            if self.next_seq in self.buffer:
                t, z = self.buffer.pop(self.next_seq)
                out += self._feed(self.next_seq, t, z)
                self.next_seq += 1
            elif final or max(self.buffer) - self.next_seq >= self.cfg.reorder_window:
                nxt = min(self.buffer)
                if nxt - self.next_seq > MAX_CARRIED:
                    self.notes.append(f"seq jumped from {self.next_seq - 1} to {nxt}: the "
                                      f"{nxt - self.next_seq} samples between are not carried")
                    self.next_seq = nxt
                    continue
                t_next = self.buffer[nxt][0]
                if self.last_time is None:
                    t = t_next - (nxt - self.next_seq) * 1e-3
                else:
                    frac = 1.0 / (nxt - self.next_seq + 1)
                    t = self.last_time + (t_next - self.last_time) * frac
                out += self._feed(self.next_seq, t, np.full(len(self.channels), np.nan))
                self.next_seq += 1
            else:
                break
        return out

    def _feed(self, seq, t, z):
        if self.last_time is not None and not t > self.last_time:
            self.notes.append(f"seq {seq}: time {t} does not follow {self.last_time}; carried as missing")
            t = math.nextafter(self.last_time, math.inf)
            z = np.full(len(self.channels), np.nan)
        self.last_time = t
        self.fed.append(seq)
        if self.switched and self.fallback_since is None:   # switched before the first sample
            self.fallback_since = seq
        out = self._pair(self.stream.push(z, t), self.switched)
        if out:
            self.last_answer = out[-1][1].estimate
        return out

    def snapshot(self) -> bytes:
        """The whole pipeline as bytes (a checkpoint): the stream, the reorder buffer, the
        next seq, the falling-behind state."""
        return pickle.dumps(self, protocol=pickle.HIGHEST_PROTOCOL)

    @staticmethod
    def restore(blob: bytes) -> "WearerPipeline":
        p = pickle.loads(blob)
        if not isinstance(p, WearerPipeline):
            raise TypeError("not a limbkin wearer checkpoint")
        return p
