"""The product path, streamed: screening, restarts, the jump limit, the floor and the NIS,
sample by sample, giving exactly what :func:`limbkin.estimate` gives on the same samples.

:class:`GuardedStream` wraps an online filter (one answer per sample) or the fixed-lag
smoother (answers ``lag_s`` late).  Each pushed sample is screened
(:class:`~limbkin.health.screening.StreamScreen`); a time gap longer than ``max_gap_s``
ends the current estimator (a lagged one is flushed) and starts a fresh one from the prior
with the next segment's seed.  Each answer then passes the same checks as the whole
recording's (:mod:`limbkin.health.monitor`), carried from answer to answer: the previous
reported answer (jump limit, NIS prediction) and the last ``nis_window - 1`` NIS terms.
"""
from __future__ import annotations

import math
import pickle
from collections import deque
from typing import NamedTuple

import numpy as np

from .. import registry
from ..estimators.results import Estimate
from .monitor import FLAG_BITS, Checker, HealthSettings, chi2_limit
from .screening import ScreenSettings, StreamScreen

#: seed offset between the segments of a recording cut at gaps
SEGMENT_SEED_STRIDE = 10007

(_MISSING, _SATURATED, _REJECTED, _RESTART, _DEGENERATE, _DIVERGED, _COLLAPSED, _FLOORED,
 _JUMP) = (FLAG_BITS[k] for k in ("missing", "saturated", "rejected", "restart", "degenerate",
                                  "diverged", "collapsed", "floored", "jump"))


class Answer(NamedTuple):
    """One sample's answer on the product path: the estimate (its mean and cov after the
    jump limit and the floor) and its health row (as :class:`~limbkin.health.Health`'s
    per-sample fields); ``fallback``: the answer came from a cheaper method than the one
    asked for (the home hub's fallback for a wearer that falls behind,
    :mod:`limbkin.service.wearer`; never set here)."""

    estimate: Estimate
    nis: float
    flags: int
    restart: bool
    saturated: int
    rejected: int
    diverged: bool
    degenerate: bool
    floored: bool
    jump: bool
    fallback: bool = False

    def as_fallback(self) -> "Answer":
        """This answer flagged ``fallback``."""
        return self._replace(fallback=True)


class GuardedStream:
    """Stream samples through ``make(seed, x0)`` estimators with the health checks
    (module doc).  ``kind``: ``online`` (``step``) or ``lagged`` (``push`` / ``flush``)."""

    def __init__(self, make, model, kind: str, *, seed: int = 0, x0=None,
                 screening: ScreenSettings | None = None, health: HealthSettings | None = None):
        self.make, self.model, self.kind = make, model, kind
        self.seed, self.x0 = seed, x0
        self.screen = StreamScreen(model, screening)
        self.settings = health or HealthSettings()
        self.segment = -1
        self.est = None
        self._pending = deque()        # (time, z used (1, m), restart, saturated, rejected) awaiting answers
        self._checker = Checker(model, self.settings)   # the previous answer, the window's terms
        self._buffers()

    def _buffers(self):
        """One row of inputs and outputs for the compiled checks (reused at each answer)."""
        self._t1 = np.zeros(1)
        self._r1 = np.zeros(1, np.bool_)
        self._out1 = np.zeros((1, 6))

    def __setstate__(self, state):
        self.__dict__.update(state)
        if "_checker" not in state:   # a checkpoint of the earlier stream: carry its window over
            self._checker = ch = Checker(self.model, self.settings)
            prev, terms = state.get("_prev"), list(state.get("_terms", ()))
            if prev is not None:
                ch.state[0, :2] = 1.0, prev[0]
                ch.state[1], ch.state[2:8] = prev[1], prev[2]
            ch.state[0, 2] = len(terms)
            for k, (v, d) in enumerate(terms):
                ch.ring[:, k] = v, d
            for k in ("_prev", "_terms", "_lim"):
                self.__dict__.pop(k, None)
            self._pending = deque((t, np.reshape(z, (1, -1)), *rest) for t, z, *rest in self._pending)
            self._buffers()

    def push(self, z, time: float) -> list[Answer]:
        """Add one sample; returns the answers that became final (oldest first)."""
        t = float(time)
        zu, restart, sat, rej = self.screen.push_one(t, z)
        out = []
        if self.est is None or restart:
            out += self._finish_segment()
            self.segment += 1
            self.est = self.make(self.seed + SEGMENT_SEED_STRIDE * self.segment,
                                 self.x0 if self.segment == 0 else None)
        self._pending.append((t, zu, restart, sat, rej))
        if self.kind == "online":
            out.append(self._check(self.est.step(zu[0], t)))
            return out
        return out + [self._check(e) for e in self.est.push(zu[0], t)]

    def flush(self) -> list[Answer]:
        """Answer every sample still waiting (the end of the stream)."""
        return self._finish_segment()

    def continue_with(self, make, kind: str, last: Estimate | None) -> list[Answer]:
        """Go on with another estimator maker ``make`` of ``kind`` (``online`` or ``lagged``):
        the answers the current estimator still owes are given now (returned), then the
        new estimator starts, with a seed of its own as after a gap, from the last answer
        given (the newest of those, else ``last``): from its state where the method takes
        one (``set_state``: the EKF and C-EKF predict the next sample from its mean,
        covariance and time), else from a prior centred on its mean; from the prior when
        there is none.  The
        screening and the checks' window carry on, so the checks see one stream.  Used by
        the home hub to switch a wearer that falls behind (:mod:`limbkin.service.wearer`)."""
        out = self.flush() if self.est is not None else []
        if out:
            last = out[-1].estimate
        self.make, self.kind = make, kind
        if self.est is None:               # no sample fed yet: the stream starts as usual
            return out
        if last is None:                   # fed, never answered: from the prior
            self.est = None
            return out
        self.segment += 1
        seed = self.seed + SEGMENT_SEED_STRIDE * self.segment
        if hasattr(registry.METHODS[make.method].factory, "set_state"):
            self.est = make(seed, None)
            self.est.set_state(np.array(last.mean, float), np.array(last.cov, float), float(last.time))
        else:
            self.est = make(seed, np.array(last.mean, float))
        return out

    def snapshot(self) -> bytes:
        """The whole stream's state as bytes (a checkpoint): the estimator (particles,
        weights, the random stream's position, buffers), the screening's runs, the samples
        awaiting answers and the health window.  :meth:`restore` of it, fed the same
        samples, gives the same answers bit for bit as the stream it was taken from."""
        return pickle.dumps(self, protocol=pickle.HIGHEST_PROTOCOL)

    @staticmethod
    def restore(blob: bytes) -> "GuardedStream":
        """The stream a :meth:`snapshot` was taken of (only restore checkpoints you wrote:
        unpickling runs code)."""
        st = pickle.loads(blob)
        if not isinstance(st, GuardedStream):
            raise TypeError("not a limbkin stream checkpoint")
        return st

    def _finish_segment(self) -> list[Answer]:
        if self.est is None or self.kind == "online":
            return []
        return [self._check(e) for e in self.est.flush()]

    def _check(self, e: Estimate) -> Answer:
        """The answer ``e`` through the compiled checks of :func:`~limbkin.health.assess`
        (one row of ``check_rows``, its state carried in the checker), with its flags."""
        t, z, restart, sat, rej = self._pending.popleft()
        s = self.settings
        mean = np.array(e.mean, float).reshape(1, 6)
        cov = np.array(e.cov, float).reshape(1, 6, 6)
        self._t1[0] = t
        self._r1[0] = restart
        o = self._out1
        self._checker.rows(self._t1, z, mean, cov, self._r1, o)
        jumped, floored = bool(o[0, 0]), bool(o[0, 1])
        nis_sum, dof = float(o[0, 4]), float(o[0, 5])
        if dof > 0:
            nis = nis_sum / max(dof, 1.0)
            diverged = nis_sum > chi2_limit(s.quantile, max(dof, 1.0))
        else:
            nis, diverged = math.nan, False
        ess = float(e.ess)
        degenerate = math.isfinite(ess) and ess < s.degenerate_ess
        flags = ((_MISSING if e.n_missing > 0 else 0) | (_SATURATED if sat > 0 else 0)
                 | (_REJECTED if rej > 0 else 0) | (_RESTART if restart else 0)
                 | (_DEGENERATE if degenerate else 0) | (_DIVERGED if diverged else 0)
                 | (_COLLAPSED if e.collapsed else 0) | (_FLOORED if floored else 0)
                 | (_JUMP if jumped else 0))
        est = Estimate(e.time, mean[0], cov[0], ess=e.ess, resampled=e.resampled, loglik=e.loglik,
                       n_missing=e.n_missing, collapsed=e.collapsed, regime_probs=e.regime_probs,
                       minor_mode=e.minor_mode)
        return Answer(est, nis, flags, restart, sat, rej, diverged, degenerate, floored, jumped)
