"""The online-filter protocol and the offline ``filter`` verb built on it.

Every estimator is an *online* object: ``step(z, time)`` takes one sample's observation
vector (NaN marks a missing channel) and returns an :class:`Estimate`.  The first call
initialises from the first sample (see :mod:`limbkin.estimators.init`).  The offline
:func:`filter` feeds a whole recording through the same object, so online and offline give
identical results by construction.
"""
from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..model.limb import LimbModel
from .results import Estimate, FilterResult


class OnlineFilter:
    """Base class: subclasses implement ``_initialise(z, time)`` and ``_advance(z, dt, time)``."""

    method = "base"

    def __init__(self, model: LimbModel, x0=None):
        self.model = model
        self.x0 = None if x0 is None else np.asarray(x0, float).reshape(6)
        self._last_time = None

    @property
    def n_particles(self) -> int:
        return 0

    def step(self, z, time: float) -> Estimate:
        """Feed one sample: observation vector ``z`` (m,) at ``time`` (s)."""
        z = np.asarray(z, dtype=float).reshape(-1)
        if z.shape[0] != self.model.n_obs:
            raise InputError(f"observation has {z.shape[0]} values, the layout expects "
                             f"{self.model.n_obs} ({', '.join(self.model.channels)})")
        if self._last_time is None:
            est = self._initialise(z, float(time))
        else:
            dt = float(time) - self._last_time
            if not dt > 0:
                raise InputError(f"time must increase strictly: got {time} after {self._last_time}")
            est = self._advance(z, dt, float(time))
        self._last_time = float(time)
        return est

    def _initialise(self, z, time) -> Estimate:  # pragma: no cover - abstract
        raise NotImplementedError

    def _advance(self, z, dt, time) -> Estimate:  # pragma: no cover - abstract
        raise NotImplementedError


def filter(flt: OnlineFilter, times, Z, progress=None) -> FilterResult:
    """Run an online filter over a whole recording (times (T,), Z (T, m))."""
    times = np.asarray(times, float)
    Z = np.asarray(Z, float)
    if Z.ndim != 2 or Z.shape[0] != times.shape[0]:
        raise InputError("observations must be a (T, m) array with one row per time stamp")
    ests = []
    rows = range(len(times))
    if progress is not None:
        rows = progress(rows)
    for t in rows:
        ests.append(flt.step(Z[t], times[t]))
    return FilterResult.from_estimates(flt.method, ests, flt.n_particles)
