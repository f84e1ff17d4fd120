"""Many wearers at once: K independent recordings filtered together on all cores.

Each recording gets its own filter (and its own seed: ``seed + k`` for the k-th recording
unless seeds are given) and runs single-threaded; the recordings are spread over a pool of
worker *processes* whose size defaults to the number of cores (threads would share one
interpreter lock: measured on 2 cores, 92 wearers in real time with threads against 137
with processes).  Since no filter shares state or random numbers with another, every result
is identical to running that recording alone with the same seed (tested).  Memory per
wearer is O(N) particles plus the returned per-sample estimates.
"""
from __future__ import annotations

import multiprocessing
import os
import sys
from concurrent.futures import ProcessPoolExecutor

from .estimators import estimate


def _one(args):
    model, t, Z, method, n_particles, seed, x0, guard, screening, options = args
    if guard:
        from .health import guarded_estimate

        def run(tt, zz, s, x):
            return estimate(method, model, tt, zz, n_particles=n_particles, seed=s, x0=x, **options)

        return guarded_estimate(run, model, t, Z, seed=seed, x0=x0, screening=screening)
    return estimate(method, model, t, Z, n_particles=n_particles, seed=seed, x0=x0, **options)


def process_pool(workers: int) -> ProcessPoolExecutor:
    """A pool of worker processes ('fork' on Linux: they start with limbkin loaded)."""
    ctx = multiprocessing.get_context("fork" if sys.platform.startswith("linux") else "spawn")
    return ProcessPoolExecutor(workers, mp_context=ctx)


def run_batch(jobs, method="c-erpf", *, n_particles=None, seed=0, seeds=None, x0s=None,
              workers=None, progress=None, guard=False, screening=None, **options):
    """Filter every ``(model, times, Z)`` of ``jobs``; returns the FilterResults in order.

    ``workers=1`` runs in this process; more use a process pool (each job is pickled).
    ``guard``: screen, restart at gaps and assess each result as :func:`limbkin.estimate`
    does (:mod:`limbkin.health`; ``screening``: its ScreenSettings); False: the raw method.
    """
    jobs = list(jobs)
    seeds = list(seeds) if seeds is not None else [seed + k for k in range(len(jobs))]
    x0s = list(x0s) if x0s is not None else [None] * len(jobs)
    workers = max(1, min(workers or os.cpu_count() or 1, len(jobs) or 1))
    args = [(*jobs[k], method, n_particles, seeds[k], x0s[k], guard, screening, options) for k in range(len(jobs))]
    if workers == 1:
        it = args if progress is None else progress(args)
        return [_one(a) for a in it]
    with process_pool(workers) as pool:
        futs = [pool.submit(_one, a) for a in args]
        it = futs if progress is None else progress(futs)
        return [f.result() for f in it]
