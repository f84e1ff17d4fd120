"""Fit the built-in ``human-adl`` parts: regimes and sd factors learnt from real human arm motion.

The ``human`` parts were fitted on limbkin's own generators with ideal sensors; on people's
motion and worn sensors their bands held the truth a quarter of the time (docs/results/
generalisation.md, the shipped columns).  ``human-adl`` is fitted by the generalisation
protocol's own procedure, :func:`limbkin.evaluation.protocol.fit_parts`, on the training
cases of its fold without ``strokes`` (:data:`~limbkin.evaluation.protocol.SHIPPED_FOLD`):
limbkin's protocol, reaching and sinusoidal motion (2 recordings each) and one recording of
each UE-ADL subject (``../shared/data/arm_motion``), 20 s at 50 Hz, sensed with 3-D physics,
out-of-plane sway and calibrated sensor errors, on the Table 3, Table 6-2 and random
geometries, each estimate started from the prior.  So the folds' scores on held-out
subjects are what this procedure gives on people it never saw, and ``strokes`` stays an
independent check of the shipped parts themselves.

Writes ``src/limbkin/model/human_adl.toml`` (the regimes) and the ``[human-adl]`` and
``[human-adl-reverting]`` sections of ``src/limbkin/calibration/sd_factors.toml`` (the other
sections are kept as they are).  About 15 minutes on two cores.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from experiments.common import STARTED_AT  # noqa: E402
from limbkin.batch import process_pool  # noqa: E402
from limbkin.calibration import sd_factors  # noqa: E402
from limbkin.evaluation import protocol as P  # noqa: E402
from limbkin.model import regimes as rg  # noqa: E402
from limbkin.registry import METHODS  # noqa: E402

#: the methods with fitted sd factors (those with an sd_factors option)
SD_METHODS = tuple(m for m, info in METHODS.items() if "sd_factors" in info.options)
TRANSITIONS = ("human-adl", "human-adl-reverting")


def training_cases(data=None):
    """The training cases of the protocol's fold without ``strokes``."""
    fold = next(f for f in P.folds(P.human_subjects(data)) if f.name == P.SHIPPED_FOLD)
    return fold, P.training_cases(fold)


def fit(methods=SD_METHODS, workers: int = 2, data=None):
    """The fitted parts (regimes and every spec's sd factors) and the training cases."""
    fold, cases = training_cases(data)
    specs = [f"{m}+{tr}" for tr in TRANSITIONS for m in methods if tr in METHODS[m].transitions]
    with process_pool(workers) as pool:
        parts = P.fit_parts("human-adl", cases, specs, P.Plan().errors, data, pool)
    return fold, cases, parts


def header(fold, cases, errors) -> list[str]:
    subjects = sorted({c.subject for c in cases if c.subject})
    fams = sorted({c.family for c in cases if not c.subject})
    return [f"commit: {STARTED_AT}; by experiments/human_adl.py",
            f"the generalisation protocol's fold {fold.name!r}: {len(cases)} training recordings of "
            f"{cases[0].duration:g} s at {P.RATE:g} Hz, seeds {cases[0].seed}-{cases[-1].seed}:",
            f"  {', '.join(fams)} (2 each) and one per UE-ADL subject ({subjects[0]}-{subjects[-1]});",
            f"  3-D physics, out-of-plane sway, calibrated sensor errors (bias {errors.acc_bias_sd} m/s^2, "
            f"scale {errors.scale_sd}, tilt {errors.tilt_sd_deg} deg),",
            "  geometries table3 / table6-2 / random, started from the prior"]


def write(fold, cases, parts) -> None:
    errors = P.Plan().errors
    head = header(fold, cases, errors)
    rg.HUMAN_ADL_PATH.write_text(
        "# The built-in human-adl regimes (limbkin.model.regimes.BUILTIN); do not edit by hand.\n"
        + "".join(f"# {h}\n" for h in head) + parts.regimes.as_toml() + "\n")
    only = sorted({sp.partition("+")[0] for sp in parts.sd_factors})
    changes = {tr: {s.partition("+")[0]: f for s, f in parts.sd_factors.items()
                    if s.partition("+")[2] == tr} for tr in TRANSITIONS}
    # the methods fitted now replace theirs; the others' are kept
    sd_factors.update(changes, lambda keep: table_header(
        keep, head, None if set(only) == set(SD_METHODS) else only))


def table_header(keep: list, head: list, only) -> list:
    """The sd-factor table's header lines after a fit: ``keep`` the table's header before
    it, ``head`` this fit's (:func:`header`), ``only`` the methods refitted (None: all).

    A fit of every method replaces the ``[human-adl]`` block (the lines from the one that
    starts with it, and the partial refits' lines before it); a refit of some methods keeps that block -- the fold and the other
    methods' provenance -- and puts one line before it naming the methods and ``head``'s
    commit, as experiments/sd_calibration.py records its refits."""
    cut = next((i for i, h in enumerate(keep) if h.startswith("[human-adl]")), len(keep))
    if only is None or cut == len(keep):
        while cut and keep[cut - 1].startswith("refit of [human-adl]"):
            cut -= 1                     # superseded by the fit of every method
        first = head[0] + ("" if only is None else f" (--methods {','.join(only)})")
        return keep[:cut] + ["[human-adl] and [human-adl-reverting]: " + first] + head[1:]
    return (keep[:cut] + [f"refit of [human-adl] and [human-adl-reverting]: --methods "
                          f"{','.join(only)}, {head[0]}"] + keep[cut:])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--methods", help="comma-separated methods (default: every method with sd factors)")
    a = p.parse_args(argv)
    t0 = time.time()
    fold, cases, parts = fit(tuple(a.methods.split(",")) if a.methods else SD_METHODS, a.workers)
    write(fold, cases, parts)
    print(f"fitted on {len(cases)} recordings in {(time.time() - t0) / 60:.1f} min")
    print(parts.regimes.as_toml())
    for s, f in parts.sd_factors.items():
        print(f"{s}: " + ", ".join(f"{v:.3f}" for v in f))
    return 0


if __name__ == "__main__":
    sys.exit(main())
