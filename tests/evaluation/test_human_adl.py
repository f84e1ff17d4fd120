"""The built-in ``human-adl`` parts are the protocol's own fit, and that fit's bands hold on
people it never saw."""
import numpy as np
import pytest

import limbkin
from limbkin.calibration.sd_factors import table
from limbkin.errors import InputError
from limbkin.evaluation.protocol import (SHIPPED, SHIPPED_FOLD, Case, Plan, check_held_out, fit_parts,
                                         folds, score_case, training_cases)
from limbkin.model.regimes import BUILTIN
from limbkin.registry import METHODS
from limbkin.simulate import human

try:
    SUBJECTS = human.subjects()
except InputError:
    SUBJECTS = ()
needs_data = pytest.mark.skipif(not SUBJECTS, reason="../shared/data/arm_motion is not beside the project")


@needs_data
def test_the_shipped_human_adl_regimes_are_the_protocols_fit_on_its_fold_without_strokes():
    """Refitting the regimes on the training cases of the fold without ``strokes`` gives the
    stored ones (kept to 8 significant digits); the reverting variant shares its noise."""
    fold = next(f for f in folds(SUBJECTS) if f.name == SHIPPED_FOLD)
    parts = fit_parts("human-adl", training_cases(fold), (), Plan().errors)     # regimes only
    got, want = parts.regimes, BUILTIN["human-adl"]
    np.testing.assert_allclose(np.asarray(want.q), np.asarray(got.q), rtol=1e-6, atol=0)
    np.testing.assert_allclose(np.asarray(want.switch), np.asarray(got.switch), rtol=1e-6, atol=1e-12)
    rev = BUILTIN["human-adl-reverting"]
    assert rev.q == want.q and rev.switch == want.switch and rev.kappa == BUILTIN["human-reverting"].kappa
    assert SHIPPED["human-adl"].regimes is want


def test_every_method_with_sd_factors_has_them_under_human_adl():
    """A user naming ``--transition human-adl[-reverting]`` gets fitted bands on every method
    that takes sd factors and that transition (none runs raw by omission)."""
    tab = table()
    for tr in ("human-adl", "human-adl-reverting"):
        for m, info in METHODS.items():
            if "sd_factors" in info.options and tr in info.transitions:
                assert m in tab[tr], (tr, m)       # the table's reader checks 6 positive factors


def test_the_recommended_transitions_run_through_the_public_api():
    """The distal-only recommendations name human-adl transitions the registry knows, and a
    method that cannot carry velocity reversion refuses the reverting one by name."""
    for mode in limbkin.MODES:
        rec = limbkin.recommend("I2A", mode)
        assert rec.transition.startswith("human-adl"), rec
        assert rec.transition in METHODS[rec.method].transitions
    assert "human-adl" in METHODS["c-erpf"].transitions
    assert "human-adl-reverting" not in METHODS["c-erpf"].transitions


@needs_data
@pytest.mark.slow
def test_human_adl_fitting_widens_the_bands_on_held_out_people():
    """The ``human-adl`` procedure on a fold that leaves a third of the subjects out (its
    training cases as the shipped parts', without those subjects): on the held-out
    subjects' recordings (the protocol's 20 s cells, two geometries), map-smoother's +-1 sd
    band holds phi1 and phi2 more often than under the ``human`` parts (which never saw
    any person) -- paired over the recordings, by more than three standard errors of the
    differences -- and no more often than the nominal 68 % by more than that.  (Per
    recording the coverage still ranges widely; the generalisation page pools every fold.)"""
    fold = next(f for f in folds(SUBJECTS) if f.test[0].subject)
    held = [s.subject for s in fold.test]
    spec = "map-smoother+human-adl"
    parts = fit_parts("test fold", training_cases(fold), (spec,), Plan().errors)
    cases = [Case("human", g, "I2A", 0, s, 20.0) for s in held for g in ("table6-2", "random")]
    for c in cases:
        check_held_out(parts, c)
    adl = [score_case(c, spec, parts, Plan().errors) for c in cases]
    old = [score_case(c, "map-smoother+human", SHIPPED["human"], Plan().errors) for c in cases]
    for angle in ("phi1", "phi2"):
        new_c = np.array([r["cover1"][angle] for r in adl])
        d = new_c - np.array([r["cover1"][angle] for r in old])
        se = d.std(ddof=1) / np.sqrt(len(d))
        assert d.mean() > 3 * se, (angle, d.mean(), se)
        assert new_c.mean() <= 0.6827 + 3 * new_c.std(ddof=1) / np.sqrt(len(new_c)), (angle, new_c.mean())


def test_a_partial_refit_keeps_the_other_methods_provenance():
    """experiments/human_adl.py: a refit of some methods adds one line naming them and its
    commit before the ``[human-adl]`` block and keeps the block (the fold, the other
    methods' provenance); a fit of every method replaces the block."""
    from experiments.human_adl import table_header

    keep = ["# sd factors", "refit: --regimes human --methods x at commit aaa",
            "[human-adl] and [human-adl-reverting]: commit: bbb; by experiments/human_adl.py",
            "the fold 'without strokes': 17 recordings"]
    head = ["commit: ccc; by experiments/human_adl.py", "the fold 'without strokes': 17 recordings"]
    once = table_header(keep, head, ["lag-smoother"])
    assert once == keep[:2] + ["refit of [human-adl] and [human-adl-reverting]: --methods "
                               "lag-smoother, commit: ccc; by experiments/human_adl.py"] + keep[2:]
    head2 = ["commit: ddd; by experiments/human_adl.py", head[1]]
    twice = table_header(once, head2, ["map-smoother", "refit-pool"])
    assert twice[:3] == once[:3] and "map-smoother,refit-pool, commit: ddd" in twice[3]
    assert twice[4:] == keep[2:]                     # the block itself is kept
    full = table_header(twice, head2, None)
    assert full == keep[:2] + ["[human-adl] and [human-adl-reverting]: " + head2[0], head2[1]]
    # a table without a [human-adl] block yet gets one
    assert table_header(keep[:2], head, ["rbpf"])[-2].endswith("(--methods rbpf)")
