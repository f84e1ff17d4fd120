"""Which processor the compiled kernels are built for (read before numba is imported).

numba compiles for the host processor by default.  On processors with AVX-512 that was
measured to be *slower* for limbkin's kernels than code for the AVX2 level: on a 2-core
Xeon VM reporting "rocketlake", C-ERPF (I2A, 3000 particles, one thread) ran 10.4 M
particle-steps/s with host code and 14.3-14.5 M with AVX2 code (``haswell``), and the RBPF
step took 2.69 ms against 1.60-1.73 ms (``limbkin bench``, README "Speed").  So where the
host has AVX-512 and the user has not chosen a target, limbkin asks numba for ``haswell``
(AVX2 + FMA, which every AVX-512 processor has).

This sets ``NUMBA_CPU_NAME`` for the whole process, so it also applies to other numba code
compiled in it; it takes effect only if numba is not yet imported when limbkin is.  Opt
out with ``LIMBKIN_NUMBA_CPU=host`` (or choose any numba target by setting
``NUMBA_CPU_NAME`` / ``NUMBA_CPU_FEATURES`` yourself).  numba keeps a separate cache per
target, so switching recompiles once.
"""
from __future__ import annotations

import os
import platform
import sys

AVX2_TARGET = "haswell"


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
    return AVX2_TARGET if "avx512f" in flags and {"avx2", "fma"} <= flags else None


def apply() -> str | None:
    """Set the target in the environment (before numba is imported); returns it."""
    if "numba" in sys.modules:
        return None
    target = choose_numba_target()
    if target is not None:
        os.environ["NUMBA_CPU_NAME"] = target
    return target
