"""The model of paper §II: kinematics, sensor layout, transition and bounds."""
from .kinematics import ANGLE_INDICES, STATE_NAMES, STATE_UNITS, wrap_angle, wrap_state
from .fit import fit_regimes, fit_transition_q, transition_residuals, with_q, with_regimes
from .regimes import Regimes
from .posture import Posture, fit_posture, with_posture
from .limb import PRESETS, LimbModel, Sensor, model_from_toml

__all__ = ["LimbModel", "Regimes", "Posture", "fit_posture", "with_posture", "fit_regimes", "fit_transition_q", "transition_residuals",
           "with_q", "with_regimes", "Sensor", "PRESETS", "model_from_toml", "STATE_NAMES", "STATE_UNITS",
           "ANGLE_INDICES", "wrap_angle", "wrap_state"]
