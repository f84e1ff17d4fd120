"""The user's entry points: read a recording, pick a method by mode, estimate.

Modes, not methods: ``offline`` (the whole recording is there: the most accurate method for
the layout), ``lagged`` (the data stream in and each answer may come a few seconds late)
and ``online`` (each sample answered at once).  :func:`recommend` names the method and
transition a mode uses for a layout, from the table in ``recommendations.toml`` (each entry
pointing at the generated results page that measured it); ``method=`` / ``transition=``
override it.
"""
from __future__ import annotations

import json
import sys
import tomllib
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import NamedTuple

import numpy as np

from . import registry
from .errors import InputError
from .estimators import estimate as run_method
from .estimators.results import FilterResult
from .model import LimbModel, with_regimes
from .model.regimes import BUILTIN

MODES = ("offline", "lagged", "online")
#: the kind of method each mode may use
MODE_KINDS = {"offline": ("offline", "lagged", "online"), "lagged": ("lagged", "online"),
              "online": ("online",)}
#: offline methods estimate in windows of this many seconds by default (bounded memory)
DEFAULT_OFFLINE_WINDOW = 300.0
TABLE = Path(__file__).with_name("recommendations.toml")


class Recommendation(NamedTuple):
    """The method and transition a mode uses for a layout, why, and where it was measured."""

    method: str
    transition: str
    why: str
    evidence: str


@dataclass(frozen=True)
class Recording:
    """One recording: time stamps (T,), observations Z (T, m) in the model's channel order
    (NaN: missing), and the layout's model."""

    time: np.ndarray
    Z: np.ndarray
    model: LimbModel
    source: str = ""


@lru_cache(maxsize=None)
def _table() -> dict:
    return tomllib.loads(TABLE.read_text())


def sensor_group(model: LimbModel) -> str:
    """``both-segments`` when a sensor sits on the upper arm, else ``distal-only``."""
    return "both-segments" if any(s.segment == "upper" for s in model.sensors) else "distal-only"


def _model(layout) -> LimbModel:
    return layout if isinstance(layout, LimbModel) else LimbModel.load(layout)


def recommend(layout, mode: str = "offline") -> Recommendation:
    """The recommended method and transition for ``layout`` (a preset name, a layout .toml
    or a :class:`LimbModel`) in ``mode``."""
    if mode not in MODES:
        raise InputError(f"mode: expected one of {', '.join(MODES)}, got {mode!r}")
    return Recommendation(**_table()[sensor_group(_model(layout))][mode])


def with_transition(model: LimbModel, transition: str | None) -> LimbModel:
    """``model`` under ``transition``: ``layout`` (or None) keeps the layout's own, a built-in
    name (``human-adl``, ``human``, or either with ``-reverting``) puts those regimes on it."""
    if transition in (None, "layout"):
        return model
    if transition not in BUILTIN:
        raise InputError(f"transition: expected one of {', '.join(registry.TRANSITIONS)}, got {transition!r}")
    return with_regimes(model, BUILTIN[transition])


def choose(model: LimbModel, mode: str = "offline", method: str | None = None,
           transition: str | None = None) -> tuple[str, str]:
    """(method, transition) to run: the recommendation for the model's sensors and ``mode``,
    with ``method`` / ``transition`` as overrides.  A layout that carries its own regimes
    keeps them unless a transition is named.  The method must suit the mode and accept the
    transition."""
    rec = recommend(model, mode)
    if method is None:
        method = rec.method
        if transition is None:
            transition = "layout" if model.regimes is not None else rec.transition
    info = registry.method_info(method)
    transition = transition or "layout"
    if info.kind not in MODE_KINDS[mode]:
        raise InputError(f"method '{info.name}' is {info.kind} and cannot answer in mode '{mode}' "
                         f"(methods for it: {', '.join(registry.names(MODE_KINDS[mode][0]))})")
    if transition not in info.transitions:
        raise InputError(f"method '{info.name}' does not take transition '{transition}' "
                         f"(it takes {', '.join(info.transitions)})")
    return info.name, transition


def read_recording(path, layout="I2A", report=None) -> Recording:
    """A recording in the core CSV format, or a raw export read through a layout .toml's
    ``[recording]`` mapping (its repair summary printed to stderr, and saved as JSON to
    ``report`` if given)."""
    from .io import read_recording as read_csv
    from .io.raw import format_from_toml, read_raw

    model = _model(layout)
    fmt = (format_from_toml(layout) if isinstance(layout, (str, Path))
           and str(layout).lower().endswith(".toml") else None)
    if fmt is None or _is_core_recording(path, model.channels):
        t, Z = read_csv(path, model.channels)
        return Recording(t, Z, model, str(path))
    t, Z, reports = read_raw(path, fmt, model)
    summary = {}
    for name, rep in reports.items():
        if rep is not None:
            print(f"limbkin: {rep.summary(name)}", file=sys.stderr)
            summary[name] = rep.as_dict()
    if report:
        Path(report).write_text(json.dumps({"recording": str(path), "rate": fmt.rate,
                                            "samples": len(t), "sensors": summary}, indent=1))
    return Recording(t, Z, model, str(path))


def _is_core_recording(path, channels) -> bool:
    """True if the file's header is the core recording format (time, then the channels)."""
    try:
        with open(path, newline="", encoding="utf-8-sig", errors="replace") as fh:
            head = [c.strip() for c in fh.readline().split(",")]
    except OSError:
        return False
    return bool(head) and head[0] == "time" and set(channels) <= set(head)


def window_for(method: str, window_s="auto"):
    """The windows ``method`` estimates in: ``"auto"`` gives 300 s windows to offline
    methods (bounded memory) and the whole recording to the others; a number of seconds
    or None (the whole recording) is kept."""
    if window_s == "auto":
        return DEFAULT_OFFLINE_WINDOW if registry.method_info(method).kind == "offline" else None
    return window_s


def estimate(recording: Recording, mode: str = "offline", *, method: str | None = None,
             transition: str | None = None, n_particles: int | None = None, seed: int = 0,
             x0=None, window_s="auto", progress=None, screening=None, health=None,
             **options) -> FilterResult:
    """Estimate a recording's kinematics with the mode's recommended method (or ``method``).

    The input is screened and every answer checked (:mod:`limbkin.health`): saturated,
    impossible and stuck channels are not used, a time gap longer than the screening's
    ``max_gap_s`` restarts the estimate from the prior, no standard deviation is below the
    floor, and ``result.health`` holds each sample's NIS and flags.
    ``window_s``: ``"auto"`` estimates offline methods in windows of 300 s (bounded memory)
    and the others whole; a number of seconds, or None for the whole recording.
    ``screening`` / ``health``: :class:`~limbkin.health.ScreenSettings` /
    :class:`~limbkin.health.HealthSettings` (None: the defaults).
    ``options``: the method's settings (``limbkin methods`` lists them).
    """
    from .health import guarded_estimate

    name, tr = choose(recording.model, mode, method, transition)
    model = with_transition(recording.model, tr)
    registry.method_info(name).build_settings(options)    # an unknown option fails first
    window = window_for(name, window_s)

    def run(t, Z, s, x):
        return run_method(name, model, t, Z, n_particles=n_particles, seed=s, x0=x,
                          progress=progress, window_s=window, **options)

    return guarded_estimate(run, model, recording.time, recording.Z, seed=seed, x0=x0,
                            screening=screening, health=health)


def online_filter(layout, mode: str = "online", *, method: str | None = None,
                  transition: str | None = None, n_particles: int | None = None, seed: int = 0,
                  x0=None, **options):
    """The raw streaming estimator for ``layout``: an online filter (``step(z, t)`` answers
    each sample) for mode ``online``, the fixed-lag smoother (``push(z, t)`` returns the
    answers that became final, ``flush()`` the rest) for mode ``lagged``.  No screening or
    health checks: :func:`stream` is the product path (what :func:`estimate` gives)."""
    if mode == "offline":
        raise InputError("online_filter: mode 'offline' needs the whole recording; use estimate()")
    model = _model(layout)
    name, tr = choose(model, mode, method, transition)
    return registry.METHODS[name].make(with_transition(model, tr), n_particles=n_particles,
                                       seed=seed, x0=x0, **options)


def stream(layout, mode: str = "online", *, method: str | None = None,
           transition: str | None = None, n_particles: int | None = None, seed: int = 0,
           x0=None, screening=None, health=None, **options):
    """A streaming estimator on the product path (:class:`limbkin.health.GuardedStream`):
    ``push(z, t)`` returns the answers that became final (one per sample online; ``lag_s``
    late in mode ``lagged``), ``flush()`` the rest.  Its answers equal those of
    :func:`estimate` on the same samples: screened, restarted after gaps, jump-limited,
    floored and flagged."""
    from .health import GuardedStream

    if mode == "offline":
        raise InputError("stream: mode 'offline' needs the whole recording; use estimate()")
    model = _model(layout)
    name, tr = choose(model, mode, method, transition)
    info = registry.METHODS[name]
    info.build_settings(options)
    md = with_transition(model, tr)
    make = MethodMaker(name, md, n_particles, dict(options))
    return GuardedStream(make, md, info.kind, seed=seed, x0=x0, screening=screening, health=health)


@dataclass(frozen=True)
class MethodMaker:
    """Builds ``method`` on ``model`` for a seed and an initial state: what a stream calls
    at each segment (a plain object, so a stream can be pickled for a checkpoint)."""

    method: str
    model: LimbModel
    n_particles: int | None
    options: dict

    def __call__(self, seed: int, x0=None):
        return registry.METHODS[self.method].make(self.model, n_particles=self.n_particles,
                                                  seed=seed, x0=x0, **self.options)
