"""Sagittal-plane arm motion for simulation studies (paper §IV-A, protocol of §V-A).

The protocol is a sequence of three motions -- *forearm only*, *straight arm*, *reaching* --
each repeated at *slow*, *intermediate* and *very fast* speed, so nine equal blocks fill the
recording.  Inside a block the limb leaves a rest posture for a target posture and comes
back, again and again, along minimum-jerk profiles (Flash & Hogan 1985), with short pauses;
a slow postural sway (a few sinusoids of 0.2-0.8 Hz, about 0.02 rad) is added on top.

Recordings shorter than 18 s hold only the first ``duration // 2`` blocks (at least one),
so that every block lasts at least 2 s and its movements stay within human ranges.

Speeds (duration of one movement, out or back; each draw varies by +-15 %):

============ ====== ============= ==========
motion       slow   intermediate  very fast
============ ====== ============= ==========
forearm only 1.4 s  0.8 s         0.4 s
straight arm 1.6 s  0.9 s         0.55 s
reaching     1.6 s  0.9 s         0.55 s
============ ====== ============= ==========

Amplitudes (rad, each drawn per block within the ranges below) keep the limb inside the
human ranges of §IV-C (phi1 in [-pi/6, pi], elbow phi2 in [0, pi], |omega| < 10 rad/s,
alpha1 in [-40, 70], |alpha2| < 100 rad/s^2).

Besides the protocol, :data:`MOTION_KINDS` offers free ``reaching`` (minimum-jerk moves of
both joints between random postures, with holds) and ``sinusoidal`` motion (three sinusoids
per joint), the harder test motions of the upper-arm/elbow split.

Angular velocities and accelerations are obtained as in the paper: numerical
differentiation (``numpy.gradient``) of the angles, followed by a zero-phase 4th-order
Butterworth low-pass filter at 8 Hz (``scipy.signal.filtfilt``).
"""
from __future__ import annotations

import numpy as np
from scipy.signal import butter, filtfilt

SPEEDS = ("slow", "intermediate", "very fast")
MOTIONS = ("forearm only", "straight arm", "reaching")
_T = {"forearm only": (1.4, 0.8, 0.4), "straight arm": (1.6, 0.9, 0.55), "reaching": (1.6, 0.9, 0.55)}
LOWPASS_HZ = 8.0
MIN_BLOCK_S = 2.0


def _minjerk(s):
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s * s)


def _postures(motion, rng):
    """(rest, target) postures [phi1, phi2] for one block."""
    u = rng.uniform
    if motion == "forearm only":
        p1 = u(0.0, 0.3)
        return np.array([p1, u(0.1, 0.3)]), np.array([p1, u(1.4, 2.0)])
    if motion == "straight arm":
        p2 = u(0.08, 0.2)
        return np.array([u(0.0, 0.15), p2]), np.array([u(1.1, 1.6), p2])
    return np.array([u(0.05, 0.25), u(1.3, 1.7)]), np.array([u(0.9, 1.3), u(0.15, 0.4)])


def protocol_angles(duration: float, rate: float, rng: np.random.Generator):
    """Time stamps (T,) and angles phi1, phi2 (T,) of one protocol run."""
    n = int(round(duration * rate))
    t = np.arange(n) / rate
    phi = np.zeros((n, 2))
    blocks = [(m, k) for m in MOTIONS for k in range(3)]
    # blocks shorter than MIN_BLOCK_S cannot move within human ranges: short recordings
    # hold only the first blocks of the protocol
    blocks = blocks[:max(1, min(len(blocks), int(duration // MIN_BLOCK_S)))]
    edges = np.linspace(0.0, duration, len(blocks) + 1)
    prev_rest = None
    for (motion, k), t0, t1 in zip(blocks, edges[:-1], edges[1:]):
        rest, target = _postures(motion, rng)
        sel = (t >= t0) & (t < t1)
        tt = t[sel] - t0
        seg = np.tile(rest, (tt.size, 1))
        span = t1 - t0
        # transition from the previous block's rest posture (at rest at both ends)
        t_tr = min(0.8, 0.45 * span)
        if prev_rest is not None:
            s = _minjerk(tt / t_tr)[:, None]
            seg = prev_rest + (rest - prev_rest) * s
        tc = t_tr + 0.1  # movements start after the transition
        while True:
            T = _T[motion][k] * rng.uniform(0.85, 1.15)
            pause = rng.uniform(0.15, 0.5)
            if tc + 2 * T + pause > span - 0.2:
                break
            go = _minjerk((tt - tc) / T)[:, None]
            back = _minjerk((tt - tc - T - pause) / T)[:, None]
            seg = seg + (target - rest) * (go - back)
            tc += 2 * T + 2 * pause
        phi[sel] = seg
        prev_rest = rest
    return t, *_sway(phi, t, rng)


def differentiate(angle, rate, cutoff_hz: float = LOWPASS_HZ):
    """omega, alpha from an angle series: np.gradient twice, each low-passed (Butterworth 4,
    zero phase).  Used by the simulator and by reference-kinematics code."""
    b, a = butter(4, cutoff_hz / (0.5 * rate))
    om = filtfilt(b, a, np.gradient(angle, 1.0 / rate))
    al = filtfilt(b, a, np.gradient(om, 1.0 / rate))
    return om, al


def reaching_angles(duration: float, rate: float, rng: np.random.Generator):
    """Time stamps and angles of free reaching: the arm goes from posture to posture.

    Each movement is a minimum-jerk path of both joints at once from the current posture to
    a target drawn uniformly in phi1 in [0, 1.5] rad (shoulder flexion), phi2 in [0.1, 2.2]
    rad (elbow flexion), lasting 0.6-1.5 s; the arm then holds the target for 0.2-1.5 s.
    The first movement starts from a random posture after a 0.5-1 s hold.  The same
    postural sway as the protocol's is added.
    """
    n = int(round(duration * rate))
    t = np.arange(n) / rate
    cur = np.array([rng.uniform(0.0, 1.5), rng.uniform(0.1, 2.2)])
    phi = np.tile(cur, (n, 1))
    tc = rng.uniform(0.5, 1.0)
    while tc < duration:
        target = np.array([rng.uniform(0.0, 1.5), rng.uniform(0.1, 2.2)])
        T = rng.uniform(0.6, 1.5)
        s = _minjerk((t - tc) / T)[:, None]
        sel = t >= tc
        phi[sel] = cur + (target - cur) * s[sel]
        cur = target
        tc += T + rng.uniform(0.2, 1.5)
    return t, *_sway(phi, t, rng)


def sinusoidal_angles(duration: float, rate: float, rng: np.random.Generator):
    """Time stamps and angles of smooth oscillating arm motion.

    Each joint follows a centre plus three sinusoids: frequencies 0.15-0.8 Hz, amplitudes
    drawn so that phi1 spans at most [0, 1.5] rad and phi2 [0.1, 2.2] rad (centres 0.75 and
    1.15 rad, amplitudes summing to at most 0.7 and 0.95 rad), random phases.
    """
    n = int(round(duration * rate))
    t = np.arange(n) / rate
    phi = np.empty((n, 2))
    for j, (centre, reach) in enumerate(((0.75, 0.7), (1.15, 0.95))):
        amp = rng.dirichlet(np.ones(3)) * reach * rng.uniform(0.6, 1.0)
        freq = rng.uniform(0.15, 0.8, 3)
        ph = rng.uniform(0.0, 2.0 * np.pi, 3)
        phi[:, j] = centre + np.sum(amp * np.sin(2.0 * np.pi * freq * t[:, None] + ph), axis=1)
    return t, phi[:, 0], phi[:, 1]


def _sway(phi, t, rng):
    for j in range(2):
        for _ in range(3):
            f = rng.uniform(0.2, 0.8)
            phi[:, j] += rng.uniform(0.003, 0.008) * np.sin(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi))
    phi[:, 1] = np.maximum(phi[:, 1], 0.02)
    return phi[:, 0], phi[:, 1]


#: Motion generators by name: ``name -> f(duration, rate, rng) -> (t, phi1, phi2)``.
MOTION_KINDS = {"protocol": protocol_angles, "reaching": reaching_angles,
                "sinusoidal": sinusoidal_angles}


def protocol_states(duration: float = 50.0, rate: float = 50.0, rng=None, motion: str = "protocol"):
    """True states (T, 6) [phi1, omega1, alpha1, phi2, omega2, alpha2] and time stamps.

    ``motion``: a name of :data:`MOTION_KINDS` (the paper's protocol by default).
    """
    rng = np.random.default_rng(rng)
    t, p1, p2 = MOTION_KINDS[motion](duration, rate, rng)
    o1, a1 = differentiate(p1, rate)
    o2, a2 = differentiate(p2, rate)
    return t, np.stack([p1, o1, a1, p2, o2, a2], axis=1)
