"""Layouts: the presets of Tables 2-3, TOML files and their error messages."""
import math

import numpy as np
import pytest

from limbkin.errors import InputError
from limbkin.model import LimbModel, model_from_toml


def test_presets_follow_tables_2_and_3():
    cfg = {k: LimbModel.preset(k) for k in ("D2A", "DA", "IAG", "I2A")}
    assert [s.name for s in cfg["D2A"].sensors] == ["acc11", "acc12", "acc21", "acc22"]
    assert [s.name for s in cfg["DA"].sensors] == ["acc12", "acc22"]
    assert [s.name for s in cfg["IAG"].sensors] == ["acc22", "gyr2"]
    assert [s.name for s in cfg["I2A"].sensors] == ["acc21", "acc22"]
    dist = {s.name: (s.segment, s.distance) for s in cfg["D2A"].sensors}
    assert dist == {"acc11": ("upper", 0.10), "acc12": ("upper", 0.25),
                    "acc21": ("forearm", 0.10), "acc22": ("forearm", 0.25)}
    assert cfg["I2A"].upper_length == 0.30
    np.testing.assert_allclose(cfg["IAG"].R_diag, [0.0036, 0.0036, 2.2e-5])
    np.testing.assert_allclose(cfg["I2A"].Q_diag, [1e-4, 1e-2, 25.0] * 2)
    np.testing.assert_allclose(cfg["I2A"].lower_bound, [-math.pi / 6, -10, -40, 0, -10, -100])
    np.testing.assert_allclose(cfg["I2A"].upper_bound, [math.pi, 10, 70, math.pi, 10, 100])
    assert cfg["IAG"].channels == ("acc22_x", "acc22_y", "gyr2")


GOOD = """
upper_length = 0.31
[[sensors]]
name = "wrist"
type = "accelerometer"
segment = "forearm"
distance = 0.22
noise_var = 0.004
[[sensors]]
name = "gyr"
type = "gyroscope"
segment = "forearm"
noise_var = 1e-4
[bounds]
lower = [-0.5, -10, -40, -0.2, -10, -100]
upper = [3.1, 10, 70, 3.1, 10, 100]
[transition]
q = [1e-4, 1e-2, 25.0]
"""


def test_toml_layout(tmp_path):
    p = tmp_path / "l.toml"
    p.write_text(GOOD)
    m = LimbModel.load(p)
    assert m.upper_length == 0.31
    assert m.channels == ("wrist_x", "wrist_y", "gyr")
    np.testing.assert_allclose(m.R_diag, [0.004, 0.004, 1e-4])
    assert m.lower[3] == -0.2
    assert m.q == (1e-4, 1e-2, 25.0) * 2


@pytest.mark.parametrize("edit, key", [
    (("upper_length = 0.31", ""), "upper_length"),
    (("distance = 0.22", ""), "distance"),
    (("distance = 0.22", 'distance = "far"'), "distance"),
    (('type = "accelerometer"', 'type = "magnetometer"'), "type"),
    (('segment = "forearm"\ndistance', 'segment = "hand"\ndistance'), "segment"),
    (("noise_var = 0.004", "noise_var = 0.004\ncolour = 1"), "colour"),
    (("q = [1e-4, 1e-2, 25.0]", "q = [1e-4, 1e-2]"), "transition.q"),
    (("upper = [3.1, 10, 70, 3.1, 10, 100]", "upper = [3.1, 10, 70, -3.1, 10, 100]"), "bounds"),
    (("[transition]", "[transitions]"), "transitions"),
])
def test_toml_errors_name_the_key(tmp_path, edit, key):
    p = tmp_path / "bad.toml"
    p.write_text(GOOD.replace(*edit, 1))
    with pytest.raises(InputError) as e:
        model_from_toml(p)
    assert key in str(e.value) and str(p) in str(e.value)


def test_unknown_preset_lists_choices():
    with pytest.raises(InputError, match="D2A, DA, IAG, I2A"):
        LimbModel.load("I3A")


def test_bounds_projection_and_indicator():
    m = LimbModel.preset("I2A")
    x = np.array([[-1.0, 20.0, 0.0, -0.1, 0.0, 200.0], [0.1, 0.0, 0.0, 0.5, 0.0, 0.0]])
    assert list(m.in_bounds(x)) == [False, True]
    p = m.project(x)
    assert m.in_bounds(p).all()
    np.testing.assert_allclose(p[0], [-math.pi / 6, 10.0, 0.0, 0.0, 0.0, 100.0])
