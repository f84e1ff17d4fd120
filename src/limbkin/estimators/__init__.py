"""Estimators over a :class:`~limbkin.model.LimbModel`, each registered once in
:mod:`limbkin.registry` (``limbkin methods`` prints the table; docs/methods.md explains them).

* online (each sample answered at once; ``step(z, t)``): ekf, c-ekf, erpf, c-erpf,
  bootstrap, rbpf, refit-filter, refit-rbpf, refit-pool;
* lagged (each sample answered ``lag_s`` late as the data stream in): lag-smoother;
* offline (the whole recording): rbpf-smoother, map-smoother.

:func:`make_filter` builds an online filter by name, :func:`estimate` runs any method over
a whole recording and returns a :class:`FilterResult`.  Most users call
:func:`limbkin.estimate`, which picks the method for a layout and mode.
"""
from __future__ import annotations

from .. import registry
from ..errors import InputError
from .base import OnlineFilter, filter
from .fixedlag import FixedLagSmoother, FixedLagSolver
from .kalman import CEKF, EKF
from .mapsmoother import MAPSmoother
from .particle import Bootstrap, CERPF, ERPF, ParticleFilter, ParticleSettings
from .rbpf import RBPF, RBPFSmoother
from .refit import RefitFilter, RefitPool, RefitRBPF
from .results import Estimate, FilterResult

METHODS = registry.names()
ONLINE_METHODS = registry.names("online")
LAGGED_METHODS = registry.names("lagged")
OFFLINE_METHODS = registry.names("offline")
POSTURE_METHODS = registry.names(posture=True)
#: the point-particle filters (compiled kernels; the paper's constant-acceleration transition)
PARTICLE_METHODS = tuple(m for m, i in registry.METHODS.items() if issubclass(i.settings, ParticleSettings))
DEFAULT_PARTICLES = {m: i.default_particles for m, i in registry.METHODS.items() if i.default_particles}


def make_filter(method: str, model, *, n_particles: int | None = None, seed: int = 0, x0=None,
                **options) -> OnlineFilter:
    """The online filter ``method`` (see ``limbkin methods``) on ``model``.

    ``options``: the method's settings (its registry entry's fields; unknown or
    inapplicable ones are an error naming the option and the method).  ``n_particles``:
    None for the method's default.  Lagged and offline methods have no ``step``; run them
    with :func:`estimate` (or stream ``lag-smoother`` with ``FixedLagSmoother.push``).
    """
    info = registry.method_info(method)
    if info.kind == "offline":
        raise InputError(f"method '{info.name}' is offline (it needs the whole recording): use "
                         f"estimate(), or one of {', '.join(ONLINE_METHODS)} online")
    if info.kind == "lagged":
        raise InputError(f"method '{info.name}' answers each sample lag_s seconds late: use "
                         f"estimate(), or FixedLagSmoother.push() to stream")
    return info.make(model, n_particles=n_particles, seed=seed, x0=x0, **options)


def estimate(method: str, model, time, Z, *, n_particles: int | None = None, seed: int = 0,
             x0=None, progress=None, window_s: float | None = None, overlap_s: float = 10.0,
             **options) -> FilterResult:
    """Run ``method`` (online, lagged or offline) over a whole recording (time (T,), Z (T, m)).

    Online filters answer through :func:`filter`, ``lag-smoother`` as the stream would have
    (``lag_s`` late), the offline smoothers with the whole recording.  ``window_s``:
    estimate in windows of that many seconds, each with ``overlap_s`` seconds of context on
    either side, keeping every sample once (bounded memory for long recordings;
    :mod:`limbkin.estimators.windowed`); None: the whole recording at once.  ``progress``
    (a wrapper of the per-sample loop) is used for a whole-recording run only.
    """
    info = registry.method_info(method)
    info.build_settings(options)       # an unknown option fails before any work
    if window_s is not None and len(time) and time[-1] - time[0] >= window_s:
        from .windowed import estimate_windowed

        def one(t, z, s, x):
            return estimate(method, model, t, z, n_particles=n_particles, seed=s, x0=x, **options)

        return estimate_windowed(one, time, Z, window_s=window_s, overlap_s=overlap_s,
                                 seed=seed, x0=x0)
    est = info.make(model, n_particles=n_particles, seed=seed, x0=x0, **options)
    if info.kind == "online":
        return filter(est, time, Z, progress)
    return est.smooth(time, Z, progress)


__all__ = ["METHODS", "ONLINE_METHODS", "OFFLINE_METHODS", "LAGGED_METHODS", "POSTURE_METHODS",
           "PARTICLE_METHODS", "DEFAULT_PARTICLES", "estimate", "make_filter", "filter",
           "OnlineFilter", "EKF", "CEKF", "ParticleFilter", "CERPF", "ERPF", "Bootstrap", "RBPF",
           "RBPFSmoother", "MAPSmoother", "FixedLagSmoother", "FixedLagSolver", "RefitFilter",
           "RefitRBPF", "RefitPool", "Estimate", "FilterResult"]
