"""limbkin: angular kinematics of a two-segment limb from distal accelerometers.

Implements and extends Villeneuve et al., "Reconstruction of angular kinematics from
wrist-worn inertial sensor data for smart home healthcare", IEEE Access 5 (2017).
"""
__version__ = "0.1.0"

from . import _target

_target.apply()   # before numba is imported: the kernels' target processor (see _target)

from .errors import InputError  # noqa: E402
from .model import LimbModel, Sensor  # noqa: E402
from .estimators import METHODS, filter, make_filter  # noqa: E402

__all__ = ["LimbModel", "Sensor", "InputError", "METHODS", "filter", "make_filter", "__version__"]
