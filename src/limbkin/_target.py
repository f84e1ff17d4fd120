"""Which processor model the compiled kernels are tuned for (read before numba is imported).

numba compiles for the host's processor model with the host's instruction-set features.  On
Intel processors with AVX-512 whose LLVM tuning prefers 256-bit vectors (Ice Lake, Rocket
Lake, Sapphire Rapids server models) the loop vectoriser then uses 256-bit registers,
although 512-bit ones are there; limbkin's particle loops run faster with 512-bit vectors
(and slower still as true AVX2 code, ``haswell`` with only its own features).

numba passes the host's feature list whatever model is named (``NUMBA_CPU_FEATURES`` unset),
so naming ``haswell`` changes the tuning -- ``haswell`` has no 256-bit preference -- and
keeps AVX-512 enabled.  So where the host has AVX-512 and the user has chosen neither model
nor features, limbkin sets ``NUMBA_CPU_NAME=haswell``; the generated loops then use 512-bit
AVX-512 registers.

This sets ``NUMBA_CPU_NAME`` for the whole process, so it also applies to other numba code
compiled in it; it takes effect only if numba is not yet imported when limbkin is.  Opt
out with ``LIMBKIN_NUMBA_CPU=host`` (or choose any numba target by setting
``NUMBA_CPU_NAME`` / ``NUMBA_CPU_FEATURES`` yourself).  numba keeps a separate cache per
target, so switching recompiles once.

Evidence: docs/negative-results.md ("Speed"); time your own host with
``python benchmarks/bench.py`` (benchmarks/README.md).
"""
from __future__ import annotations

import os
import platform
import sys

#: the processor model named on AVX-512 hosts (its tuning lets LLVM use 512-bit vectors)
TUNING_MODEL = "haswell"


def _host_flags() -> set[str]:
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as f:
            for line in f:
                if line.startswith("flags"):
                    return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return set()


def choose_numba_target(environ=os.environ, flags=None, machine=None) -> str | None:
    """The ``NUMBA_CPU_NAME`` to set (module doc), or None to leave numba's default."""
    if "NUMBA_CPU_NAME" in environ or "NUMBA_CPU_FEATURES" in environ:
        return None
    if environ.get("LIMBKIN_NUMBA_CPU", "auto").lower() == "host":
        return None
    machine = (machine or platform.machine()).lower()
    if machine not in ("x86_64", "amd64"):
        return None
    flags = _host_flags() if flags is None else set(flags)
    return TUNING_MODEL if "avx512f" in flags and {"avx2", "fma"} <= flags else None


def apply() -> str | None:
    """Set the target in the environment (before numba is imported); returns it."""
    if "numba" in sys.modules:
        return None
    target = choose_numba_target()
    if target is not None:
        os.environ["NUMBA_CPU_NAME"] = target
    return target
