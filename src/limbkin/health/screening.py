"""Input screening: what a sensor stream may not be trusted with, found before estimating.

Each sample's channels are checked against what a worn accelerometer / gyroscope can
report; a channel that fails is *not used* at that sample (the estimators see it as
missing, so its weight in every update is zero) and the sample is flagged with why:

* **saturated**: ``|value| >= (1 - margin) * range`` (accelerometers ``acc_range_g`` g,
  default 8 g; gyroscopes ``gyro_range`` rad/s, default 2000 deg/s).  A clipped reading
  only says "at least the range", so using it as a measurement would bias the estimate
  towards a smaller acceleration; it is dropped instead.
* **rejected**: physically impossible (``|value| > impossible_factor * range``, e.g.
  1e308 m/s^2: no sensor of that range can report it), or **stuck**: the channel has
  repeated exactly the same value for ``stuck_s`` seconds (and at least ``stuck_min``
  samples) while another channel of the recording changed.  A real sensor's noise makes
  exact repeats rare; a channel frozen while the others move is a dead channel.  Flagging
  starts at the sample where the run becomes long enough (a stream cannot know earlier).
* **gaps**: a time step longer than ``max_gap_s`` splits the recording into segments.
  Each segment is estimated from the prior (the first from ``x0`` if given) and its first
  sample is flagged ``restart``: coasting a motion model through seconds of nothing would
  report an extrapolation as an estimate.

The same rules run on a whole recording (:func:`screen`) and on a stream one batch at a
time (:class:`StreamScreen`); both give the same flags (tested).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..model.limb import LimbModel

G = 9.80665


@dataclass(frozen=True)
class ScreenSettings:
    """Sensor ranges and the limits of the screening (module doc)."""

    acc_range_g: float = 8.0
    gyro_range: float = math.radians(2000.0)
    margin: float = 0.005
    impossible_factor: float = 1.5
    stuck_s: float = 1.0
    stuck_min: int = 10
    max_gap_s: float = 3.0

    def check(self) -> "ScreenSettings":
        for name in ("acc_range_g", "gyro_range", "impossible_factor", "stuck_s", "max_gap_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError(f"screening {name}: expected a positive number, got {v!r}")
        if not 0 <= self.margin < 1:
            raise InputError(f"screening margin: expected a fraction in [0, 1), got {self.margin!r}")
        if self.impossible_factor < 1:
            raise InputError(f"screening impossible_factor: expected >= 1, got {self.impossible_factor!r}")
        return self


def channel_ranges(model: LimbModel, settings: ScreenSettings) -> np.ndarray:
    """Full-scale range (m,) of each observation channel, in its unit."""
    acc = settings.acc_range_g * G
    return np.array([acc if s.kind == "accelerometer" else settings.gyro_range
                     for s in model.sensors for _ in s.channels], float)


@dataclass(frozen=True)
class Screened:
    """A screened recording: ``Z`` with every channel not to be used set to NaN, and per
    sample (T,) the number of channels ``saturated`` and ``rejected`` (impossible or
    stuck), ``restart`` (True at the first sample of each segment after a gap) and the
    ``segments`` (slices) the recording is estimated in."""

    Z: np.ndarray
    saturated: np.ndarray
    rejected: np.ndarray
    restart: np.ndarray
    segments: tuple


def _value_flags(Z, ranges, s: ScreenSettings):
    """(saturated, impossible) boolean (T, m) masks of the finite values of Z."""
    a = np.abs(Z)
    with np.errstate(invalid="ignore"):
        impossible = a > s.impossible_factor * ranges
        saturated = (a >= (1.0 - s.margin) * ranges) & ~impossible
    return saturated, impossible


class StreamScreen:
    """The screening of one stream, a batch of samples at a time (module doc).

    :meth:`push` takes consecutive samples (time (n,), Z (n, m)) and returns their
    :class:`Screened` rows; ``restart`` is True at a sample that follows a gap longer
    than ``max_gap_s``.  Each channel's current run of
    equal values (its value, start time and length) is carried from batch to batch, so
    any split of a stream into batches gives the same flags."""

    def __init__(self, model: LimbModel, settings: ScreenSettings | None = None):
        self.settings = (settings or ScreenSettings()).check()
        self.ranges = channel_ranges(model, self.settings)
        m = len(self.ranges)
        self._last_time = None
        self._value = np.full(m, np.nan)
        self._start = np.full(m, -np.inf)
        self._count = np.zeros(m, np.int64)

    def push(self, time, Z) -> Screened:
        s = self.settings
        time = np.asarray(time, float).reshape(-1)
        n = len(time)
        Z = np.array(Z, float).reshape(n, len(self.ranges))
        sat, imp = _value_flags(Z, self.ranges, s)
        before = np.concatenate([[np.nan if self._last_time is None else self._last_time], time[:-1]])
        cut = ~(time - before <= s.max_gap_s)              # a gap (or the stream's start)
        restart = cut.copy()
        if self._last_time is None and n:
            restart[0] = False                              # a start, not a restart
        prev = np.vstack([self._value[None, :], Z[:-1]])
        new = ~(Z == prev) | cut[:, None]               # NaN never equals: always new
        idx = np.arange(n)[:, None]
        si = np.maximum.accumulate(np.where(new, idx, -1), axis=0)
        carried = si < 0
        start = np.where(carried, self._start[None, :], time[np.maximum(si, 0)])
        count = np.where(carried, self._count[None, :] + idx + 1, idx - si + 1)
        long_run = ~new & (count >= s.stuck_min) & (time[:, None] - start >= s.stuck_s)
        stuck = np.zeros_like(long_run)
        if long_run.any():
            # stuck only if another channel changed (began a new run) after this one began
            top = np.sort(start, axis=1)
            m = start.shape[1]
            best = top[:, -1:] if m > 1 else np.full((n, 1), -np.inf)
            second = top[:, -2:-1] if m > 1 else np.full((n, 1), -np.inf)
            other_latest = np.where(start == best, second, best)
            stuck = long_run & (other_latest > start)
        if n:
            self._last_time = float(time[-1])
            self._value, self._start, self._count = Z[-1].copy(), start[-1].copy(), count[-1].copy()
        rejected = imp | stuck
        Zu = np.where(sat | rejected, np.nan, Z)
        cuts = [0] + [int(i) for i in np.flatnonzero(cut) if i > 0] + [n]
        segs = tuple(slice(a, b) for a, b in zip(cuts[:-1], cuts[1:]) if b > a)
        return Screened(Zu, sat.sum(1).astype(np.int64), rejected.sum(1).astype(np.int64),
                        restart, segs)


def screen(model: LimbModel, time, Z, settings: ScreenSettings | None = None) -> Screened:
    """Screen a whole recording (module doc); ``segments`` are its stretches between gaps."""
    time = np.asarray(time, float)
    Z = np.asarray(Z, float)
    if Z.ndim != 2 or Z.shape[0] != time.shape[0]:
        raise InputError("observations must be a (T, m) array with one row per time stamp")
    if Z.shape[1] != model.n_obs:
        raise InputError(f"observations have {Z.shape[1]} channels, the layout expects "
                         f"{model.n_obs} ({', '.join(model.channels)})")
    return StreamScreen(model, settings).push(time, Z)
