"""Shared fixtures.  Tests are grouped by topic: model, estimators, simulation, io, cli."""
import sys
from pathlib import Path

import pytest

from limbkin.model import LimbModel

# the repository root, so that the scripts outside the package import as modules
# (``import experiments.pendulum``, ``import benchmarks.bench``)
ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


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
