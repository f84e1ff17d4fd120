"""The generalisation protocol's split is enforced in code, and its cases are reproducible."""
import numpy as np
import pytest

from limbkin.errors import InputError
from limbkin.evaluation import geometry as geo
from limbkin.evaluation.protocol import (SHIPPED, Case, Source, SplitError, check_held_out, fit_parts,
                                         folds, make_case, run_case, training_cases)
from limbkin.simulate import human

try:
    SUBJECTS = human.subjects()
except InputError:
    SUBJECTS = ()
needs_data = pytest.mark.skipif(not SUBJECTS, reason="../shared/data/arm_motion is not beside the project")


@pytest.mark.parametrize("family", ["protocol", "reaching", "sinusoidal"])
def test_the_shipped_parts_cannot_be_scored_on_what_they_were_fitted_on(family):
    case = Case(family, "table3", "I2A", 0)
    with pytest.raises(SplitError, match=family):
        check_held_out(SHIPPED["human"], case)
    with pytest.raises(SplitError):
        run_case(case, "map-smoother+human", SHIPPED["human"])
    with pytest.raises(SplitError, match=family):
        run_case(case, "map-smoother+human-adl", SHIPPED["human-adl"])


@needs_data
def test_the_shipped_parts_are_held_out_for_the_new_families():
    for case in (Case("strokes", "table3", "I2A", 0), Case("human", "table6-2", "I2A", 0, "ADL001"),
                 Case("human-trunk", "random", "IA", 0, "ADL011")):
        check_held_out(SHIPPED["human"], case)
    check_held_out(SHIPPED["human-adl"], Case("strokes", "table3", "I2A", 0))
    for subject in SUBJECTS:       # human-adl saw every subject, with or without trunk motion
        for family in ("human", "human-trunk"):
            with pytest.raises(SplitError, match=subject):
                check_held_out(SHIPPED["human-adl"], Case(family, "table3", "I2A", 0, subject))


@needs_data
def test_every_fold_holds_out_what_it_scores_and_every_subject_is_scored_once():
    fs = folds(SUBJECTS)
    scored = []
    for f in fs:
        train = set(f.train)
        for src in f.test:
            assert src not in train
            assert Source(src.family) not in train
        scored += [s.subject for s in f.test if s.subject]
    assert sorted(scored) == sorted(SUBJECTS)
    gen = [f for f in fs if not f.test[0].subject]
    assert [f.test[0].family for f in gen] == ["protocol", "reaching", "sinusoidal", "strokes"]


@needs_data
def test_fitted_parts_remember_their_training_subjects_and_refuse_them():
    fold = next(f for f in folds(SUBJECTS) if f.test[0].subject)
    train = [c for c in training_cases(fold, per_source=1, duration=6.0) if c.family == "human"][:2]
    parts = fit_parts("fold", train)           # regimes only: cheap
    assert parts.seen == {c.source for c in train}
    seen_subject = train[0].subject
    for fam in ("human", "human-trunk"):       # human-trunk is the same subject's arm
        with pytest.raises(SplitError, match=seen_subject):
            check_held_out(parts, Case(fam, "table3", "I2A", 0, seen_subject))
    check_held_out(parts, Case("human", "table3", "I2A", 0, fold.test[0].subject))
    check_held_out(parts, Case("reaching", "table3", "I2A", 0))


def test_a_case_is_deterministic_and_its_layouts_see_the_same_arm():
    a = make_case(Case("strokes", "random", "I2A", 3, duration=5.0))
    b = make_case(Case("strokes", "random", "I2A", 3, duration=5.0))
    c = make_case(Case("strokes", "random", "IAG", 3, duration=5.0))
    np.testing.assert_array_equal(a.Z, b.Z)
    np.testing.assert_array_equal(a.truth, c.truth)
    assert a.true_geometry == c.true_geometry
    assert make_case(Case("strokes", "random", "I2A", 4, duration=5.0)).true_geometry != a.true_geometry


def test_geometries_place_the_sensors_and_the_estimator_gets_them_measured():
    g = geo.GEOMETRIES["table6-2"]
    m = geo.layout_model("I2A", g)
    assert m.upper_length == 0.29 and [s.distance for s in m.sensors] == [0.20, 0.24]
    assert [s.distance for s in geo.layout_model("IAG", g).sensors if s.kind == "accelerometer"] == [0.24]
    assert [s.distance for s in geo.layout_model("D2A", g).sensors] == [0.14, 0.17, 0.20, 0.24]
    rng = np.random.default_rng(0)
    for _ in range(200):
        r = geo.draw_geometry(rng)
        assert 0.25 <= r.upper_length <= 0.35 and 0.03 <= r.spacing <= 0.15 and r.l21 > 0
        mm = geo.measured(r)
        assert abs(mm.l22 - r.l22) <= 0.005 + 1e-12 and abs(round(mm.l22 * 100) - mm.l22 * 100) < 1e-9
    with pytest.raises(InputError, match="unknown geometry"):
        geo.geometry("table9")


def test_the_goal_check_holds_exactly_the_issue_limits():
    from limbkin.evaluation.report import goal_check

    good = {"angle": np.array([0.07, 0.05]), "rates": 0.05, "cover1": np.array([0.6, 0.8]),
            "cover2": np.array([0.9, 0.98])}
    assert goal_check(good, offline=True)
    assert not goal_check({**good, "angle": np.array([0.071, 0.05])}, offline=True)
    assert goal_check({**good, "angle": np.array([0.10, 0.05])}, offline=False)
    assert not goal_check({**good, "cover1": np.array([0.59, 0.7])}, offline=True)
    assert not goal_check({**good, "cover2": np.array([0.95, 0.99])}, offline=True)
    assert not goal_check({**good, "rates": 0.051}, offline=False)


@needs_data
def test_reproduce_generalisation_runs_the_protocol_from_the_command_line(capsys):
    from limbkin.cli.main import main

    assert main(["reproduce", "--table", "generalisation", "--methods", "c-erpf", "--runs", "1",
                 "--duration", "4", "--workers", "2"]) in (0, None)
    out = capsys.readouterr().out
    assert "#### c-erpf · I2A" in out and "| human-trunk |" in out and "| strokes |" in out
    assert main(["reproduce", "--table", "generalisation", "--methods", "c-erpf+walking"]) == 2
    assert "unknown method 'c-erpf+walking'" in capsys.readouterr().err


def test_a_spec_scores_a_method_variant_with_its_settings():
    """``METHOD+TRANSITION@KEY=VALUE``: the variant's settings reach the estimator (the
    same case run with them directly gives the same answers, and differs from the method's
    defaults), its sd factors are looked up under the whole spec (none shipped for a
    variant: raw bands), and a setting the method does not declare is refused by name."""
    from limbkin import Recording, estimate
    from limbkin.evaluation.protocol import spec_options
    from limbkin.model import with_regimes

    assert spec_options("lag-smoother+human-adl@fit_window_s=10@split_every=5") == (
        "lag-smoother+human-adl", {"fit_window_s": 10, "split_every": 5})
    assert spec_options("c-erpf@ess_threshold=0.3") == ("c-erpf", {"ess_threshold": 0.3})
    for bad, key in (("lag-smoother+human@windo=3", "windo"), ("lag-smoother@fit_window_s", "KEY=VALUE"),
                     ("lag-smoother@fit_window_s=ten", "ten")):
        with pytest.raises(InputError, match=key):
            spec_options(bad)
    case = Case("strokes", "table3", "I2A", 0, duration=8.0)
    spec = "lag-smoother+human-adl@fit_window_s=6@split_every=3"
    cd, res = run_case(case, spec, SHIPPED["human-adl"])
    model = with_regimes(cd.model, SHIPPED["human-adl"].regimes_for("human-adl"))
    same = estimate(Recording(cd.time, cd.Z, model), "lagged", method="lag-smoother",
                    transition="layout", seed=case.seed, fit_window_s=6, split_every=3,
                    calibrated_sd=False)
    np.testing.assert_array_equal(res.mean, same.mean)
    np.testing.assert_array_equal(res.sd, same.sd)
    _, default = run_case(case, "lag-smoother+human-adl", SHIPPED["human-adl"])
    assert np.max(np.abs(default.mean - res.mean)) > 1e-6


def test_a_spec_sets_the_particle_count_of_a_method_with_particles():
    """``@n_particles=N`` is the particle count of a method that has particles (the same
    case run with it directly gives the same answers, unlike the registered default) and is
    refused by name for a method without."""
    from limbkin import Recording, estimate
    from limbkin.evaluation.protocol import spec_options

    assert spec_options("map-smoother+human-adl@n_particles=256") == (
        "map-smoother+human-adl", {"n_particles": 256})
    with pytest.raises(InputError, match="n_particles"):
        spec_options("lag-smoother+human-adl@n_particles=256")
    case = Case("strokes", "table3", "D2A", 0, duration=4.0)
    cd, res = run_case(case, "c-erpf@n_particles=50", SHIPPED["human-adl"])
    same = estimate(Recording(cd.time, cd.Z, cd.model), "online", method="c-erpf",
                    transition="layout", seed=case.seed, n_particles=50)
    np.testing.assert_array_equal(res.mean, same.mean)
    assert set(res.n_particles if np.ndim(res.n_particles) else [res.n_particles]) == {50}
    _, default = run_case(case, "c-erpf", SHIPPED["human-adl"])
    assert np.max(np.abs(default.mean - res.mean)) > 1e-6
