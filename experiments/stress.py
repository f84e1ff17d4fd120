"""The stress matrix: every registered method on every stress case, through the product path.

Each cell runs :func:`limbkin.estimate` (screening, restarts at gaps, the jump limit, the
sigma floor, the health flags) with the method and the transition a user would give it
(:func:`transition_for`) on a case of :data:`limbkin.simulate.stress.STRESS_CASES` (I2A),
and reports: NaNs, the smallest sigma, the largest one-step angle change against the
bounds' limit, the flags raised (and whether every expected one was), the angles' mean
error, and the ±2σ coverage of both angles overall and on the worst 10 s window.

``python experiments/stress.py`` writes docs/results/stress.md (``--methods``, ``--cases``
to run part of it; ``--print`` to print the table instead).  tests/health/test_stress.py
runs the same cells and asserts the properties that must hold everywhere.
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from limbkin import registry  # noqa: E402
from limbkin.api import Recording, estimate, recommend  # noqa: E402
from limbkin.health import FLAG_BITS, HealthSettings, ScreenSettings  # noqa: E402
from limbkin.health.monitor import step_limits  # noqa: E402
from limbkin.model import LimbModel  # noqa: E402
from limbkin.model import kinematics as kin  # noqa: E402
from limbkin.simulate.stress import STRESS_CASES  # noqa: E402

LAYOUT = "I2A"
WINDOW_S = 10.0


def transition_for(method: str) -> str:
    """The transition a user would run ``method`` with on I2A: the recommended one where
    the method is recommended, else ``human`` where it takes it, else the layout's."""
    for mode in ("offline", "lagged", "online"):
        r = recommend(LAYOUT, mode)
        if r.method == method:
            return r.transition
    return "human" if "human" in registry.METHODS[method].transitions else "layout"


@dataclass
class Cell:
    """One method on one case: the case, the result and the figures."""

    method: str
    case: object
    result: object
    nan: int
    min_sd_ratio: float         # smallest sigma / its floor (>= 1)
    max_jump_ratio: float       # largest one-step angle change / the bounds' limit (<= 1)
    missed: dict                # expected flag -> samples where it was not raised
    counts: dict                # flag -> samples raised
    error: tuple                # mean |error| of phi1, phi2
    cover2: tuple               # +-2 sigma coverage of phi1, phi2
    worst_window: tuple         # +-2 sigma coverage of the worst 10 s window, phi1, phi2


def window_coverage(time, inside, window_s=WINDOW_S):
    """Coverage (fraction of samples inside the band) of each window of ``window_s``
    seconds of sample time, per column of ``inside`` (T, k)."""
    k = np.floor((time - time[0]) / window_s).astype(int)
    return np.array([inside[k == w].mean(axis=0) for w in np.unique(k)])


def run_cell(method: str, case_name: str, seed: int = 0) -> Cell:
    model = LimbModel.preset(LAYOUT)
    case = STRESS_CASES[case_name](model, seed)
    res = estimate(Recording(case.time, case.Z, model), "offline", method=method,
                   transition=transition_for(method), seed=seed,
                   screening=ScreenSettings(**case.screening))
    h = res.health
    floor = np.sqrt(HealthSettings().floor_var)
    sd = res.sd
    dt = np.diff(case.time)
    om1, al1, om2, al2 = step_limits(model)
    limit = np.column_stack([om1 * dt + 0.5 * al1 * dt**2, om2 * dt + 0.5 * al2 * dt**2])
    step = np.abs(kin.wrap_angle(np.diff(res.mean[:, [0, 3]], axis=0))) / limit
    step[h.restart[1:]] = 0.0
    missed = {}
    for flag, where in case.expect.items():
        raised = (h.flags & FLAG_BITS[flag]) != 0
        missed[flag] = int(np.count_nonzero(where & ~raised))
    err = np.abs(kin.wrap_angle(res.mean[:, [0, 3]] - case.truth[:, [0, 3]]))
    inside = err <= 2 * sd[:, [0, 3]]
    wc = window_coverage(case.time, inside)
    return Cell(method, case, res, int(np.isnan(res.mean).sum() + np.isnan(sd).sum()),
                float(np.min(sd / floor)), float(step.max()), missed,
                {k: v for k, v in h.counts().items() if v}, tuple(err.mean(axis=0)),
                tuple(inside.mean(axis=0)), tuple(wc.min(axis=0)))


def format_table(cells) -> str:
    lines = ["| case | method | transition | NaN | min σ / floor | max step / limit | flags raised | "
             "expected flags missed | φ1 / φ2 error | ±2σ φ1 / φ2 | worst 10 s ±2σ |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for c in cells:
        flags = ", ".join(f"{v} {k}" for k, v in c.counts.items()) or "none"
        missed = ", ".join(f"{v} {k}" for k, v in c.missed.items()) or "–"
        lines.append(f"| {c.case.name} | {c.method} | {transition_for(c.method)} | {c.nan} | "
                     f"{c.min_sd_ratio:.3g} | {c.max_jump_ratio:.3f} | {flags} | {missed} | "
                     f"{c.error[0]:.3f} / {c.error[1]:.3f} | {c.cover2[0]:.2f} / {c.cover2[1]:.2f} | "
                     f"{c.worst_window[0]:.2f} / {c.worst_window[1]:.2f} |")
    return "\n".join(lines)


def page(cells) -> str:
    from experiments.common import markdown_header

    cases = "\n".join(f"- **{n}**: {b.__doc__}" for n, b in STRESS_CASES.items())
    return (markdown_header("python experiments/stress.py") + "\n# Stress matrix\n\n"
            "Every method of the registry on every stress case (I2A, simulated, seed 0), through "
            "`limbkin.estimate` with its health checks (docs/health.md). The cases:\n\n"
            f"{cases}\n\nColumns: NaNs in the answers; the smallest σ over its floor (≥ 1 by "
            "construction); the largest one-step angle change over the limit the bounds allow "
            "(≤ 1 by construction, restarts excepted); the flags raised (samples); expected flags "
            "not raised (must be none); the angles' mean absolute error (rad); ±2σ coverage of "
            "the angles over the whole case and on its worst 10 s window.\n\n"
            + format_table(cells) + "\n")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--methods", default=",".join(registry.names()))
    ap.add_argument("--cases", default=",".join(STRESS_CASES))
    ap.add_argument("--print", action="store_true", help="print the table, write nothing")
    a = ap.parse_args(argv)
    cells = []
    for case in a.cases.split(","):
        for method in a.methods.split(","):
            cells.append(run_cell(method, case))
            print(format_table(cells[-1:]).splitlines()[-1], file=sys.stderr, flush=True)
    if a.print:
        print(format_table(cells))
    else:
        out = ROOT / "docs" / "results" / "stress.md"
        out.write_text(page(cells))
        print(f"wrote {out}")


if __name__ == "__main__":
    main()
