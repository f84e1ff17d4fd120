"""Stress recordings: the motions and sensor faults that break estimators in daily wear.

Each case is a function of (model, seed) registered in :data:`STRESS_CASES`; it returns a
:class:`StressCase`: a recording (time stamps as the device wrote them, readings with the
fault applied), the true states, the screening settings the case is meant to be read with,
and the samples where a flag must be raised (``expect``: flag name -> (T,) bool).

The truths are built from angle functions (their rates and accelerations by
:func:`limbkin.simulate.motion.differentiate`), the readings from the model's observation
function (eqs. 3-5, 10-12) plus white noise of the layout's R, so a case is exact and
independent of the motion generators the estimators' fitted parts were trained on.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..model.limb import LimbModel
from .motion import differentiate

RATE = 50.0
G = 9.80665
#: the length of the short cases (s)
CASE_S = 12.0


@dataclass(frozen=True)
class StressCase:
    """One stress recording (module doc)."""

    name: str
    time: np.ndarray
    Z: np.ndarray
    truth: np.ndarray
    screening: dict = field(default_factory=dict)   # ScreenSettings fields for this case
    expect: dict = field(default_factory=dict)      # flag -> (T,) bool: must be raised there
    note: str = ""


STRESS_CASES: dict = {}


def stress_case(name: str, note: str):
    """Register a stress-case builder ``fn(model, rng) -> (time, Z, truth, screening, expect)``."""
    def deco(fn):
        def build(model: LimbModel, seed: int = 0) -> StressCase:
            rng = np.random.default_rng(np.random.SeedSequence([seed, len(name)]))
            t, Z, X, scr, exp = fn(model, rng)
            return StressCase(name, t, Z, X, scr, exp, note)

        build.__doc__ = note
        STRESS_CASES[name] = build
        return fn
    return deco


def _states(t, phi1, phi2):
    om1, al1 = differentiate(phi1, RATE)
    om2, al2 = differentiate(phi2, RATE)
    return np.column_stack([phi1, om1, al1, phi2, om2, al2])


def _readings(model, X, rng):
    return model.h(X) + rng.standard_normal((len(X), model.n_obs)) * np.sqrt(model.R_diag)


def _base(seconds):
    return np.arange(int(round(seconds * RATE))) / RATE


def _reaching(model, rng, seconds=CASE_S):
    """Time base, true states and readings of free reaching (:func:`_reach`) for ``seconds``."""
    t = _base(seconds)
    X = _states(t, *_reach(t, rng))
    return t, X, _readings(model, X, rng)


def _reach(t, rng, lo1=0.0, hi1=2.2, lo2=0.1, hi2=2.0, move_s=1.2, hold_s=(0.5, 2.0)):
    """Minimum-jerk moves between random postures with random holds."""
    p1, p2 = np.empty_like(t), np.empty_like(t)
    a1, a2 = rng.uniform(lo1, hi1), rng.uniform(lo2, hi2)
    i = 0
    while i < len(t):
        b1, b2 = rng.uniform(lo1, hi1), rng.uniform(lo2, hi2)
        n_move = int(move_s * RATE)
        s = np.linspace(0, 1, n_move)
        mj = 10 * s**3 - 15 * s**4 + 6 * s**5
        seg1, seg2 = a1 + (b1 - a1) * mj, a2 + (b2 - a2) * mj
        n_hold = int(rng.uniform(*hold_s) * RATE)
        seg1 = np.concatenate([seg1, np.full(n_hold, b1)])
        seg2 = np.concatenate([seg2, np.full(n_hold, b2)])
        k = min(len(seg1), len(t) - i)
        p1[i:i + k], p2[i:i + k] = seg1[:k], seg2[:k]
        i += k
        a1, a2 = b1, b2
    return p1, p2


@stress_case("fast-at-bounds", "fast swings reaching both angles' bounds (upper arm -0.45 to 3.05 rad, "
             "elbow 0.05 to 3.0 rad at 0.7 Hz)")
def _fast(model, rng):
    t = _base(CASE_S)
    ph = rng.uniform(0, 2 * np.pi)
    phi1 = 1.3 - 1.75 * np.cos(2 * np.pi * 0.7 * t + ph)
    phi2 = 1.525 - 1.475 * np.cos(2 * np.pi * 0.9 * t)
    X = _states(t, phi1, phi2)
    return t, _readings(model, X, rng), X, {}, {}


@stress_case("long-hold", "a reach, then the arm held still for 90 s, then another reach")
def _hold(model, rng):
    t = _base(100.0)
    p1, p2 = _reach(t[:250], rng)
    phi1 = np.concatenate([p1, np.full(len(t) - 500, p1[-1]), np.linspace(p1[-1], 0.3, 250)])
    phi2 = np.concatenate([p2, np.full(len(t) - 500, p2[-1]), np.linspace(p2[-1], 1.2, 250)])
    X = _states(t, phi1, phi2)
    return t, _readings(model, X, rng), X, {}, {}


@stress_case("overhead", "the arm raised above the head: upper-arm angle near pi, its bound")
def _overhead(model, rng):
    t = _base(CASE_S)
    phi1 = 2.95 + 0.17 * np.sin(2 * np.pi * 0.4 * t) ** 2 - 0.05 * np.cos(2 * np.pi * 0.13 * t)
    phi1 = np.minimum(phi1, np.pi - 1e-3)
    phi2 = 0.6 + 0.5 * np.sin(2 * np.pi * 0.3 * t) ** 2
    X = _states(t, phi1, phi2)
    return t, _readings(model, X, rng), X, {}, {}


@stress_case("saturation", "fast moves read by a +-2 g accelerometer: readings clipped at the range")
def _saturation(model, rng):
    t = _base(CASE_S)
    phi1 = 1.0 - 0.9 * np.cos(2 * np.pi * 0.6 * t)
    phi2 = 1.5 - 1.3 * np.cos(2 * np.pi * 1.1 * t)
    X = _states(t, phi1, phi2)
    Z = _readings(model, X, rng)
    rng_ms2 = 2.0 * G
    clipped = np.abs(Z) >= rng_ms2
    acc = np.array([s.kind == "accelerometer" for s in model.sensors for _ in s.channels])
    clipped &= acc[None, :]
    Z = np.where(clipped, np.sign(Z) * rng_ms2, Z)
    return t, Z, X, {"acc_range_g": 2.0}, {"saturated": clipped.any(axis=1)}


@stress_case("impossible", "physically impossible readings (1e308, -1e12, 5e3 m/s^2) at random samples")
def _impossible(model, rng):
    t, X, Z = _reaching(model, rng)
    rows = rng.choice(len(t), 12, replace=False)
    cols = rng.integers(0, model.n_obs, 12)
    Z[rows, cols] = rng.choice([1e308, -1e12, 5e3], 12)
    bad = np.zeros(len(t), bool)
    bad[rows] = True
    return t, Z, X, {}, {"rejected": bad}


@stress_case("stuck", "one channel frozen at its last value for 6 s while the arm moves")
def _stuck(model, rng):
    t, X, Z = _reaching(model, rng)
    a, b = 200, 500
    Z[a:b, 0] = Z[a, 0]
    must = np.zeros(len(t), bool)
    must[a + int(RATE) + 1:b] = True        # flagged once frozen for the screening's stuck_s (1 s)
    return t, Z, X, {}, {"rejected": must}


@stress_case("dropout", "the first sensor drops out for a minute, then returns")
def _dropout(model, rng):
    t, X, Z = _reaching(model, rng, 70.0)
    a, b = 250, 250 + int(60 * RATE)
    Z[a:b, model.sensor_slices[0]] = np.nan
    must = np.zeros(len(t), bool)
    must[a:b] = True
    return t, Z, X, {}, {"missing": must}


@stress_case("clock-fast", "the device's sample clock runs 1 % fast: time stamps 1 % longer than the truth's")
def _clock(model, rng):
    t, X, Z = _reaching(model, rng)
    return t * 1.01, Z, X, {}, {}


@stress_case("time-gap", "the time stamps jump by 1000 s after 6 s (the device slept)")
def _gap(model, rng):
    t, X, Z = _reaching(model, rng)
    tt = t.copy()
    tt[300:] += 1000.0
    must = np.zeros(len(t), bool)
    must[300] = True
    return tt, Z, X, {}, {"restart": must}


@stress_case("unusual-start", "the recording starts with the arm overhead and the elbow folded")
def _start(model, rng):
    t = _base(CASE_S)
    p1, p2 = _reach(t, rng)
    ramp = np.clip(t / 3.0, 0, 1)
    phi1 = 2.9 * (1 - ramp) + p1 * ramp
    phi2 = 2.6 * (1 - ramp) + p2 * ramp
    X = _states(t, phi1, phi2)
    return t, _readings(model, X, rng), X, {}, {}


def _minjerk_path(tau):
    """Minimum-jerk profile s(tau) and its first two derivatives in tau, tau in [0, 1]."""
    s = tau**3 * (10 - 15 * tau + 6 * tau**2)
    ds = 30 * tau**2 * (1 - tau) ** 2
    dds = 60 * tau - 180 * tau**2 + 120 * tau**3
    return s, ds, dds


def daily_life(model: LimbModel, seed: int = 0, rate: float = RATE, chunk_s: float = 60.0,
               hold_mean_s: float = 12.0):
    """An endless continuous recording of everyday arm use, in chunks: minimum-jerk moves of
    0.8-2 s between random postures (upper arm 0-2 rad, elbow 0.1-2 rad), each followed by
    a hold of exponential length (mean ``hold_mean_s``, at most 120 s), so that most of the
    time the arm is still, as in daily wear.  The states are exact (analytic derivatives of
    the moves), the readings the model's plus white noise of R.  Yields (time (n,), Z (n, m),
    truth (n, 6)) per ``chunk_s`` seconds, forever; same seed, same stream."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 7]))
    n_chunk = int(round(chunk_s * rate))
    k = 0
    pos = np.array([rng.uniform(0.0, 2.0), rng.uniform(0.1, 2.0)])
    plan_end, plan = 0.0, []            # [(t0, duration, from, to)] moves; holds between them
    while True:
        t = (k + np.arange(n_chunk)) / rate
        while plan_end <= t[-1]:
            move = rng.uniform(0.8, 2.0)
            target = np.array([rng.uniform(0.0, 2.0), rng.uniform(0.1, 2.0)])
            plan.append((plan_end, move, pos, target))
            pos = target
            plan_end += move + min(rng.exponential(hold_mean_s), 120.0)
        X = np.zeros((n_chunk, 6))
        X[:, 0], X[:, 3] = plan[0][2]
        for t0, dur, a, b in plan:
            after = t >= t0
            X[after, 0], X[after, 3] = b[0], b[1]
            inside = after & (t < t0 + dur)
            if inside.any():
                s, ds, dds = _minjerk_path((t[inside] - t0) / dur)
                for j, c in enumerate((0, 3)):
                    d = b[j] - a[j]
                    X[inside, c] = a[j] + d * s
                    X[inside, c + 1] = d * ds / dur
                    X[inside, c + 2] = d * dds / dur**2
        plan = [p for p in plan if p[0] + p[1] > t[-1]] or plan[-1:]
        yield t, _readings(model, X, rng), X
        k += n_chunk
