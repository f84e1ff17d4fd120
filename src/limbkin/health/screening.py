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
from numba import njit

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


@njit(cache=True, nogil=True)
def screen_rows(time, Z, par, clock, value, start, count, Zu, out):
    """The screening of consecutive samples (module doc) in compiled code, sample by sample,
    carrying ``clock`` = (a sample seen 0/1, its time) and each channel's current run of
    equal values (``value``, ``start`` time, ``count``) in place from call to call, so that
    any split of a stream into calls gives the same rows.  ``par``: each channel's
    saturated threshold (m), its impossible one (m), then max_gap_s, stuck_s, stuck_min.
    Written per sample i: ``Zu[i]`` (unused channels NaN) and ``out[:, i]`` = (saturated
    channels, rejected channels, cut (a gap, or the stream's start) 0/1, restart (a gap) 0/1)."""
    n, m = Z.shape
    sat_at = par[:m]
    imp_at = par[m:2 * m]
    max_gap, stuck_s, stuck_min = par[2 * m], par[2 * m + 1], par[2 * m + 2]
    imp = np.zeros(m, np.bool_)
    clip = np.zeros(m, np.bool_)
    long_run = np.zeros(m, np.bool_)
    stuck = np.zeros(m, np.bool_)
    top = np.empty(m)
    for i in range(n):
        t = time[i]
        seen = clock[0] != 0.0
        before = clock[1] if seen else np.nan
        c = not (t - before <= max_gap)
        out[2, i] = c
        out[3, i] = c and seen                        # a start, not a restart
        any_long = False
        for k in range(m):
            z = Z[i, k]
            a = abs(z)
            imp[k] = a > imp_at[k]
            clip[k] = a >= sat_at[k] and not imp[k]
            new = not (z == value[k]) or c                # NaN never equals: always new
            if new:
                start[k] = t
                count[k] = 1
            else:
                count[k] += 1
            value[k] = z
            long_run[k] = not new and count[k] >= stuck_min and t - start[k] >= stuck_s
            any_long = any_long or long_run[k]
            stuck[k] = False
        if any_long:
            # stuck only if another channel changed (began a new run) after this one began
            top[:] = start
            top.sort()
            best = top[m - 1] if m > 1 else -np.inf
            second = top[m - 2] if m > 1 else -np.inf
            for k in range(m):
                other = second if start[k] == best else best
                stuck[k] = long_run[k] and other > start[k]
        ns = 0
        nr = 0
        for k in range(m):
            bad = imp[k] or stuck[k]
            ns += clip[k]
            nr += bad
            Zu[i, k] = np.nan if bad or clip[k] else Z[i, k]
        out[0, i] = ns
        out[1, i] = nr
        clock[0] = 1.0
        clock[1] = t


class StreamScreen:
    """The screening of one stream, a batch of samples at a time (module doc).

    :meth:`push` takes consecutive samples (time (n,), Z (n, m)) and returns their
    :class:`Screened` rows; ``restart`` is True at a sample that follows a gap longer
    than ``max_gap_s``.  Each channel's current run of
    equal values (its value, start time and length) is carried from batch to batch, so
    any split of a stream into batches gives the same flags.  :meth:`push_one` is the same
    for one sample (the streamed product path's), without the :class:`Screened`."""

    def __init__(self, model: LimbModel, settings: ScreenSettings | None = None):
        self.settings = (settings or ScreenSettings()).check()
        self.ranges = channel_ranges(model, self.settings)
        m = len(self.ranges)
        self._clock = np.zeros(2)                 # (a sample seen, its time)
        self._value = np.full(m, np.nan)
        self._start = np.full(m, -np.inf)
        self._count = np.zeros(m, np.int64)
        self._setup()

    def _setup(self):
        """The thresholds and the one-sample buffers (not part of the state: rebuilt when
        a pickled screen is loaded)."""
        s, m = self.settings, len(self.ranges)
        self._par = np.concatenate([(1.0 - s.margin) * self.ranges, s.impossible_factor * self.ranges,
                                    [s.max_gap_s, s.stuck_s, s.stuck_min]])
        self._t1 = np.zeros(1)
        self._z1 = np.zeros((1, m))
        self._out1 = np.zeros((4, 1), np.int64)

    def __getstate__(self):
        keep = ("settings", "ranges", "_clock", "_value", "_start", "_count")
        return {k: self.__dict__[k] for k in keep}

    def __setstate__(self, state):
        if "_clock" not in state:                 # a checkpoint of the earlier screen
            last = state.pop("_last_time")
            state["_clock"] = np.array([0.0, 0.0] if last is None else [1.0, last])
        self.__dict__.update(state)
        self._setup()

    def push(self, time, Z) -> Screened:
        time = np.ascontiguousarray(time, float).reshape(-1)
        n = len(time)
        Z = np.array(Z, float, order="C").reshape(n, len(self.ranges))
        Zu = np.empty_like(Z)
        out = np.zeros((4, n), np.int64)
        screen_rows(time, Z, self._par, self._clock, self._value, self._start, self._count, Zu, out)
        cut = out[2] != 0
        cuts = [0] + [int(i) for i in np.flatnonzero(cut) if i > 0] + [n]
        segs = tuple(slice(a, b) for a, b in zip(cuts[:-1], cuts[1:]) if b > a)
        return Screened(Zu, out[0], out[1], out[3] != 0, segs)

    def push_one(self, time: float, z):
        """One sample (time, z (m,)): (z with its unused channels NaN, a new (1, m) array;
        restart, saturated count, rejected count), as :meth:`push` of that sample."""
        z = np.asarray(z, float)
        if z.shape != self._z1.shape[1:]:
            z = z.reshape(self._z1.shape[1])
        self._t1[0] = time
        self._z1[0] = z
        zu = np.empty_like(self._z1)
        o = self._out1
        screen_rows(self._t1, self._z1, self._par, self._clock, self._value, self._start,
                    self._count, zu, o)
        return zu, bool(o[3, 0]), int(o[0, 0]), int(o[1, 0])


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
