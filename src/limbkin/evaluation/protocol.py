"""The generalisation protocol: every fitted part is scored on motion it never saw.

A **case** is one simulated recording: a motion family (:mod:`.families`, of one subject for
the human ones), a geometry (:mod:`.geometry`), a layout, a seed and a length.  Its readings
come from :func:`limbkin.simulate.sensors.sense` (3-D physics, out-of-plane and trunk motion,
mounting tilt, scale, bias, noise, 8 g clipping); the estimator gets the layout with the
geometry as a tape measures it (:func:`.geometry.measured`) and starts from the prior (no
true first state).  It runs through the product path, :func:`limbkin.estimate` (screening
and health checks included), so a case scores what a user would get.

**Fitted parts** (:class:`FittedParts`): the transition regimes (:func:`limbkin.model.fit_regimes`
on the training cases' true states; the velocity-reverting variant carries the same noise,
as the built-in ``human-reverting`` does) and each method's sd factors
(:func:`fit_sd_factors`: the methods run raw on the training cases, their standardised
errors pooled, :func:`limbkin.metrics.fit_sd_scale`).  Every part records the data
**sources** it saw: (family, subject) pairs, the family's ``source`` (``human-trunk`` is made
of ``human`` data).  :func:`check_held_out` refuses to score a case on parts that saw its
source -- its family for the generators, its subject for the human families -- and
:func:`run_case` calls it before anything runs, so the split is enforced in code, not by
convention.

**Folds** (:func:`folds`): leave-one-family-out for the generators (train on the other
generators and on every human subject), leave-subjects-out for the human families (the
subjects in ``subject_folds`` groups; train on the generators and the other groups'
subjects).  ``SHIPPED`` are the built-in parts as a user gets them, per transition: ``human``
fitted on limbkin's three generators (held out for ``strokes`` and the human families);
``human-adl`` fitted as the fold without ``strokes`` is (those generators and every human
subject; held out for ``strokes`` only) -- the folds' scores on the human families are
what its fitting procedure gives on people it never saw.

Training cases use seeds from :data:`TRAIN_SEED` on, evaluation cases from 0, each case's
random streams spawned from ``SeedSequence([seed, family, subject, geometry, layout])``;
the motion does not depend on the layout, so the layouts of one case see the same arm.
"""
from __future__ import annotations

import ast
import zlib
from dataclasses import dataclass, field, replace

import numpy as np

from ..api import Recording, estimate
from ..errors import InputError
from ..metrics import errors as state_errors
from ..metrics import evaluate, fit_sd_scale
from ..model import LimbModel, with_regimes
from ..model.fit import fit_regimes
from ..model.regimes import BUILTIN, Regimes
from ..registry import METHODS
from ..simulate.sensors import SensorErrors, sense
from . import geometry as geo
from .families import FAMILIES, GENERATORS, LIMBKIN_GENERATORS, family_motion

RATE = 50.0
TRAIN_SEED = 1000
REVERTING_KAPPA = (10.0, 10.0)     # as the built-in human-reverting


class SplitError(AssertionError):
    """A fitted part would be scored on data it was fitted on."""


@dataclass(frozen=True)
class Source:
    """Whose data: a family's ``source`` and, for the human families, the subject."""

    family: str
    subject: str | None = None


@dataclass(frozen=True)
class Case:
    """One recording of the protocol (module doc)."""

    family: str
    geometry: str
    layout: str
    seed: int
    subject: str | None = None
    duration: float = 30.0

    @property
    def source(self) -> Source:
        return Source(FAMILIES[self.family].source, self.subject)

    def key(self) -> list[int]:
        """The case's seed sequence entropy (layout excluded: the same arm for every layout)."""
        h = lambda s: zlib.crc32(str(s).encode())  # noqa: E731
        return [self.seed, h(self.family), h(self.subject), h(self.geometry)]


@dataclass(frozen=True)
class CaseData:
    """A case's recording: time, readings, true states, and the estimator's model."""

    case: Case
    time: np.ndarray
    Z: np.ndarray
    truth: np.ndarray
    model: LimbModel             # the measured geometry (what the estimator is told)
    true_geometry: geo.Geometry
    saturated: float             # fraction of readings clipped


def make_case(case: Case, errors: SensorErrors = SensorErrors(), data=None) -> CaseData:
    """Simulate ``case`` (module doc); deterministic in the case."""
    motion_ss, geom_ss, sensor_ss = np.random.SeedSequence(case.key()).spawn(3)
    mo = family_motion(case.family, case.duration, RATE, np.random.default_rng(motion_ss),
                       case.subject, data)
    g = geo.geometry(case.geometry, np.random.default_rng(geom_ss))
    true_model = geo.layout_model(case.layout, g)
    sensed = sense(true_model, mo.truth, np.random.default_rng(sensor_ss), errors, mo.body)
    model = geo.layout_model(case.layout, geo.measured(g))
    return CaseData(case, mo.time, sensed.Z, mo.truth, model, g, float(sensed.saturated.mean()))


# ---- fitted parts -----------------------------------------------------------------
@dataclass(frozen=True)
class FittedParts:
    """Regimes and sd factors, with the sources they were fitted on.

    ``sd_factors``: {``method+transition``: 6 factors}; a method missing there runs raw.
    """

    name: str
    regimes: Regimes
    sd_factors: dict = field(default_factory=dict)
    seen: frozenset = frozenset()

    def regimes_for(self, transition: str) -> Regimes:
        """The regimes under ``transition``: ``human`` or ``human-adl`` (constant acceleration),
        or either with ``-reverting`` (the same noise, velocity reversion)."""
        base = transition.removesuffix("-reverting")
        if base not in FITTED_TRANSITIONS:
            raise InputError(f"fitted parts: transition {transition!r}: expected one of "
                             f"{', '.join(t + s for t in FITTED_TRANSITIONS for s in ('', '-reverting'))}")
        if base == transition:
            return self.regimes
        return Regimes(q=self.regimes.q, switch=self.regimes.switch,
                       name=self.regimes.name + "-reverting", kappa=REVERTING_KAPPA)


#: the built-in transitions whose parts are fitted (their regimes and sd factors)
FITTED_TRANSITIONS = ("human", "human-adl")
#: the fold that fits the shipped ``human-adl`` parts: every source but the ``strokes``
#: generator, which stays held out from them (experiments/human_adl.py)
SHIPPED_FOLD = "without strokes"


def _shipped() -> dict[str, FittedParts]:
    from ..calibration.sd_factors import table

    tab = table()
    out = {}
    for base, seen in (("human", frozenset(Source(f) for f in LIMBKIN_GENERATORS)),
                       ("human-adl", frozenset([*(Source(f) for f in LIMBKIN_GENERATORS), Source("human")]))):
        f = {f"{m}+{tr}": v for tr in (base, base + "-reverting") for m, v in tab.get(tr, {}).items()}
        out[base] = FittedParts(f"shipped {base}", BUILTIN[base], f, seen)
    return out


#: The built-in parts as a user gets them, by transition: ``human`` fitted on limbkin's three
#: generators; ``human-adl`` on those and every human subject (a ``Source("human")`` with no
#: subject: it saw them all), held out for ``strokes`` only.
SHIPPED = _shipped()


def shipped_for(spec: str) -> FittedParts | None:
    """The shipped parts a ``METHOD+TRANSITION`` spec runs on (None: ``layout``, no parts)."""
    tr = _method(spec)[1]
    return None if tr == "layout" else SHIPPED[tr.removesuffix("-reverting")]


def check_held_out(parts: FittedParts, case: Case) -> None:
    """Raise :class:`SplitError` when ``parts`` saw ``case``'s data (module doc)."""
    src = case.source
    hit = [s for s in parts.seen if s.family == src.family and (s.subject is None or s.subject == src.subject)]
    if hit:
        who = src.family + (f" subject {src.subject}" if src.subject else "")
        raise SplitError(f"fitted parts {parts.name!r} saw {who}: cannot score case {case}")


def spec_options(spec: str) -> tuple[str, dict]:
    """A spec ``METHOD[+TRANSITION][@KEY=VALUE...]`` split into ``METHOD[+TRANSITION]`` and
    its method settings (each VALUE a Python literal: ``@fit_window_s=10@split_every=5``),
    checked against the method's declared settings; ``n_particles`` too for a method with
    particles (``@n_particles=256``: its particle count instead of the registered default).
    Why: a variant of a method is scored under the same folds as the method, its sd factors
    fitted per fold like the method's."""
    base, *pairs = spec.split("@")
    name = base.partition("+")[0]
    opts = {}
    for pair in pairs:
        key, eq, text = pair.partition("=")
        if not eq or not key:
            raise InputError(f"protocol: method setting {pair!r} in {spec!r}: expected KEY=VALUE")
        particles = key == "n_particles" and name in METHODS and METHODS[name].default_particles
        if name in METHODS and key not in METHODS[name].options and not particles:
            raise InputError(f"protocol: {name} has no setting {key!r} (in {spec!r})")
        try:
            opts[key] = ast.literal_eval(text)
        except (ValueError, SyntaxError):
            raise InputError(f"protocol: setting {key} in {spec!r}: {text!r} is not a literal") from None
    return base, opts


def _method(spec: str):
    name, _, transition = spec_options(spec)[0].partition("+")
    if name not in METHODS:
        raise InputError(f"protocol: unknown method {name!r}")
    return name, transition or "layout"


def _model_for(spec: str, base: LimbModel, parts: FittedParts) -> tuple[str, LimbModel, dict]:
    name, transition = _method(spec)
    settings = spec_options(spec)[1]
    if transition == "layout":
        return name, base, settings
    opts = {}
    if "sd_factors" in METHODS[name].options:
        f = parts.sd_factors.get(spec)
        opts = {"sd_factors": f} if f is not None else {"calibrated_sd": False}
    return name, with_regimes(base, parts.regimes_for(transition)), {**settings, **opts}


def run_case(case: Case, spec: str, parts: FittedParts, errors: SensorErrors = SensorErrors(),
             raw: bool = False, data=None):
    """Estimate ``case`` with method ``spec`` (``METHOD`` or ``METHOD+human[-reverting]``) on
    ``parts``; returns (CaseData, FilterResult).  ``raw``: without the sd factors (for
    fitting them).  Refuses (SplitError) parts that saw the case's data."""
    check_held_out(parts, case)
    cd = make_case(case, errors, data)
    name, model, opts = _model_for(spec, cd.model, parts)
    if raw and "sd_factors" in METHODS[name].options and _method(spec)[1] != "layout":
        opts = {**spec_options(spec)[1], "calibrated_sd": False}
    mode = "offline" if METHODS[name].kind == "offline" else (
        "lagged" if METHODS[name].kind == "lagged" else "online")
    res = estimate(Recording(cd.time, cd.Z, model), mode, method=name, transition="layout",
                   seed=case.seed, **opts)
    return cd, res


def score_case(case: Case, spec: str, parts: FittedParts, errors: SensorErrors = SensorErrors(),
               data=None) -> dict:
    """Scores of one case (:func:`limbkin.metrics.evaluate`) with the case and the flags."""
    cd, res = run_case(case, spec, parts, errors, data=data)
    out = evaluate(res.mean, cd.truth, res.sd)
    out["case"] = case
    out["saturated"] = cd.saturated
    out["flagged"] = float(np.mean(res.health.flags != 0)) if res.health is not None else 0.0
    return out


def _ratios(case: Case, spec: str, parts: FittedParts, errors, data):
    cd, res = run_case(case, spec, parts, errors, raw=True, data=data)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.abs(state_errors(res.mean, cd.truth)) / res.sd


def fit_parts(name: str, training, methods=(), errors: SensorErrors = SensorErrors(), data=None,
              pool=None) -> FittedParts:
    """Regimes from ``training`` cases' true states and the sd factors of ``methods`` (specs
    with a ``human`` transition) from raw runs on them; ``seen`` = the training sources.
    ``pool``: an executor to run the raw estimates on (None: here)."""
    training = list(training)
    if not training:
        raise InputError("fit_parts: no training cases")
    motions = [make_case(c, errors, data) for c in training]
    regimes = fit_regimes([(m.time, m.truth) for m in motions], name=name)
    seen = frozenset(c.source for c in training)
    parts = FittedParts(name, regimes, {}, frozenset())   # sees nothing yet: raw runs on training data
    specs = [s for s in methods if _method(s)[1] != "layout" and "sd_factors" in METHODS[_method(s)[0]].options]
    jobs = [(c, s) for s in specs for c in training]
    if pool is None:
        ratios = [_ratios(c, s, parts, errors, data) for c, s in jobs]
    else:
        futs = [pool.submit(_ratios, c, s, parts, errors, data) for c, s in jobs]
        ratios = [f.result() for f in futs]
    factors = {}
    for s in specs:
        r = np.concatenate([x for (c, sp), x in zip(jobs, ratios) if sp == s])
        factors[s] = tuple(float(v) for v in fit_sd_scale(r))
    return replace(parts, sd_factors=factors, seen=seen)


# ---- folds ------------------------------------------------------------------------
@dataclass(frozen=True)
class Fold:
    """Training sources and the evaluation sources held out from them."""

    name: str
    train: tuple[Source, ...]
    test: tuple[Source, ...]


def folds(subjects, generators=GENERATORS, subject_folds: int = 3) -> list[Fold]:
    """Leave-one-family-out over ``generators`` and leave-subjects-out over ``subjects``
    (split into ``subject_folds`` groups of consecutive subjects); module doc."""
    subjects = tuple(sorted(subjects))
    groups = [g for g in np.array_split(np.array(subjects, dtype=object), min(subject_folds, len(subjects))) if len(g)]
    out = []
    for f in generators:
        train = tuple(Source(g) for g in generators if g != f) + tuple(Source("human", s) for s in subjects)
        out.append(Fold(f"without {f}", train, (Source(f),)))
    for grp in groups:
        held = tuple(grp.tolist())
        train = tuple(Source(g) for g in generators) + tuple(Source("human", s) for s in subjects if s not in held)
        out.append(Fold(f"without {', '.join(held)}", train, tuple(Source("human", s) for s in held)))
    return out


def training_cases(fold: Fold, per_source: int = 2, duration: float = 20.0, layout: str = "I2A",
                   geometries=("table3", "table6-2", "random")) -> list[Case]:
    """Training cases of a fold: ``per_source`` recordings per source (one per human subject),
    cycling through ``geometries``, seeds from :data:`TRAIN_SEED`."""
    out = []
    k = 0
    for src in fold.train:
        n = 1 if src.subject else per_source
        for _ in range(n):
            out.append(Case(src.family, geometries[k % len(geometries)], layout, TRAIN_SEED + k,
                            src.subject, duration))
            k += 1
    return out


# ---- the whole protocol -----------------------------------------------------------
#: the methods the protocol scores by default: the recommended ones and the paper's
DEFAULT_METHODS = ("map-smoother+human-adl", "lag-smoother+human-adl", "refit-pool+human-adl-reverting", "c-erpf")
#: scored on their shipped parts only, for comparison: the recommendations before ``human-adl``
COMPARE_METHODS = ("map-smoother+human", "lag-smoother+human", "refit-pool+human-reverting")


@dataclass(frozen=True)
class Plan:
    """What :func:`run_protocol` scores: ``families`` x ``geometries`` x ``layouts`` x
    ``methods``, ``seeds`` recordings per cell (``subject_seeds`` per subject for the human
    families) of ``duration`` s; ``parts``: ``folds`` (fitted per fold, module doc), ``shipped`` (the
    built-in parts, :data:`SHIPPED`, on the families they did not see), or both; ``compare``:
    specs scored on their shipped parts only (the earlier defaults); ``extra`` cells
    [(layout, geometry)] beyond the full grid (e.g. IAG and IA on one geometry)."""

    families: tuple = tuple(FAMILIES)
    geometries: tuple = geo.GEOMETRY_NAMES
    layouts: tuple = ("I2A",)
    methods: tuple = DEFAULT_METHODS
    seeds: int = 3
    subject_seeds: int = 1
    duration: float = 20.0
    parts: tuple = ("folds", "shipped")
    compare: tuple = COMPARE_METHODS
    extra: tuple = ()
    train_per_source: int = 2
    train_duration: float = 20.0
    subject_folds: int = 3
    errors: SensorErrors = SensorErrors.calibrated()


def _score_job(case, spec, parts, errors, data):
    s = score_case(case, spec, parts, errors, data)
    s["parts"] = parts.name
    return s


def run_protocol(plan: Plan, pool=None, data=None, log=None) -> list[dict]:
    """Score every cell of ``plan``; returns one dict per (case, method, parts) with the
    scores of :func:`score_case`, ``method`` and ``parts`` (the parts' name: the fold's,
    or ``shipped <transition>``).  ``pool``: an executor (None: here); ``log``: a callable for progress
    lines."""
    say = log or (lambda s: None)
    subjects = human_subjects(data) if any(FAMILIES[f].per_subject for f in plan.families) else ()
    cells = [(lay, g) for lay in plan.layouts for g in plan.geometries] + list(plan.extra)

    def cases_for(sources):
        out = []
        for src in sources:
            fams = [f for f in plan.families if FAMILIES[f].source == src.family]
            for f in fams:
                for lay, g in cells:
                    for s in range(plan.subject_seeds if src.subject else plan.seeds):
                        out.append(Case(f, g, lay, s, src.subject, plan.duration))
        return out

    def submit(fn, *a):
        return pool.submit(fn, *a) if pool is not None else _Done(fn(*a))

    jobs = []
    if "folds" in plan.parts:
        for fold in folds(subjects, tuple(f for f in GENERATORS if f in plan.families), plan.subject_folds):
            train = training_cases(fold, plan.train_per_source, plan.train_duration)
            say(f"fitting {fold.name}: {len(train)} training recordings")
            parts = fit_parts(fold.name, train, plan.methods, plan.errors, data, pool)
            for case in cases_for(fold.test):
                for spec in plan.methods:
                    jobs.append((spec, submit(_score_job, case, spec, parts, plan.errors, data)))
    if "shipped" in plan.parts:
        srcs = [Source(f) for f in plan.families if not FAMILIES[f].per_subject and FAMILIES[f].source == f] + \
               [Source("human", s) for s in subjects]
        for spec in dict.fromkeys(plan.methods + plan.compare):
            parts = shipped_for(spec)
            if parts is None:          # the layout's own transition: nothing fitted, as in the folds
                continue
            for case in cases_for(srcs):
                if not _seen(parts, case):
                    jobs.append((spec, submit(_score_job, case, spec, parts, plan.errors, data)))
    out = []
    for k, (spec, fut) in enumerate(jobs):
        r = fut.result()
        r["method"] = spec
        out.append(r)
        if (k + 1) % 20 == 0:
            say(f"{k + 1} of {len(jobs)} scored")
    return out


class _Done:
    def __init__(self, v):
        self.v = v

    def result(self):
        return self.v


def _seen(parts, case) -> bool:
    try:
        check_held_out(parts, case)
        return False
    except SplitError:
        return True


def human_subjects(data=None) -> tuple[str, ...]:
    """The human subjects of the arm-motion data."""
    from ..simulate import human

    return human.subjects(data)
