"""The generalisation protocol (issue 22): every method scored on motion its fitted parts never saw.

Runs :func:`limbkin.evaluation.protocol.run_protocol` -- motion families x geometries x
layouts x methods, fitted parts per leave-one-family-out / leave-subjects-out fold and the
shipped parts where they are held out -- and writes docs/results/generalisation.md (and the
raw rows as JSON beside it with ``--json``).  ``--quick`` runs a small plan to try it out.
"""
from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from experiments.common import markdown_header  # noqa: E402
from limbkin.batch import process_pool  # noqa: E402
from limbkin.evaluation import protocol as P  # noqa: E402
from limbkin.evaluation.families import FAMILIES, OOP_RMS_DEG  # noqa: E402
from limbkin.evaluation.report import format_summary, format_tables  # noqa: E402
from limbkin.registry import METHODS  # noqa: E402

OUT = ROOT / "docs" / "results" / "generalisation.md"


def plan_from(a) -> P.Plan:
    if a.quick:
        return P.Plan(families=("reaching", "strokes", "human"), geometries=("table6-2",),
                      methods=("map-smoother+human-adl", "c-erpf"), compare=("map-smoother+human",), seeds=1, duration=10.0,
                      train_per_source=1, train_duration=10.0, subject_folds=2)
    extra = tuple((lay, "table6-2") for lay in ("IAG", "IA"))
    return P.Plan(seeds=a.seeds, duration=a.duration, extra=extra,
                  methods=tuple(a.methods.split(",")) if a.methods else P.DEFAULT_METHODS,
                  parts=tuple(a.parts.split(",")),
                  compare=tuple(a.compare.split(",")) if a.compare else
                  (() if a.compare == "" else P.COMPARE_METHODS))


def rows_from_json(doc):
    """The rows and seconds of a file written by ``--json``."""
    out = []
    for d in doc["rows"]:
        r = dict(d)
        r["case"] = P.Case(**d["case"])
        out.append(r)
    return out, doc["seconds"]


def rows_to_json(rows):
    out = []
    for r in rows:
        c = r["case"]
        d = {k: v for k, v in r.items() if k != "case"}
        d["case"] = {"family": c.family, "geometry": c.geometry, "layout": c.layout, "seed": c.seed,
                     "subject": c.subject, "duration": c.duration}
        out.append(d)
    return out


def page(plan, rows, command, seconds) -> str:
    offline = [m for m, i in METHODS.items() if i.kind == "offline"]
    e = plan.errors
    lines = [markdown_header(command), "# Generalisation: scored on motion the fitted parts never saw", "",
             "Each cell: normalised mean error of φ1 / φ2 (± its sd over the cell's recordings), the ±1σ and ±2σ "
             "coverage of φ1 / φ2, the mean score of the four rates and accelerations, the number of 20 s "
             "recordings; ✓ where issue 22's goal holds (angles ≤ 0.07 offline / 0.10 online, rates ≤ 0.05, "
             "±1σ in 60–80 % and ±2σ in 90–98 % for both angles).", "",
             "Families: " + "; ".join(f"`{f.name}` {f.note}" for f in FAMILIES.values()) + ".", "",
             f"Readings: 3-D physics (`limbkin.simulate.sensors`), out-of-plane sway {OOP_RMS_DEG:g}° rms on the "
             f"human families, sensor errors after calibration (bias {e.acc_bias_sd} m/s², scale {e.scale_sd}, "
             f"tilt {e.tilt_sd_deg}°, 8 g clipping). The estimator gets the geometry rounded to the cm and "
             "starts from the prior. Geometries: `table3` (L 0.30 m, 15 cm spacing), `table6-1`, `table6-2` "
             "(L 0.29 m, forearm accelerometers 4 cm apart), `random` (L 0.25–0.35 m, spacing 3–15 cm).", "",
             f"Fitted parts per fold: regimes from the training recordings' truths and each method's sd factors "
             f"from raw runs on them ({plan.train_per_source} recordings of {plan.train_duration:g} s per "
             "generator, one per human subject); folds leave one generator family out, or a third of the "
             f"subjects ({plan.subject_folds} groups). `limbkin.evaluation.protocol.check_held_out` refuses any "
             "cell whose parts saw its family or subject. The shipped parts are those limbkin ships, scored on "
             "the families they did not see: `human` (fitted on its own three generators; the earlier "
             "recommendations, for comparison) and `human-adl` (fitted as the fold without `strokes` is, on "
             "those generators and every human subject; so its folds' cells on the human families are what it "
             "gives on people it never saw, and `strokes` checks the shipped parts themselves).", "",
             f"{len(rows)} runs in {seconds / 60:.0f} min.", "",
             "## Every geometry pooled", "", format_summary(rows, offline),
             "## Per geometry", "", format_tables(rows, offline)]
    return "\n".join(lines) + "\n"


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="a small plan (minutes)")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--duration", type=float, default=20.0)
    p.add_argument("--methods", help="comma-separated METHOD[+TRANSITION][@SETTING=VALUE...] (default: the "
                                     "recommended ones and c-erpf; a setting scores a variant, e.g. "
                                     "lag-smoother+human-adl@fit_window_s=15)")
    p.add_argument("--parts", default="folds,shipped", help="folds, shipped or both (default)")
    p.add_argument("--compare", help="comma-separated specs scored on their shipped parts only "
                                     "(default: the earlier recommendations; '' for none)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--json", help="also write the rows to this JSON file")
    p.add_argument("--from-json", help="write the page from the rows of an earlier --json run")
    p.add_argument("--out", default=str(OUT))
    a = p.parse_args(argv)
    plan = plan_from(a)
    if a.from_json:
        rows, el = rows_from_json(json.loads(Path(a.from_json).read_text()))
    else:
        t0 = time.time()
        with process_pool(a.workers) as pool:
            rows = P.run_protocol(plan, pool=pool, log=lambda s: print(s, file=sys.stderr, flush=True))
        el = time.time() - t0
    args = sys.argv[1:] if argv is None else list(argv)
    for flag in ("--json", "--from-json", "--out"):     # where the rows went, not what ran
        while flag in args and args.index(flag) + 1 < len(args):
            del args[args.index(flag):args.index(flag) + 2]
    cmd = " ".join(["python experiments/generalisation.py", *map(shlex.quote, args)])
    text = page(plan, rows, cmd, el)
    Path(a.out).write_text(text)
    if a.json:
        Path(a.json).write_text(json.dumps({"seconds": el, "rows": rows_to_json(rows)}))
    print(text)


if __name__ == "__main__":
    main()
