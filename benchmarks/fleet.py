"""``python benchmarks/fleet.py``: throughput of ``limbkin batch`` on a synthetic fleet.

A fleet of ``--wearers`` simulated I2A wearers (50 Hz) of ``--minutes`` each is estimated
in mode ``--mode`` with ``--method`` (default ``c-ekf``) into a Parquet dataset.  The
wearers' motion (``--motion``): ``human`` (the default), real human arm trajectories of
``../shared/data/arm_motion`` (UE-ADL), each wearer one subject's trials chained into
continuous activity (:func:`limbkin.simulate.human.human_states`; the subjects taken in
turn), read by the layout's sensors with the errors left after a calibration and the arm
swaying 10 degrees rms out of its plane (:mod:`limbkin.simulate.sensors`), as the
generalisation protocol's human family; or ``simulator``, :func:`limbkin.simulate.simulate`'s
own motion and white noise.  The fleet is estimated twice:

1. in one process, without Dask: each chunk estimated and written in turn (the work the
   cluster spreads);
2. by :func:`limbkin.fleet.run_fleet` on a ``LocalCluster`` of 2 worker processes (one
   thread each), timed without the cluster's start, which is printed on its own.

Printed: wall time of each, seconds of computing per second of data (wall, and CPU
summed over the processes), the speed-up and the scaling efficiency (speed-up / 2), and
the peak resident memory of this process and of each worker (``ru_maxrss``).  Both runs
write the same parts (checked).
"""
from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))


def peak_rss_mib() -> float:
    """This process's peak resident memory (MiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def cpu_s() -> float:
    """This process's user + system CPU seconds."""
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


#: the human wearers' out-of-plane sway (degrees rms), as the protocol's human family
SWAY_DEG = 10.0


def make_fleet(folder: Path, wearers: int, minutes: float, motion: str = "human") -> list[Path]:
    """``wearers`` recording CSVs of ``minutes`` each in ``folder`` (module doc, ``motion``);
    wearer k is seeded 100 + k."""
    import numpy as np

    from limbkin.io import write_recording
    from limbkin.model import LimbModel
    from limbkin.simulate import human, sensors, simulate

    model = LimbModel.preset("I2A")
    if motion == "human":
        subjects = human.subjects()
        pools = {s: human.trials(subjects=(s,)) for s in subjects}
    paths = []
    for k in range(wearers):
        p = folder / f"wearer{k:02d}.csv"
        if motion == "human":
            rng = np.random.default_rng(100 + k)
            t, X, _ = human.human_states(pools[subjects[k % len(subjects)]], minutes * 60.0, 50.0, rng)
            body = sensors.out_of_plane(t, SWAY_DEG, rng)
            Z = sensors.sense(model, X, rng, sensors.SensorErrors.calibrated(), body).Z
            write_recording(p, t, Z, model.channels)
        else:
            r = simulate(model, minutes * 60.0, 50.0, seed=100 + k)
            write_recording(p, r.time, r.Z, r.channels)
        paths.append(p)
    return paths


def single_process(paths, out, mode, method, n_particles):
    """Every chunk estimated and written in this process, in turn (no Dask)."""
    from limbkin.api import choose, read_recording
    from limbkin.fleet import chunks, estimate_chunk, utc_ns, parse_start
    from limbkin.fleet.store import Store, day_of, part_path, table

    store = Store(out)
    start = parse_start(None)
    for k, p in enumerate(paths):
        rec = read_recording(p, "I2A")
        name, tr = choose(rec.model, mode, method)
        for c in chunks(rec.time, mode, seed=k):
            keep = slice(c.keep.start - c.run.start, c.keep.stop - c.run.start)
            rows = estimate_chunk(rec.model, rec.time[c.run], rec.Z[c.run], keep, mode, name, tr,
                                  n_particles, c.seed, "auto", None, {})
            u = utc_ns(rec.time[c.keep], start)
            d = day_of(u)
            for day in dict.fromkeys(d):
                sel = d == day
                store.write(part_path(p.stem, day, c.index), table({k2: v[sel] for k2, v in rows.items()}, u[sel]),
                            {"wearer": p.stem, "day": day, "chunk": c.index})


def worker_stats():
    """A worker's CPU seconds and peak resident memory (VmHWM; the workers are spawned, so
    it is their own)."""
    r = resource.getrusage(resource.RUSAGE_SELF)
    hwm = next(int(line.split()[1]) for line in open("/proc/self/status") if line.startswith("VmHWM"))
    return {"peak_mib": hwm / 1024, "cpu_s": r.ru_utime + r.ru_stime}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--wearers", type=int, default=8)
    ap.add_argument("--minutes", type=float, default=30.0)
    ap.add_argument("--mode", default="online")
    ap.add_argument("--method", default="c-ekf", help="default c-ekf; e.g. c-erpf --particles 300")
    ap.add_argument("--particles", type=int, default=None)
    ap.add_argument("--motion", choices=("human", "simulator"), default="human",
                    help="the wearers' motion (module doc; default human: the arm-motion data)")
    a = ap.parse_args(argv)

    import dask
    from distributed import Client, LocalCluster

    dask.config.set({"distributed.worker.multiprocessing-method": "spawn"})

    import limbkin  # noqa: F401  (compile / load the kernels before timing)
    from limbkin.errors import InputError
    from limbkin.fleet import read_parts, run_fleet

    tmp = Path(tempfile.mkdtemp(prefix="limbkin-fleet-bench-"))
    t0 = time.perf_counter()
    try:
        paths = make_fleet(tmp, a.wearers, a.minutes, a.motion)
    except InputError as e:
        print(f"fleet: {e}", file=sys.stderr)
        return 2
    t_make = time.perf_counter() - t0
    data_s = a.wearers * a.minutes * 60.0
    # warm-up: load the compiled kernels in this process
    single_process(paths[:1], tmp / "warm", a.mode, a.method, a.particles)

    c0, t0 = cpu_s(), time.perf_counter()
    single_process(paths, tmp / "single", a.mode, a.method, a.particles)
    t_single, cpu_single = time.perf_counter() - t0, cpu_s() - c0
    rss_single = peak_rss_mib()

    t0 = time.perf_counter()
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                      silence_logs=40) as cluster, Client(cluster) as client:
        t_start = time.perf_counter() - t0
        run_fleet(paths[:1], "I2A", tmp / "warm2", mode=a.mode, method=a.method,
                  n_particles=a.particles, client=client)          # warm both workers' kernels
        run_fleet(paths[1:3], "I2A", tmp / "warm3", mode=a.mode, method=a.method,
                  n_particles=a.particles, client=client)
        before = client.run(worker_stats)
        c0, t0 = cpu_s(), time.perf_counter()
        rep = run_fleet(paths, "I2A", tmp / "cluster", mode=a.mode, method=a.method,
                        n_particles=a.particles, client=client)
        t_cluster, cpu_client = time.perf_counter() - t0, cpu_s() - c0
        after = client.run(worker_stats)
    cpu_workers = sum(after[w]["cpu_s"] - before[w]["cpu_s"] for w in after)
    same = read_parts(tmp / "single").drop(columns=[]).equals(read_parts(tmp / "cluster"))

    speedup = t_single / t_cluster
    motion = ("real human arm motion (UE-ADL trials chained, one subject each; calibrated "
              f"sensor errors, {SWAY_DEG:g} deg out-of-plane sway)" if a.motion == "human"
              else "limbkin.simulate's motion, white noise")
    print(f"fleet: {a.wearers} wearers x {a.minutes:g} min I2A at 50 Hz ({data_s / 3600:g} h of data), "
          f"{rep.method} + {rep.transition}, mode {a.mode}, {rep.computed} chunks, {os.cpu_count()} cores")
    print(f"motion: {motion}; recordings simulated and written in {t_make:.1f} s (not included)")
    print(f"single process : {t_single:7.2f} s wall, {t_single / data_s * 1e3:.3f} ms of computing "
          f"per s of data ({data_s / t_single:,.0f} x real time), CPU {cpu_single:.2f} s, "
          f"peak memory {rss_single:.0f} MiB")
    print(f"LocalCluster 2 : {t_cluster:7.2f} s wall, {t_cluster / data_s * 1e3:.3f} ms of computing "
          f"per s of data ({data_s / t_cluster:,.0f} x real time), CPU {cpu_workers:.2f} s in the "
          f"workers + {cpu_client:.2f} s in the client; cluster start {t_start:.2f} s (not included)")
    print(f"speed-up {speedup:.2f} x on 2 workers, scaling efficiency {speedup / 2:.0%}")
    for w, s in sorted(after.items()):
        print(f"worker {w}: peak memory {s['peak_mib']:.0f} MiB")
    print(f"same parts in both runs: {same}")


if __name__ == "__main__":
    sys.exit(main())
