"""``python benchmarks/longrun.py``: weeks of wear streamed through the recommended methods.

A continuous simulated recording of daily arm use (:func:`limbkin.simulate.stress.daily_life`:
moves between postures, holds of seconds to minutes; I2A, 50 Hz) is streamed sample by
sample, as the hub would, through the online and the lagged recommended methods
(:func:`limbkin.api.online_filter`).  Printed for each method, per block of ``--block-h``
hours: the computing time per second of data, the process's resident memory (RSS) at the
block's end, the NaN count, and the angles' mean absolute error; then the first and last
blocks side by side: memory must stay flat, the time per sample flat, no NaN, and the
error on the last block as on the first.

``--hours 168`` is the week (about 30 M samples); the default is one hour.  The hour of the
lagged method (about 5 minutes of a core) and four minutes of the online one (whose hour
takes some 15 minutes of a core, more than CI can give it) are CI tests
(tests/health/test_longrun.py).
"""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from limbkin.api import recommend, stream as open_stream  # noqa: E402
from limbkin.model import LimbModel  # noqa: E402
from limbkin.model import kinematics as kin  # noqa: E402
from limbkin.simulate.stress import daily_life  # noqa: E402


def rss_mb() -> float:
    """The process's resident memory now (MiB), from /proc/self/statm."""
    try:
        pages = int(Path("/proc/self/statm").read_text().split()[1])
    except (OSError, IndexError, ValueError):
        return float("nan")
    import os

    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


@dataclass
class Block:
    """One block of the stream: hours covered, s of computing per s of data, RSS (MiB) at
    its end, NaNs and the angles' mean |error| over the samples answered in it, how many
    were answered, how many carried a health flag, and the angles' +-2 sigma coverage."""

    start_h: float
    hours: float
    cost: float
    rss: float
    nan: int
    error: tuple
    answered: int
    flagged: int
    cover2: tuple


@dataclass
class LongRun:
    method: str
    mode: str
    blocks: list = field(default_factory=list)


def stream(mode: str, hours: float, block_h: float = 1.0, seed: int = 0, chunk_s: float = 60.0,
           layout: str = "I2A") -> LongRun:
    """Stream ``hours`` of daily life through the ``mode`` recommended method (module doc)."""
    model = LimbModel.preset(layout)
    rec = recommend(layout, mode)
    est = open_stream(layout, mode, seed=seed)
    gen = daily_life(model, seed, chunk_s=chunk_s)
    out = LongRun(rec.method, mode)
    truth_of = {}                      # sample time -> truth, until answered (lagged)
    n_chunks = int(round(hours * 3600 / chunk_s))
    per_block = max(1, int(round(block_h * 3600 / chunk_s)))
    err_sum, err_n, nan, busy, t_block, flagged, inside = np.zeros(2), 0, 0, 0.0, 0.0, 0, np.zeros(2)
    for c in range(n_chunks):
        t, Z, X = next(gen)
        answers = []
        t0 = time.perf_counter()
        for k in range(len(t)):
            answers += est.push(Z[k], t[k])
        if c + 1 == n_chunks:
            answers += est.flush()
        busy += time.perf_counter() - t0
        for k in range(len(t)):
            truth_of[t[k]] = X[k]
        for ans in answers:
            a = ans.estimate
            flagged += ans.flags != 0
            x = truth_of.pop(a.time)
            nan += int(np.isnan(a.mean).sum() + np.isnan(a.cov).sum())
            e = np.abs(kin.wrap_angle(a.mean[[0, 3]] - x[[0, 3]]))
            err_sum += e
            inside += e <= 2 * np.sqrt(np.diag(a.cov)[[0, 3]])
            err_n += 1
        t_block += chunk_s
        if (c + 1) % per_block == 0 or c + 1 == n_chunks:
            out.blocks.append(Block(((c + 1) * chunk_s - t_block) / 3600,
                                    t_block / 3600, busy / t_block, rss_mb(), nan,
                                    tuple(err_sum / max(err_n, 1)), err_n, flagged,
                                    tuple(inside / max(err_n, 1))))
            err_sum, err_n, nan, busy, t_block, flagged, inside = np.zeros(2), 0, 0, 0.0, 0.0, 0, np.zeros(2)
    return out


def format_run(run: LongRun) -> str:
    lines = [f"{run.method} ({run.mode}):",
             f"  {'hours':>11} {'s/s':>7} {'RSS MiB':>8} {'NaN':>4} {'phi1 err':>9} {'phi2 err':>9}"
             f" {'flagged':>8} {'2sd cover':>10}"]
    for b in run.blocks:
        lines.append(f"  {b.start_h:5.2f}-{b.start_h + b.hours:<5.2f} {b.cost:7.4f} {b.rss:8.1f} "
                     f"{b.nan:4d} {b.error[0]:9.4f} {b.error[1]:9.4f} {b.flagged / max(b.answered, 1):8.1%} "
                     f"{b.cover2[0]:5.2f}/{b.cover2[1]:4.2f}")
    f, last = run.blocks[0], run.blocks[-1]
    lines.append(f"  first vs last block: s/s {f.cost:.4f} -> {last.cost:.4f} "
                 f"(ratio {last.cost / f.cost:.2f}), RSS {f.rss:.1f} -> {last.rss:.1f} MiB, "
                 f"phi1 error {f.error[0]:.4f} -> {last.error[0]:.4f}, "
                 f"NaN {sum(b.nan for b in run.blocks)}")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=1.0, help="hours of wear (168: a week)")
    ap.add_argument("--block-h", type=float, default=None, help="hours per printed block")
    ap.add_argument("--modes", default="lagged,online")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    block = a.block_h or (a.hours / 6 if a.hours <= 6 else 24.0)
    print(f"limbkin long run: {a.hours:g} h of daily life at 50 Hz, I2A, blocks of {block:g} h")
    for mode in a.modes.split(","):
        print(format_run(stream(mode, a.hours, block, a.seed)), flush=True)


if __name__ == "__main__":
    main()
