"""limbkin: angular kinematics of a two-segment limb from distal accelerometers.

Implements and extends Villeneuve et al., "Reconstruction of angular kinematics from
wrist-worn inertial sensor data for smart home healthcare", IEEE Access 5 (2017).

    rec = limbkin.read_recording("rec.csv", layout="I2A")
    est = limbkin.estimate(rec)                  # mode="offline"; "lagged", "online"
    limbkin.recommend("I2A", "online")           # the method a mode uses, and why
"""
__version__ = "0.1.0"

from . import _target

_target.apply()   # before numba is imported: the kernels' target processor (see _target)

from .errors import InputError  # noqa: E402
from .model import LimbModel, Sensor  # noqa: E402
from .estimators import METHODS, Estimate, FilterResult, filter, make_filter  # noqa: E402
from .api import (MODES, Recommendation, Recording, estimate, online_filter,  # noqa: E402
                  read_recording, recommend, stream)

__all__ = ["LimbModel", "Sensor", "InputError", "METHODS", "MODES", "Estimate", "FilterResult",
           "Recording", "Recommendation", "estimate", "online_filter", "read_recording",
           "recommend", "stream", "filter", "make_filter", "__version__"]
