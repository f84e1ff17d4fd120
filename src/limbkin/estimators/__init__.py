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
rbpf       Rao-Blackwellised PF: particles sample the transition regimes,  beyond
           each carries a C-EKF (for models with regimes, ``--transition
           human``; without regimes it is a C-EKF)
rbpf-      *offline*: RBPF forward pass, then the iterated extended Kalman  beyond
smoother   smoother along the heaviest lineages' regime paths
map-       *offline*: the RBPF smoother, then the MAP trajectory under the   beyond
smoother   movement Q searched from several upper-arm/elbow splits; the
           distinct minima weighted by exp(-J) (best on I2A)
lag-       *fixed lag*: streaming MAP fits of the last 30 s every second,   beyond
smoother   each sample answered at least ``lag_s`` (2 s) late
           (:class:`~limbkin.estimators.fixedlag.FixedLagSmoother`)
refit-     online: a C-EKF re-anchored every 0.5 s by the lag smoother's    beyond
filter     fit of the last 30 s; each sample answered at once
           (:class:`~limbkin.estimators.refit.RefitFilter`)
refit-     online: an RBPF (512 particles) answers each sample; the same   beyond
rbpf       fits every 0.5 s re-anchor it where their split disagrees
           (:class:`~limbkin.estimators.refit.RefitRBPF`)
refit-     online: refit-filter's and refit-rbpf's answers, from one run,   beyond
pool       pooled with equal weights; their spread widens the band
           (:class:`~limbkin.estimators.refit.RefitPool`)
========== ============================================================== =============

``estimate(method, model, time, Z, ...)`` runs any of them over a recording: the online
filters through :func:`filter`, the offline ``rbpf-smoother`` through
:class:`~limbkin.estimators.rbpf.RBPFSmoother` and ``map-smoother`` through
:class:`~limbkin.estimators.mapsmoother.MAPSmoother`, ``lag-smoother`` through
:meth:`~limbkin.estimators.fixedlag.FixedLagSmoother.smooth` (the answers as the stream
would have given them, ``lag_s`` late).  Default particle counts: 3000 for the
particle filters (the paper's), 1024 for the RBPF (each of its particles is a whole EKF),
512 for the RBPF of ``refit-rbpf`` and ``refit-pool``.
"""
from __future__ import annotations

from ..errors import InputError
from .base import OnlineFilter, filter
from .kalman import CEKF, EKF
from .particle import Bootstrap, CERPF, ERPF, ParticleFilter
from .results import Estimate, FilterResult
from .rbpf import RBPF, RBPFSmoother
from .mapsmoother import MAPSmoother
from .fixedlag import FixedLagSmoother
from .refit import RBPF_PARTICLES, RefitFilter, RefitPool, RefitRBPF

ONLINE_METHODS = ("ekf", "c-ekf", "erpf", "c-erpf", "bootstrap", "rbpf", "refit-filter",
                  "refit-rbpf", "refit-pool")
OFFLINE_METHODS = ("rbpf-smoother", "map-smoother")
#: answers a fixed time late, as the data stream in (bounded memory: no windows needed)
LAGGED_METHODS = ("lag-smoother",)
DEFAULT_PARTICLES = {"rbpf": 1024, "rbpf-smoother": 1024, "map-smoother": 1024,
                     "refit-rbpf": RBPF_PARTICLES, "refit-pool": RBPF_PARTICLES}
METHODS = ONLINE_METHODS + OFFLINE_METHODS + LAGGED_METHODS
PARTICLE_METHODS = ("erpf", "c-erpf", "bootstrap")   # point-particle filters (kernels, options)
POSTURE_METHODS = ("rbpf", "rbpf-smoother", "map-smoother", "lag-smoother",
                   "refit-filter", "refit-rbpf", "refit-pool")   # use a posture prior
PARTICLE_OPTIONS = {"ess_threshold", "resampling_scheme", "bandwidth_scale", "kernel", "backend",
                    "threads", "calibrated_sd", "lag_s", "regime_rounds", "every_s"}


def _check_options(particle_options):
    unknown = set(particle_options) - PARTICLE_OPTIONS
    if unknown:
        raise InputError(f"unknown filter option '{sorted(unknown)[0]}': expected one of "
                         f"{', '.join(sorted(PARTICLE_OPTIONS))}")


def _given(options: dict, keys) -> dict:
    """The entries of ``options`` named in ``keys`` (the defaults of the rest live in the class)."""
    return {k: options[k] for k in keys if k in options}


def make_filter(method: str, model, *, n_particles: int | None = None, seed: int = 0, x0=None,
                **particle_options) -> OnlineFilter:
    """An online filter by name (see the table above).

    ``particle_options``: ``ess_threshold``, ``resampling_scheme``, ``bandwidth_scale``,
    ``kernel``, ``backend``, ``threads``, ``calibrated_sd``, ``lag_s`` (the delay of
    ``lag-smoother``, seconds; ignored by the others), ``regime_rounds`` (the regime
    refinement of ``map-smoother``, ``lag-smoother`` and ``refit-filter``, 0 turns it off;
    ignored by the others), ``every_s`` (seconds between the fits of ``lag-smoother`` and
    ``refit-filter``; ignored by the others).  They tune particle filters
    only; Kalman filters have none of these parts and accept and ignore them, the RBPF uses
    only ``ess_threshold``, ``backend`` and ``calibrated_sd`` (apply the regime model's sd
    factors, default True), ``refit-filter`` only ``calibrated_sd``, ``regime_rounds`` and
    ``every_s``, ``refit-rbpf`` and ``refit-pool`` those and ``ess_threshold`` and ``backend``, and the point-particle filters ignore ``calibrated_sd``, so one
    call serves every method.  Unknown option names are an error
    for every method.  ``n_particles``: None for the method's default (see above).
    """
    _check_options(particle_options)
    key = method.lower()
    if n_particles is None:
        n_particles = DEFAULT_PARTICLES.get(key, 3000)
    if key == "rbpf":
        return RBPF(model, n_particles, seed=seed, x0=x0,
                    ess_threshold=particle_options.get("ess_threshold", 0.5),
                    backend=particle_options.get("backend", "numba"),
                    calibrated_sd=bool(particle_options.get("calibrated_sd", True)))
    if key == "refit-filter":
        return RefitFilter(model, x0=x0, **_given(particle_options, ("calibrated_sd", "regime_rounds",
                                                                      "every_s")))
    if key in ("refit-rbpf", "refit-pool"):
        cls = RefitRBPF if key == "refit-rbpf" else RefitPool
        return cls(model, n_particles, seed=seed, x0=x0,
                   **_given(particle_options, ("calibrated_sd", "regime_rounds", "every_s",
                                               "ess_threshold", "backend")))
    if key == "ekf":
        return EKF(model, x0=x0, seed=seed)
    if key == "c-ekf":
        return CEKF(model, x0=x0, seed=seed)
    particle_options.pop("calibrated_sd", None)
    particle_options.pop("lag_s", None)
    particle_options.pop("regime_rounds", None)
    particle_options.pop("every_s", None)
    ctor = {"erpf": ERPF, "c-erpf": CERPF, "bootstrap": Bootstrap}.get(key)
    if key in OFFLINE_METHODS:
        raise InputError(f"method '{method}' is offline (it needs the whole recording): use "
                         f"estimate(), or one of {', '.join(ONLINE_METHODS)} online")
    if key in LAGGED_METHODS:
        raise InputError(f"method '{method}' answers each sample lag_s seconds late: use "
                         f"estimate(), or FixedLagSmoother.push() to stream")
    if ctor is None:
        raise InputError(f"unknown method '{method}': expected one of {', '.join(METHODS)}")
    return ctor(model, n_particles, seed=seed, x0=x0, **particle_options)


def estimate(method: str, model, time, Z, *, n_particles: int | None = None, seed: int = 0,
             x0=None, progress=None, window_s: float | None = None, overlap_s: float = 10.0,
             **particle_options) -> FilterResult:
    """Run ``method`` (online or offline, see the table above) over a whole recording.

    ``window_s``: estimate in windows of that many seconds, each with ``overlap_s`` seconds
    of context on either side, keeping every sample once (bounded memory for long
    recordings; :mod:`limbkin.estimators.windowed`); None: the whole recording at once.
    A recording shorter than one window is estimated whole.  ``progress`` (a wrapper of
    the per-sample loop) is used for a whole-recording run only.
    """
    if window_s is not None and len(time) and time[-1] - time[0] >= window_s:
        from .windowed import estimate_windowed

        def one(t, z, s, x):
            return estimate(method, model, t, z, n_particles=n_particles, seed=s, x0=x,
                            **particle_options)

        return estimate_windowed(one, time, Z, window_s=window_s, overlap_s=overlap_s,
                                 seed=seed, x0=x0)
    key = method.lower()
    if key in LAGGED_METHODS:
        _check_options(particle_options)
        opts = _given(particle_options, ("lag_s", "calibrated_sd", "regime_rounds", "every_s"))
        return FixedLagSmoother(model, x0=x0, **opts).smooth(time, Z, progress)
    if key in OFFLINE_METHODS:
        _check_options(particle_options)
        n = DEFAULT_PARTICLES[key] if n_particles is None else n_particles
        cls = RBPFSmoother if key == "rbpf-smoother" else MAPSmoother
        extra = ({"regime_rounds": int(particle_options["regime_rounds"])}
                 if key == "map-smoother" and "regime_rounds" in particle_options else {})
        return cls(model, n, seed=seed, x0=x0,
                            ess_threshold=particle_options.get("ess_threshold", 0.5),
                            backend=particle_options.get("backend", "numba"),
                            calibrated_sd=bool(particle_options.get("calibrated_sd", True)),
                            **extra).smooth(time, Z, progress)
    flt = make_filter(method, model, n_particles=n_particles, seed=seed, x0=x0, **particle_options)
    return filter(flt, time, Z, progress)


__all__ = ["METHODS", "ONLINE_METHODS", "OFFLINE_METHODS", "LAGGED_METHODS", "POSTURE_METHODS", "estimate",
           "RBPF", "RBPFSmoother", "MAPSmoother", "FixedLagSmoother", "RefitFilter", "RefitRBPF", "RefitPool",
           "PARTICLE_METHODS", "make_filter", "filter", "OnlineFilter", "EKF", "CEKF",
           "ParticleFilter", "CERPF", "ERPF", "Bootstrap", "Estimate", "FilterResult"]
