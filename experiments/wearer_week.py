"""A wearer-week through the fleet chain: ``limbkin batch``, ``summarize`` and ``report``.

One simulated I2A wearer is followed for ``--days`` days (7 by default) of ``--hours`` hours
of wear each (14 h, 07:00 to 21:00 UTC) at 50 Hz.  Each day's motion is the simulator's
model of daily wear, :func:`limbkin.simulate.stress.daily_life` (minimum-jerk moves between
random postures, each followed by a still hold of exponential length, mean 12 s, at most
120 s, so that the arm is still most of the time), seeded per day, sensed by the layout's
model with its white noise.  The nights are not worn: no samples.

A file per day, as a wearable's gateway writes them: each day is one recording CSV,
``<YYYY-MM-DD>.csv``, stamped in UNIX seconds from that day's 07:00 UTC, and the week's
files go to one ``limbkin batch ... --wearer W`` together (docs/fleet.md: the parts are
named by their file, the files must not overlap in time).  The batch writes them into
``day=`` partitions by the UTC day, which is what the summaries and the report read; the
nights fall between files, so every day begins its own chunks, estimated from the prior.

The method: ``--method`` (default ``c-ekf``) and ``--mode`` (default online);
``--method recommended`` lets the batch pick the recommended method for the mode.  Why
``c-ekf`` by default: the recommended methods compute 0.04-0.12 s per second of data
(benchmarks/last_run.txt), so a wearer-week with them is hours of CPU on a 2-core machine;
the cheap online filter makes the chain's own costs (reading, chunking, Dask, Parquet,
summaries, report) visible within minutes.

Stages, each through the real CLI in a child process (``python -m limbkin``), timed by wall
clock, with the CPU time and the peak resident memory of the child and all its descendants
(the batch's Dask workers) sampled by ``psutil``:

1. simulate the week and write the day files (in this process);
2. ``limbkin batch DAY1.csv ... DAYn.csv --mode MODE [--method M] --workers N --wearer W``;
3. ``limbkin summarize OUT -o summary.parquet``;
4. ``limbkin report OUT -o report.html``.

Checked (a failure is a one-line error and exit status 1): every input sample is in the
batch output exactly once (rows per day against the rows simulated for that day, and the
output's time stamps against the input's), and every day has one summary row whose
``n_samples`` is that day's input rows.  The same metrics computed on the true motion (no
draws) are printed beside the estimate's, and compared metric by metric with the
estimate's at the same confident samples (:func:`truth_on_confident`): the fraction of
metric-days within 1 and 2 of their sd tests the summaries' bands on this motion.

Everything is written under a work folder (a temporary one, removed afterwards, unless
``--workdir`` names one, which must be empty and outside the repository and is kept).
``--quick``: 7 days of 2 minutes, 1-minute chunks, well under a minute.
``--markdown PATH`` writes the results page (docs/results/wearer-week.md).
"""
from __future__ import annotations

import argparse
import datetime as dt
import os
import shlex
import signal
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

if __package__ in (None, ""):   # run as a script: the repository root on the path
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from experiments.common import ROOT, markdown_header  # noqa: E402

RATE = 50.0
LAYOUT = "I2A"
METHOD = "c-ekf"
MODE = "online"
#: ``--method recommended``: the batch picks the recommended method for the mode
RECOMMENDED = "recommended"
WEARER = "w01"
#: the first worn hour of every day (UTC) and the latest a day's wear may end
WAKE_HOUR = 7
LAST_HOUR = 24
#: where the recommended methods' seconds of computing per second of data on one core are
#: read from (``bash benchmarks/run.sh`` writes it; not remeasured by this driver)
LAST_RUN = ROOT / "benchmarks" / "last_run.txt"
#: the summary columns shown per day: (column, heading, decimals)
SHOWN = (("active_min", "active min", 1), ("gmac_min", "GMAC min", 1),
         ("n_movements", "movements", 0), ("move_min", "moving min", 1),
         ("shoulder_p50_deg", "shoulder p50 °", 1), ("elbow_p50_deg", "elbow p50 °", 1),
         ("shoulder_above30_min", "shoulder ≥30° min", 1), ("sparc_median", "SPARC", 2))


class BadInput(Exception):
    """A bad option of this driver: one line, exit status 2."""


class CheckFailed(Exception):
    """A count that does not add up: one line, exit status 1."""


@dataclass
class Stage:
    """One timed stage: its name, wall and CPU seconds (all its processes), the peak of
    their resident memory summed (MiB; None when not measured), the lines it printed, the
    number of processes it ran, the peak of its first process alone (the CLI's own; MiB)
    and the CPU seconds the machine's other processes used meanwhile (the load it shared
    the cores with)."""

    name: str
    wall_s: float
    cpu_s: float
    peak_mib: float | None
    printed: list = field(default_factory=list)
    processes: int = 1
    root_peak_mib: float | None = None
    others_cpu_s: float | None = None


@dataclass
class Week:
    """What the simulation wrote: the day files, the days (ISO dates), the rows of each
    day, every time stamp, and the metrics of each day's true motion."""

    files: list
    days: list
    rows: dict
    time: np.ndarray
    truth_rows: dict


def recommended_costs() -> dict:
    """{"method (transition), mode": s per s of data} of each mode's recommended row in
    :data:`LAST_RUN` (the first row per mode of its table; empty when it is absent)."""
    import re

    found = {}
    if not LAST_RUN.exists():
        return found
    for line in LAST_RUN.read_text().splitlines():
        m = re.match(r"(offline|lagged|online)\s+(\S+ \([^)]*\))\s+([0-9.]+)\s", line)
        if m and not any(k.endswith(f", {m[1]}") for k in found):
            found[f"{m[2]}, {m[1]}"] = float(m[3])
    return found


def day_names(first: dt.date, n: int) -> list[str]:
    """The ISO dates of ``n`` consecutive days from ``first``."""
    return [(first + dt.timedelta(days=k)).isoformat() for k in range(n)]


def simulate_week(folder: Path, days: int, hours: float, first: dt.date, seed: int) -> Week:
    """Simulate the wearer-week (module doc) and write a recording CSV per day.

    Day k's samples are ``daily_life(model, seed + k)``'s first ``hours`` hours, stamped in
    UNIX seconds, ``k * 86400 + i / RATE`` s after the first day's wake-up; each day is
    written with :func:`limbkin.io.write_recording` to ``folder/<day>.csv``, so only
    one day is held in memory.  Also returns each day's metrics on the true motion
    (:func:`limbkin.summary.daily.summarize_day` without draws).
    """
    from limbkin.fleet import parse_start, utc_ns
    from limbkin.io import write_recording
    from limbkin.model import LimbModel
    from limbkin.summary import SummarySettings
    from limbkin.summary.daily import summarize_day

    model = LimbModel.load(LAYOUT)
    start = parse_start(start_iso(first))
    n = int(round(hours * 3600 * RATE))
    names = day_names(first, days)
    files, rows, times, truth_rows = [], {}, [], {}
    settings = SummarySettings(draws=0)
    for k, day in enumerate(names):
        t, Z, X = simulate_day(model, seed, k, n, start)
        files.append(folder / f"{day}.csv")
        write_recording(files[-1], t, Z, model.channels)
        rows[day] = n
        times.append(t)
        zeros = np.zeros(n)
        cols = {"time": t, "utc": utc_ns(t, 0.0), "phi1": X[:, 0], "omega1": X[:, 1],
                "phi2": X[:, 3], "omega2": X[:, 4], "phi1_sd": zeros, "omega1_sd": zeros,
                "phi2_sd": zeros, "omega2_sd": zeros, "flags": np.zeros(n, np.int64)}
        truth_rows[day], _ = summarize_day(cols, settings, np.random.default_rng(0))
    return Week(files, names, rows, np.concatenate(times), truth_rows)


def simulate_day(model, seed: int, k: int, n: int, start: float):
    """Day k's first ``n`` samples (module doc): time stamps (UNIX s), readings, true states;
    the same arrays on every call with the same arguments."""
    from limbkin.simulate.stress import daily_life

    chunk_s = 60.0
    gen = daily_life(model, seed=seed + k, rate=RATE, chunk_s=chunk_s)
    parts = [next(gen) for _ in range(-(-n // int(round(chunk_s * RATE))))]
    t = np.concatenate([p[0] for p in parts])[:n] + k * 86400.0 + start
    return t, np.concatenate([p[1] for p in parts])[:n], np.concatenate([p[2] for p in parts])[:n]


#: the groups of samples whose bands are scored one by one: (name, what it holds)
SAMPLE_GROUPS = (("all", "every sample"), ("confident", "the summaries' samples"),
                 ("still", "true arm still"), ("moving", "true arm moving"),
                 ("confident, still", "confident and still"),
                 ("confident, moving", "confident and moving"))
#: a sample's true arm is still when both true angular velocities are below this (rad/s)
STILL_RAD_S = 0.05


@dataclass
class SampleScores:
    """The estimate's angles against the truth sample by sample, per group of
    :data:`SAMPLE_GROUPS`: counts, summed |errors| of phi1, phi2 and of the forearm's
    inclination phi1 + phi2, summed sds, and counts within 1 and 2 sd (phi1, phi2)."""

    n: dict = field(default_factory=dict)
    sums: dict = field(default_factory=dict)

    def add(self, name: str, mask, e1, e2, s1, s2) -> None:
        z1, z2 = np.abs(e1[mask]) / s1[mask], np.abs(e2[mask]) / s2[mask]
        got = np.array([np.abs(e1[mask]).sum(), np.abs(e2[mask]).sum(),
                        np.abs(e1[mask] + e2[mask]).sum(), s1[mask].sum(), s2[mask].sum(),
                        (z1 <= 1).sum(), (z2 <= 1).sum(), (z1 <= 2).sum(), (z2 <= 2).sum()], float)
        self.n[name] = self.n.get(name, 0) + int(mask.sum())
        self.sums[name] = self.sums.get(name, np.zeros(9)) + got

    def row(self, name: str) -> dict:
        """The group's share of all samples, mean |e| phi1 / phi2 / forearm (rad), mean sd
        phi1 / phi2 (rad) and the fractions within 1 and 2 sd."""
        n = self.n.get(name, 0)
        m = self.sums.get(name, np.zeros(9)) / max(n, 1)
        return {"share": n / max(self.n.get("all", 0), 1), "n": n, "e1": m[0], "e2": m[1],
                "forearm": m[2], "sd1": m[3], "sd2": m[4], "in1": (m[5], m[6]), "in2": (m[7], m[8])}


def truth_on_confident(out: Path, week: Week, first: dt.date, seed: int,
                       hours: float) -> tuple[dict, SampleScores]:
    """Each day's metrics on the true motion at the samples the estimate's summary used:
    the true angles and rates with the estimate's phi sds and flags, so that the same
    samples are confident (no draws); {day: row}.  Also the estimate's angles against the
    truth sample by sample (:class:`SampleScores`).  The day is simulated again (the same
    arrays) and read back from the batch output one day at a time."""
    import pyarrow.parquet as pq

    from limbkin.fleet import parse_start, utc_ns
    from limbkin.model import LimbModel
    from limbkin.summary import SummarySettings
    from limbkin.summary.daily import excluding_bits, summarize_day
    from limbkin.summary.metrics import confident

    model = LimbModel.load(LAYOUT)
    start = parse_start(start_iso(first))
    n = int(round(hours * 3600 * RATE))
    settings = SummarySettings(draws=0)
    rows, scores = {}, SampleScores()
    for k, day in enumerate(week.days):
        t, _, X = simulate_day(model, seed, k, n, start)
        parts = sorted((out / f"wearer={WEARER}" / f"day={day}").glob("part-*.parquet"))
        tab = [pq.read_table(f, columns=["time", "phi1", "phi2", "phi1_sd", "phi2_sd", "flags"])
               for f in parts]
        got = {c: np.concatenate([x.column(c).to_numpy() for x in tab]) for c in tab[0].column_names}
        order = np.argsort(got["time"], kind="stable")
        if len(order) != n or not np.allclose(got["time"][order], t, rtol=0, atol=1e-6):
            raise CheckFailed(f"{day}: the batch output's time stamps are not the day's")
        got = {c: v[order] for c, v in got.items()}
        flags = got["flags"].astype(np.int64)
        cols = {"time": t, "utc": utc_ns(t, 0.0), "phi1": X[:, 0], "omega1": X[:, 1],
                "phi2": X[:, 3], "omega2": X[:, 4], "phi1_sd": got["phi1_sd"],
                "phi2_sd": got["phi2_sd"], "omega1_sd": np.zeros(n),
                "omega2_sd": np.zeros(n), "flags": flags}
        rows[day], _ = summarize_day(cols, settings, np.random.default_rng(0))
        e1, e2 = got["phi1"] - X[:, 0], got["phi2"] - X[:, 3]
        ok = np.isfinite(e1) & np.isfinite(e2)
        conf = confident(got["phi1_sd"], got["phi2_sd"], flags, ok, settings.sd_threshold,
                         excluding_bits(settings))
        still = (np.abs(X[:, 1]) < STILL_RAD_S) & (np.abs(X[:, 4]) < STILL_RAD_S)
        masks = {"all": ok, "confident": conf, "still": ok & still, "moving": ok & ~still,
                 "confident, still": conf & still, "confident, moving": conf & ~still}
        for name, _ in SAMPLE_GROUPS:
            scores.add(name, masks[name], e1, e2, got["phi1_sd"], got["phi2_sd"])
    return rows, scores


def sample_lines(scores: SampleScores) -> list[str]:
    """The sample-by-sample scores as Markdown table lines."""
    lines = ["| samples | share | mean \\|error\\| φ1 / φ2 (rad) | mean sd φ1 / φ2 (rad) | "
             "within 1 sd φ1 / φ2 | within 2 sd φ1 / φ2 | mean \\|error\\| of φ1 + φ2 (rad) |",
             "|---|---|---|---|---|---|---|"]
    for name, what in SAMPLE_GROUPS:
        r = scores.row(name)
        lines.append(f"| {name} ({what}) | {100 * r['share']:.1f} % | {r['e1']:.3f} / {r['e2']:.3f} | "
                     f"{r['sd1']:.3f} / {r['sd2']:.3f} | {100 * r['in1'][0]:.0f} / "
                     f"{100 * r['in1'][1]:.0f} % | {100 * r['in2'][0]:.0f} / {100 * r['in2'][1]:.0f} % | "
                     f"{r['forearm']:.4f} |")
    return lines


def start_iso(first: dt.date) -> str:
    """The first day's wake-up, UTC (ISO 8601)."""
    return f"{first.isoformat()}T{WAKE_HOUR:02d}:00:00Z"


class Sampler:
    """Resource use of a process and all its descendants, sampled every ``period`` s in a
    thread (``psutil``, a dependency of Dask distributed): the CPU time of every process
    seen (its last sample; the final fraction of a period of each is missed) and the peak
    of the resident memory summed over the processes alive at a sample."""

    def __init__(self, pid: int, period: float = 0.2):
        import threading

        import psutil

        self.root = psutil.Process(pid)
        self.period = period
        self.cpu = {}
        self.peak_rss = 0
        self.root_rss = 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._loop, daemon=True)
        self.thread.start()

    def _loop(self):
        import psutil

        while not self.stop.is_set():
            try:
                procs = [self.root, *self.root.children(recursive=True)]
            except psutil.Error:
                procs = []
            rss = 0
            for p in procs:
                try:
                    with p.oneshot():
                        c = p.cpu_times()
                        self.cpu[p.pid] = c.user + c.system
                        m = p.memory_info().rss
                        rss += m
                        if p.pid == self.root.pid:
                            self.root_rss = max(self.root_rss, m)
                except psutil.Error:
                    continue
            self.peak_rss = max(self.peak_rss, rss)
            self.stop.wait(self.period)

    def close(self) -> tuple[float, float, int, float]:
        """Stop sampling; (CPU seconds of all processes, peak summed RSS MiB, processes
        seen, peak RSS MiB of the first process alone)."""
        self.stop.set()
        self.thread.join()
        return sum(self.cpu.values()), self.peak_rss / 2**20, len(self.cpu), self.root_rss / 2**20


def busy_cpu_s() -> float:
    """CPU seconds the whole machine has spent busy (all processes) since boot."""
    import psutil

    c = psutil.cpu_times()
    return sum(getattr(c, f, 0.0) for f in ("user", "nice", "system", "irq", "softirq", "steal"))


def run_stage(name: str, args: list, log_dir: Path) -> Stage:
    """Run ``python -m limbkin ARGS`` as a child process, its output to files in
    ``log_dir``; its CPU time and peak memory are those of the child and all its
    descendants (the batch's Dask workers), sampled by :class:`Sampler`.  A failure raises
    CheckFailed with the child's last line of error output."""
    import subprocess

    out, err = log_dir / f"{name}.stdout", log_dir / f"{name}.stderr"
    cmd = [sys.executable, "-m", "limbkin", *map(str, args)]
    t0, busy0 = time.perf_counter(), busy_cpu_s()
    with open(out, "wb") as fo, open(err, "wb") as fe:
        proc = subprocess.Popen(cmd, stdout=fo, stderr=fe, stdin=subprocess.DEVNULL)
        sampler = Sampler(proc.pid)
        proc.wait()
        cpu, peak, n_proc, root_peak = sampler.close()
    wall, busy = time.perf_counter() - t0, busy_cpu_s() - busy0
    if proc.returncode != 0:
        lines = [ln for ln in err.read_text(errors="replace").splitlines() if ln.strip()]
        raise CheckFailed(f"limbkin {name} exited with {proc.returncode}: "
                          f"{lines[-1] if lines else '(no error output)'}")
    printed = [ln for ln in out.read_text().splitlines() if ln.strip()]
    return Stage(name, wall, cpu, peak, printed, n_proc, root_peak, max(0.0, busy - cpu))


def count_output(out: Path) -> dict:
    """Rows per ``day=`` partition of the batch output, with every time stamp, read from the
    Parquet parts themselves (not the manifest): {day: times}."""
    import pyarrow.parquet as pq

    found = {}
    for wd in sorted(out.glob("wearer=*")):
        if wd.name != f"wearer={WEARER}":
            raise CheckFailed(f"{out}: unexpected wearer folder {wd.name} (only {WEARER} was run)")
        for dd in sorted(wd.glob("day=*")):
            ts = [pq.read_table(f, columns=["time"]).column("time").to_numpy()
                  for f in sorted(dd.glob("part-*.parquet"))]
            found[dd.name.removeprefix("day=")] = np.concatenate(ts) if ts else np.empty(0)
    return found


def check_counts(week: Week, found: dict, table) -> list[str]:
    """Every input sample once in the output, one summary row per day; the lines to print.
    Raises CheckFailed naming the first day that does not add up."""
    lines = []
    if sorted(found) != week.days:
        raise CheckFailed(f"batch output days {sorted(found)} are not the simulated days {week.days}")
    for day in week.days:
        got, want = len(found[day]), week.rows[day]
        if got != want:
            raise CheckFailed(f"{day}: {got} rows in the batch output, {want} samples simulated")
    out_t = np.sort(np.concatenate([found[d] for d in week.days]))
    if np.any(np.diff(out_t) <= 0):
        raise CheckFailed("the batch output repeats a time stamp")
    if out_t.shape != week.time.shape or not np.allclose(out_t, week.time, rtol=0, atol=1e-6):
        raise CheckFailed("the batch output's time stamps are not the day files'")
    days = list(table["day"])
    if sorted(days) != week.days or len(days) != len(set(days)):
        raise CheckFailed(f"summary rows {days} are not one per simulated day {week.days}")
    for _, r in table.iterrows():
        if int(r["n_samples"]) != week.rows[r["day"]]:
            raise CheckFailed(f"{r['day']}: summary n_samples {int(r['n_samples'])}, "
                              f"{week.rows[r['day']]} samples simulated")
    total = sum(week.rows.values())
    lines.append(f"check: {total:,} samples simulated = {len(out_t):,} rows in the batch output "
                 f"(each time stamp once; per day {', '.join(f'{d} {len(found[d]):,}' for d in week.days)})")
    lines.append(f"check: {len(table)} summary rows, one per day, each with n_samples = the day's samples")
    return lines


def csv_bytes(week: Week) -> int:
    """Bytes of the week's day files."""
    return sum(f.stat().st_size for f in week.files)


def parquet_bytes(out: Path) -> int:
    """Bytes of the batch output's Parquet parts."""
    return sum(f.stat().st_size for f in out.rglob("part-*.parquet"))


def clock(hours: float) -> str:
    """A time of day, HH:MM, from hours after midnight."""
    m = int(round(hours * 60))
    return f"{m // 60:02d}:{m % 60:02d}"


def fmt(x, decimals: int) -> str:
    """A number for a table; NaN as an empty cell."""
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return ""
    return f"{x:,.{decimals}f}"


def summary_rows(table, week: Week) -> tuple[list[str], list[str]]:
    """The per-day summary as Markdown lines (value ± sd, with the confident counts) and the
    same metrics on the true motion."""
    head = ("| day | samples | confident | " + " | ".join(h for _, h, _ in SHOWN) + " |")
    rule = "|" + "---|" * (3 + len(SHOWN))
    est = [head, rule]
    for _, r in table.sort_values("day").iterrows():
        cells = [r["day"], f"{int(r['n_samples']):,}", f"{int(r['n_confident']):,}"]
        for c, _, d in SHOWN:
            v, s = float(r[c]), float(r[f"{c}_sd"])
            cells.append(fmt(v, d) + (f" ± {fmt(s, d)}" if np.isfinite(s) else ""))
        est.append("| " + " | ".join(cells) + " |")
    tru = [head, rule]
    for day in week.days:
        r = week.truth_rows[day]
        cells = [day, f"{int(r['n_samples']):,}", f"{int(r['n_confident']):,}"]
        cells += [fmt(float(r[c]), d) for c, _, d in SHOWN]
        tru.append("| " + " | ".join(cells) + " |")
    return est, tru


def run(workdir: Path, days: int, hours: float, first: dt.date, seed: int, workers: int,
        chunk_hours: float, method: str = METHOD, mode: str = MODE) -> dict:
    """The whole chain in ``workdir`` (module doc); returns what the page reports."""
    import pandas as pd

    log = workdir / "logs"
    log.mkdir(parents=True)
    stages = []
    t0, c0, busy0 = time.perf_counter(), time.process_time(), busy_cpu_s()
    week = simulate_week(workdir, days, hours, first, seed)
    cpu = time.process_time() - c0
    stages.append(Stage("simulate", time.perf_counter() - t0, cpu, None,
                        [f"wrote {len(week.files)} day files {week.files[0].name} .. "
                         f"{week.files[-1].name} ({sum(week.rows.values()):,} samples, "
                         f"{csv_bytes(week) / 1e6:.1f} MB)"],
                        others_cpu_s=max(0.0, busy_cpu_s() - busy0 - cpu)))
    out, summary, report = workdir / "out", workdir / "summary.parquet", workdir / "report.html"
    chosen = [] if method == RECOMMENDED else ["--method", method]
    batch_args = ["batch", *week.files, "--layout", LAYOUT, "--mode", mode, *chosen,
                  "--workers", workers, "--wearer", WEARER,
                  "--chunk-hours", repr(chunk_hours), "-o", out]
    stages.append(run_stage("batch", batch_args, log))
    stages.append(run_stage("summarize", ["summarize", out, "-o", summary], log))
    stages.append(run_stage("report", ["report", out, "-o", report], log))
    table = pd.read_parquet(summary)
    checks = check_counts(week, count_output(out), table)
    truth, scores = truth_on_confident(out, week, first, seed, hours)
    n = sum(week.rows.values())
    pq_bytes = parquet_bytes(out)
    return {"week": week, "stages": stages, "table": table, "checks": checks, "samples": n,
            "data_s": n / RATE, "parquet_bytes": pq_bytes, "csv_bytes": csv_bytes(week),
            "manifest_bytes": (out / "manifest.json").stat().st_size,
            "summary_bytes": summary.stat().st_size, "report_bytes": report.stat().st_size,
            "parts": len(list(out.rglob("part-*.parquet"))), "days": days, "hours": hours,
            "workers": workers, "chunk_hours": chunk_hours, "first": first, "seed": seed,
            "batch_args": batch_args, "method": batch_method(out), "mode": mode,
            "asked": method,
            "against": against_truth(table, week, truth), "samples_scored": scores}


def batch_method(out: Path) -> str:
    """The method and transition the batch ran, from its manifest: ``method + transition``."""
    import json

    m = json.loads((out / "manifest.json").read_text())
    return f"{m['method']} + {m['transition']}" if m.get("transition") else str(m["method"])


@dataclass
class Against:
    """One summary metric against the same metric on the true motion, over the days:
    the mean of estimate − truth, the mean reported sd, and the fraction of days whose
    |estimate − truth| ≤ 1 sd and ≤ 2 sd."""

    metric: str
    bias: float
    sd: float
    within1: float
    within2: float
    days: int


def against_truth(table, week: Week, truth: dict) -> list[Against]:
    """Every summary metric that has an ``_sd`` column and a finite value on both sides,
    against the truth's (``truth``: {day: row}, :func:`truth_on_confident`); in the
    table's column order."""
    rows = {r["day"]: r for _, r in table.iterrows()}
    out = []
    for c in table.columns:
        if (c.endswith("_sd") or f"{c}_sd" not in table.columns
                or any(c not in truth[day] for day in week.days)):
            continue    # the truth has no second arm: no use or magnitude ratio
        d, s = [], []
        for day in week.days:
            e, sd, t = (float(rows[day][c]), float(rows[day][f"{c}_sd"]),
                        float(truth[day][c]))
            if np.isfinite(e) and np.isfinite(sd) and np.isfinite(t):
                d.append(e - t)
                s.append(sd)
        if not d:
            continue
        d, s = np.array(d), np.array(s)
        out.append(Against(c, float(d.mean()), float(s.mean()), float(np.mean(np.abs(d) <= s)),
                           float(np.mean(np.abs(d) <= 2 * s)), len(d)))
    return out


def against_lines(rows: list[Against]) -> list[str]:
    """The comparison with the truth as Markdown table lines, and a last line pooling the
    metrics (the fraction of metric-days within 1 and 2 sd)."""
    lines = ["| metric | days | mean estimate − truth | mean sd | within 1 sd | within 2 sd |",
             "|---|---|---|---|---|---|"]
    for a in rows:
        lines.append(f"| `{a.metric}` | {a.days} | {a.bias:+.3g} | {a.sd:.3g} | "
                     f"{100 * a.within1:.0f} % | {100 * a.within2:.0f} % |")
    n = sum(a.days for a in rows)
    w1 = sum(a.within1 * a.days for a in rows) / max(n, 1)
    w2 = sum(a.within2 * a.days for a in rows) / max(n, 1)
    lines.append(f"| **all {len(rows)} metrics** | {n} metric-days | | | **{100 * w1:.0f} %** | "
                 f"**{100 * w2:.0f} %** |")
    return lines


def figure_lines(r: dict) -> list[str]:
    """The printed figures (also the page's)."""
    b = next(s for s in r["stages"] if s.name == "batch")
    lines = [f"data: {r['days']} days x {r['hours']:g} h at {RATE:g} Hz = {r['samples']:,} samples, "
             f"{r['data_s'] / 3600:.1f} h of data; {r['method']}, mode {r['mode']}"]
    for s in r["stages"]:
        mem = (f", peak {s.peak_mib:,.0f} MiB (summed over {s.processes} "
               f"process{'es' if s.processes != 1 else ''})"
               if s.peak_mib is not None else "")
        lines.append(f"{s.name}: {s.wall_s:.1f} s wall, {s.cpu_s:.1f} s CPU{mem}; other "
                     f"processes {s.others_cpu_s:.1f} s CPU meanwhile")
    lines.append(f"batch: {b.wall_s / r['data_s']:.5f} s wall per s of data on {r['workers']} "
                 f"workers, {b.cpu_s / r['data_s']:.5f} s CPU per s of data (all processes), "
                 f"{r['parts']} parts")
    lines.append(f"sizes: day files {r['csv_bytes'] / 1e6:,.1f} MB "
                 f"({r['csv_bytes'] / r['samples']:.1f} B/sample); Parquet parts "
                 f"{r['parquet_bytes'] / 1e6:,.1f} MB ({r['parquet_bytes'] / r['samples']:.1f} "
                 f"B/sample); manifest {r['manifest_bytes'] / 1e3:.1f} kB; summary "
                 f"{r['summary_bytes'] / 1e3:.1f} kB; report {r['report_bytes'] / 1e6:.2f} MB")
    rows = r["against"]
    n = sum(a.days for a in rows)
    lines.append("against the truth: " + ", ".join(
        f"{a.metric} {a.bias:+.3g} (sd {a.sd:.3g})" for a in rows))
    lines.append(f"against the truth: {n} metric-days, within 1 sd "
                 f"{100 * sum(a.within1 * a.days for a in rows) / max(n, 1):.0f} %, within 2 sd "
                 f"{100 * sum(a.within2 * a.days for a in rows) / max(n, 1):.0f} %")
    for name, _ in SAMPLE_GROUPS:
        x = r["samples_scored"].row(name)
        lines.append(f"samples, {name}: {100 * x['share']:.1f} %, |error| phi1 {x['e1']:.3f} phi2 "
                     f"{x['e2']:.3f} phi1+phi2 {x['forearm']:.4f} rad, sd {x['sd1']:.3f} / "
                     f"{x['sd2']:.3f}, within 1 sd {x['in1'][0]:.2f} / {x['in1'][1]:.2f}, within 2 sd "
                     f"{x['in2'][0]:.2f} / {x['in2'][1]:.2f}")
    return lines + r["checks"]


def markdown(r: dict, header: str) -> str:
    """The results page."""
    st = {s.name: s for s in r["stages"]}
    est, tru = summary_rows(r["table"], r["week"])
    week_s = r["data_s"]
    cost = [f"| {m} | {v:.4f} | {v * week_s / 3600:,.2f} h | {v * week_s / 3600 / r['workers']:,.2f} h |"
            for m, v in recommended_costs().items()]
    b = st["batch"]
    stage_rows = []
    for s in r["stages"]:
        mem = f"{s.peak_mib:,.0f}" if s.peak_mib is not None else "—"
        own = f"{s.root_peak_mib:,.0f}" if s.root_peak_mib is not None else "—"
        stage_rows.append(f"| {s.name} | {s.wall_s:.1f} | {s.cpu_s:.1f} | {mem} | {own} | "
                          f"{s.others_cpu_s:.1f} |")
    cli = "\n".join(f"    {ln}" for s in r["stages"] for ln in s.printed)
    args = ["limbkin", *("WORK/" + Path(a).name if isinstance(a, Path) else str(a)
                         for a in r["batch_args"])]
    return "\n".join([
        header,
        ("# A wearer-week" if r["days"] == 7 else f"# {r['days']} days of a wearer")
        + " through batch, summarize and report",
        "",
        f"One simulated {LAYOUT} wearer, {r['days']} days of {r['hours']:g} h of wear "
        f"({WAKE_HOUR:02d}:00 to {clock(WAKE_HOUR + r['hours'])} UTC from {r['first']}) at "
        f"{RATE:g} Hz: {r['samples']:,} samples, {week_s / 3600:.1f} h of data, through the "
        f"real CLI: `limbkin batch` (`{r['method']}`, mode {r['mode']}, {r['workers']} workers, "
        f"{r['chunk_hours']:g} h chunks), `limbkin summarize` and `limbkin report`. "
        "Made by `experiments/wearer_week.py` (its docstring has the details).",
        "",
        "**Motion.** Each day is `limbkin.simulate.stress.daily_life` (seed "
        f"{r['seed']} + day): minimum-jerk moves of 0.8–2 s between random postures (upper arm "
        "0–2 rad, elbow 0.1–2 rad), each followed by a still hold of exponential length "
        "(mean 12 s, at most 120 s), so the arm is still most of the day; the readings are "
        "the layout's model plus its white noise. The real human trials of "
        "`../shared/data/arm_motion` are not used: the simulator's path for them "
        "(`limbkin.simulate.human.chain`) strings them into continuous activity with "
        "holds of 0.3–1.5 s and has no long rests, and interleaving them with rests would "
        "be new motion invented here. " + human_note(r),
        "",
        "**A file per day.** Each day is one recording CSV stamped in UNIX seconds from "
        f"its {WAKE_HOUR:02d}:00 UTC, and the week's files go to one `limbkin batch "
        "--wearer` (docs/fleet.md: the parts are named by their file, and files of a "
        f"wearer that overlap in time are refused). {night_note(r)}",
        "",
        why_method(r, cost),
        "",
        "## Costs",
        "",
        "| stage | wall s | CPU s | peak MiB, all its processes | peak MiB, the CLI process | "
        "other processes' CPU s meanwhile |",
        "|---|---|---|---|---|---|",
        *stage_rows,
        "",
        f"* batch: **{b.wall_s / week_s:.5f} s of wall time per second of data** on "
        f"{r['workers']} workers ({b.cpu_s / week_s:.5f} s of CPU per second of data, all "
        f"processes: reading the CSV, planning, the workers, writing {r['parts']} parts); "
        f"{'a week' if r['days'] == 7 else 'these days'} of data in {b.wall_s / 60:.1f} min.",
        f"* sizes: the {r['days']} day files {r['csv_bytes'] / 1e6:,.1f} MB "
        f"({r['csv_bytes'] / r['samples']:.1f} B/sample); the Parquet parts "
        f"{r['parquet_bytes'] / 1e6:,.1f} MB (**{r['parquet_bytes'] / r['samples']:.1f} bytes "
        f"per sample**, 20 columns, mostly float64); the manifest "
        f"{r['manifest_bytes'] / 1e3:.1f} kB; the summary table {r['summary_bytes'] / 1e3:.1f} kB; "
        f"the report **{r['report_bytes'] / 1e6:.2f} MB**.",
        "* CPU and peak memory of a CLI stage are sampled every 0.2 s over its process and "
        "all its descendants (the batch's Dask workers and their helpers, "
        f"{st['batch'].processes} processes in all): CPU summed over them, memory the peak "
        "of their resident sets summed; the CLI process's own peak beside it (for the "
        f"batch, the client that reads one day file at a time and holds it while its chunks "
        f"are computed: {st['batch'].root_peak_mib:,.0f} MiB, "
        f"{st['batch'].root_peak_mib * 2**20 / (r['samples'] / r['days']):,.0f} B per sample "
        "of a day, the interpreter's own included). `simulate` ran in the driver's own "
        "process (its CPU; no memory "
        f"figure). The machine ({os.cpu_count()} cores) was not reserved: the last column is "
        "the CPU the machine's other processes used during the stage (psutil's busy time "
        "less the stage's own), the share of the cores the stage did not have.",
        "",
        "The commands (`WORK` the work folder):",
        "",
        f"    {shlex.join(args)}",
        "    limbkin summarize WORK/out -o WORK/summary.parquet",
        "    limbkin report WORK/out -o WORK/report.html",
        "",
        "What they printed:",
        "",
        cli,
        "",
        "## Checks",
        "",
        *(f"* {ln.removeprefix('check: ')}" for ln in r["checks"]),
        "",
        "## The week's summary",
        "",
        "One row per day as `limbkin summarize` writes it (value ± its `_sd`, 16 draws, "
        "AR(1) 1 s; confident: phi1_sd and phi2_sd ≤ 0.25 rad and no excluding flag):",
        "",
        *est,
        "",
        "The same metrics on the true motion (all samples, no draws), for scale:",
        "",
        *tru,
        "",
        *against_section(r),
        "",
        *([contrast(r), ""] if r["asked"] == METHOD else []),
    ])


def why_method(r: dict, cost: list) -> str:
    """The paragraph on the method run, with the recommended methods' costs."""
    table = "\n".join(["| method, mode | s per s of data | CPU for these days | wall on "
                       f"{r['workers']} cores |", "|---|---|---|---|", *cost])
    if r["asked"] == METHOD:
        return ("**Why `c-ekf`.** The recommended methods compute, per second of data on one "
                "core (benchmarks/last_run.txt, `bash benchmarks/run.sh`; not remeasured "
                "here), and would take on these days:\n\n" + table + "\n\nso the cheap online "
                "filter is run instead: this page measures the chain, not the estimates' "
                "accuracy ([choosing-a-method.md](../choosing-a-method.md) has that).")
    return (f"**Why `{r['method']}`.** It is the method `limbkin batch --mode {r['mode']}` "
            f"picks for {LAYOUT} (`limbkin.recommend`). The recommended methods compute, per "
            "second of data on one core (benchmarks/last_run.txt, `bash benchmarks/run.sh`; "
            "not remeasured here):\n\n" + table + "\n\nThe batch's own figure below "
            "includes reading, chunking with overlap, Dask and Parquet.")


def against_section(r: dict) -> list[str]:
    """The section comparing the summaries with the truth's at the same samples."""
    return [
        "## The summaries against the truth",
        "",
        "Each metric of each day against the same metric on the true motion at the samples "
        "the estimate's summary used (the true angles and rates with the estimate's phi sds "
        "and flags, so that the same samples are confident; no draws): the bands of the "
        "summaries are tested, not which samples are confident. With honest sds about 68 % "
        "of the metric-days lie within 1 sd and 95 % within 2 sd (fewer for metrics whose sd "
        "is a lower bound, docs/summaries.md).",
        "",
        *against_lines(r["against"]),
        "",
        confident_note(r),
        "",
        "## The estimate sample by sample",
        "",
        "The estimate's φ1 and φ2 against the truth at every sample of the days, by group "
        f"(still: both true angular velocities below {STILL_RAD_S:g} rad/s; confident: as the "
        "summaries choose them). The last column is the forearm's inclination, φ1 + φ2, "
        "which the forearm's accelerometers see directly:",
        "",
        *sample_lines(r["samples_scored"]),
    ]


def confident_note(r: dict) -> str:
    """How many samples were confident, per day."""
    t = r["table"].sort_values("day")
    per = ", ".join(f"{d} {100 * c / n:.1f} %" for d, c, n in
                    zip(t["day"], t["n_confident"], t["n_samples"]))
    total = 100 * t["n_confident"].sum() / t["n_samples"].sum()
    return (f"Confident samples (phi1_sd and phi2_sd ≤ 0.25 rad, no excluding flag): "
            f"{total:.1f} % of all ({per}).")


def night_note(r: dict) -> str:
    """What the batch did at the nights (between the day files), with the restart flags."""
    restarts = int(r["table"]["n_flagged_restart"].sum())
    per_day = -(-r["hours"] // r["chunk_hours"])
    return (f"The nights fall between the files: each day file is cut into its own "
            f"{per_day:.0f} chunk{'s' if per_day != 1 else ''}, the first estimated from the "
            f"prior; the week's parts carry {restarts} `restart` flag{'s' if restarts != 1 else ''}.")


def human_note(r: dict) -> str:
    """How much real human motion there is against the week's moving time."""
    from limbkin.errors import InputError
    from limbkin.simulate import human

    moving_h = sum(float(x["move_min"]) for x in r["week"].truth_rows.values()) / 60
    try:
        trials = human.trials()
    except InputError:
        return f"The week's true motion moves for {moving_h:.1f} h."
    total_min = sum(float(t.time[-1]) for t in trials) / 60
    return (f"They hold {len(trials)} trials, {total_min:.0f} minutes of motion in all, and "
            f"the week's true motion moves for {moving_h:.1f} h: each trial would recur about "
            f"{moving_h * 60 / total_min:.1f} times.")


def contrast(r: dict) -> str:
    """A paragraph on what the cheap filter's summaries say against the truth's, from the
    week's means."""
    t = r["table"]
    truth = r["week"].truth_rows
    def mean(c):
        return float(t[c].mean()), float(np.mean([truth[d][c] for d in r["week"].days]))
    act, sh, el = mean("active_min"), mean("shoulder_p50_deg"), mean("elbow_p50_deg")
    conf = float(t["n_confident"].sum() / t["n_samples"].sum())
    return (f"Over the week the estimate's days average {act[0]:.1f} active minutes against "
            f"the truth's {act[1]:.1f}, a median shoulder angle of {sh[0]:.1f}° against "
            f"{sh[1]:.1f}° and a median elbow angle of {el[0]:.1f}° against {el[1]:.1f}°; "
            f"{100 * conf:.1f} % of the samples are confident. These are `{METHOD}`'s answers "
            f"on {LAYOUT} (both accelerometers on the forearm), which does not split the "
            "forearm's orientation between the shoulder and the elbow and whose noisy rates "
            "read as activity: what this page measures is the chain's throughput, sizes and "
            "bookkeeping, not the summaries a recommended method would give.")


def parse_args(argv):
    """The options (module doc); BadInput for a bad one."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="7 days of 2 minutes, 1-minute chunks")
    p.add_argument("--days", type=int, help="days of wear (default 7)")
    p.add_argument("--hours", type=float, help=f"hours of wear per day, from {WAKE_HOUR:02d}:00 "
                   "UTC (default 14; --quick 2 minutes)")
    p.add_argument("--first-day", default="2024-03-04", help="the first day, YYYY-MM-DD (UTC)")
    p.add_argument("--seed", type=int, default=0, help="seed of the first day's motion (day k: + k)")
    p.add_argument("--workers", type=int, default=2, help="the batch's worker processes (default 2)")
    p.add_argument("--chunk-hours", type=float, help="the batch's chunks (default 1; --quick 1/60)")
    p.add_argument("--method", default=METHOD, help=f"the batch's method (default {METHOD}; "
                   f"'{RECOMMENDED}': the batch's own choice for the mode, "
                   "limbkin.recommend)")
    p.add_argument("--mode", default=MODE, help=f"the batch's mode: offline, lagged or online "
                   f"(default {MODE})")
    p.add_argument("--workdir", help="an empty or new folder outside the repository for the "
                   "day files and the outputs, kept (default: a temporary folder, removed)")
    p.add_argument("--markdown", metavar="FILE", help="also write the results page")
    a = p.parse_args(argv)
    a.days = a.days if a.days is not None else 7
    a.hours = a.hours if a.hours is not None else (2 / 60 if a.quick else 14.0)
    a.chunk_hours = a.chunk_hours if a.chunk_hours is not None else (1 / 60 if a.quick else 1.0)
    if a.days < 1:
        raise BadInput(f"--days: expected at least 1, got {a.days}")
    if not 0 < a.hours <= LAST_HOUR - WAKE_HOUR:
        raise BadInput(f"--hours: expected more than 0 and at most {LAST_HOUR - WAKE_HOUR} (wear "
                       f"from {WAKE_HOUR:02d}:00 UTC ends by midnight), got {a.hours:g}")
    if a.hours * 3600 * RATE < 50:
        raise BadInput(f"--hours: a day needs at least one second of samples, got {a.hours:g} h")
    from limbkin.registry import KINDS, names

    if a.mode not in KINDS:
        raise BadInput(f"--mode: expected one of {', '.join(KINDS)}, got {a.mode!r}")
    if a.method != RECOMMENDED and a.method not in names():
        raise BadInput(f"--method: expected '{RECOMMENDED}' or one of {', '.join(names())}, "
                       f"got {a.method!r}")
    if a.workers < 1:
        raise BadInput(f"--workers: expected at least 1, got {a.workers}")
    if not a.chunk_hours > 0:
        raise BadInput(f"--chunk-hours: expected a positive number, got {a.chunk_hours:g}")
    try:
        a.first = dt.date.fromisoformat(a.first_day)
    except ValueError:
        raise BadInput(f"--first-day: expected YYYY-MM-DD, got {a.first_day!r}") from None
    if a.workdir is not None:
        w = Path(a.workdir).resolve()
        if w == ROOT or ROOT in w.parents:
            raise BadInput(f"--workdir {a.workdir}: inside the repository; choose a folder outside it")
        if w.exists() and (not w.is_dir() or any(w.iterdir())):
            raise BadInput(f"--workdir {a.workdir}: exists and is not an empty folder")
    if a.markdown is not None and not Path(a.markdown).resolve().parent.is_dir():
        raise BadInput(f"--markdown {a.markdown}: folder {Path(a.markdown).parent} does not exist")
    return a


def main(argv=None) -> int:
    """Run the chain, print the figures, write the page; 2 on bad options, 1 on a failed
    stage or check."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if threading.current_thread() is threading.main_thread():
        # a terminated run still removes its temporary folder (SystemExit unwinds it)
        signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    try:
        a = parse_args(argv)
    except BadInput as e:
        print(f"wearer_week: {e}", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="limbkin-week-") as tmp:
        work = Path(a.workdir) if a.workdir else Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        try:
            r = run(work, a.days, a.hours, a.first, a.seed, a.workers, a.chunk_hours,
                    a.method, a.mode)
        except CheckFailed as e:
            print(f"wearer_week: {e}", file=sys.stderr)
            return 1
        for line in figure_lines(r):
            print(line)
        est, _ = summary_rows(r["table"], r["week"])
        print("\n".join(est))
        if a.markdown:
            page = markdown(r, markdown_header(shlex.join(["python", "experiments/wearer_week.py", *argv])))
            Path(a.markdown).write_text(page)
            print(f"wrote {a.markdown}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
