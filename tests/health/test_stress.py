"""The stress matrix (experiments/stress.py): every registered method on every stress case
through limbkin.estimate.  Wherever the motion or the sensor goes wrong, no answer is NaN,
no sigma is below its floor, no angle moves further in one step than the bounds allow,
and every flag the case calls for is raised where it must be (and the fault flags nowhere
else)."""
import numpy as np
import pytest

from experiments.stress import run_cell
from limbkin import registry
from limbkin.health import FLAG_BITS, ScreenSettings
from limbkin.health.screening import channel_ranges
from limbkin.model import LimbModel
from limbkin.simulate.stress import STRESS_CASES

pytestmark = pytest.mark.stress

FAULT_FLAGS = ("saturated", "rejected", "restart")


@pytest.mark.parametrize("case", list(STRESS_CASES))
@pytest.mark.parametrize("method", registry.names())
def test_stress_cell(method, case):
    c = run_cell(method, case)
    assert c.nan == 0
    assert c.min_sd_ratio >= 1.0 - 1e-9
    assert c.max_jump_ratio <= 1.0 + 1e-9
    assert all(v == 0 for v in c.missed.values()), c.missed
    flags = c.result.health.flags
    for flag in FAULT_FLAGS:
        raised = (flags & FLAG_BITS[flag]) != 0
        expected = c.case.expect.get(flag, np.zeros(len(flags), bool))
        if flag == "rejected" and case == "stuck":
            # flagged from stuck_s into the frozen run, never outside it
            frozen = np.zeros(len(flags), bool)
            frozen[200:500] = True
            assert not np.any(raised & ~frozen)
        elif flag == "saturated":
            # every clipped sample, and otherwise only readings within the range's margin
            s = ScreenSettings(**c.case.screening)
            near = np.any(np.abs(c.case.Z) >= (1 - s.margin) * channel_ranges(LimbModel.preset("I2A"), s), axis=1)
            assert np.all(raised[expected]) and not np.any(raised & ~near)
        else:
            np.testing.assert_array_equal(raised, expected, err_msg=flag)
    if case == "dropout":
        assert np.all(c.result.n_missing[c.case.expect["missing"]] == 2)
