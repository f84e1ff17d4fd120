"""Daily summaries a clinician can use, from a ``limbkin batch`` output folder.

:func:`summarize` reads ``OUT/wearer=<ID>/day=<YYYY-MM-DD>/part-*.parquet`` and returns one
row per wearer and day: range of motion, posture time, movements and their speed and
smoothness (SPARC), active and functional-use (GMAC-style) minutes and, for a person with
both arms instrumented (wearers ``<person>-L`` and ``<person>-R``), the use and magnitude
ratios; each from the confident samples only and with its standard deviation over
trajectories drawn from the estimate's bands.  :mod:`.metrics` defines the metrics,
:mod:`.bands` the draws, :mod:`.daily` the table; docs/summaries.md documents each metric
with its source.  :mod:`.features` gives the same folder's per-window activity features
(``limbkin features``, docs/features.md).
"""
from .daily import summarize, write
from .metrics import METRICS, SummarySettings, sparc

__all__ = ["summarize", "write", "SummarySettings", "METRICS", "sparc"]
