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

import pickle
from collections import deque
from typing import NamedTuple

import numpy as np

from ..estimators.results import Estimate
from .monitor import (FLAG_BITS, HealthSettings, chi2_limit, floor_cov, limit_jumps_inplace,
                      step_limits, step_nis)
from .screening import ScreenSettings, StreamScreen

#: seed offset between the segments of a recording cut at gaps
SEGMENT_SEED_STRIDE = 10007


class Answer(NamedTuple):
    """One sample's answer on the product path: the estimate (its mean and cov after the
    jump limit and the floor) and its health row (as :class:`~limbkin.health.Health`'s
    per-sample fields)."""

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
        self._pending = deque()        # (time, z used, restart, saturated, rejected) awaiting answers
        self._prev = None              # previous reported (time, mean, cov)
        self._terms = deque(maxlen=self.settings.nis_window - 1)   # (nis, dof) of the window
        self._lim = step_limits(model)

    def push(self, z, time: float) -> list[Answer]:
        """Add one sample; returns the answers that became final (oldest first)."""
        sc = self.screen.push(np.array([time], float), np.asarray(z, float).reshape(1, -1))
        zu = sc.Z[0]
        out = []
        if self.est is None or sc.restart[0]:
            out += self._finish_segment()
            self.segment += 1
            self.est = self.make(self.seed + SEGMENT_SEED_STRIDE * self.segment,
                                 self.x0 if self.segment == 0 else None)
        self._pending.append((float(time), zu, bool(sc.restart[0]), int(sc.saturated[0]),
                              int(sc.rejected[0])))
        if self.kind == "online":
            raw = [self.est.step(zu, float(time))]
        else:
            raw = self.est.push(zu, float(time))
        return out + [self._check(e) for e in raw]

    def flush(self) -> list[Answer]:
        """Answer every sample still waiting (the end of the stream)."""
        return self._finish_segment()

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
        t, z, restart, sat, rej = self._pending.popleft()
        s = self.settings
        mean = np.array(e.mean, float).reshape(1, 6)
        cov = np.array(e.cov, float).reshape(1, 6, 6)
        jumped = np.zeros(1, np.bool_)
        if self._prev is not None and not restart:
            pt, pm, pc = self._prev
            m2, c2 = np.vstack([pm[None], mean]), np.concatenate([pc[None], cov])
            j2 = np.zeros(2, np.bool_)
            limit_jumps_inplace(np.array([pt, t]), m2, c2, np.zeros(2, np.bool_), self._lim, j2)
            mean, cov, jumped = m2[1:], c2[1:], j2[1:]
        cov, floored = floor_cov(cov, s.floor_var)
        if restart:
            self._terms.clear()
        if self._prev is None or restart:
            n, m = 0.0, 0
        else:
            pt, pm, pc = self._prev
            nn, mm = step_nis(self.model, np.array([pt, t]), np.vstack([np.full_like(z, np.nan), z]),
                              np.vstack([pm[None], mean]), np.concatenate([pc[None], cov]))
            n, m = float(nn[1]), int(mm[1])
        n = n if np.isfinite(n) else 1e300
        w = s.nis_window
        vals = np.array([v for v, _ in self._terms] + [n])
        dofs = np.array([d for _, d in self._terms] + [float(m)])
        pad = np.zeros(w - len(vals))
        nis_sum = np.lib.stride_tricks.sliding_window_view(np.concatenate([pad, vals]), w).sum(axis=1)[-1]
        dof = np.lib.stride_tricks.sliding_window_view(np.concatenate([pad, dofs]), w).sum(axis=1)[-1]
        self._terms.append((n, float(m)))
        with np.errstate(invalid="ignore", divide="ignore"):
            nis = nis_sum / max(dof, 1) if dof > 0 else np.nan
            limit = chi2_limit(s.quantile, float(max(dof, 1))) if dof > 0 else np.inf
        diverged = bool(dof > 0 and nis_sum > limit)
        degenerate = bool(np.isfinite(e.ess) and e.ess < s.degenerate_ess)
        bits = {"missing": e.n_missing > 0, "saturated": sat > 0, "rejected": rej > 0,
                "restart": restart, "degenerate": degenerate, "diverged": diverged,
                "collapsed": bool(e.collapsed), "floored": bool(floored[0]), "jump": bool(jumped[0])}
        flags = sum(FLAG_BITS[k] for k, on in bits.items() if on)
        self._prev = (t, mean[0], cov[0])
        est = Estimate(e.time, mean[0], cov[0], ess=e.ess, resampled=e.resampled, loglik=e.loglik,
                       n_missing=e.n_missing, collapsed=e.collapsed, regime_probs=e.regime_probs,
                       minor_mode=e.minor_mode)
        return Answer(est, float(nis), int(flags), restart, sat, rej, diverged, degenerate,
                      bool(floored[0]), bool(jumped[0]))
