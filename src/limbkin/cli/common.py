"""What the command modules share: argument types, the estimator options, progress bars."""
from __future__ import annotations

import argparse
import sys

from .. import registry
from ..api import MODES

CONVENTIONS = """\
conventions:
  state      phi1, omega1, alpha1, phi2, omega2, alpha2 (rad, rad/s, rad/s^2)
  phi1       upper-arm angle from the downward vertical: hanging = 0, forward flexion > 0
  phi2       elbow angle relative to the upper arm: straight = 0
  angles     wrapped to ]-pi, pi]
  sensors    x along the segment, away from its proximal joint; y = x turned +90 deg in
             the motion plane; accelerometers read specific force (at rest, hanging:
             x = -g, y = 0) in m/s^2; gyroscopes read rad/s
  layouts    presets D2A, DA, IAG, I2A (paper Table 2, geometry of Table 3), IA or a .toml file
"""

MOTION_CHOICES = ("protocol", "reaching", "sinusoidal")
TRANSITIONS = registry.TRANSITIONS


def method_help() -> str:
    """--method's help, from the registry: each method's kind and one line."""
    return ("expert override of the mode's recommended method: " +
            "; ".join(f"{m.name} ({m.kind}): {m.summary}" for m in registry.METHODS.values()) +
            " ('limbkin methods' lists their options)")


TRANSITION_HELP = ("expert override of the transition model: 'layout' (the layout's own; the paper's Q "
                   "for the presets), 'human-adl' (hold / slow / moving regimes fitted to real human arm "
                   "motion), 'human' (the same fitted to simulated arm motion only), or either with "
                   "'-reverting' (velocity reversion); default: the mode's recommendation "
                   "(docs/choosing-a-method.md)")


def fmt(description):
    return dict(description=description, epilog=CONVENTIONS,
                formatter_class=argparse.RawDescriptionHelpFormatter)


def count(n: int, noun: str) -> str:
    """``n`` with thousands separators and ``noun`` in the plural unless n is 1
    (``count(1, "part")`` is "1 part", ``count(2000, "sample")`` "2,000 samples")."""
    return f"{n:,} {noun}" + ("" if n == 1 else "s")


def whole_number(least: int, what: str):
    """An argparse type: a whole number of at least ``least`` (``what`` names the range)."""
    def parse(s):
        try:
            v = int(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {s!r}") from None
        if v < least:
            raise argparse.ArgumentTypeError(f"expected {what}, got {v}")
        return v
    return parse




positive_int = whole_number(1, "a positive number")
nonnegative_int = whole_number(0, "zero or a positive whole number")


def nonnegative_float(s):
    try:
        v = float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {s!r}") from None
    if not v >= 0:
        raise argparse.ArgumentTypeError(f"expected zero or a positive number, got {v}")
    return v


def positive_float(s):
    try:
        v = float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {s!r}") from None
    if not v > 0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {v}")
    return v


def estimator_args(p, seed_help):
    """The options every reconstructing command shares (options left unset are not passed:
    each method's defaults live in its registry settings)."""
    p.add_argument("--layout", default="I2A", help="preset or layout .toml (default I2A)")
    p.add_argument("--mode", default="offline", choices=MODES,
                   help="offline (default: the whole recording is there; the most accurate method), "
                        "lagged (answers a few seconds late, as a stream would) or online (each "
                        "sample at once); the method is the mode's recommendation for the layout")
    p.add_argument("--method", default=None, help=method_help())
    p.add_argument("--transition", default=None, choices=TRANSITIONS, help=TRANSITION_HELP)
    p.add_argument("--particles", type=positive_int, default=None,
                   help="particle count (default: the method's; 'limbkin methods')")
    p.add_argument("--seed", type=int, default=0, help=seed_help)
    p.add_argument("--window", type=nonnegative_float, default=None, metavar="SECONDS",
                   help="estimate in windows of this many seconds (10 s of overlap each side, "
                        "every sample kept once; bounded memory): default 300 for the offline "
                        "methods, the whole recording for the others; 0: the whole recording")
    p.add_argument("--lag", type=nonnegative_float, default=None, metavar="SECONDS",
                   help="lag-smoother: answer each sample at least this many seconds late (default 2)")
    p.add_argument("--every", type=positive_float, default=None, metavar="SECONDS",
                   help="lag-smoother and the refit methods: seconds between the fits")
    p.add_argument("--fit-passes", type=nonnegative_int, default=None, metavar="N",
                   help="lag-smoother and the refit methods: spread each fit over the samples after "
                        "it, N passes per sample, so no sample waits for a whole fit (lag-smoother: "
                        "the same answers, given a little later; refit: less accurate); default 0")
    p.add_argument("--regime-rounds", type=nonnegative_int, default=None, metavar="N",
                   help="map-smoother, lag-smoother, refit methods: rounds of the regime refinement (0: off)")
    p.add_argument("--raw-sd", action="store_true",
                   help="report the method's own sd, without the fitted sd factors")


def estimator_options(a) -> dict:
    """The method options given on the command line (the rest keep the method's defaults)."""
    pairs = (("lag_s", a.lag), ("every_s", getattr(a, "every", None)),
             ("fit_passes", getattr(a, "fit_passes", None)),
             ("regime_rounds", getattr(a, "regime_rounds", None)),
             ("ess_threshold", getattr(a, "ess_threshold", None)),
             ("resampling_scheme", getattr(a, "resampling", None)),
             ("backend", getattr(a, "backend", None)),
             ("calibrated_sd", False if getattr(a, "raw_sd", False) else None))
    return {k: v for k, v in pairs if v is not None}


def window(a):
    """--window as estimate()'s window_s: "auto" when not given, None for 0."""
    return "auto" if a.window is None else (a.window or None)


def progress(total, desc):
    if not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    return lambda it: tqdm(it, total=total, desc=desc, unit="sample", leave=False, file=sys.stderr)
