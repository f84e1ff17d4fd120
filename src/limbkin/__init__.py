"""limbkin: angular kinematics of a two-segment limb from distal accelerometers.

Implements and extends Villeneuve et al., "Reconstruction of angular kinematics from
wrist-worn inertial sensor data for smart home healthcare", IEEE Access 5 (2017).
"""
__version__ = "0.1.0"

from .errors import InputError
from .model import LimbModel, Sensor
from .estimators import METHODS, filter, make_filter

__all__ = ["LimbModel", "Sensor", "InputError", "METHODS", "filter", "make_filter", "__version__"]
