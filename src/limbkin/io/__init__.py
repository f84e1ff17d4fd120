"""Data readers and writers (the public file formats of docs/conventions.md)."""
from .csvfiles import (SD_NAMES, estimate_frame, read_initial_state, read_recording, read_states,
                       write_estimate, write_recording, write_truth)

from .opensim import read_mot, write_mot

__all__ = ["write_mot", "read_mot", "read_recording", "read_states", "read_initial_state", "write_recording", "write_truth",
           "write_estimate", "estimate_frame", "SD_NAMES"]
