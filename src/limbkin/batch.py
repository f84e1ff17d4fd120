"""Many wearers at once: K independent recordings filtered together on all cores.

Each recording gets its own filter (and its own seed: ``seed + k`` for the k-th recording
unless seeds are given) and runs single-threaded; the recordings are spread over a thread
pool whose size defaults to the number of cores.  The compiled kernels release the GIL, so
the pool runs them in parallel; since no filter shares state or random numbers with
another, every result is identical to running that recording alone with the same seed
(tested).  Memory per wearer is O(N) particles plus the returned per-sample estimates.
"""
from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

from .estimators import PARTICLE_METHODS, filter, make_filter


def run_batch(jobs, method="c-erpf", *, n_particles=3000, seed=0, seeds=None, x0s=None,
              workers=None, progress=None, **options):
    """Filter every ``(model, times, Z)`` of ``jobs``; returns the FilterResults in order."""
    jobs = list(jobs)
    seeds = list(seeds) if seeds is not None else [seed + k for k in range(len(jobs))]
    x0s = list(x0s) if x0s is not None else [None] * len(jobs)
    if method.lower() not in PARTICLE_METHODS:
        options = {}
    workers = max(1, min(workers or os.cpu_count() or 1, len(jobs) or 1))

    def one(k):
        model, t, Z = jobs[k]
        flt = make_filter(method, model, n_particles=n_particles, seed=seeds[k], x0=x0s[k], **options)
        return filter(flt, t, Z)

    with ThreadPoolExecutor(workers) as pool:
        futs = [pool.submit(one, k) for k in range(len(jobs))]
        it = futs if progress is None else progress(futs)
        return [f.result() for f in it]
