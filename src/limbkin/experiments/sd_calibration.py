"""How the built-in ``HUMAN`` regime model's sd factors were fitted (and how to refit them).

The RBPF methods' raw standard deviations are too small on simulated arm motion (their
+-1 sd bands held the truth 40-50 % of the time instead of 68 %): the regime model is a
Gaussian-mixture approximation of movement, and the errors it leaves are heavier-tailed
than a Gaussian.  :func:`fit_human_sd_scale` runs ``rbpf`` and ``rbpf-smoother`` (HUMAN
regimes, I2A, default particle counts, started from the true first state as in the
simulation study) on simulated protocol, reaching and sinusoidal motion, 50 s at 50 Hz,
*training* seeds 1000-1003 (the evaluation seeds of ``limbkin reproduce`` are 0-9), and fits
the factors with :func:`limbkin.calibration.calibrate_sd`.  It takes a few minutes; the
result is stored in :data:`limbkin.model.regimes.HUMAN`.
"""
from __future__ import annotations

from ..calibration import calibrate_sd
from ..model import LimbModel, with_regimes
from ..model.regimes import SD_SCALE_METHODS, Regimes
from ..simulate import MOTION_KINDS, simulate

TRAINING_SEEDS = (1000, 1001, 1002, 1003)


def fit_human_sd_scale(regimes: Regimes, seeds=TRAINING_SEEDS, motions=MOTION_KINDS,
                       layout: str = "I2A", duration: float = 50.0, rate: float = 50.0) -> Regimes:
    """``regimes`` with sd factors for ``rbpf`` and ``rbpf-smoother`` fitted on simulated
    training motion (module doc); each run's filter seed is its recording's seed."""
    sensors = LimbModel.preset(layout)
    recs, run_seeds = [], []
    for motion in motions:
        for s in seeds:
            r = simulate(sensors, duration, rate, seed=s, motion=motion)
            recs.append((r.time, r.Z, r.truth))
            run_seeds.append(s)
    model = with_regimes(sensors, regimes)
    fitted = calibrate_sd(model, recs, SD_SCALE_METHODS, x0_from_reference=True, seeds=run_seeds)
    return fitted.regimes
