"""How the built-in ``HUMAN`` regime model's sd factors were fitted (and how to refit them).

The RBPF methods' raw standard deviations are too small on simulated arm motion (their
+-1 sd bands held the truth 40-50 % of the time instead of 68 %): the regime model is a
Gaussian-mixture approximation of movement, and the errors it leaves are heavier-tailed
than a Gaussian.  :func:`fit_human_sd_scale` runs ``rbpf``, ``rbpf-smoother``, ``map-smoother``,
``lag-smoother``, ``refit-filter``, ``refit-rbpf`` and ``refit-pool`` (HUMAN regimes, I2A, default particle counts, started from the true first state as in the
simulation study) on simulated protocol, reaching and sinusoidal motion, 50 s at 50 Hz,
*training* seeds 1000-1003 (the evaluation seeds of ``limbkin reproduce`` are 0-9; for
``lag-smoother`` and the refit methods 1000-1011, :data:`METHOD_SEEDS`), and fits the factors with
:func:`limbkin.calibration.calibrate_sd`.  ``map-smoother`` and
``lag-smoother`` (its default settings: 2 s late, tempered bands) are fitted on the
reaching and sinusoidal runs only (:data:`METHOD_MOTIONS`): map-smoother's raw bands are close to
nominal there (angles +-1 sd 0.58-0.60, +-2 sd 0.85-0.91 on the evaluation seeds) and far
too narrow on the paper's stop-and-go protocol (0.36-0.37 / 0.61), so one factor over all three
motions would widen the arm-like motions' bands past 80 % to pay for the protocol's; the
README reports the protocol's coverage as it is.  ``lag-smoother``'s factors come from
twelve training seeds instead of four: its reaching bands are heavy-tailed (the misses
come in episodes of a wrong split, so a run's share of misses ranges 0-19 %), and four
seeds per motion were too few to pin the factor down -- the factor on phi1 moved from
1.260 (seeds 1000-1003) to 1.262 (1000-1007), 1.327 (1000-1011) and 1.360 (1004-1011
alone).  The twelve-seed factors hold phi1 on the evaluation seeds 0-9 within +-2 sd 90 %
of the time on reaching motion (four seeds: 89 %) and 95-97 % on sinusoidal motion (96 %).
Both smoothers' factors were refitted (same seeds) when their regime refinement came in
(:func:`limbkin.estimators.mapsmoother.refine_under_regimes`): phi1's +-2 sd band on the
evaluation seeds then held 92 % / 95 % (map-smoother, reaching / sinusoidal) and 93 % /
97 % (lag-smoother) of the time.
``refit-filter`` was fitted like ``lag-smoother`` (reaching and sinusoidal motion, seeds
1000-1011; raw +-1 sd bands held phi1 43-71 % of the time on those runs, its bridging C-EKF's
covariance being overconfident about the split): factors 1.07-1.35.
``refit-rbpf`` was fitted like ``refit-filter`` (reaching and sinusoidal motion, seeds
1000-1011): its RBPF's raw bands are far too narrow (+-1 sd 0.44-0.51 on phi1), and one
factor per component puts both motions near nominal (training runs, phi1: reaching 0.67 /
0.93, sinusoidal 0.71 / 0.92 on ``human-reverting``).
``refit-pool`` was fitted the same way (the pool of refit-filter's and refit-rbpf's answers;
its raw bands are the widest of the three, +-1 sd 0.49-0.75 on phi1 per run, since they
include the spread between the two answers): one factor per component holds every
component within 0.64-0.73 / 0.93-0.96 on both training motions (``human-reverting``).
The other methods keep four training seeds (more seeds would change their published
rows; not done).  It takes several minutes on one core; the result is stored in
:data:`limbkin.model.regimes.HUMAN`.

``HUMAN_REVERTING`` (HUMAN's regimes with velocity reversion) carries factors fitted the
same way, ``fit_human_sd_scale(HUMAN_REVERTING, methods=...)`` with the same seeds and
motions per method: ``rbpf`` 1.73-2.90, ``rbpf-smoother`` 1.87-3.19, ``map-smoother``
0.87-1.12, ``lag-smoother`` 0.88-1.16, ``refit-filter`` 1.00-1.21, ``refit-rbpf``
1.51-1.73 and ``refit-pool`` 0.91-1.14 (HUMAN's: 1.52-1.87,
1.80-2.48, 0.97-1.48, 0.99-1.52, 1.07-1.35, 1.53-1.62 and 0.99-1.28: the smoothers' and the refit filter's raw
bands are closer to nominal under velocity reversion, the RBPF's further from it).
"""
from __future__ import annotations

import argparse
from pathlib import Path
import sys

if __package__ in (None, ""):   # run as a script: the repository root on the path
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from experiments.common import STARTED_AT  # noqa: E402
from limbkin.calibration import calibrate_sd
from limbkin.model import LimbModel, with_regimes
from limbkin.calibration import sd_factors
from limbkin.model.regimes import BUILTIN, Regimes
from limbkin.registry import METHODS
from limbkin.simulate import MOTION_KINDS, simulate

TRAINING_SEEDS = (1000, 1001, 1002, 1003)
#: the methods with fitted sd factors (those with an sd_factors option)
SD_SCALE_METHODS = tuple(m for m, info in METHODS.items() if "sd_factors" in info.options)
#: the online methods built on the fixed-lag solve (limbkin.estimators.refit)
REFIT_METHODS = ("refit-filter", "refit-rbpf", "refit-pool")
#: the training motions of a method, where not all of MOTION_KINDS (module doc)
METHOD_MOTIONS = {m: ("reaching", "sinusoidal") for m in ("map-smoother", "lag-smoother") + REFIT_METHODS}
#: the training seeds of a method, where not TRAINING_SEEDS (module doc)
METHOD_SEEDS = {m: tuple(range(1000, 1012)) for m in ("lag-smoother",) + REFIT_METHODS}


def fit_human_sd_scale(regimes: Regimes, seeds=None, motions=MOTION_KINDS,
                       layout: str = "I2A", duration: float = 50.0, rate: float = 50.0,
                       methods=SD_SCALE_METHODS) -> dict:
    """The sd factors {method: (6,)} on ``regimes`` of every method of ``methods`` (default
    all of ``SD_SCALE_METHODS``) fitted on
    simulated training motion (module doc: ``motions``, or the method's own of
    ``METHOD_MOTIONS``; ``seeds`` for every method if given, else the method's own of
    ``METHOD_SEEDS`` or ``TRAINING_SEEDS``); each run's filter seed is its recording's seed."""
    sensors = LimbModel.preset(layout)
    model = with_regimes(sensors, regimes)
    runs = {}                                  # (motion, seed) -> recording, simulated once
    out = {}
    for method in methods:
        own = METHOD_SEEDS.get(method, TRAINING_SEEDS) if seeds is None else seeds
        keys = [(motion, s) for motion in METHOD_MOTIONS.get(method, motions) for s in own]
        for motion, s in keys:
            if (motion, s) not in runs:
                r = simulate(sensors, duration, rate, seed=s, motion=motion)
                runs[motion, s] = (r.time, r.Z, r.truth)
        out.update(calibrate_sd(model, [runs[k] for k in keys], (method,), x0_from_reference=True,
                                seeds=[s for _, s in keys]))
    return out


def provenance(regimes: str, methods, earlier=()) -> list[str]:
    """The header lines of the table: what wrote it, at which commit, on which runs, after
    the ``earlier`` lines of the table's header (what fitted the factors kept from before)."""
    commit = STARTED_AT
    title = ["Fitted sd factors per transition and method (limbkin.calibration.sd_factors).",
             "Written by experiments/sd_calibration.py; do not edit by hand."]
    kept = [h for h in earlier if h not in title]
    # before the [human-adl] lines, which experiments/human_adl.py rewrites from there on
    cut = next((i for i, h in enumerate(kept) if h.startswith("[human-adl]")), len(kept))
    lines = [f"refit: --regimes {regimes} --methods {','.join(methods)} at commit {commit};",
             "  simulated I2A, 50 s at 50 Hz, each run started at the true state; per method:"]
    for m in methods:
        seeds = METHOD_SEEDS.get(m, TRAINING_SEEDS)
        lines.append(f"  {m}: seeds {seeds[0]}-{seeds[-1]}, motions "
                     f"{', '.join(METHOD_MOTIONS.get(m, MOTION_KINDS))}")
    return title + kept[:cut] + lines + kept[cut:]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python experiments/sd_calibration.py",
        description="Refit the sd factors of a built-in regime model (module doc: training motions "
                    "and seeds per method), print them next to the stored ones and, with --write, "
                    "store them in limbkin's table (src/limbkin/calibration/sd_factors.toml).  "
                    "Several minutes per method.")
    p.add_argument("--regimes", default="human", choices=tuple(BUILTIN),
                   help="the built-in regime model (default human; human-reverting: HUMAN_REVERTING)")
    p.add_argument("--methods", default=",".join(SD_SCALE_METHODS),
                   help="comma-separated methods (default: all of " + ", ".join(SD_SCALE_METHODS) + ")")
    p.add_argument("--write", action="store_true", help="write the fitted factors into the table")
    a = p.parse_args(argv)
    methods = tuple(m.strip() for m in a.methods.split(",") if m.strip())
    bad = [m for m in methods if m not in SD_SCALE_METHODS]
    if bad or not methods:
        p.error(f"--methods: unknown method {bad[0]!r}" if bad else "--methods: none given")
    stored = sd_factors.table().get(a.regimes, {})
    fitted = fit_human_sd_scale(BUILTIN[a.regimes], methods=methods)
    print(f"sd factors of {a.regimes!r} (phi1, omega1, alpha1, phi2, omega2, alpha2):")
    for meth in methods:
        print(f"{meth} = [" + ", ".join(f"{v:.7g}" for v in fitted[meth]) + "]")
        if meth in stored:
            print("# stored:  [" + ", ".join(f"{v:.7g}" for v in stored[meth]) + "]")
    if a.write:
        sd_factors.update({a.regimes: fitted},
                          lambda earlier: provenance(a.regimes, methods, earlier))
        print(f"wrote {sd_factors.TABLE_PATH}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
