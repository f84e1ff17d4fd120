"""Estimators: every one an online filter over a :class:`~limbkin.model.LimbModel`.

``make_filter(method, model, ...)`` builds one by its plain name; :func:`filter` runs it
over a whole recording and returns a :class:`FilterResult`.

========== ============================================================== =============
name       what                                                            paper
========== ============================================================== =============
ekf        extended Kalman filter                                          §III-B
c-ekf      EKF with the predicted state projected into C                   §IV-B
erpf       extended regularised particle filter, no bounds                 §IV-B
c-erpf     constrained ERPF, the paper's method                            §III-C, Tab. 1
bootstrap  bootstrap SIR filter (transition proposal, 1_C), a baseline     ref. [36]
========== ============================================================== =============
"""
from __future__ import annotations

from ..errors import InputError
from .base import OnlineFilter, filter
from .kalman import CEKF, EKF
from .particle import Bootstrap, CERPF, ERPF, ParticleFilter
from .results import Estimate, FilterResult

METHODS = ("ekf", "c-ekf", "erpf", "c-erpf", "bootstrap")
PARTICLE_METHODS = ("erpf", "c-erpf", "bootstrap")
PARTICLE_OPTIONS = {"ess_threshold", "resampling_scheme", "bandwidth_scale", "backend", "threads"}


def make_filter(method: str, model, *, n_particles: int = 3000, seed: int = 0, x0=None,
                **particle_options) -> OnlineFilter:
    """An online filter by name (see the table above).

    ``particle_options``: ``ess_threshold``, ``resampling_scheme``, ``bandwidth_scale``,
    ``backend``, ``threads``.  They tune particle filters only; Kalman filters have none of
    these parts and accept and ignore them, so one call serves every method.  Unknown
    option names are an error for every method.
    """
    unknown = set(particle_options) - PARTICLE_OPTIONS
    if unknown:
        raise InputError(f"unknown filter option '{sorted(unknown)[0]}': expected one of "
                         f"{', '.join(sorted(PARTICLE_OPTIONS))}")
    key = method.lower()
    if key == "ekf":
        return EKF(model, x0=x0, seed=seed)
    if key == "c-ekf":
        return CEKF(model, x0=x0, seed=seed)
    ctor = {"erpf": ERPF, "c-erpf": CERPF, "bootstrap": Bootstrap}.get(key)
    if ctor is None:
        raise InputError(f"unknown method '{method}': expected one of {', '.join(METHODS)}")
    return ctor(model, n_particles, seed=seed, x0=x0, **particle_options)


__all__ = ["METHODS", "PARTICLE_METHODS", "make_filter", "filter", "OnlineFilter", "EKF", "CEKF",
           "ParticleFilter", "CERPF", "ERPF", "Bootstrap", "Estimate", "FilterResult"]
