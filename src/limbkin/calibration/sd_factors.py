"""Fitted sd factors: how much each method's reported standard deviations are scaled.

A fitted motion model (the ``human`` regimes) is an approximation of real movement, and an
estimator's covariance inherits its error.  Per transition and method, six factors s
(phi1, omega1, alpha1, phi2, omega2, alpha2) fitted on training runs so that the +-1 sd and
+-2 sd bands hold the truth 68 % and 95 % of the time on average
(:func:`limbkin.metrics.fit_sd_scale`) scale the reported covariance as diag(s) P diag(s);
means are unchanged.

The factors are data, not part of the motion model: they live in ``sd_factors.toml`` beside
this module, written by ``experiments/sd_calibration.py`` with its provenance (commit,
seeds, motions) in the file's header, and keyed by the transition's name (the regime
model's ``name``).  A model whose regimes have another name (a fitted or custom one) has no
factors here; pass them explicitly (the ``sd_factors`` option) or get the raw bands.
"""
from __future__ import annotations

import math
import tomllib
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..errors import InputError

TABLE_PATH = Path(__file__).with_name("sd_factors.toml")


def read(path: str | Path = TABLE_PATH) -> dict[str, dict[str, tuple[float, ...]]]:
    """{transition: {method: (6 factors)}} read from ``path`` now (uncached)."""
    doc = tomllib.loads(Path(path).read_text())
    out = {}
    for transition, methods in doc.items():
        out[transition] = {m: check_factors(f, f"{path}: [{transition}] {m}") for m, f in methods.items()}
    return out


@lru_cache(maxsize=None)
def table(path: str | Path = TABLE_PATH) -> dict[str, dict[str, tuple[float, ...]]]:
    """{transition: {method: (6 factors)}} read from ``path`` once per process (the
    estimators' lookup); writers use :func:`update`, which reads the file afresh."""
    return read(path)


def header_lines(text: str) -> list[str]:
    """The comment lines of a table's text, without their ``# `` (an empty ``#`` as "")."""
    return [ln[2:] if ln.startswith("# ") else "" for ln in text.splitlines() if ln.startswith("#")]


def update(changes: dict, header, path: str | Path = TABLE_PATH) -> dict:
    """Write ``changes`` ({transition: {method: factors}}) into the table at ``path``.

    The file is read when the write happens, under an exclusive lock of its folder, so a
    fit that ran for minutes merges into the table as it is *now*: the rows another fit
    wrote meanwhile are kept, not overwritten with the copy read at the fit's start.  The
    new text replaces the file atomically (a temporary file renamed over it), and this
    process's cached :func:`table` is dropped.

    Parameters
    ----------
    changes : the fitted factors; other transitions and methods are kept as they are.
    header : a function from the file's current header lines (:func:`header_lines`) to
        the new ones (the fit's provenance merged in).
    path : the table (default limbkin's own).

    Returns
    -------
    The table as written.
    """
    import fcntl
    import os
    import tempfile

    path = Path(path)
    fd = os.open(path.parent, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        text = path.read_text()
        merged = {k: dict(v) for k, v in read(path).items()}
        for transition, methods in changes.items():
            if not methods:
                continue
            merged.setdefault(transition, {}).update(
                {m: check_factors(f, f"{transition} {m}") for m, f in methods.items()})
        out = format_table(merged, header(header_lines(text)))
        with tempfile.NamedTemporaryFile("w", dir=path.parent, prefix=f".{path.name}.",
                                         delete=False) as f:
            f.write(out)
        os.replace(f.name, path)
    finally:
        os.close(fd)         # releases the lock
    table.cache_clear()
    return merged


def check_factors(factors, where: str) -> tuple[float, ...]:
    """``factors`` as 6 positive finite floats; else an InputError naming ``where``."""
    try:
        f = tuple(float(v) for v in factors)
    except (TypeError, ValueError):
        f = ()
    if len(f) != 6 or any(not (math.isfinite(v) and v > 0) for v in f):
        raise InputError(f"{where}: expected 6 positive sd factors (phi1, omega1, alpha1, phi2, "
                         f"omega2, alpha2), got {factors!r}")
    return f


def for_method(model, method: str, calibrated_sd: bool = True, sd_factors=None):
    """The factors (6,) a method applies on ``model``, or None for its raw covariance:
    None when ``calibrated_sd`` is False; ``sd_factors`` when given; else the table's entry
    for the model's regime model and ``method`` (None where there is none)."""
    if not calibrated_sd:
        return None
    if sd_factors is not None:
        return np.array(check_factors(sd_factors, f"{method}: sd_factors"), float)
    if model.regimes is None:
        return None
    f = table().get(model.regimes.name, {}).get(method)
    return None if f is None else np.array(f, float)


def format_table(factors: dict, header_lines) -> str:
    """The TOML text of {transition: {method: factors}} under ``header_lines`` (comments)."""
    lines = [f"# {h}" if h else "#" for h in header_lines]
    for transition, methods in factors.items():
        lines += ["", f"[{transition}]"]
        lines += [f'"{m}" = [' + ", ".join(f"{v:.7g}" for v in f) + "]" for m, f in methods.items()]
    return "\n".join(lines) + "\n"
