"""Jump-Markov transition noise: human movement alternates between holding still and moving.

The paper's transition (6)-(8) draws v_t ~ N(0, Q) with one Q for all time.  Human arm
motion is intermittent: a limb holds a posture (its angular acceleration barely changes),
then moves (the acceleration changes by several rad/s^2 per sample).  One Gaussian cannot
be both: the paper's Q (loose) lets the I2A upper-arm/elbow split drift during holds, a Q
fitted by maximum likelihood (tight, :func:`limbkin.model.fit_transition_q`) cannot follow
a fast movement.  Here each link i carries a discrete regime r^i_t in {0 .. K_i - 1}, a
Markov chain with switching matrix S^i (S^i[a, b] = P(r_t = b | r_{t-1} = a)), and

    v^i_t | r^i_t = k  ~  N(0, diag(q^i_k)),   q^i_k = (var phi, var omega, var alpha) per step

(a switching linear dynamical system, as in manoeuvring-target tracking).  Particle filters
carry the regimes as part of each particle; Kalman filters (and the particle filters'
initial prior) use the moment-matched Q = sum_k pi^i_k q^i_k, with pi^i the stationary
distribution of S^i.

``HUMAN`` is a 3-regime model (hold, slow, moving) fitted by :func:`limbkin.model.fit_regimes`
to simulated protocol, reaching and sinusoidal motion (seeds 1000-1011, 50 s at 50 Hz; the
evaluation seeds are 0-9); see the README for how it was measured and when to refit it.
It carries sd factors for the RBPF methods and the MAP and fixed-lag smoothers
(:attr:`Regimes.sd_scale`), fitted on seeds 1000-1003 (the fixed-lag smoother's on 1000-1011,
the regimes' own training seeds) by :mod:`limbkin.experiments.sd_calibration`.
``HUMAN_REVERTING`` is the same noise on the velocity-reverting transition (kappa = 10 / s^2,
:func:`~limbkin.model.transition.link_transition`), with sd factors of its own.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from ..errors import InputError
from .transition import check_kappa

LINKS = ("upper", "forearm")


@njit(cache=True)
def _forward_backward(L, S, p0, post):
    """Posterior marginals of a Markov chain (switching S, r_0 ~ p0) given per-step
    likelihoods L (T, K), into ``post`` (T, K): the normalised forward a_t and backward
    b_t recursions of :meth:`Regimes.posteriors` (compiled loops: 0.5 ms for both links
    of a 1500-step window, 24 ms as NumPy row operations)."""
    T, K = L.shape
    a = np.empty((T, K))
    p = p0.copy()
    q = np.empty(K)
    for t in range(T):
        if t:
            for k in range(K):
                acc = 0.0
                for j in range(K):
                    acc += p[j] * S[j, k]
                q[k] = acc
        else:
            q[:] = p
        tot = 0.0
        for k in range(K):
            q[k] *= L[t, k]
            tot += q[k]
        for k in range(K):
            p[k] = q[k] / tot
            a[t, k] = p[k]
    b = np.ones(K)
    c = np.empty(K)
    for t in range(T - 1, -1, -1):
        tot = 0.0
        for k in range(K):
            post[t, k] = a[t, k] * b[k]
            tot += post[t, k]
        for k in range(K):
            post[t, k] /= tot
        tot = 0.0
        for j in range(K):
            acc = 0.0
            for k in range(K):
                acc += S[j, k] * L[t, k] * b[k]
            c[j] = acc
            tot += acc
        for j in range(K):
            b[j] = c[j] / tot


#: estimators whose reported sd a regime model may carry a calibration for
SD_SCALE_METHODS = ("rbpf", "rbpf-smoother", "map-smoother", "lag-smoother", "refit-filter",
                    "refit-rbpf", "refit-pool")


@dataclass(frozen=True)
class Regimes:
    """Per link (upper arm, forearm): variances ``q[i]`` (K_i x 3) and switching ``switch[i]``
    (K_i x K_i, rows summing to 1).

    ``kappa``: the velocity reversion (upper arm, forearm; 1/s^2) of the transition this
    noise goes with (:func:`~limbkin.model.transition.link_transition`; 0: constant
    acceleration); :func:`~limbkin.model.with_regimes` puts it on the model.

    ``sd_scale``: optional ((method, (6 factors)), ...) for methods of ``SD_SCALE_METHODS``:
    the factors on the standard deviations that method reports with this motion model,
    fitted by :func:`limbkin.metrics.fit_sd_scale` on training runs (the covariance is
    scaled as diag(s) P diag(s), correlations kept).  A fitted Gaussian-mixture motion model
    is an approximation of real movement, and the estimators' sds inherit its error; the
    factors correct that on average over the motion they were fitted to.
    """

    q: tuple
    switch: tuple
    name: str = "custom"
    sd_scale: tuple = ()
    kappa: tuple = (0.0, 0.0)

    def __post_init__(self):
        q = tuple(tuple(tuple(float(v) for v in row) for row in link) for link in self.q)
        s = tuple(tuple(tuple(float(v) for v in row) for row in link) for link in self.switch)
        object.__setattr__(self, "q", q)
        object.__setattr__(self, "switch", s)
        if len(q) != 2 or len(s) != 2:
            raise InputError("regimes: expected tables for the two links (upper, forearm)")
        for i, link in enumerate(LINKS):
            k = len(q[i])
            if k < 1 or any(len(r) != 3 for r in q[i]):
                raise InputError(f"regimes: q_{link}: expected K rows of 3 variances (phi, omega, alpha)")
            if any(not (v > 0 and np.isfinite(v)) for r in q[i] for v in r):
                raise InputError(f"regimes: q_{link}: variances must be positive")
            if len(s[i]) != k or any(len(r) != k for r in s[i]):
                raise InputError(f"regimes: switch_{link}: expected a {k} x {k} matrix (K = {k} regimes)")
            for a, r in enumerate(s[i]):
                if any(not (0.0 <= v <= 1.0) for v in r) or abs(sum(r) - 1.0) > 1e-6:
                    raise InputError(f"regimes: switch_{link}: row {a}: expected probabilities "
                                     f"summing to 1, got {list(r)}")
        sc = tuple((str(meth), tuple(float(v) for v in f)) for meth, f in self.sd_scale)
        for meth, f in sc:
            if meth not in SD_SCALE_METHODS:
                raise InputError(f"regimes: sd_scale: unknown method {meth!r} (expected one of "
                                 f"{', '.join(SD_SCALE_METHODS)})")
            if len(f) != 6 or any(not (v > 0 and np.isfinite(v)) for v in f):
                raise InputError(f"regimes: sd_scale_{meth.replace('-', '_')}: expected 6 positive factors")
        object.__setattr__(self, "sd_scale", sc)
        object.__setattr__(self, "kappa", check_kappa(self.kappa, "regimes: kappa"))
        # rows as given to 1e-6 (printed tables); used exactly normalised
        s = tuple(tuple(tuple(v / sum(r) for v in r) for r in link) for link in s)
        object.__setattr__(self, "switch", s)

    def with_sd_scale(self, method: str, factors) -> "Regimes":
        """A copy carrying ``factors`` (6,) as ``method``'s sd calibration (replacing any)."""
        from dataclasses import replace

        keep = tuple((m, f) for m, f in self.sd_scale if m != method)
        return replace(self, sd_scale=keep + ((method, tuple(float(v) for v in factors)),))

    def sd_scale_for(self, method: str):
        """The sd factors (6,) calibrated for ``method``, or None."""
        for meth, f in self.sd_scale:
            if meth == method:
                return np.array(f, float)
        return None

    @property
    def sizes(self) -> tuple[int, int]:
        return len(self.q[0]), len(self.q[1])

    def q_table(self, link: int) -> np.ndarray:
        return np.array(self.q[link], float)

    def switch_matrix(self, link: int) -> np.ndarray:
        return np.array(self.switch[link], float)

    def stationary(self, link: int) -> np.ndarray:
        """Stationary distribution pi of the link's switching chain (left eigenvector)."""
        S = self.switch_matrix(link)
        w, v = np.linalg.eig(S.T)
        p = np.real(v[:, np.argmin(np.abs(w - 1.0))])
        p = np.abs(p) / np.abs(p).sum()
        return p

    def mixture_q(self) -> tuple[float, ...]:
        """Moment-matched per-step variances (6,): sum_k pi_k q_k per link."""
        return tuple(float(v) for i in range(2) for v in self.stationary(i) @ self.q_table(i))

    def posteriors(self, X) -> tuple[np.ndarray, np.ndarray]:
        """Per link, P(r_t = k | trajectory X (T, 6)): the regime chain's forward-backward
        pass with the angular-acceleration increments of X as its observations.

        For link i, d_t = alpha_t - alpha_{t-1} ~ N(0, q^i_k[alpha]) given r_t = k (the
        constant-acceleration transition (6)-(8) keeps alpha but for the noise), r_t a
        Markov chain with switching S^i started from its stationary pi^i (d_0 = 0):

            a_t(k) prop. to N(d_t; 0, q_k) sum_j a_{t-1}(j) S[j, k],
            b_t(j) prop. to sum_k S[j, k] N(d_{t+1}; 0, q_k) b_{t+1}(k),
            P(r_t = k | X) prop. to a_t(k) b_t(k).

        Only the accelerations' increments: a MAP trajectory's angle and rate residuals are
        shrunk to almost nothing by their tiny variances (1e-13 rad^2 per step while holding)
        and would say "hold" whatever the limb did.  A step whose d_t is not finite (a
        reference with gaps) carries no evidence: its likelihood is 1 for every regime.
        Returns two arrays (T, K_i).

        The E step uses the point increments d_t^2, not E[d_t^2] = d_t^2 + Var(d_t) under
        the state's posterior: measured with the variance added (from the smoother's lag-one
        cross-covariances), the refinement's gain on arm motion was mostly lost
        (``lag-smoother --lag 0`` phi1 0.079 / 0.075 on reaching / sinusoidal evaluation
        seeds, against 0.072 / 0.072 with d_t^2 and 0.082 / 0.076 without the refinement),
        while on the RepoIMU pendulum it removed the refinement's loss there (IA,
        ``map-smoother`` with the posture prior, three trials: within 0.0005 of no refinement
        on phi1, where d_t^2 lost 0.006-0.013; README).
        """
        X = np.asarray(X, float)
        out = []
        for i in range(2):
            qa = self.q_table(i)[:, 2]
            S, p = self.switch_matrix(i), self.stationary(i)
            d = np.diff(X[:, 3 * i + 2], prepend=X[0, 3 * i + 2])
            ll = -0.5 * d[:, None] ** 2 / qa - 0.5 * np.log(qa)
            ll[~np.isfinite(d)] = 0.0            # a step with a missing state: no evidence
            L = np.exp(ll - ll.max(axis=1, keepdims=True))       # rows scaled to max 1
            post = np.empty_like(L)
            _forward_backward(L, S, p, post)
            out.append(post)
        return out[0], out[1]

    def posterior_q(self, X) -> np.ndarray:
        """Per-step variances (T, 6) of a trajectory X: for each step the regimes' variances
        weighted by their posterior (:meth:`posteriors`), sum_k P(r_t = k | X) q_k per link --
        the step's own moment-matched Q where :meth:`mixture_q` uses the chain's stationary
        weights for every step.  Row t is the step t-1 -> t (row 0 is not used)."""
        pu, pf = self.posteriors(X)
        return np.concatenate([pu @ self.q_table(0), pf @ self.q_table(1)], axis=1)

    def as_toml(self) -> str:
        def mat(m):
            return "[" + ", ".join("[" + ", ".join(f"{v:.8g}" for v in r) + "]" for r in m) + "]"
        return "\n".join(["[transition.regimes]"] +
                         [f"q_{link} = {mat(self.q[i])}" for i, link in enumerate(LINKS)] +
                         [f"switch_{link} = {mat(self.switch[i])}" for i, link in enumerate(LINKS)] +
                         ([f"kappa = [{self.kappa[0]:.8g}, {self.kappa[1]:.8g}]"] if any(self.kappa) else []) +
                         [f"sd_scale_{meth.replace('-', '_')} = [" + ", ".join(f"{v:.6g}" for v in f) + "]"
                          for meth, f in self.sd_scale])


#: Fitted by limbkin.model.fit_regimes(k=3) on simulated protocol, reaching and sinusoidal
#: motion, seeds 1000-1011, 50 s at 50 Hz (tests/test_regimes.py re-fits and compares).
#: Regimes per link: 0 hold, 1 slow, 2 moving.
HUMAN = Regimes(
    q=(((6.9212868e-14, 5.389102e-09, 5.2659183e-05),
        (6.4237311e-12, 7.3393072e-06, 0.073277811),
        (1.3724554e-08, 0.0003184086, 3.0528497)),
       ((1.9488835e-13, 9.5926301e-09, 9.380017e-05),
        (1.6428072e-11, 1.0169177e-05, 0.10137945),
        (9.5458332e-08, 0.0015922289, 14.962903))),
    switch=(((0.92840154, 0.068891987, 0.0027064709),
             (0.031786779, 0.93127336, 0.036939862),
             (0.0048516663, 0.15628728, 0.83886105)),
            ((0.92113527, 0.077672218, 0.001192511),
             (0.037869753, 0.92570725, 0.036422999),
             (0.0033012985, 0.13527988, 0.86141882))),
    name="human",
    # sd factors (phi1, omega1, alpha1, phi2, omega2, alpha2): fitted by
    # limbkin.experiments.sd_calibration.fit_human_sd_scale (training seeds 1000-1003,
    # lag-smoother and the refit methods 1000-1011; map-smoother, lag-smoother and the
    # refit methods on reaching and sinusoidal motion only, see there)
    sd_scale=(("rbpf", (1.87242, 1.75634, 1.64531, 1.84472, 1.65194, 1.5231)),
              ("rbpf-smoother", (2.33013, 2.40488, 1.96797, 2.4797, 2.27714, 1.8005)),
              ("map-smoother", (1.26562, 1.482319, 1.002447, 1.270257, 1.360606, 0.974448)),
              ("lag-smoother", (1.325266, 1.516382, 1.016919, 1.328305, 1.398817, 0.99121)),
              ("refit-filter", (1.354232, 1.342974, 1.081331, 1.328469, 1.199171, 1.074372)),
              ("refit-rbpf", (1.618758, 1.577145, 1.533303, 1.614351, 1.593769, 1.533973)),
              ("refit-pool", (1.278749, 1.265807, 1.006449, 1.271816, 1.182675, 0.994049))))

#: ``HUMAN``'s regimes with velocity reversion kappa = 10 / s^2 on both links
#: (:func:`~limbkin.model.transition.link_transition`): the variances and switching are HUMAN's
#: (fitted under constant acceleration); kappa was chosen on training seeds 1000-1007 of
#: sinusoidal motion among 0 / 4 / 10 / 25 (refit-filter phi1 0.044 / 0.039 / 0.032 / 0.046)
#: and checked on reaching (0.084 -> 0.068); README, "Velocity reversion".  Its sd factors
#: were fitted as HUMAN's (:mod:`limbkin.experiments.sd_calibration`), for the methods listed.
HUMAN_REVERTING = Regimes(
    q=HUMAN.q, switch=HUMAN.switch, name="human-reverting", kappa=(10.0, 10.0),
    sd_scale=(("rbpf", (2.803368, 2.262722, 1.914551, 2.902168, 2.086498, 1.725212)),
              ("rbpf-smoother", (3.190913, 2.925331, 2.018417, 2.932131, 2.695715, 1.872776)),
              ("map-smoother", (1.111343, 1.108826, 0.917277, 1.117479, 1.063088, 0.874661)),
              ("lag-smoother", (1.162941, 1.144107, 0.920159, 1.164276, 1.097692, 0.882665)),
              ("refit-filter", (1.213785, 1.117834, 0.996713, 1.212166, 1.052, 0.998665)),
              ("refit-rbpf", (1.657017, 1.730644, 1.564084, 1.677857, 1.704048, 1.506632)),
              ("refit-pool", (1.136273, 1.059576, 0.921834, 1.132383, 0.997798, 0.905455))))

#: Built-in regime models by name (``[transition] regimes = "human"``, ``--transition human``).
BUILTIN = {"human": HUMAN, "human-reverting": HUMAN_REVERTING}


def from_dict(d: dict, where: str) -> Regimes:
    keys = {f"{p}_{link}" for p in ("q", "switch") for link in LINKS}
    optional = {f"sd_scale_{meth.replace('-', '_')}": meth for meth in SD_SCALE_METHODS}
    extra = set(d) - keys - set(optional) - {"kappa"}
    if extra:
        raise InputError(f"{where}: unknown key '{sorted(extra)[0]}' (expected "
                         f"{', '.join(sorted(keys | set(optional) | {'kappa'}))})")
    missing = keys - set(d)
    if missing:
        raise InputError(f"{where}: missing key '{sorted(missing)[0]}'")
    try:
        return Regimes(q=(d["q_upper"], d["q_forearm"]), switch=(d["switch_upper"], d["switch_forearm"]),
                       name=where, sd_scale=tuple((meth, d[k]) for k, meth in optional.items() if k in d),
                       kappa=d.get("kappa", (0.0, 0.0)))
    except (TypeError, ValueError) as e:
        raise InputError(f"{where}: expected arrays of numbers ({e})") from None
    except InputError as e:
        raise InputError(f"{where}: {e}") from None
