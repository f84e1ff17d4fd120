"""Estimator health: is each answer's uncertainty believable?

Every method's answer is checked the same way, from its output alone, so that a
clinician, a classifier or the hub's store can tell a trustworthy sample from one that is
not:

* **Normalised innovation squared (NIS).**  The previous sample's answer, carried one step
  by the transition (eqs. 7-8, and Q of eq. 9)::

      x- = F x_{t-1},   P- = F P_{t-1} F^T + Q,
      y  = z_t - h(x-),  S = H P- H^T + R,  H = dh/dx at x-,
      nis_t = y^T S^-1 y  over the channels used at t (m_t of them)

  predicts each observation with a covariance S.  If the answers' covariances are right,
  the sum of nis over a window of W samples is chi-square with sum m_t degrees of
  freedom; ``nis`` reports that sum divided by sum m_t (near 1 or below when the bands
  are honest; a smoother's answers, which saw the future, give less), and ``diverged``
  flags a window whose sum exceeds the chi-square ``quantile`` (0.999): the data
  disagree with the answer by more than its sigma allows, so the estimate has lost the
  limb or its band is too narrow.
* **Degenerate particle clouds.**  ``degenerate`` where a particle method's effective
  sample size is below ``degenerate_ess`` particles: its moments come from a handful of
  particles.
* **No teleporting.**  A limb's angle cannot move further in one step than its rate and
  acceleration bounds allow: ``omega_max dt + alpha_max dt^2 / 2`` (the box C of eq. 9).
  A method whose answer moves further (a mixture's weight passing from one split of
  the arm to the other, a window's new fit) is reported moving at that limit towards its
  answer, the remaining difference d added to that angle's variance (``P_kk + d^2``, so
  the band still holds the method's answer), and the sample flagged ``jump``; the report
  catches up within a few samples.  Not applied across a restart.
* **A floor on sigma.**  No answer claims to know a quantity exactly: each standard
  deviation is at least ``sd_floor`` (angle, rate, acceleration; far below what any
  method resolves, so it only ever lifts a collapsed band), and samples where the floor
  was applied are flagged ``floored``.

The window restarts with each segment (after a gap, :mod:`limbkin.health.screening`).

All of it runs in compiled code, one answer after the other: ``check_rows`` of the module
:func:`health_kernels` generates for the sensor layout, on the layout's compiled measurement
model (the EKF's and the particle kernels' h and H), with y^T S^-1 y from a Cholesky factor
of S (least squares where S is not positive definite).  :func:`assess` runs a whole
recording through it in one call and :class:`~limbkin.health.GuardedStream` one answer per
call, carrying the previous answer and the window's terms (:class:`Checker`): the same
function on the same numbers, so the stream's answers equal the batch's bit for bit.
Each window sum adds its own window's terms, oldest first (never a difference of running
sums).
"""
from __future__ import annotations

import hashlib
import importlib.util
import math
import os
import sys
import threading
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
from numba import njit
from scipy.stats import chi2

from ..estimators.particle import DEGENERATE_ESS
from ..model.limb import LimbModel

#: per-sample flag bits of :attr:`Health.flags` (and of the estimate CSV's ``flags`` column)
FLAG_BITS = {"missing": 1, "saturated": 2, "rejected": 4, "restart": 8, "degenerate": 16,
             "diverged": 32, "collapsed": 64, "floored": 128, "jump": 256}


@dataclass(frozen=True)
class HealthSettings:
    """Window and thresholds of the health checks (module doc)."""

    nis_window: int = 100
    quantile: float = 0.999
    degenerate_ess: float = DEGENERATE_ESS
    sd_floor: tuple = (1e-4, 1e-3, 1e-2)      # rad, rad/s, rad/s^2 (both segments)

    @property
    def floor_var(self) -> np.ndarray:
        f = np.asarray(self.sd_floor, float)
        return np.concatenate([f, f]) ** 2


@dataclass(frozen=True)
class Health:
    """Per-sample health (T,) of an estimate (module doc): ``nis`` (window NIS per
    channel), ``diverged``, ``degenerate``, ``floored``, ``jump``; from the screening ``restart``,
    ``saturated`` and ``rejected`` (channel counts); ``flags`` packs them with
    ``missing`` and ``collapsed`` into the bits of :data:`FLAG_BITS`."""

    nis: np.ndarray
    diverged: np.ndarray
    degenerate: np.ndarray
    floored: np.ndarray
    jump: np.ndarray
    restart: np.ndarray
    saturated: np.ndarray
    rejected: np.ndarray
    flags: np.ndarray

    def counts(self) -> dict:
        """Number of samples carrying each flag."""
        return {k: int(np.count_nonzero(self.flags & b)) for k, b in FLAG_BITS.items()}


@njit(cache=True, nogil=True)
def floor_one(c, floor_var) -> bool:
    """In place: one covariance (6, 6) with each variance at least ``floor_var`` (6,), the
    diagonal lifted and the correlations kept (:func:`floor_cov`); returns whether it was
    lifted.  The batch and the stream both floor each answer with this function."""
    low = False
    for i in range(6):
        if not c[i, i] >= floor_var[i]:          # NaN variances count as low
            low = True
    if not low:
        return False
    new = np.empty(6)
    s = np.empty(6)
    for i in range(6):
        dd = c[i, i]
        new[i] = dd if dd >= floor_var[i] else floor_var[i]
        s[i] = math.sqrt(new[i] / dd if dd > 0 else 1.0)
    for i in range(6):
        for j in range(6):
            v = new[i] if i == j else c[i, j] * s[i] * s[j]
            if not math.isfinite(v):
                v = floor_var[i] if i == j else 0.0
            c[i, j] = v
    return True


@njit(cache=True, nogil=True)
def _floor_rows(cov, floor_var, floored):
    for t in range(cov.shape[0]):
        floored[t] = floor_one(cov[t], floor_var)


def floor_cov(cov, floor_var):
    """``cov`` (T, 6, 6) with each variance at least ``floor_var`` (6,): the diagonal is
    lifted, the correlations kept; returns (cov, floored (T,) bool) (``cov`` itself where
    nothing was lifted, else a copy)."""
    cov = np.asarray(cov, float)
    floor_var = np.ascontiguousarray(floor_var, float)
    d = np.diagonal(cov, axis1=1, axis2=2)
    floored = (~(d >= floor_var)).any(axis=1)
    if not floored.any():
        return cov, floored
    out = np.array(cov, float, order="C")
    _floor_rows(out, floor_var, floored)
    return out, floored


def step_limits(model: LimbModel) -> np.ndarray:
    """(omega_max, alpha_max) of each link (4,): the largest magnitudes the box C allows."""
    lo, hi = np.abs(model.lower_bound), np.abs(model.upper_bound)
    m = np.maximum(lo, hi)
    return np.array([m[1], m[2], m[4], m[5]])


@njit(cache=True, nogil=True)
def limit_step(dt, prev, mean, cov, lim) -> bool:
    """In place: the answer ``mean`` (6,), ``cov`` (6, 6) with each angle at most
    omega_max dt + alpha_max dt^2 / 2 from the previous reported one ``prev`` (6,) (module
    doc); returns whether an angle was held back.  The batch and the stream both limit each
    answer with this function."""
    two_pi = 2.0 * np.pi
    jumped = False
    for j in range(2):
        k = 3 * j
        step = lim[2 * j] * dt + 0.5 * lim[2 * j + 1] * dt * dt
        d = mean[k] - prev[k]
        d -= two_pi * np.floor((d + np.pi) / two_pi)
        if abs(d) > step:
            new = prev[k] + (step if d > 0 else -step)
            new -= two_pi * np.floor((new + np.pi) / two_pi)
            rest = abs(d) - step
            cov[k, k] += rest * rest
            mean[k] = new
            jumped = True
    return jumped


@njit(cache=True, nogil=True)
def limit_jumps_inplace(time, mean, cov, restart, lim, jumped):
    """In place: each angle moves at most omega_max dt + alpha_max dt^2 / 2 per step from
    the previous reported one (module doc)."""
    for t in range(1, time.shape[0]):
        if restart[t]:
            continue
        if limit_step(time[t] - time[t - 1], mean[t - 1], mean[t], cov[t], lim):
            jumped[t] = True


def limit_jumps(model: LimbModel, time, mean, cov, restart):
    """(mean, cov, jump (T,) bool): the answers with no angle moving further in one step
    than the bounds allow (module doc)."""
    mean = np.array(mean, float)
    cov = np.array(cov, float)
    jumped = np.zeros(len(time), np.bool_)
    limit_jumps_inplace(np.asarray(time, float), mean, cov, np.asarray(restart, np.bool_),
                 step_limits(model), jumped)
    return mean, cov, jumped


def prediction_q(model: LimbModel) -> np.ndarray:
    """The per-step variances (6,) the NIS predicts with: Q of eq. (9), or with jump-Markov
    regimes each link's largest (its moving regime), so that a fast movement the regimes
    expect is not taken for a divergence."""
    if model.regimes is None:
        return model.Q_diag
    r = model.regimes
    return np.concatenate([r.q_table(0).max(axis=0), r.q_table(1).max(axis=0)])


#: the generated module of :func:`health_kernels`, for one sensor layout structure.  Its
#: functions call the layout's compiled measurement model (``observe`` of the module that
#: :func:`limbkin.estimators.codegen.kernels_for` generates: the EKF's and the particle
#: kernels' h and Jacobian), so they are generated per structure like those kernels.
_KERNEL_SOURCE = '''"""GENERATED by limbkin.health.monitor: the health checks for the sensor layout
structure @STRUCTURE@ on that layout's compiled measurement model (@KERNELS@.observe).
Do not edit: the cache key changes with the generator."""
import math

import numpy as np
from numba import njit

from limbkin.estimators.gaussian import sandwich
from limbkin.estimators.kernels import wrap_scalar as wrap
from limbkin.health.monitor import floor_one, limit_step
from limbkin.model.transition import transition_into
from @KERNELS@ import observe

#: par: lim (4), floor_var (6), q (6), L, g, kappa (2), then R (m)
R0 = 20


@njit(cache=True, nogil=True)
def scratch(m):
    """The work arrays of nis_term for m channels."""
    return np.zeros((4, 6, 6)), np.zeros((2, m, 6)), np.zeros((10 + 2 * m, m))


@njit(cache=True, nogil=True)
def nis_term(dt, pm, pc, z, par, dist, ws, wh, wm):
    """(nis, channels used) of one step: the previous answer pm (6,), pc (6, 6) carried over
    dt (x- = F x wrapped, P- = F P F^T + Q), y = z - h(x-), S = H P- H^T + R over the
    finite entries of y, nis = y^T S^-1 y (Cholesky of S; least squares where S is not
    positive definite; inf where S is not finite).  ws, wh, wm: scratch()."""
    m = z.shape[0]
    F = ws[0]
    Pp = ws[1]
    FP = ws[2]
    xp = ws[3, 0]
    no_k = ws[3, :, :0]
    no_r = ws[3, 1, :0]
    Hf = wh[0]
    H = wh[1]
    hv = wm[0]
    y = wm[1]
    rk = wm[2]
    v = wm[3]
    PHt = wm[4:10]
    S = wm[10:10 + m]
    C = wm[10 + m:10 + 2 * m]
    transition_into(F, dt, par[18], par[19])
    for i in range(6):
        acc = 0.0
        for k in range(6):
            acc += F[i, k] * pm[k]
        xp[i] = acc
    xp[0] = wrap(xp[0])
    xp[3] = wrap(xp[3])
    for i in range(6):
        for j in range(6):
            Pp[i, j] = pc[i, j]
    sandwich(F, Pp, FP, no_k, no_r)
    for i in range(6):
        Pp[i, i] += par[10 + i]
    observe(xp, hv, Hf, dist, par[16], par[17])
    n = 0
    for r in range(m):
        yr = z[r] - hv[r]
        if math.isfinite(yr):
            y[n] = yr
            rk[n] = par[R0 + r]
            for i in range(6):
                H[n, i] = Hf[r, i]
            n += 1
    if n == 0:
        return 0.0, 0
    for i in range(6):
        for r in range(n):
            acc = 0.0
            for k in range(6):
                acc += Pp[i, k] * H[r, k]
            PHt[i, r] = acc
    finite = True
    for r in range(n):
        for c in range(r + 1):
            acc = 0.0
            for k in range(6):
                acc += H[r, k] * PHt[k, c]
            S[r, c] = acc
            S[c, r] = acc
        S[r, r] += rk[r]
        for c in range(r + 1):
            finite = finite and math.isfinite(S[r, c])
    if not finite:
        return np.inf, n
    q = 0.0
    ok = True
    for c in range(n):                 # Cholesky S = C C^T, v = C^-1 y
        d = S[c, c]
        for k in range(c):
            d -= C[c, k] * C[c, k]
        if not d > 0.0:
            ok = False
            break
        C[c, c] = math.sqrt(d)
        for r in range(c + 1, n):
            s = S[r, c]
            for k in range(c):
                s -= C[r, k] * C[c, k]
            C[r, c] = s / C[c, c]
        s = y[c]
        for k in range(c):
            s -= C[c, k] * v[k]
        v[c] = s / C[c, c]
        q += v[c] * v[c]
    if ok:
        return q, n
    sol = np.linalg.lstsq(np.ascontiguousarray(S[:n, :n]), np.ascontiguousarray(y[:n]))[0]
    q = 0.0
    for r in range(n):
        q += y[r] * sol[r]
    return q, n


@njit(cache=True, nogil=True)
def nis_rows(time, Z, mean, cov, par, dist, nis, used):
    """nis[t], used[t]: nis_term from row t - 1 to row t, for t >= 1 (row 0 untouched)."""
    ws, wh, wm = scratch(Z.shape[1])
    for t in range(1, time.shape[0]):
        nis[t], used[t] = nis_term(time[t] - time[t - 1], mean[t - 1], cov[t - 1], Z[t], par,
                                   dist, ws, wh, wm)


@njit(cache=True, nogil=True)
def check_rows(time, Z, mean, cov, restart, par, dist, state, ring, out):
    """The health checks of consecutive answers, mean (T, 6) and cov (T, 6, 6) in place,
    carried in ``state`` and ``ring`` from call to call (any split of a recording into
    calls, a stream's one row each, gives the same numbers).  Per row t: the jump limit
    from the previous answer (limit_step), the floor (floor_one), the step's nis_term from
    the previous answer (0 at a segment's start: restart[t] or no previous answer;
    1e300 where not finite) and the window sums of the terms and of the channels used
    over the segment's last W rows.

    state (8, 6): [0] = (a previous answer 0/1, its time, ring count, ring start), [1] its
    mean, [2:8] its cov.  ring (2, W - 1): the previous W - 1 terms and channel counts,
    oldest at the ring start; each window sum adds them oldest first, then row t's (as a
    sum over the window from its start, never a difference of running sums).
    out (T, 6): jumped, floored, nis term, channels used, window nis sum, window dof."""
    T = Z.shape[0]
    W1 = ring.shape[1]
    ws, wh, wm = scratch(Z.shape[1])
    lim = par[0:4]
    fv = par[4:10]
    for t in range(T):
        mt = mean[t]
        ct = cov[t]
        first = restart[t] or state[0, 0] == 0.0
        jumped = False
        if not first:
            jumped = limit_step(time[t] - state[0, 1], state[1], mt, ct, lim)
        floored = floor_one(ct, fv)
        term = 0.0
        used = 0
        if first:
            state[0, 2] = 0.0
            state[0, 3] = 0.0
        else:
            term, used = nis_term(time[t] - state[0, 1], state[1], state[2:8], Z[t], par, dist,
                                  ws, wh, wm)
            if not math.isfinite(term):
                term = 1e300
        cnt = int(state[0, 2])
        pos = int(state[0, 3])
        s = 0.0
        d = 0.0
        for k in range(cnt):
            i = pos + k
            i = i - W1 if i >= W1 else i
            s += ring[0, i]
            d += ring[1, i]
        s += term
        d += used
        if W1 > 0:
            if cnt < W1:
                i = pos + cnt
                i = i - W1 if i >= W1 else i
                cnt += 1
            else:
                i = pos
                pos = pos + 1 if pos + 1 < W1 else 0
            ring[0, i] = term
            ring[1, i] = used
        state[0, 0] = 1.0
        state[0, 1] = time[t]
        state[0, 2] = cnt
        state[0, 3] = pos
        for i in range(6):
            state[1, i] = mt[i]
            for j in range(6):
                state[2 + i, j] = ct[i, j]
        out[t, 0] = 1.0 if jumped else 0.0
        out[t, 1] = 1.0 if floored else 0.0
        out[t, 2] = term
        out[t, 3] = used
        out[t, 4] = s
        out[t, 5] = d
'''

_lock = threading.Lock()
_kernels: dict = {}


def health_kernels(structure):
    """The generated module (``check_rows``, ``nis_rows``, ``nis_term``) of a layout
    structure: written under :func:`limbkin.estimators.codegen.cache_dir` next to the
    layout's estimator kernels, named by a hash of its text (which names those kernels'
    module, itself named by a hash of their sources) and of this module's source, and
    imported once per process; numba caches its machine code next to it."""
    structure = tuple((int(k), int(s)) for k, s in structure)
    mod = _kernels.get(structure)
    if mod is not None:
        return mod
    from ..estimators import codegen

    with _lock:
        mod = _kernels.get(structure)
        if mod is not None:
            return mod
        est = codegen.kernels_for(structure)
        text = _KERNEL_SOURCE.replace("@KERNELS@", est.__name__).replace("@STRUCTURE@", str(structure))
        key = hashlib.sha256(text.encode() + Path(__file__).resolve().read_bytes()).hexdigest()[:16]
        name = f"limbkin_health_{key}"
        try:
            folder = codegen.cache_dir()
            folder.mkdir(parents=True, exist_ok=True)
            path = folder / f"{name}.py"
            if not path.exists() or path.read_text() != text:
                tmp = path.with_suffix(f".{os.getpid()}.tmp")
                tmp.write_text(text)
                os.replace(tmp, path)
        except OSError:  # read-only cache folder: a private temporary one (compiles every run)
            import tempfile

            path = Path(tempfile.mkdtemp(prefix="limbkin-health-")) / f"{name}.py"
            path.write_text(text)
        spec = importlib.util.spec_from_file_location(name, path)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod
        spec.loader.exec_module(mod)
        _kernels[structure] = mod
        return mod


def health_params(model: LimbModel, settings: HealthSettings) -> np.ndarray:
    """The numbers of the model and the settings that the compiled checks take, packed as
    the generated module's ``par``: the jump limits (4), the floor (6), the prediction's
    variances (6), L, g, kappa (2), then R (m)."""
    return np.concatenate([step_limits(model), settings.floor_var, prediction_q(model),
                           [model.upper_length, model.gravity, model.kappa[0], model.kappa[1]],
                           model.R_diag]).astype(float)


def step_nis(model: LimbModel, time, Z, mean, cov):
    """(nis_t, m_t) for t >= 1 of one segment (module doc); index 0 gets (0, 0).  A step
    whose S is not finite gets inf."""
    time = np.ascontiguousarray(time, float)
    T = len(time)
    nis = np.zeros(T)
    used = np.zeros(T, np.int64)
    health_kernels(model.structure).nis_rows(
        time, np.ascontiguousarray(Z, float), np.ascontiguousarray(mean, float),
        np.ascontiguousarray(cov, float), health_params(model, HealthSettings()),
        np.ascontiguousarray(model.sensor_table()[2], float), nis, used)
    return nis, used


@lru_cache(maxsize=4096)
def chi2_limit(quantile: float, dof: float) -> float:
    """The chi-square ``quantile`` with ``dof`` degrees of freedom (a window's channel count:
    few distinct values, so each is computed once for the batch and the stream alike)."""
    return float(chi2.ppf(quantile, dof))


class Checker:
    """The compiled health checks of one model and settings, with the state they carry from
    answer to answer (the previous answer, the window's last ``nis_window - 1`` terms).
    :meth:`rows` runs consecutive rows through ``check_rows`` of :func:`health_kernels`:
    :func:`assess` a whole recording in one call, :class:`~limbkin.health.GuardedStream`
    one answer per call, with the same numbers bit for bit."""

    def __init__(self, model: LimbModel, settings: HealthSettings):
        self.structure = model.structure
        self.par = health_params(model, settings)
        self.dist = np.ascontiguousarray(model.sensor_table()[2], float)
        self.state = np.zeros((8, 6))
        self.ring = np.zeros((2, max(int(settings.nis_window) - 1, 0)))
        self._run = None

    def __getstate__(self):
        return {**self.__dict__, "_run": None}     # the compiled function is looked up again

    def rows(self, time, Z, mean, cov, restart, out):
        """``check_rows`` on time (T,), Z (T, m), mean (T, 6) and cov (T, 6, 6) in place,
        restart (T,) bool, out (T, 6) (all C-contiguous): per row jumped, floored, nis
        term, channels used, window nis sum, window dof."""
        run = self._run
        if run is None:
            run = self._run = health_kernels(self.structure).check_rows
        run(time, Z, mean, cov, restart, self.par, self.dist, self.state, self.ring, out)


def assess(model: LimbModel, time, Z, result, restart, saturated, rejected,
           settings: HealthSettings | None = None):
    """Limit the answers' jumps, floor their covariances and compute their :class:`Health`
    (module doc).

    ``Z``: the observations the method was given (unused channels NaN); ``restart``,
    ``saturated``, ``rejected``: the screening's (T,) rows.  Returns (mean, cov, Health)."""
    s = settings or HealthSettings()
    time = np.ascontiguousarray(time, float)
    T = len(time)
    mean = np.array(result.mean, float, order="C")
    cov = np.array(result.cov, float, order="C")
    restart = np.ascontiguousarray(restart, np.bool_)
    out = np.zeros((T, 6))
    Checker(model, s).rows(time, np.ascontiguousarray(Z, float), mean, cov, restart, out)
    jumped, floored = out[:, 0] != 0, out[:, 1] != 0
    nis_sum, dof = out[:, 4], out[:, 5]
    with np.errstate(invalid="ignore", divide="ignore"):
        nis = np.where(dof > 0, nis_sum / np.maximum(dof, 1), np.nan)
        uniq, inv = np.unique(np.maximum(dof, 1), return_inverse=True)
        limit = np.where(dof > 0, np.array([chi2_limit(s.quantile, float(d)) for d in uniq])[inv], np.inf)
    diverged = (dof > 0) & (nis_sum > limit)
    ess = np.asarray(result.ess, float)
    degenerate = np.isfinite(ess) & (ess < s.degenerate_ess)
    flags = np.zeros(T, np.int64)
    for name, on in (("missing", np.asarray(result.n_missing) > 0), ("saturated", saturated > 0),
                     ("rejected", rejected > 0), ("restart", restart), ("degenerate", degenerate),
                     ("diverged", diverged), ("collapsed", np.asarray(result.collapsed, bool)),
                     ("floored", floored), ("jump", jumped)):
        flags |= np.where(on, FLAG_BITS[name], 0)
    return mean, cov, Health(nis, diverged, degenerate, floored, jumped, restart,
                             np.asarray(saturated), np.asarray(rejected), flags)
