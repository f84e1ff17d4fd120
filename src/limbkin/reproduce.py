"""The paper's simulation study: Table 4 (C-ERPF over the four configurations) and Table 5
(four methods on I2A), our numbers beside the published ones.

Rows ``METHOD+human`` (beyond the paper) run on the human-motion transition, rows
``METHOD+human-reverting`` on its velocity-reverting form (docs/methods.md,
"`human-reverting`: the same with velocity reversion").  Particle counts: ``particles``
for every particle method, else each method's default (3000; 1024 for the RBPF methods,
128 for map-smoother's RBPF pass, 512 for refit-rbpf and refit-pool).

Protocol (§IV-C): for each run r = 0 .. runs-1, one simulated protocol recording with motion
seed ``seed + r`` (50 s at 50 Hz, sensors of Table 3), seen through every configuration;
each estimator starts from the prior N(x_0, Q) around the true initial state, particle
filters with their own seed ``seed + r``; scores are the normalised errors of
:mod:`limbkin.metrics`, averaged over runs (the spread over runs is reported too), plus
the +-1 sigma / +-2 sigma coverage.  Runs execute on a pool of worker processes; results
do not depend on the number of workers.
"""
from __future__ import annotations

import os

import numpy as np

from .api import with_transition
from .batch import process_pool
from .registry import METHODS
from .estimators import estimate
from .estimators.fixedlag import LAG_S
from .metrics import evaluate
from .model import LimbModel
from .model.kinematics import STATE_NAMES
from .simulate import simulate

PUBLISHED = {
    4: {  # C-ERPF, four configurations
        "D2A": (0.0087, 0.0084, 0.0171, 0.0095, 0.0190, 0.0405),
        "DA": (0.0173, 0.0067, 0.0171, 0.0233, 0.0410, 0.0808),
        "IAG": (0.1530, 0.1308, 0.1059, 0.1573, 0.1309, 0.1384),
        "I2A": (0.1495, 0.1488, 0.1317, 0.1499, 0.1508, 0.1285),
    },
    5: {  # I2A, four methods
        "ekf": (0.4459, 0.2170, 0.4380, 0.4356, 0.2095, 0.4477),
        "c-ekf": (1.0573, 1.3047, 0.6012, 0.1861, 1.3818, 0.6189),
        "erpf": (0.3085, 0.3022, 0.4031, 0.3088, 0.3485, 0.4077),
        "c-erpf": (0.1495, 0.1488, 0.1317, 0.1499, 0.1508, 0.1285),
    },
}


#: Table 5's rows: the paper's four methods, then limbkin's own (beyond the paper).  A row
#: ``METHOD+human`` runs METHOD on the human-motion transition (limbkin.model.regimes),
#: ``METHOD+human-reverting`` on its velocity-reverting form.
TABLE5_METHODS = tuple(PUBLISHED[5]) + ("rbpf+human", "rbpf+human-reverting", "refit-filter+human",
                                        "refit-filter+human-reverting", "refit-rbpf+human-reverting",
                                        "refit-pool+human-reverting", "rbpf-smoother+human",
                                        "map-smoother+human", "lag-smoother+human")


def table_rows(table: int, methods=None):
    """(row label, layout, method) of a table; method may carry '+human' or '+human-reverting'."""
    if table == 4:
        return [(cfg, cfg, "c-erpf") for cfg in PUBLISHED[4]]
    if table == 5:
        return [(m, "I2A", m) for m in (methods or TABLE5_METHODS)]
    raise ValueError(f"table must be 4 or 5, got {table}")


def _one(layout, method, run_seed, duration, rate, particles, backend, motion="protocol", lag_s=None):
    sensors = LimbModel.preset(layout)
    method, _, transition = method.partition("+")
    model = with_transition(sensors, transition or None)
    rec = simulate(sensors, duration, rate, seed=run_seed, motion=motion)
    info = METHODS[method]
    extra = {k: v for k, v in (("lag_s", lag_s), ("backend", backend))
             if v is not None and k in info.options}
    res = estimate(method, model, rec.time, rec.Z, seed=run_seed, x0=rec.truth[0],
                   n_particles=particles if info.default_particles else None, **extra)
    return evaluate(res.mean, rec.truth, res.sd)


def reproduce(table: int, runs: int = 10, particles: int | None = None, seed: int = 0,
              duration: float = 50.0, rate: float = 50.0, workers: int | None = None,
              backend: str = "numba", methods=None, progress=None, motion: str = "protocol",
              lag_s: float | None = None) -> dict:
    """Run the study; returns ``{label: {"mean": {metric: (6,)}, "sd": ..., "runs": [...]}}``.

    ``lag_s``: the delay of the ``lag-smoother`` rows (default: that method's, ``LAG_S``)."""
    rows = table_rows(table, methods)
    jobs = [(label, layout, method, seed + r) for label, layout, method in rows for r in range(runs)]
    workers = workers or min(len(jobs), os.cpu_count() or 1)
    if workers == 1:
        scores = [_one(layout, method, s, duration, rate, particles, backend, motion, lag_s)
                  for _, layout, method, s in jobs]
    else:
        with process_pool(workers) as pool:
            futs = [pool.submit(_one, layout, method, s, duration, rate, particles, backend, motion, lag_s)
                    for _, layout, method, s in jobs]
            it = futs if progress is None else progress(futs)
            scores = [f.result() for f in it]
    out = {}
    for label, _, _ in rows:
        runs_ = [s for (lab, *_), s in zip(jobs, scores) if lab == label]
        agg = {}
        for metric in ("score", "rmse", "cover1", "cover2"):
            arr = np.array([[r[metric][c] for c in STATE_NAMES] for r in runs_])
            agg[metric] = (arr.mean(axis=0), arr.std(axis=0, ddof=1) if len(arr) > 1 else np.zeros(6))
        out[label] = {"mean": {k: v[0] for k, v in agg.items()},
                      "sd": {k: v[1] for k, v in agg.items()}, "runs": runs_}
    return out


def format_reproduction(table: int, result: dict, runs: int, particles: int,
                        motion: str = "protocol", lag_s: float | None = None) -> str:
    """The paper's table layout: per row, published, ours (mean +- sd over runs), coverage.

    The published numbers are shown for the paper's protocol motion only.
    """
    what = ("Table 4: C-ERPF, normalised error per configuration" if table == 4
            else "Table 5: I2A, normalised error per method")
    if motion != "protocol":
        what += f", {motion} motion (not the paper's; no published numbers)"
    W = max(8, max((len(k) for k in result), default=0) + 2)
    if particles is not None:
        count = f"{particles} particles"
    elif table == 4:
        count = "3000 particles"
    else:
        count = "default particle counts (3000; RBPF 1024, map-smoother 128, refit-rbpf and refit-pool 512)"
    lines = [f"{what} ({runs} runs, {count})",
             f"{'row':<{W}}{'source':<10}" + "".join(f"{c:>16}" for c in STATE_NAMES)]
    for label, r in result.items():
        pub = PUBLISHED[table].get(label) if motion == "protocol" else None
        if pub is not None:
            lines.append(f"{label:<{W}}{'paper':<10}" + "".join(f"{v:>16.4f}" for v in pub))
        m, s = r["mean"]["score"], r["sd"]["score"]
        lines.append(f"{'' if pub is not None else label:<{W}}{'limbkin':<10}" + "".join(f"{a:>9.4f} ±{b:<6.4f}" for a, b in zip(m, s)))
        c1, c2 = r["mean"]["cover1"], r["mean"]["cover2"]
        lines.append(f"{'':<{W}}{'cover 1σ':<10}" + "".join(f"{a:>16.2f}" for a in c1))
        lines.append(f"{'':<{W}}{'cover 2σ':<10}" + "".join(f"{a:>16.2f}" for a in c2))
    lines.append("score: mean |error| / range of the truth (paper's measure); ± is the sd over "
                 "runs; cover: fraction of samples with the truth inside ±1σ / ±2σ (ideal 0.68 / 0.95)")
    if any(label.partition("+")[0] == "lag-smoother" for label in result):
        lines.append(f"lag-smoother: each sample answered by the first fit at least "
                     f"{LAG_S if lag_s is None else lag_s:g} s after it (at most 1 s more)")
    return "\n".join(lines)
