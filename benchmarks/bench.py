"""``python benchmarks/bench.py``: speed figures of the particle filters, measured in one run.

Printed, for C-ERPF on I2A (3000 particles is the paper's setting):

1. N = 300, 3000, 30000 particles, one thread: particle-steps per second, real-time factor
   for one 50 Hz wearer, peak memory of the filter (``tracemalloc``: NumPy allocations), for
   the compiled path and for the vectorised NumPy reference, with the speed-up ratio (the
   median over alternating rounds of both, with the rounds' range; see
   :func:`compare_backends`);
2. how many 3000-particle wearers the whole machine follows in real time (all cores, one
   filter per wearer, :func:`limbkin.batch.run_batch`; the time includes starting the
   worker processes);
3. the online step at 3000 particles: median and 99th percentile of the time to feed one
   sample;
4. EKF and C-EKF samples per second over the whole recording, compiled and NumPy reference
   with their ratio (:func:`kalman_speeds`), the RBPF's step, and the computing per second of data of
   ``lag-smoother``, ``refit-filter`` and ``refit-pool`` (:func:`streaming_seconds`: how
   many wearers one core follows with them; ``refit-pool`` also as a ratio to
   ``refit-filter``'s in the same run), with the refit filters' time per sample (a sample
   that runs a fit takes far longer than the others);
5. the recommended methods, one row per mode (:func:`recommended_rows`: the method
   :func:`limbkin.recommend` names for I2A in each mode, read at run time), on one simulated
   reaching recording, through the public API (:func:`mode_figures`; ``offline``:
   :func:`limbkin.estimate` over the whole recording; ``lagged`` and ``online``: each
   sample handed alone to :func:`limbkin.stream`, the steady part after the fit windows
   have filled): seconds of computing per second of data on one core, the wearers one core
   follows (its inverse), the time from handing a sample to getting its answers (median,
   99th percentile, slowest; offline: the whole recording's time), the ``tracemalloc``
   peak of the run (offline at half the recording and the whole: how it grows with the
   length), the target of issue 23 (:data:`TARGETS`) with whether it is met, and C-ERPF's
   computing per second of data (3000 particles, the same recording, mode and path) with
   the recommended method's ratio to it, and for the streams a second row with sliced
   solves (:data:`SLICED_PASSES`, the option ``fit_passes``: no sample waits for a whole
   fit); ``--recommended`` prints only these rows;
6. the roofline: the core's measured rate of vector multiply-adds (:func:`vector_peak`),
   the time C-ERPF's per-particle propagation takes (:func:`propagation_ns`) in units of
   that rate, and the arithmetic its generated loop asks for
   (:func:`limbkin.estimators.codegen.loop_arithmetic`), with the time its 6 square roots
   and 6 reciprocals (the Cholesky's) take alone (:func:`roots_ns`) -- how close the
   kernel runs to what the core can do.

Timings exclude compilation (every path is warmed up first).  The NumPy reference's
batched 6 x 6 LAPACK calls run one matrix at a time, single-threaded.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time
import tracemalloc

import numpy as np

from limbkin.estimators import filter, make_filter
from limbkin.estimators.codegen import loop_arithmetic
from limbkin.estimators.fastmath import njit
from limbkin.model import LimbModel
from limbkin.simulate import simulate

RATE = 50.0


def _feed(push, time_s, Z):
    """Hand the samples to ``push(z, t)`` one at a time; returns (each call's seconds, the
    answers the calls returned: a list of them, or one answer)."""
    each = np.empty(len(time_s))
    answers = 0
    for k in range(len(time_s)):
        a = time.perf_counter()
        got = push(Z[k], time_s[k])
        each[k] = time.perf_counter() - a
        answers += len(got) if isinstance(got, list) else 1
    return each, answers


def _steps(flt, rec, n_steps, start=0):
    """Feed n_steps samples; returns (elapsed seconds, per-step seconds)."""
    per = np.empty(n_steps)
    t0 = time.perf_counter()
    for k in range(start, start + n_steps):
        a = time.perf_counter()
        flt.step(rec.Z[k], rec.time[k])
        per[k - start] = time.perf_counter() - a
    return time.perf_counter() - t0, per


def _new_filter(model, rec, n, backend, method):
    """A filter initialised on the first sample and warmed up (compiled code loaded)."""
    flt = make_filter(method, model, n_particles=n, seed=0, x0=rec.truth[0], backend=backend)
    flt.step(rec.Z[0], rec.time[0])
    _steps(flt, rec, 3, 1)
    return flt


def peak_memory_mib(model, rec, n, backend, n_steps=50, method="c-erpf"):
    """Peak of NumPy allocations (MiB) from a filter's construction through n_steps steps
    (its particle buffers included), without the recording and outside the compiled code's
    few block-sized scratch arrays (``tracemalloc``)."""
    tracemalloc.start()
    flt = make_filter(method, model, n_particles=n, seed=0, x0=rec.truth[0], backend=backend)
    flt.step(rec.Z[0], rec.time[0])
    _steps(flt, rec, n_steps, 1)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return peak / 2**20


def measure_filter(model, rec, n, backend, budget_s, method="c-erpf", memory=True):
    """Particle-steps/s, real-time factor and (``memory``) peak memory (MiB) of one filter,
    timed over about ``budget_s`` seconds of steps (at most the recording's length)."""
    flt = _new_filter(model, rec, n, backend, method)
    el, _ = _steps(flt, rec, 5, 4)
    n_steps = int(np.clip(budget_s / max(el / 5, 1e-9), 10, len(rec.time) - 20))
    flt = _new_filter(model, rec, n, backend, method)
    el, _ = _steps(flt, rec, n_steps, 4)
    ps = n * n_steps / el
    return {"particles": n, "backend": backend, "steps": n_steps, "particle_steps_per_s": ps,
            "realtime_factor": n_steps / el / RATE,
            "peak_MiB": (peak_memory_mib(model, rec, n, backend, min(n_steps, 50), method)
                         if memory else float("nan"))}


def compare_backends(model, rec, n, budget_s, rounds=3, method="c-erpf"):
    """The compiled path against the NumPy reference, measured in alternating rounds.

    Each round times the compiled filter (budget_s / rounds seconds) and then the reference
    (half that), so both see the same machine conditions (a shared machine's speed drifts by
    tens of per cent over seconds); the speed-up is the median of the rounds' ratios, the
    rates are the medians of the rounds' rates.  Returns (fast, ref, ratio, ratio range)."""
    per = {"numba": [], "numpy": []}
    ratios = []
    for k in range(rounds):
        f = measure_filter(model, rec, n, "numba", budget_s / rounds, method, memory=k == 0)
        r = measure_filter(model, rec, n, "numpy", budget_s / rounds / 2, method, memory=k == 0)
        per["numba"].append(f)
        per["numpy"].append(r)
        ratios.append(f["particle_steps_per_s"] / r["particle_steps_per_s"])

    def median_row(rows):
        out = dict(rows[0])
        for key in ("particle_steps_per_s", "realtime_factor"):
            out[key] = float(np.median([x[key] for x in rows]))
        return out

    return (median_row(per["numba"]), median_row(per["numpy"]), float(np.median(ratios)),
            (min(ratios), max(ratios)))


@njit
def _multiply_add_chains(x, out, reps):
    """8 independent chains of 16 dependent multiply-adds per element, vectorised across
    elements: 128 multiply-adds per element and pass, nothing else in the loop."""
    n = x.shape[0]
    for _ in range(reps):
        for i in range(n):
            v = x[i]
            a0, a1, a2, a3 = v, v + 1.0, v + 2.0, v + 3.0
            a4, a5, a6, a7 = v + 4.0, v + 5.0, v + 6.0, v + 7.0
            for _k in range(16):
                a0 = a0 * 0.999 + 0.001
                a1 = a1 * 0.999 + 0.001
                a2 = a2 * 0.999 + 0.001
                a3 = a3 * 0.999 + 0.001
                a4 = a4 * 0.999 + 0.001
                a5 = a5 * 0.999 + 0.001
                a6 = a6 * 0.999 + 0.001
                a7 = a7 * 0.999 + 0.001
            out[i] = a0 + a1 + a2 + a3 + a4 + a5 + a6 + a7


@njit
def _roots_and_reciprocals(x, out, reps):
    """6 independent square roots and 6 reciprocals per element (what one particle's 6 x 6
    Cholesky needs), vectorised across elements."""
    n = x.shape[0]
    for _ in range(reps):
        for i in range(n):
            v = x[i]
            s = 0.0
            for k in range(6):
                s += 1.0 / (math.sqrt(v + 1.0 + k) + 0.5)
            out[i] = s


def _best_seconds(run, rounds):
    """The shortest of ``rounds`` timed calls of ``run()`` (after one untimed call that
    loads or compiles what it needs)."""
    run()
    best = np.inf
    for _ in range(rounds):
        t0 = time.perf_counter()
        run()
        best = min(best, time.perf_counter() - t0)
    return best


def roots_ns(n: int = 3000, reps: int = 1000, rounds: int = 5) -> float:
    """Nanoseconds per element of :func:`_roots_and_reciprocals` (best of ``rounds``)."""
    x, out = np.random.default_rng(0).random(n), np.empty(n)
    return _best_seconds(lambda: _roots_and_reciprocals(x, out, reps), rounds) / reps / n * 1e9


def vector_peak(n: int = 3000, reps: int = 1000, rounds: int = 5) -> float:
    """Double-precision multiply-adds per second on one core, compiled like the kernels
    (same numba options and processor model; the best of ``rounds``): the ceiling for
    arithmetic of the kind the particle kernels do."""
    x, out = np.random.default_rng(0).random(n), np.empty(n)
    return n * reps * 128 / _best_seconds(lambda: _multiply_add_chains(x, out, reps), rounds)


def propagation_ns(model, rec, n: int = 3000, reps: int = 500, rounds: int = 5) -> float:
    """Nanoseconds per particle of C-ERPF's compiled propagation (eqs. 16-19: predict, h, H,
    precision, Cholesky, solves, draw, projection, log-densities; ``propagate_ekf``) on a
    cloud warmed up on ``rec``, the draws and the moments outside (best of ``rounds``)."""
    flt = _new_filter(model, rec, n, "numba", "c-erpf")
    z, rinv, lognorm = flt._obs_terms(rec.Z[10])
    eps = np.random.default_rng(0).standard_normal((6, n))
    Xn, lwn = np.empty((n, 6), order="F"), np.empty(n)
    args = (flt.X.T, flt.logw, z, rinv, lognorm, 1.0 / RATE, model.Q_diag, model.lower_bound,
            model.upper_bound, True, flt._dist, model.upper_length, model.gravity, eps, Xn.T,
            lwn, 0, n)
    fn = flt._gen.propagate_ekf

    def run():
        for _ in range(reps):
            fn(*args)
    return _best_seconds(run, rounds) / reps / n * 1e9


def kalman_speeds(model, rec, method="ekf", rounds=3):
    """Samples per second of ``method`` (ekf or c-ekf, started at the true first state)
    over the whole recording ``rec`` through :func:`filter`, compiled (``numba``)
    and NumPy reference, in alternating rounds (best compiled time of 5 runs a round, the
    reference once).  Returns (compiled, numpy, median ratio, (lowest, highest) ratio)."""
    n = len(rec.time)
    x0 = rec.truth[0]
    filter(make_filter(method, model, x0=x0), rec.time[:10], rec.Z[:10])   # compiles

    def seconds(backend, reps):
        best = np.inf
        for _ in range(reps):
            flt = make_filter(method, model, x0=x0, backend=backend)
            t0 = time.perf_counter()
            filter(flt, rec.time, rec.Z)
            best = min(best, time.perf_counter() - t0)
        return best

    fast, ref = [], []
    for _ in range(rounds):
        fast.append(seconds("numba", 5))
        ref.append(seconds("numpy", 1))
    ratios = [r / f for f, r in zip(fast, ref)]
    return n / np.median(fast), n / np.median(ref), float(np.median(ratios)), (min(ratios), max(ratios))


def wearers_in_real_time(model, n_particles=3000, duration=20.0, workers=None):
    """Run many wearers at once on all cores; returns (wearers followable, details)."""
    from limbkin.batch import run_batch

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


def streaming_seconds(method: str = "lag-smoother", duration: float = 60.0, seed: int = 1):
    """``lag-smoother`` (I2A, human regimes, 2 s late), ``refit-filter`` or ``refit-pool`` (its
    defaults: a 128-particle RBPF and fits that stop early) fed a simulated
    reaching recording sample by sample: the computing time of each second of data (the
    pushes or steps of its 50 samples, some of which run the fits), for the seconds after
    the method's fit window has filled (15 s for ``lag-smoother`` and ``refit-pool``, 30 s
    for ``refit-filter``; the steady cost), and for those before; and each sample's
    own time in the steady part (the refit filter's samples that run a fit take longest).
    Returns (steady, filling, per-sample steady) arrays."""
    from limbkin.estimators import FixedLagSmoother, RefitFilter, RefitPool
    from limbkin.model import with_regimes
    from limbkin.registry import METHODS
    from limbkin.model.regimes import HUMAN

    sensors = LimbModel.preset("I2A")
    rec = simulate(sensors, duration, RATE, seed=seed, motion="reaching")
    model = with_regimes(sensors, HUMAN)
    cls, verb = {"lag-smoother": (FixedLagSmoother, "push"), "refit-filter": (RefitFilter, "step"),
                 "refit-pool": (RefitPool, "step")}[method]
    n_warm = int(3 * RATE)
    _feed(getattr(cls(model, x0=rec.truth[0]), verb), rec.time[:n_warm], rec.Z[:n_warm])  # compiles
    each, _ = _feed(getattr(cls(model, x0=rec.truth[0]), verb), rec.time, rec.Z)
    per = np.zeros(int(np.ceil(duration)))
    np.add.at(per, np.minimum((rec.time - rec.time[0]).astype(int), len(per) - 1), each)
    filled = int(METHODS[method].settings().fit_window_s) + 1
    return per[filled:], per[1:filled], each[rec.time - rec.time[0] >= filled]


#: the recording the recommended methods are measured on (s), full run and --quick: the
#: streams' steady cost starts once their fit windows have filled
RECOMMENDED_S = {False: 90.0, True: 36.0}

#: the sliced-solve variants measured beside the recommended rows: RTS passes per sample
#: (``fit_passes``; limbkin.estimators.fixedlag, "Sliced solves")
SLICED_PASSES = {"lagged": 2, "online": 4}

#: issue 23's targets per mode: seconds of computing per second of data and, online, the
#: 99th percentile of the time to answer one sample
TARGETS = {"offline": {"s_per_s": 0.005}, "lagged": {"s_per_s": 0.01},
           "online": {"s_per_s": 0.02, "p99_s": 0.020}}


def mode_figures(model, time_s, Z, mode: str, *, method=None, n_particles=None,
                 settle_s: float = 0.0, memory: bool = True, **options) -> dict:
    """The cost of ``mode`` (its recommended method for ``model``, or ``method``) on one
    recording, through the public API: ``offline`` times :func:`limbkin.estimate` over the
    whole recording; ``lagged`` and ``online`` hand the samples one at a time to
    :func:`limbkin.stream` (the product path: screening and health checks included) and time
    each ``push`` (the time from handing a sample to getting the answers it makes final),
    then ``flush`` the rest.  ``s_per_s``: seconds of computing per second of data, for the
    streams over the samples ``settle_s`` or more after the start (the steady cost; the
    flush, the stream's end, is not counted).  ``peak_MiB``: the ``tracemalloc`` peak of a
    second, untimed run (NumPy and Python allocations from the estimator's construction to
    its last answer, the recording itself outside).  ``cpu_per_wall``: the process's CPU
    time over the timed run's wall time (about 1: one core).  ``options``: the method's
    settings, as :func:`limbkin.estimate` takes them (the row's ``options``)."""
    from limbkin import Recording, estimate, stream

    time_s, Z = np.asarray(time_s, float), np.asarray(Z, float)
    dt = float(np.median(np.diff(time_s)))
    steady = time_s - time_s[0] >= settle_s
    if mode != "offline" and not steady.any():
        raise ValueError(f"mode_figures: no sample {settle_s} s or more after the start")

    def run():
        if mode == "offline":
            a = time.perf_counter()
            res = estimate(Recording(time_s, Z, model), "offline", method=method,
                           n_particles=n_particles, **options)
            return np.array([time.perf_counter() - a]), len(res.time), res.method
        st = stream(model, mode, method=method, n_particles=n_particles, **options)
        each, answers = _feed(st.push, time_s, Z)
        return each, answers + len(st.flush()), st.make.method

    c0, w0 = time.process_time(), time.perf_counter()
    each, answers, name = run()
    cpu_per_wall = (time.process_time() - c0) / (time.perf_counter() - w0)
    row = {"mode": mode, "method": name, "options": dict(options), "samples": len(time_s),
           "answers": answers,
           "seconds": len(time_s) * dt, "cpu_per_wall": cpu_per_wall}
    if mode == "offline":
        row.update(whole_s=float(each[0]), s_per_s=float(each[0]) / (len(time_s) * dt),
                   latency_s=None)
    else:
        e = each[steady]
        row.update(s_per_s=float(e.sum()) / (len(e) * dt),
                   latency_s=(float(np.median(e)), float(np.percentile(e, 99)), float(e.max())))
    row["wearers_per_core"] = 1.0 / row["s_per_s"]
    row["peak_MiB"] = float("nan")
    if memory:
        tracing = tracemalloc.is_tracing()
        if not tracing:
            tracemalloc.start()
        tracemalloc.reset_peak()
        run()
        row["peak_MiB"] = tracemalloc.get_traced_memory()[1] / 2**20
        if not tracing:
            tracemalloc.stop()
    return row


def meets_target(row) -> bool:
    """Whether a :func:`mode_figures` row is within its mode's :data:`TARGETS`."""
    t = TARGETS[row["mode"]]
    return (row["s_per_s"] <= t["s_per_s"]
            and ("p99_s" not in t or row["latency_s"][1] <= t["p99_s"]))


def recommended_rows(seconds: float = 90.0, *, layout: str = "I2A", seed: int = 1,
                     settle_s: float | None = None, warm_s: float = 3.0,
                     c_erpf_particles: int = 3000) -> list[dict]:
    """One :func:`mode_figures` row per mode of :data:`limbkin.MODES`, for the method
    :func:`limbkin.recommend` names for ``layout`` (read now), on one simulated reaching
    recording of ``seconds``; each row also holds C-ERPF's ``s_per_s`` (``c_erpf_particles``,
    the same recording and mode, ``c_erpf_s_per_s``) and the ratio of the two
    (``vs_c_erpf``), and whether the row meets the target (``meets``).  The offline row is
    measured at half the recording and the whole (``lengths``: the two rows; the whole's
    figures are the row's).  ``settle_s``: the streams' start left out of their steady cost
    (None: the longest fit window, the refit methods' 30 s, plus a second).  Every method is
    first run on a ``warm_s`` recording of another seed (compilation outside the timings)."""
    from limbkin import MODES, recommend
    from limbkin.estimators.fixedlag import SolveSettings

    settle = SolveSettings.fit_window_s + 1.0 if settle_s is None else settle_s
    model = LimbModel.preset(layout)
    rec = simulate(model, seconds, RATE, seed, motion="reaching")
    warm = simulate(model, warm_s, RATE, seed + 1000, motion="reaching")
    rows = []
    for mode in MODES:
        advice = recommend(layout, mode)
        c_erpf = {"method": "c-erpf", "n_particles": c_erpf_particles}
        for kw in ({}, c_erpf):
            mode_figures(model, warm.time, warm.Z, mode, memory=False, **kw)
        base = mode_figures(model, rec.time, rec.Z, mode, settle_s=settle, memory=False, **c_erpf)
        for opts in [{}] + ([{"fit_passes": SLICED_PASSES[mode]}] if mode in SLICED_PASSES else []):
            if mode == "offline":
                half = len(rec.time) // 2
                lengths = [mode_figures(model, rec.time[:n], rec.Z[:n], mode)
                           for n in (half, len(rec.time))]
                row = dict(lengths[-1], lengths=lengths)
            else:
                row = mode_figures(model, rec.time, rec.Z, mode, settle_s=settle, **opts)
            row.update(layout=layout, transition=advice.transition,
                       settle_s=0.0 if mode == "offline" else settle,
                       c_erpf_s_per_s=base["s_per_s"], vs_c_erpf=row["s_per_s"] / base["s_per_s"],
                       c_erpf_particles=c_erpf_particles, meets=meets_target(row))
            rows.append(row)
    return rows


def print_recommended(rows, out=print):
    """The :func:`recommended_rows` as a table, one row per mode, and the offline memory's
    growth with the recording's length."""
    def target(r):
        t = TARGETS[r["mode"]]
        return (("✓" if r["meets"] else "✗") + f" <= {t['s_per_s']:g} s/s"
                + (f", p99 <= {t['p99_s'] * 1e3:g} ms" if "p99_s" in t else ""))

    def latency(r):
        if r["latency_s"] is None:
            return f"whole recording {r['whole_s']:.2f} s"
        return " / ".join(f"{v * 1e3:.2f}" for v in r["latency_s"])

    table = [("mode", "method (transition)", "s/s", "wearers/core", "latency med / p99 / max ms",
              "peak MiB", "target", f"C-ERPF {rows[0]['c_erpf_particles']} s/s", "/ C-ERPF")]
    table += [(r["mode"], f"{r['method']} ({r['transition']})"
               + "".join(f", {k}={v}" for k, v in r.get("options", {}).items()), f"{r['s_per_s']:.4f}",
               f"{r['wearers_per_core']:.1f}", latency(r), f"{r['peak_MiB']:.2f}", target(r),
               f"{r['c_erpf_s_per_s']:.4f}", f"{r['vs_c_erpf']:.1f}x") for r in rows]
    width = [max(len(line[i]) for line in table) for i in range(len(table[0]))]
    left = (0, 1, 6)                                   # text columns; the figures to the right
    out(f"recommended methods, {rows[0]['layout']}, one core, one wearer, a reaching recording "
        f"of {max(r['seconds'] for r in rows):.0f} s (streams: each sample handed over alone, "
        f"the steady cost after {max(r['settle_s'] for r in rows):.0f} s):")
    for line in table:
        out("  ".join(c.ljust(w) if i in left else c.rjust(w)
                      for i, (c, w) in enumerate(zip(line, width))).rstrip())
    for r in rows:
        if "lengths" in r:
            (a, b) = r["lengths"]
            out(f"{r['mode']} {r['method']} at {a['seconds']:.0f} s / {b['seconds']:.0f} s of "
                f"recording: peak {a['peak_MiB']:.2f} / {b['peak_MiB']:.2f} MiB "
                f"({b['peak_MiB'] / a['peak_MiB']:.2f}x for {b['seconds'] / a['seconds']:.1f}x the "
                f"length), {a['s_per_s']:.4f} / {b['s_per_s']:.4f} s/s")
    cpu = [x["cpu_per_wall"] for r in rows for x in r.get("lengths", [r])]
    out(f"process CPU time / wall time of the timed runs: {min(cpu):.2f}-{max(cpu):.2f} (below 1: "
        f"the machine was busy and the times are inflated); lagged answers come their lag late "
        f"on top of the latency")


def run(quick: bool = False, out=print):
    model = LimbModel.preset("I2A")
    rec = simulate(model, 60.0, RATE, seed=1)
    sizes = (300, 3000) if quick else (300, 3000, 30000)
    budget = 0.5 if quick else 4.0
    from numba.core import config as numba_config

    target = (f"model {numba_config.CPU_NAME or 'host'}, "
              + ("host features" if numba_config.CPU_FEATURES is None else f"features {numba_config.CPU_FEATURES}"))
    out(f"limbkin bench: C-ERPF, I2A, one thread{' (quick)' if quick else ''}; "
        f"machine: {os.cpu_count()} cores; kernels: {target}")
    out(f"{'N':>7} {'path':<7} {'particle-steps/s':>17} {'x real time':>12} {'peak MiB':>9} {'speed-up':>9}")
    rows = []
    for n in sizes:
        fast, ref, ratio, (lo, hi) = compare_backends(model, rec, n, budget, rounds=2 if quick else 3)
        for r in (fast, ref):
            out(f"{n:>7} {r['backend']:<7} {r['particle_steps_per_s']:>17,.0f} "
                f"{r['realtime_factor']:>12.1f} {r['peak_MiB']:>9.2f} "
                + (f"{ratio:>8.1f}x  (rounds {lo:.1f}-{hi:.1f}x)" if r is fast else f"{'1.0x':>9}"))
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
    kalman = {}
    for method in ("ekf", "c-ekf"):
        fast, ref, ratio, (lo, hi) = kalman_speeds(model, rec, method, rounds=2 if quick else 3)
        kalman[method] = fast
        out(f"{method.upper()}: {fast:,.0f} samples/s compiled ({fast / RATE:,.0f}x real time), "
            f"{ref:,.0f} samples/s numpy, {ratio:.1f}x (rounds {lo:.1f}-{hi:.1f}x)")
    from limbkin.model import with_regimes
    from limbkin.model.regimes import HUMAN

    rb = make_filter("rbpf", with_regimes(model, HUMAN), seed=0, x0=rec.truth[0])
    rb.step(rec.Z[0], rec.time[0])
    _steps(rb, rec, 3, 1)
    _, per_rb = _steps(rb, rec, 50 if quick else 250, 4)
    out(f"RBPF, 1024 EKFs, human regimes: median {np.median(per_rb) * 1e3:.2f} ms per sample "
        f"({1.0 / np.median(per_rb) / RATE:.1f}x real time)")
    steady, filling, _ = streaming_seconds("lag-smoother", 36.0 if quick else 90.0)
    med = float(np.median(steady))
    out(f"lag-smoother, human regimes, 2 s late: {med:.3f} s of computing per second of data "
        f"once its 15 s window has filled (median of {len(steady)} s, worst {steady.max():.3f} s; "
        f"{np.median(filling):.3f} s while filling), {1.0 / med:.1f} wearers per core")
    refit, worst = {}, {}
    for method in ("refit-filter", "refit-pool"):
        steady_r, filling_r, each = streaming_seconds(method, 36.0 if quick else 90.0)
        refit[method] = rmed = float(np.median(steady_r))
        worst[method] = float(each.max())
        ratio = ("" if method == "refit-filter"
                 else f", {rmed / refit['refit-filter']:.2f}x refit-filter's")
        out(f"{method}, human regimes, each sample at once: {rmed:.3f} s of computing per second "
            f"of data once its window has filled (worst {steady_r.max():.3f} s; "
            f"{np.median(filling_r):.3f} s while filling{ratio}), {1.0 / rmed:.1f} wearers per "
            f"core; one sample: median {np.median(each) * 1e3:.2f} ms, a sample that runs the fit "
            f"up to {each.max() * 1e3:.0f} ms")
    recommended = recommended_rows(RECOMMENDED_S[quick])
    print_recommended(recommended, out)
    peak = vector_peak(reps=200 if quick else 1000)
    ns = propagation_ns(model, rec, reps=100 if quick else 500)
    roots = roots_ns(reps=200 if quick else 1000)
    ar = loop_arithmetic(model.structure)
    out(f"roofline: {peak / 1e9:.1f} G multiply-adds/s on one core; C-ERPF propagation "
        f"{ns:.1f} ns per particle = the time of {ns * 1e-9 * peak:.0f} of them, for a loop of "
        f"{ar['ops']} arithmetic operations ({ar['sincos']} sincos and {ar['wrap']} wraps "
        f"expanded; the Cholesky's 6 reciprocals among them) and {ar['sqrt']} square roots "
        f"(roots and reciprocals alone {roots:.1f} ns, the time of {roots * 1e-9 * peak:.0f})")
    return {"filters": rows, "wearers": w, "online_median_s": float(np.median(per)),
            "ekf_samples_per_s": kalman["ekf"], "c_ekf_samples_per_s": kalman["c-ekf"],
            "rbpf_median_s": float(np.median(per_rb)),
            "lag_smoother_s_per_s": med, "refit_filter_s_per_s": refit["refit-filter"],
            "refit_filter_worst_sample_s": worst["refit-filter"], "refit_pool_s_per_s": refit["refit-pool"],
            "multiply_adds_per_s": peak, "propagation_ns": ns, "loop_ops": ar["ops"],
            "roots_ns": roots, "recommended": recommended}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python benchmarks/bench.py",
        description="Print speed figures of C-ERPF on I2A: compiled path vs the NumPy reference at "
                    "300, 3000 and 30000 particles, wearers followed in real time on all cores, "
                    "online step latency, EKF samples/s, the RBPF's step, the streaming methods' "
                    "computing per second of data, the recommended methods' cost per mode against "
                    "the targets and C-ERPF, and the propagation kernel's roofline.")
    p.add_argument("--quick", action="store_true", help="smaller sizes and budgets (a smoke run)")
    p.add_argument("--recommended", action="store_true",
                   help="print only the recommended methods' rows (every mode: computing per second "
                        "of data, wearers per core, latency, peak memory, the target, C-ERPF's cost)")
    a = p.parse_args(argv)
    try:
        if a.recommended:
            print_recommended(recommended_rows(RECOMMENDED_S[a.quick]))
        else:
            run(quick=a.quick)
    except BrokenPipeError:  # output piped into e.g. `head`
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return 0


if __name__ == "__main__":
    sys.exit(main())
