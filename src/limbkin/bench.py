"""``limbkin bench``: speed figures of the particle filters, measured in one run.

Printed, for C-ERPF on I2A (3000 particles is the paper's setting):

1. N = 300, 3000, 30000 particles, one thread: particle-steps per second, real-time factor
   for one 50 Hz wearer, peak memory of the filter (``tracemalloc``: NumPy allocations), for
   the compiled path and for the vectorised NumPy reference, with the speed-up ratio;
2. how many 3000-particle wearers the whole machine follows in real time (all cores, one
   filter per wearer, :func:`limbkin.batch.run_batch`; the time includes starting the
   worker processes);
3. the online step at 3000 particles: median and 99th percentile of the time to feed one
   sample;
4. EKF samples per second.

Timings exclude compilation (every path is warmed up first).  The NumPy reference's
batched 6 x 6 LAPACK calls run one matrix at a time, single-threaded.
"""
from __future__ import annotations

import os
import time
import tracemalloc

import numpy as np

from .estimators import filter, make_filter
from .model import LimbModel
from .simulate import simulate

RATE = 50.0


def _steps(flt, rec, n_steps, start=0):
    """Feed n_steps samples; returns (elapsed seconds, per-step seconds)."""
    per = np.empty(n_steps)
    t0 = time.perf_counter()
    for k in range(start, start + n_steps):
        a = time.perf_counter()
        flt.step(rec.Z[k], rec.time[k])
        per[k - start] = time.perf_counter() - a
    return time.perf_counter() - t0, per


def measure_filter(model, rec, n, backend, budget_s, method="c-erpf"):
    """Particle-steps/s, real-time factor and peak memory (MiB) of one filter.

    Memory: the peak of NumPy allocations from the filter's construction through its steps
    (its particle buffers included), without the recording and outside the compiled code's
    few block-sized scratch arrays.
    """
    warm = make_filter(method, model, n_particles=n, seed=0, x0=rec.truth[0], backend=backend)
    warm.step(rec.Z[0], rec.time[0])
    el, _ = _steps(warm, rec, 5, 1)  # compiled code loaded; how many steps fit the budget
    n_steps = int(np.clip(budget_s / max(el / 5, 1e-9), 10, len(rec.time) - 20))
    del warm
    tracemalloc.start()
    flt = make_filter(method, model, n_particles=n, seed=0, x0=rec.truth[0], backend=backend)
    flt.step(rec.Z[0], rec.time[0])
    _steps(flt, rec, min(n_steps, 50), 1)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    del flt
    # timing without tracemalloc's overhead
    flt2 = make_filter(method, model, n_particles=n, seed=0, x0=rec.truth[0], backend=backend)
    flt2.step(rec.Z[0], rec.time[0])
    _steps(flt2, rec, 3, 1)
    el, _ = _steps(flt2, rec, n_steps, 4)
    ps = n * n_steps / el
    return {"particles": n, "backend": backend, "steps": n_steps, "particle_steps_per_s": ps,
            "realtime_factor": n_steps / el / RATE, "peak_MiB": peak / 2**20}


def wearers_in_real_time(model, n_particles=3000, duration=20.0, workers=None):
    """Run many wearers at once on all cores; returns (wearers followable, details)."""
    from .batch import run_batch

    workers = workers or os.cpu_count() or 1
    k = 2 * workers
    recs = [simulate(model, duration, RATE, seed=100 + i) for i in range(k)]
    # the workers are forked from this (warm) process, so they start with compiled kernels
    run_batch([(model, r.time[:5], r.Z[:5]) for r in recs[:1]], "c-erpf", n_particles=n_particles,
              workers=1)
    t0 = time.perf_counter()
    run_batch([(model, r.time, r.Z) for r in recs], "c-erpf", n_particles=n_particles,
              workers=workers)
    el = time.perf_counter() - t0
    samples = sum(len(r.time) for r in recs)
    return samples / el / RATE, {"workers": workers, "recordings": k, "seconds": el}


def run(quick: bool = False, out=print):
    model = LimbModel.preset("I2A")
    rec = simulate(model, 60.0, RATE, seed=1)
    sizes = (300, 3000) if quick else (300, 3000, 30000)
    budget = 0.5 if quick else 4.0
    out(f"limbkin bench: C-ERPF, I2A, one thread{' (quick)' if quick else ''}; "
        f"machine: {os.cpu_count()} cores")
    out(f"{'N':>7} {'path':<7} {'particle-steps/s':>17} {'x real time':>12} {'peak MiB':>9} {'speed-up':>9}")
    rows = []
    for n in sizes:
        fast = measure_filter(model, rec, n, "numba", budget)
        ref = measure_filter(model, rec, n, "numpy", budget / 2)
        ratio = fast["particle_steps_per_s"] / ref["particle_steps_per_s"]
        for r in (fast, ref):
            out(f"{n:>7} {r['backend']:<7} {r['particle_steps_per_s']:>17,.0f} "
                f"{r['realtime_factor']:>12.1f} {r['peak_MiB']:>9.2f} "
                + (f"{ratio:>8.1f}x" if r is fast else f"{'1.0x':>9}"))
        rows.append((fast, ref, ratio))
    w, det = wearers_in_real_time(model, duration=6.0 if quick else 20.0)
    out(f"wearers at 3000 particles followed in real time on all {det['workers']} cores: "
        f"{w:.0f} ({det['recordings']} recordings in {det['seconds']:.1f} s)")
    flt = make_filter("c-erpf", model, n_particles=3000, seed=0, x0=rec.truth[0])
    flt.step(rec.Z[0], rec.time[0])
    _steps(flt, rec, 5, 1)
    _, per = _steps(flt, rec, 200 if quick else 1000, 6)
    out(f"online step, 3000 particles: median {np.median(per) * 1e3:.3f} ms, "
        f"99th percentile {np.percentile(per, 99) * 1e3:.3f} ms (sample period 20 ms)")
    ekf = make_filter("ekf", model, x0=rec.truth[0])
    t0 = time.perf_counter()
    res = filter(ekf, rec.time, rec.Z)
    el = time.perf_counter() - t0
    out(f"EKF: {len(res.time) / el:,.0f} samples/s ({len(res.time) / el / RATE:.0f}x real time)")
    from .model import with_regimes
    from .model.regimes import HUMAN

    rb = make_filter("rbpf", with_regimes(model, HUMAN), seed=0, x0=rec.truth[0])
    rb.step(rec.Z[0], rec.time[0])
    _steps(rb, rec, 3, 1)
    _, per_rb = _steps(rb, rec, 50 if quick else 250, 4)
    out(f"RBPF, 1024 EKFs, human regimes: median {np.median(per_rb) * 1e3:.2f} ms per sample "
        f"({1.0 / np.median(per_rb) / RATE:.1f}x real time)")
    return {"filters": rows, "wearers": w, "online_median_s": float(np.median(per)),
            "ekf_samples_per_s": len(res.time) / el, "rbpf_median_s": float(np.median(per_rb))}
