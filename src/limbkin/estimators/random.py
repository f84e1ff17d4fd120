"""The random stream of the particle filters: counter-based, reproducible, fast.

Draw number i of a filter with seed s is ``SplitMix64(key(s) + i * gamma)`` (Steele, Lea &
Flood, "Fast splittable pseudorandom number generators", OOPSLA 2014: the generator that
passes BigCrush), so any stretch of the stream can be produced independently: in NumPy (the
reference backend) or in a vectorised numba kernel (the fast backend), with the same values
(up to the last bit of the elementary functions).  Uniforms take the top 53 bits; normals
come in Box-Muller pairs ``(r cos t, r sin t)``, ``r = sqrt(-2 log u1)``, ``t = 2 pi u2``
with ``u1 = (k + 0.5) 2^-53`` in (0, 1).

:class:`CounterRNG` offers the few ``numpy.random.Generator`` methods limbkin uses
(``random``, ``uniform``, ``standard_normal``) plus :meth:`CounterRNG.normals_soa`, which
returns a ``(6, N)`` block for the kernels.
"""
from __future__ import annotations

import numpy as np

from . import fastmath

GAMMA = 0x9E3779B97F4A7C15
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_MASK = (1 << 64) - 1


def _mix(z: np.ndarray) -> np.ndarray:
    z = (z ^ (z >> np.uint64(30))) * _M1
    z = (z ^ (z >> np.uint64(27))) * _M2
    return z ^ (z >> np.uint64(31))


def _stream(key: int, pos: int, n: int) -> np.ndarray:
    """Raw 64-bit outputs at positions pos .. pos + n - 1 (NumPy, wrapping arithmetic)."""
    base = np.uint64((key + pos * GAMMA) & _MASK)
    with np.errstate(over="ignore"):
        z = base + np.arange(n, dtype=np.uint64) * np.uint64(GAMMA)
        return _mix(z)


def seed_key(seed: int) -> int:
    """The stream key of a seed (any Python int)."""
    return int(_stream(seed & _MASK, 1, 1)[0])


def normals_numpy(key: int, pos: int, n: int) -> np.ndarray:
    """n (even) standard normals from position ``pos``, computed with NumPy."""
    z = _stream(key, pos, n)
    u1 = ((z[0::2] >> np.uint64(11)).astype(float) + 0.5) * fastmath.INV_2_53
    t = (z[1::2] >> np.uint64(11)).astype(float) * fastmath.INV_2_53 * fastmath.TWO_PI
    r = np.sqrt(-2.0 * np.log(u1))
    out = np.empty(n)
    out[0::2] = r * np.cos(t)
    out[1::2] = r * np.sin(t)
    return out


def _py_uniforms(key: int, pos: int, n: int) -> list:
    """The same uniforms as :func:`uniforms_numpy`, in exact Python integer arithmetic."""
    m1, m2 = int(_M1), int(_M2)
    out = []
    for i in range(n):
        z = (key + (pos + i) * GAMMA) & _MASK
        z = ((z ^ (z >> 30)) * m1) & _MASK
        z = ((z ^ (z >> 27)) * m2) & _MASK
        z ^= z >> 31
        out.append((z >> 11) * fastmath.INV_2_53)
    return out


def uniforms_numpy(key: int, pos: int, n: int) -> np.ndarray:
    return (_stream(key, pos, n) >> np.uint64(11)).astype(float) * fastmath.INV_2_53


class CounterRNG:
    """A filter's random stream; ``backend`` 'numba' or 'numpy' only changes who computes."""

    def __init__(self, seed: int, backend: str = "numba"):
        self.key = seed_key(int(seed))
        self.pos = 0
        self.backend = backend

    def _take(self, n):
        p = self.pos
        self.pos += n
        return p

    def _normals(self, n: int) -> np.ndarray:
        m = n + (n & 1)
        p = self._take(m)
        if self.backend == "numba":
            out = np.empty(m)
            fastmath.fill_normals(np.uint64(self.key), p, out)
        else:
            out = normals_numpy(self.key, p, m)
        return out[:n]

    def normals_soa(self, n: int) -> np.ndarray:
        """(6, n) standard normals, C-contiguous (row k: component k of every particle)."""
        return self._normals(6 * n).reshape(6, n)

    def standard_normal(self, size=None):
        size = () if size is None else size
        k = int(np.prod(size))
        out = self._normals(k).reshape(size)
        return float(out) if size == () else out

    def random(self, size=None):
        k = 1 if size is None else int(np.prod(size))
        p = self._take(k)
        if k <= 8:  # a few values (systematic resampling's one uniform): plain Python ints
            out = np.array(_py_uniforms(self.key, p, k))
        elif self.backend == "numba":
            out = np.empty(k)
            fastmath.fill_uniforms(np.uint64(self.key), p, out)
        else:
            out = uniforms_numpy(self.key, p, k)
        return float(out[0]) if size is None else out.reshape(size)

    def uniform(self, low=0.0, high=1.0, size=None):
        return low + (high - low) * self.random(size)
