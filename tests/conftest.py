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


def pytest_collection_modifyitems(config, items):
    """Start the ``longrun`` tests first, one at the head of each part of the collection.

    ``make test`` runs ``--dist worksteal``: each worker is first handed one contiguous
    part of the collection (half of it on two workers), and an idle worker steals from
    the tail of another's.  A test that streams for minutes is then best at the head of a
    part: it starts at once, beside the other worker's, and the short tests fill in around
    it; left where it falls it may start when little else is left, and the run waits for
    it alone.  Without xdist the order changes nothing but what runs first."""
    long = [it for it in items if it.get_closest_marker("longrun") is not None]
    if not long:
        return
    order = [it for it in items if it.get_closest_marker("longrun") is None]
    for k, it in enumerate(long):                      # increasing positions: exact heads
        order.insert(k * len(items) // len(long), it)
    items[:] = order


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
