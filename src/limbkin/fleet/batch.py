"""Many recordings on a Dask distributed cluster, chunk by chunk, resumable.

:func:`run_fleet` reads each recording in the client (the process that runs
``limbkin batch``), cuts it into chunks (:mod:`limbkin.fleet.plan`), skips the chunks whose
parts are already complete in the output folder (:mod:`limbkin.fleet.store`, checked on
disk) and submits the others to the cluster: an in-process ``LocalCluster`` of worker
processes with one thread each by default, or a running scheduler (``dask scheduler`` and
``dask worker`` on one or several machines).  Each task estimates one chunk on the product
path (:func:`limbkin.estimate`: screening, restarts at gaps, health flags) and sends back
its core's rows; the client writes them.  Only the client touches the output folder, so
workers need neither the inputs nor the output on their file systems.

A chunk carries its samples in the task itself, so when a worker dies the scheduler can
run the chunk again on another worker (at most ``distributed.scheduler.allowed-failures``
times, 3 by default); a task that raises is retried ``retries`` times.  At most
``2 x workers`` chunks are in flight, so the client and the scheduler hold a bounded amount
of data whatever the fleet's size.  Results do not depend on the cluster, the order tasks
finish in or retries: the same inputs, settings and seed give the same parts.
"""
from __future__ import annotations

import json
import logging
import os
import sys
import time
import warnings
from contextlib import ExitStack, contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .. import __version__, registry
from ..errors import InputError
from .plan import (DEFAULT_CHUNK_S, DEFAULT_OVERLAP_S, chunks, parse_start, part_source, utc_ns,
                   wearer_ids)
from .store import Store, day_of, part_path, sha256_file, table

#: seconds to wait for a scheduler (``--scheduler``) to answer and to have a worker
CONNECT_TIMEOUT_S = 10.0


@dataclass(frozen=True)
class FleetReport:
    """What a run did: chunks estimated and skipped (already complete), parts written,
    samples written, the method and transition, the number of workers and the wall time (s)."""

    computed: int
    skipped: int
    parts: int
    samples: int
    method: str
    transition: str
    workers: int
    wall_s: float


def estimate_chunk(model, time, Z, keep, mode, method, transition, n_particles, seed,
                   window_s, screening, options) -> dict:
    """Estimate one chunk on a worker: :func:`limbkin.estimate` on ``time`` / ``Z`` (the
    chunk's run: core and overlap), keeping the rows ``keep`` (a slice into the run).

    Returns the kept rows as arrays: ``time``, ``mean`` (n, 6), ``sd`` (n, 6),
    ``n_missing``, ``flags`` and ``nis``.
    """
    from ..api import Recording, estimate

    res = estimate(Recording(time, Z, model), mode, method=method, transition=transition,
                   n_particles=n_particles, seed=seed, window_s=window_s, screening=screening,
                   **options)
    return {"time": res.time[keep], "mean": res.mean[keep], "sd": res.sd[keep],
            "n_missing": res.n_missing[keep], "flags": res.health.flags[keep],
            "nis": res.health.nis[keep]}


def worker_version() -> str:
    """The limbkin version a worker runs (checked against the client's on connecting)."""
    return __version__


@contextmanager
def cluster_client(scheduler: str | None = None, workers: int | None = None,
                   timeout: float = CONNECT_TIMEOUT_S):
    """A Dask client: to the scheduler at ``scheduler`` (``tcp://HOST:PORT``), or to a new
    in-process ``LocalCluster`` of ``workers`` processes (default: one per core) with one
    thread each.  The local cluster is shut down on leaving; a remote one is left running.
    A scheduler that cannot be reached, has no worker within ``timeout`` seconds or whose
    workers run another limbkin is an InputError."""
    from distributed import Client, LocalCluster

    if scheduler is None:
        n = workers or os.cpu_count() or 1
        with LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                          dashboard_address=None, silence_logs=logging.ERROR) as cluster, \
                Client(cluster) as client:
            yield client
        return
    try:
        client = Client(scheduler, timeout=timeout)
    except (OSError, ValueError, TypeError) as e:
        msg = " ".join(str(e).split()) or type(e).__name__
        raise InputError(f"--scheduler {scheduler}: cannot connect ({msg}); expected the "
                         "address of a running `dask scheduler`, tcp://HOST:PORT") from None
    try:
        try:
            client.wait_for_workers(1, timeout=timeout)
        except TimeoutError:
            raise InputError(f"--scheduler {scheduler}: no worker joined within {timeout:g} s "
                             "(start one with `dask worker " + scheduler + "`)") from None
        try:
            versions = client.run(worker_version)
        except Exception as e:   # a worker that cannot even unpickle limbkin's function
            raise InputError(f"--scheduler {scheduler}: the workers cannot run limbkin "
                             f"({type(e).__name__}: {' '.join(str(e).split())})") from None
        other = {w: v for w, v in versions.items() if v != __version__}
        if other:
            w, v = next(iter(other.items()))
            raise InputError(f"--scheduler {scheduler}: worker {w} runs limbkin {v}, this "
                             f"client {__version__}: install the same version everywhere")
        yield client
    finally:
        client.close()


def _layout_info(layout) -> dict:
    if isinstance(layout, (str, Path)) and str(layout).lower().endswith(".toml"):
        p = Path(layout)
        return {"name": p.name, "sha256": sha256_file(p) if p.is_file() else None}
    return {"name": str(getattr(layout, "name", layout)), "sha256": None}


def _jsonable(obj):
    return json.loads(json.dumps(obj, default=str))


def run_fleet(recordings, layout, out, *, mode: str = "offline", method: str | None = None,
              transition: str | None = None, n_particles: int | None = None, seed: int = 0,
              window_s="auto", screening=None, chunk_s: float = DEFAULT_CHUNK_S,
              overlap_s: float = DEFAULT_OVERLAP_S, start: str | None = None,
              wearer: str | None = None, scheduler: str | None = None,
              workers: int | None = None, client=None, retries: int = 2,
              progress: bool = False, connect_timeout: float = CONNECT_TIMEOUT_S,
              **options) -> FleetReport:
    """Estimate every recording of ``recordings`` into the dataset ``out`` (module doc).

    Parameters: ``layout`` (a preset or layout .toml), ``mode`` / ``method`` /
    ``transition`` / ``n_particles`` / ``window_s`` / ``screening`` / ``options`` as in
    :func:`limbkin.estimate`; ``seed`` the first recording's seed (recording k uses
    ``seed + k``, its chunk j ``seed + k + CHUNK_SEED_STRIDE j``); ``chunk_s`` /
    ``overlap_s`` the chunks (:mod:`limbkin.fleet.plan`); ``start`` the ISO 8601 UTC time
    of time 0 for recordings not stamped in UNIX seconds; ``wearer`` the ID of every
    recording (default: each file's stem; one wearer's files must not overlap in time,
    and their stems name the parts, :func:`~limbkin.fleet.plan.part_source`);
    ``scheduler`` / ``workers`` / ``client`` the cluster (see :func:`cluster_client`; a
    given ``client`` is used as it is);
    ``retries`` reruns of a task that raised; ``progress`` a bar on stderr.

    Returns a :class:`FleetReport`.  Bad input (a missing file, an unknown layout, a
    scheduler that cannot be reached, an output folder of another run) raises InputError
    before any estimate is written.
    """
    from ..api import choose, read_recording
    from ..model import LimbModel

    t0 = time.perf_counter()
    paths = [Path(p) for p in recordings]
    for p in paths:
        if not p.is_file():
            raise InputError(f"{p}: file not found")
    if not chunk_s > 0:
        raise InputError(f"--chunk-hours: expected a positive number, got {chunk_s / 3600:g}")
    model = layout if isinstance(layout, LimbModel) else LimbModel.load(layout)
    name, tr = choose(model, mode, method, transition)
    registry.method_info(name).build_settings(dict(options))
    ids = wearer_ids(paths, wearer)
    start_unix = parse_start(start)
    store = Store(out)
    common = _jsonable({"method": name, "transition": tr, "mode": mode,
                        "layout": _layout_info(layout), "limbkin": __version__,
                        "chunk_s": chunk_s, "overlap_s": overlap_s, "particles": n_particles,
                        "options": dict(options), "start": start_unix,
                        "screening": None if screening is None else asdict(screening)})
    stats = {"computed": 0, "skipped": 0, "parts": 0, "samples": 0}
    with ExitStack() as stack:
        held = []

        def connect():
            """The cluster, started (or reached) when the first chunk needs estimating."""
            if not held:
                cl = client if client is not None else stack.enter_context(
                    cluster_client(scheduler, workers, connect_timeout))
                held.append((cl, max(1, len(cl.scheduler_info()["workers"]))))
            return held[0]

        if scheduler is not None:
            connect()           # a bad address fails before any recording is read
        bar = stack.enter_context(_bar()) if progress else None
        _submit_all(connect, store, paths, ids, layout, model, name, tr, mode, n_particles, seed,
                    window_s, screening, options, chunk_s, overlap_s, start_unix, common,
                    retries, stats, bar, read_recording)
        n_workers = held[0][1] if held else 0
    return FleetReport(method=name, transition=tr, workers=n_workers,
                       wall_s=time.perf_counter() - t0, **stats)


def _bar():
    from tqdm import tqdm

    return tqdm(total=0, desc="batch", unit="chunk", file=sys.stderr, leave=False)


def _span(first_ns: int, last_ns: int) -> str:
    """UTC nanoseconds [first, last] as ISO 8601 seconds, for a message."""
    def iso(ns):
        return np.datetime_as_string(np.datetime64(ns, "ns"), "s") + "Z"
    return f"{iso(first_ns)} to {iso(last_ns)}"


def _check_disjoint(spans: list, u, path, wearer: str, store=None, sha256=None) -> None:
    """One wearer's recordings must not overlap in time (their samples would be stored
    twice), neither in this run (``spans``) nor with the inputs an earlier run wrote into
    ``store``: an InputError naming both files, else this one's span joins ``spans``."""
    first, last = int(u[0]), int(u[-1])
    earlier = [] if store is None else store.input_spans(wearer, path, sha256)
    for a, b, other in spans + earlier:
        if first <= b and a <= last:
            where = "" if (a, b, other) in spans else f", written to {store.root} by an earlier run"
            raise InputError(f"{path}: its samples ({_span(first, last)}) overlap those of "
                             f"{other} ({_span(a, b)}){where}, both for wearer {wearer}: stamp "
                             "one wearer's recordings in UNIX seconds, or run each with its --start")
    spans.append((first, last, path))


def _submit_all(connect, store, paths, ids, layout, model, name, tr, mode, n_particles, seed,
                window_s, screening, options, chunk_s, overlap_s, start_unix, common, retries,
                stats, bar, read_recording):
    """Plan, skip, submit with at most two chunks per worker in flight, and write as they
    finish; ``connect()`` gives (client, workers)."""
    from distributed import as_completed

    pending = {}
    done = None         # the as_completed queue, made with the client

    def finish(fut):
        wearer, chunk, days, u, entry = pending.pop(fut)
        try:
            rows = fut.result()
        except InputError:
            raise
        except Exception as e:
            if type(e).__name__ == "KilledWorker":
                raise InputError(f"wearer {wearer} chunk {chunk}: the chunk killed its worker "
                                 "repeatedly (out of memory?); lower --chunk-hours, then rerun "
                                 "the same command to resume") from None
            raise
        for day, rel in days:
            sel = day_of(u) == day
            sub = {k: v[sel] for k, v in rows.items()}
            store.write(rel, table(sub, u[sel]), {**entry, "day": day})
            stats["parts"] += 1
            stats["samples"] += int(sel.sum())
        stats["computed"] += 1
        if bar is not None:
            bar.update(1)

    spans = {}          # wearer -> [(first utc, last utc, path)] of its recordings so far
    for k, (path, wearer) in enumerate(zip(paths, ids)):
        rec = read_recording(path, layout)
        source = part_source(path, wearer)
        entry0 = {**common, "wearer": wearer, "input": str(path), "input_sha256": sha256_file(path)}
        store.check_settings(wearer, entry0, source)
        u_all = utc_ns(rec.time, start_unix)
        _check_disjoint(spans.setdefault(wearer, []), u_all, path, wearer, store,
                        entry0["input_sha256"])
        entry0["input_span"] = [int(u_all[0]), int(u_all[-1])]
        plan = chunks(rec.time, mode, chunk_s=chunk_s, overlap_s=overlap_s, seed=seed + k)
        if bar is not None:
            bar.total += len(plan)
            bar.refresh()
        for c in plan:
            u = u_all[c.keep]
            d = day_of(u)
            days = [(day, part_path(wearer, day, c.index, source)) for day in dict.fromkeys(d)]
            entry = {**entry0, "chunk": c.index, "seed": c.seed}
            run = {key: entry[key] for key in ("method", "transition", "mode", "layout",
                                               "limbkin", "seed", "input_sha256", "chunk_s",
                                               "overlap_s", "particles", "options", "start",
                                               "screening", "wearer", "chunk")}
            if all(store.complete(rel, {**run, "day": day}, int((d == day).sum()))
                   for day, rel in days):
                stats["skipped"] += 1
                if bar is not None:
                    bar.update(1)
                continue
            cl, n_workers = connect()
            if done is None:
                done = as_completed()
            while len(pending) >= 2 * n_workers:
                finish(next(done))
            keep = slice(c.keep.start - c.run.start, c.keep.stop - c.run.start)
            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", message="Large object")
                fut = cl.submit(estimate_chunk, model, np.ascontiguousarray(rec.time[c.run]),
                                np.ascontiguousarray(rec.Z[c.run]), keep, mode, name, tr,
                                n_particles, c.seed, window_s, screening, dict(options),
                                pure=False, retries=retries)
            pending[fut] = (wearer, c.index, days, u, entry)
            done.add(fut)
    while pending:
        finish(next(done))
