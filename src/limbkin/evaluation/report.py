"""Tables of the generalisation protocol: every cell with its spread over recordings."""
from __future__ import annotations

from collections import defaultdict

import numpy as np

from .families import FAMILIES

ANGLES = ("phi1", "phi2")
RATES = ("omega1", "alpha1", "omega2", "alpha2")


def aggregate(rows, by=("parts_kind", "layout", "method", "family", "geometry")) -> dict:
    """{key: summary} over the rows of :func:`~limbkin.evaluation.protocol.run_protocol`,
    grouped by ``by`` (``parts_kind`` is ``folds`` or ``shipped``): per group the number of
    recordings and, over them, the mean and sd of the angle scores, the rates' mean score,
    the +-1 sd / +-2 sd coverage of each angle, and the flagged fraction."""
    groups = defaultdict(list)
    for r in rows:
        c = r["case"]
        key = {"parts_kind": "shipped" if r["parts"].startswith("shipped") else "folds", "layout": c.layout,
               "method": r["method"], "family": c.family, "geometry": c.geometry}
        groups[tuple(key[k] for k in by)].append(r)
    out = {}
    for k, rs in groups.items():
        arr = lambda metric, comps: np.array([[r[metric][c] for c in comps] for r in rs])  # noqa: E731
        ang = arr("score", ANGLES)
        out[k] = {"n": len(rs), "angle": ang.mean(axis=0), "angle_sd": ang.std(axis=0, ddof=1) if len(rs) > 1 else np.zeros(2),
                  "rates": arr("score", RATES).mean(), "cover1": arr("cover1", ANGLES).mean(axis=0),
                  "cover1_sd": arr("cover1", ANGLES).std(axis=0, ddof=1) if len(rs) > 1 else np.zeros(2),
                  "cover2": arr("cover2", ANGLES).mean(axis=0),
                  "flagged": float(np.mean([r["flagged"] for r in rs]))}
    return out


def goal_check(s, offline: bool) -> bool:
    """Issue 22's goal on one cell: angles <= 0.07 offline (0.10 online), rates <= 0.05, both
    angles' +-1 sd coverage in 60-80 % and +-2 sd in 90-98 %."""
    lim = 0.07 if offline else 0.10
    return bool(np.all(s["angle"] <= lim) and s["rates"] <= 0.05 and np.all((s["cover1"] >= 0.6) & (s["cover1"] <= 0.8))
                and np.all((s["cover2"] >= 0.9) & (s["cover2"] <= 0.98)))


def format_tables(rows, offline_methods=()) -> str:
    """Markdown: per (parts, layout, method) a table of families x geometries; each cell
    ``phi1 / phi2 (sd) · ±1σ phi1/phi2 · ±2σ · rates``, a check mark where the goal holds."""
    agg = aggregate(rows)
    geoms = sorted({k[4] for k in agg}, key=lambda g: (g == "random", g))
    lines = []
    for pk in ("folds", "shipped"):
        keys = sorted({k[1:3] for k in agg if k[0] == pk})
        if not keys:
            continue
        lines.append(f"### Fitted parts: {'per fold (held out)' if pk == 'folds' else 'shipped (human: fitted on protocol, reaching, sinusoidal; human-adl: those and every human subject)'}")
        lines.append("")
        for lay, meth in keys:
            lines.append(f"#### {meth} · {lay}")
            lines.append("")
            lines.append("| family | " + " | ".join(geoms) + " |")
            lines.append("|---|" + "---|" * len(geoms))
            for fam in FAMILIES:
                cells = []
                for g in geoms:
                    s = agg.get((pk, lay, meth, fam, g))
                    if s is None:
                        cells.append("")
                        continue
                    ok = " ✓" if goal_check(s, meth.split("+")[0] in offline_methods) else ""
                    cells.append(f"{s['angle'][0]:.3f}/{s['angle'][1]:.3f} (±{max(s['angle_sd']):.3f}) · "
                                 f"1σ {s['cover1'][0]:.2f}/{s['cover1'][1]:.2f} · 2σ {s['cover2'][0]:.2f}/{s['cover2'][1]:.2f} · "
                                 f"rates {s['rates']:.3f} · n {s['n']}{ok}")
                if any(cells):
                    lines.append(f"| {fam} | " + " | ".join(cells) + " |")
            lines.append("")
    return "\n".join(lines)


def format_summary(rows, offline_methods=()) -> str:
    """Markdown: per layout, families x (parts, method), every geometry pooled; each cell
    ``phi1 / phi2 · ±1σ · ±2σ · rates`` over all the family's recordings (the per-geometry
    cells are in :func:`format_tables`)."""
    agg = aggregate(rows, by=("layout", "parts_kind", "method", "family"))
    lines = []
    for lay in sorted({k[0] for k in agg}, key=lambda s: (s != "I2A", s)):
        cols = sorted({k[1:3] for k in agg if k[0] == lay}, key=lambda c: (c[0] != "folds", c[1]))
        lines += [f"#### {lay}, all geometries", "",
                  "| family | " + " | ".join(f"{m} ({p})" for p, m in cols) + " |",
                  "|---|" + "---|" * len(cols)]
        for fam in FAMILIES:
            cells = []
            for p, m in cols:
                s = agg.get((lay, p, m, fam))
                if s is None:
                    cells.append("")
                    continue
                ok = " ✓" if goal_check(s, m.split("+")[0] in offline_methods) else ""
                cells.append(f"{s['angle'][0]:.3f}/{s['angle'][1]:.3f} · 1σ {s['cover1'][0]:.2f}/{s['cover1'][1]:.2f} · "
                             f"2σ {s['cover2'][0]:.2f}/{s['cover2'][1]:.2f} · rates {s['rates']:.3f} · n {s['n']}{ok}")
            if any(cells):
                lines.append(f"| {fam} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)
