"""Simulated recordings (paper §IV-A): protocol motion, then sensor readings from the model.

``simulate(model, duration, rate, seed)`` returns a :class:`Recording` of noisy sensor
readings and the true states.  The motion depends on the seed only (not on the layout), so
the same seed gives the same arm movement seen through every sensor configuration, as in
the paper's comparison; short recordings hold only the protocol's first blocks (see
:mod:`limbkin.simulate.motion`).  The sensor noise stream is separate (both from
``numpy.random.SeedSequence(seed)``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..model.limb import LimbModel
from .motion import MOTION_KINDS, MOTIONS, SPEEDS, differentiate, protocol_angles, protocol_states


#: the zero-phase 4th-order low-pass of the simulated velocities pads 15 samples each side
MIN_SAMPLES = 16


@dataclass(frozen=True)
class Recording:
    """Sensor readings on a time base; ``truth`` (T, 6) when known (simulation)."""

    time: np.ndarray          # (T,) s
    Z: np.ndarray             # (T, m), NaN = missing
    channels: tuple[str, ...]
    truth: np.ndarray | None = None


def simulate(model: LimbModel, duration: float = 50.0, rate: float = 50.0, seed: int = 1,
             motion: str = "protocol") -> Recording:
    """Noisy readings of ``model``'s sensors on ``motion`` (a name of ``MOTION_KINDS``)."""
    if motion not in MOTION_KINDS:
        raise InputError(f"motion: expected one of {', '.join(MOTION_KINDS)}, got {motion!r}")
    if not duration > 0 or not rate > 0:
        raise InputError(f"duration and rate must be positive, got {duration} s and {rate} Hz")
    if int(round(duration * rate)) < MIN_SAMPLES:
        raise InputError(f"a recording needs at least {MIN_SAMPLES} samples (duration x rate = "
                         f"{duration * rate:g}): the velocities come from a zero-phase low-pass filter")
    if rate < 2 * 8.0 + 1:
        raise InputError(f"rate: expected at least 17 Hz (the motion is low-passed at 8 Hz), got {rate}")
    motion_ss, noise_ss = np.random.SeedSequence(seed).spawn(2)
    t, X = protocol_states(duration, rate, np.random.default_rng(motion_ss), motion)
    noise = np.random.default_rng(noise_ss).standard_normal((len(t), model.n_obs))
    Z = model.h(X) + noise * np.sqrt(model.R_diag)
    return Recording(t, Z, model.channels, X)


__all__ = ["MOTION_KINDS", "simulate", "Recording", "protocol_states", "protocol_angles", "differentiate",
           "MOTIONS", "SPEEDS"]
