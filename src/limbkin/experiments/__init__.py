"""Experiments of the paper, reproduced (simulation tables)."""
from .reproduce import PUBLISHED, format_reproduction, reproduce

__all__ = ["reproduce", "format_reproduction", "PUBLISHED"]
