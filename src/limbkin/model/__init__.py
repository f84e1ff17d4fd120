"""The model of paper §II: kinematics, sensor layout, transition and bounds."""
from .kinematics import ANGLE_INDICES, STATE_NAMES, STATE_UNITS, wrap_angle, wrap_state
from .limb import PRESETS, LimbModel, Sensor, model_from_toml

__all__ = ["LimbModel", "Sensor", "PRESETS", "model_from_toml", "STATE_NAMES", "STATE_UNITS",
           "ANGLE_INDICES", "wrap_angle", "wrap_state"]
