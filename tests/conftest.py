"""Shared fixtures.  Tests mirror the package: model/, estimators/, simulate/, io/, calibration/,
cli/, and the whole-package checks here; helpers shared between test modules are in helpers/."""
import sys
from pathlib import Path

import pytest

from limbkin.model import LimbModel

# the repository root, so that the scripts outside the package import as modules
# (``import experiments.pendulum``, ``import benchmarks.bench``)
ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

# the tests folder itself, so that the tests in every subfolder import the shared helpers
# (``from helpers.linear import ...``) and these fixtures (``from conftest import ...``)
TESTS = Path(__file__).resolve().parent
if str(TESTS) not in sys.path:
    sys.path.insert(0, str(TESTS))
pytest.register_assert_rewrite("helpers")


@pytest.fixture(params=["D2A", "DA", "IAG", "I2A"])
def preset(request):
    return LimbModel.preset(request.param)


def random_states(rng, n, model=None):
    """States spread over C (the box of §IV-C), rates well inside it."""
    m = model or LimbModel.preset("I2A")
    lo, hi = m.lower_bound, m.upper_bound
    X = rng.uniform(lo, hi, size=(n, 6))
    X[:, [1, 4]] *= 0.5
    X[:, [2, 5]] *= 0.5
    return X
