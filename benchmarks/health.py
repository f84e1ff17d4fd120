"""``python benchmarks/health.py``: what the product path's health checks cost per sample.

A simulated reaching recording (I2A, 50 Hz, 20 s: 1000 samples; ``--seconds``) is fed
sample by sample to two things side by side, for C-ERPF (3000 particles) and C-EKF:

* the raw online filter, ``make_filter(method, model, n_particles=..., seed=0).step(z, t)``;
* the guarded stream, ``limbkin.stream(model, mode="online", method=..., transition="layout")``
  ``.push(z, t)``: the same filter wrapped in the screening, the restarts, the jump limit,
  the sigma floor, the window NIS and the flags (issue 23).

Both are fed sample k before either gets sample k + 1 (interleaved), so a shared machine's
drift in speed hits both alike; each sample's push time minus its raw step time is the
health overhead of that sample.  Printed per method: the median and 99th percentile per
sample (microseconds) of the raw step, the push, and their difference (the overhead; the
median of the per-sample differences), and the overhead over the raw step's median.
``--rounds`` repeats the whole feed (fresh filters) and prints each round.  Every method
is run once on a short recording first, so compilation stays outside the timings.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import limbkin  # noqa: E402
from limbkin.estimators import make_filter  # noqa: E402
from limbkin.model import LimbModel  # noqa: E402
from limbkin.simulate import simulate  # noqa: E402

METHODS = {"c-erpf": 3000, "c-ekf": None}


def feed(model, method: str, n_particles, time_s, Z):
    """(raw step seconds (T,), push seconds (T,)) of feeding the recording interleaved."""
    raw = make_filter(method, model, n_particles=n_particles, seed=0)
    st = limbkin.stream(model, mode="online", method=method, transition="layout",
                        n_particles=n_particles)
    T = len(time_s)
    a, b = np.empty(T), np.empty(T)
    clock = time.perf_counter
    for k in range(T):
        z, t = Z[k], float(time_s[k])
        t0 = clock()
        raw.step(z, t)
        t1 = clock()
        st.push(z, t)
        t2 = clock()
        a[k], b[k] = t1 - t0, t2 - t1
    return a, b


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=20.0, help="recording length (s), 50 Hz")
    p.add_argument("--rounds", type=int, default=3, help="feeds per method")
    args = p.parse_args(argv)
    m = LimbModel.preset("I2A")
    r = simulate(m, args.seconds, 50.0, 1, motion="reaching")
    warm = simulate(m, 1.0, 50.0, 2, motion="reaching")
    for method, n in METHODS.items():
        feed(m, method, n, warm.time, warm.Z)
    us = 1e6
    print(f"health overhead per sample, I2A, {len(r.time)} samples, {args.rounds} rounds "
          "(microseconds; overhead = push - raw step, per sample)")
    print(f"{'method':11s} {'round':>5s} | {'raw med':>8s} {'raw p99':>8s} | {'push med':>8s} "
          f"{'push p99':>8s} | {'over med':>8s} {'over p99':>8s} | {'over/raw':>8s}")
    c0 = time.process_time()
    w0 = time.perf_counter()
    for method, n in METHODS.items():
        label = method + (f"/{n}" if n else "")
        for k in range(args.rounds):
            a, b = feed(m, method, n, r.time, r.Z)
            a, b = a[1:], b[1:]                      # the first sample initialises
            d = b - a
            print(f"{label:11s} {k:5d} | {np.median(a) * us:8.1f} {np.percentile(a, 99) * us:8.1f} | "
                  f"{np.median(b) * us:8.1f} {np.percentile(b, 99) * us:8.1f} | "
                  f"{np.median(d) * us:8.1f} {np.percentile(d, 99) * us:8.1f} | "
                  f"{np.median(d) / np.median(a):8.3f}")
    cpu = (time.process_time() - c0) / (time.perf_counter() - w0)
    print(f"CPU time / wall time of the timed part: {cpu:.2f} (below 1: the machine was busy)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
