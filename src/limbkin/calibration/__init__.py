"""Calibration: the sensors' geometry, tilts and noise (:mod:`.sensors`), and the fitted sd
factors of the estimators' bands (:mod:`.sd_factors`)."""
from .sensors import (Calibration, apply_tilts, calibrate_at_rest, calibrate_sd,
                      calibrate_with_reference, layout_toml, reference_at, rest_windows)

__all__ = ["Calibration", "apply_tilts", "calibrate_at_rest", "calibrate_sd",
           "calibrate_with_reference", "layout_toml", "reference_at", "rest_windows"]
