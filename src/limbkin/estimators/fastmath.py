"""Branch-free elementary functions that LLVM vectorises (SIMD) inside numba loops.

``math.sin``, ``math.log`` and ``math.exp`` compile to scalar libm calls, which stop a loop
over particles from being vectorised (numba has no vector math library here).  These
versions are the fdlibm algorithms (Sun Microsystems' freely distributable libm, the one
behind Java's StrictMath) written without branches: Cody-Waite range reduction, the fdlibm
minimax polynomials, and bit manipulation through array views for the exponent.  Errors are
about 1 ulp (tests compare with NumPy over wide ranges).

Valid ranges: ``sincos`` for |x| < 1e5; ``log_array`` for positive normal numbers (0, +inf);
``exp_array`` maps x < -708 (and -inf) to 0 and is meant for x <= 0 (log-weights).
"""
from __future__ import annotations

import math
from functools import partial

import llvmlite.binding as _llvm
import numpy as np
from numba import njit as _njit

# The block kernels update ~30 rows of scratch arrays in one loop over particles; LLVM's
# loop vectoriser gives up when proving those rows independent needs more than 128 runtime
# pointer comparisons (its default), leaving the loop scalar.  Raise the limit (a global
# LLVM option of this process; it only lets more loops be vectorised).
_llvm.set_option("", "-vectorize-memory-check-threshold=1024")

#: every kernel: cached on disk, NumPy error model (a float division by zero gives inf
#: instead of raising, which removes the branch that would stop vectorisation)
njit = partial(_njit, cache=True, error_model="numpy", fastmath={"contract"})

TWO_OVER_PI = 6.36619772367581382433e-01
PIO2_1 = 1.57079632673412561417e+00
PIO2_1T = 6.07710050650619224932e-11
S1, S2, S3 = -1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04
S4, S5, S6 = 2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10
C1, C2, C3 = 4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05
C4, C5, C6 = -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11

LN2_HI = 6.93147180369123816490e-01
LN2_LO = 1.90821492927058770002e-10
LG1, LG2, LG3 = 6.666666666666735130e-01, 3.999999999940941908e-01, 2.857142874366239149e-01
LG4, LG5, LG6 = 2.222219843214978396e-01, 1.818357216161805012e-01, 1.531383769920937332e-01
LG7 = 1.479819860511658591e-01
SQRT2 = 1.41421356237309504880

INV_LN2 = 1.44269504088896338700e+00
P1, P2, P3 = 1.66666666666666019037e-01, -2.77777777770155933842e-03, 6.61375632143793436117e-05
P4, P5 = -1.65339022054652515390e-06, 4.13813679705723846039e-08


@njit(inline="always")
def sincos(x):
    """(sin x, cos x), branch-free (quadrant chosen by selects)."""
    k = math.floor(x * TWO_OVER_PI + 0.5)
    r = (x - k * PIO2_1) - k * PIO2_1T
    z = r * r
    s = r + r * z * (S1 + z * (S2 + z * (S3 + z * (S4 + z * (S5 + z * S6)))))
    c = 1.0 - 0.5 * z + z * z * (C1 + z * (C2 + z * (C3 + z * (C4 + z * (C5 + z * C6)))))
    qf = k - 4.0 * math.floor(k * 0.25)
    swap = (qf == 1.0) or (qf == 3.0)
    sn = c if swap else s
    cs = s if swap else c
    ss = -1.0 if qf >= 2.0 else 1.0
    sc = -1.0 if (qf == 1.0 or qf == 2.0) else 1.0
    return ss * sn, sc * cs


@njit()
def log_array(x, out, n):
    """out[:n] = log(x[:n]) for positive normal x (vectorised; uses ``out`` as scratch)."""
    xb = x.view(np.uint64)
    ob = out.view(np.uint64)
    mant = np.uint64(0x000FFFFFFFFFFFFF)
    one = np.uint64(0x3FF0000000000000)
    for i in range(n):
        ob[i] = (xb[i] & mant) | one          # mantissa in [1, 2)
    for i in range(n):
        k = float((xb[i] >> np.uint64(52)) & np.uint64(0x7FF)) - 1023.0
        y = out[i]
        b = 1.0 if y > SQRT2 else 0.0
        y = y - 0.5 * y * b
        k = k + b
        f = y - 1.0
        hfsq = 0.5 * f * f
        s = f / (2.0 + f)
        z = s * s
        w = z * z
        t1 = w * (LG2 + w * (LG4 + w * LG6))
        t2 = z * (LG1 + w * (LG3 + w * (LG5 + w * LG7)))
        R = t2 + t1
        out[i] = k * LN2_HI - ((hfsq - (s * (hfsq + R) + k * LN2_LO)) - f)


@njit()
def exp_array(x, out, n):
    """out[:n] = exp(x[:n]); x < -708 (or -inf) gives 0 (vectorised)."""
    ob = out.view(np.int64)
    for i in range(n):
        v = x[i]
        v = -708.0 if v < -708.0 else v
        k = math.floor(v * INV_LN2 + 0.5)
        hi = v - k * LN2_HI
        lo = k * LN2_LO
        r = hi - lo
        t = r * r
        c = r - t * (P1 + t * (P2 + t * (P3 + t * (P4 + t * P5))))
        y = 1.0 - ((lo - (r * c) / (2.0 - c)) - hi)
        ob[i] = np.int64(k + 1023.0) << np.int64(52)   # 2^k
        out[i] = out[i] * y
    for i in range(n):
        out[i] = 0.0 if x[i] < -708.0 else out[i]


# ---- counter-based random numbers -----------------------------------------------------
GAMMA = np.uint64(0x9E3779B97F4A7C15)
M1 = np.uint64(0xBF58476D1CE4E5B9)
M2 = np.uint64(0x94D049BB133111EB)
TWO_PI = 2.0 * math.pi
INV_2_53 = 1.0 / 9007199254740992.0


@njit(inline="always")
def _mix(z):
    """SplitMix64's output function (Steele, Lea & Flood 2014)."""
    z = (z ^ (z >> np.uint64(30))) * M1
    z = (z ^ (z >> np.uint64(27))) * M2
    return z ^ (z >> np.uint64(31))


@njit(nogil=True)
def fill_normals(key, pos, out):
    """Standard normals into the flat array ``out`` (even length) from stream position
    ``pos``: SplitMix64 outputs x_i = mix(key + (pos + i) * gamma) turned into pairs by
    Box-Muller, (r cos t, r sin t), r = sqrt(-2 log u1), u1 in (0, 1), t = 2 pi u2."""
    n2 = out.shape[0] // 2
    u = np.empty(n2)
    lg = np.empty(n2)
    base = key + np.uint64(pos) * GAMMA
    for i in range(n2):
        zi = _mix(base + np.uint64(2 * i) * GAMMA)
        u[i] = (float(zi >> np.uint64(11)) + 0.5) * INV_2_53
    log_array(u, lg, n2)
    for i in range(n2):
        zi = _mix(base + np.uint64(2 * i + 1) * GAMMA)
        t = float(zi >> np.uint64(11)) * INV_2_53 * TWO_PI
        s, c = sincos(t)
        r = math.sqrt(-2.0 * lg[i])
        out[2 * i] = r * c
        out[2 * i + 1] = r * s


@njit(nogil=True)
def fill_uniforms(key, pos, out):
    """Uniforms in [0, 1) from stream position ``pos`` (53-bit resolution)."""
    base = key + np.uint64(pos) * GAMMA
    for i in range(out.shape[0]):
        out[i] = float(_mix(base + np.uint64(i) * GAMMA) >> np.uint64(11)) * INV_2_53


@njit(inline="always")
def uniform_at(key, pos):
    """The uniform at stream position ``pos`` (as fill_uniforms)."""
    return float(_mix(key + np.uint64(pos) * GAMMA) >> np.uint64(11)) * INV_2_53
