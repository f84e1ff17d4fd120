"""Estimator health: screen the input, restart after gaps, check and flag every answer.

The product path around every estimator (:func:`limbkin.estimate`, ``limbkin estimate``
and ``limbkin batch``):

1. :mod:`~limbkin.health.screening` drops saturated, impossible and stuck channels (not
   used, flagged) and cuts the recording at time gaps longer than ``max_gap_s``;
2. each segment is estimated on its own from the prior (segment k with seed
   ``seed + SEGMENT_SEED_STRIDE * k``; the first from ``x0`` if given), so nothing is
   coasted through a gap;
3. :mod:`~limbkin.health.monitor` keeps each angle from moving further in one step than
   the bounds allow (the rest of the move goes into its variance), lifts any standard
   deviation below the floor and computes the per-sample health: the window NIS,
   ``diverged``, ``degenerate``, ``floored``, ``jump`` and the flag bits.

:class:`GuardedStream` does the same sample by sample (the hub's path), with the same
answers.  The raw method runner, :func:`limbkin.estimators.estimate`, does none of this (research
code and the bit-for-bit tests use it).
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..estimators.results import FilterResult
from .monitor import FLAG_BITS, Health, HealthSettings, assess, floor_cov, limit_jumps, step_nis
from .screening import ScreenSettings, Screened, StreamScreen, screen
from .stream import SEGMENT_SEED_STRIDE, Answer, GuardedStream


def guarded_estimate(run, model, time, Z, *, seed: int = 0, x0=None,
                     screening: ScreenSettings | None = None,
                     health: HealthSettings | None = None) -> FilterResult:
    """Screen, estimate segment by segment and assess (module doc).

    ``run(time, Z, seed, x0)`` estimates one segment and returns its FilterResult.
    Returns the stitched FilterResult with floored covariances and ``health`` set.
    """
    from ..estimators.windowed import stitch

    time = np.asarray(time, float)
    sc = screen(model, time, Z, screening)
    parts = []
    for k, seg in enumerate(sc.segments):
        res = run(time[seg], sc.Z[seg], seed + SEGMENT_SEED_STRIDE * k, x0 if k == 0 else None)
        parts.append((res, seg, seg))
    res = parts[0][0] if len(parts) == 1 else stitch(parts[0][0].method, time, parts)
    mean, cov, h = assess(model, time, sc.Z, res, sc.restart, sc.saturated, sc.rejected, health)
    return replace(res, mean=mean, cov=cov, health=h)


__all__ = ["FLAG_BITS", "Answer", "GuardedStream", "Health", "HealthSettings", "ScreenSettings", "Screened", "StreamScreen",
           "SEGMENT_SEED_STRIDE", "assess", "floor_cov", "limit_jumps", "guarded_estimate", "screen", "step_nis"]
