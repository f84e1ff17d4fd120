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
to simulated protocol, reaching and sinusoidal training motion, never the evaluation runs.
``HUMAN_REVERTING`` is the same noise on the velocity-reverting transition (kappa = 10 / s^2,
:func:`~limbkin.model.transition.link_transition`).  ``human-adl`` (and its reverting form)
is the same 3-regime model fitted on real human arm motion, kept as data in
``human_adl.toml`` (written by ``experiments/human_adl.py``, loaded into :data:`BUILTIN`).  The estimators' fitted sd factors for
these models are data kept apart from them (:mod:`limbkin.calibration.sd_factors`).

See docs/methods.md ("`human`: hold / slow / moving regimes") for how the estimators use them
and when to refit them.
"""
from __future__ import annotations

import tomllib
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from numba import njit

from ..errors import InputError
from .transition import check_kappa

LINKS = ("upper", "forearm")


@njit(cache=True)
def _forward_backward(L, S, p0, post):
    """Posterior marginals of a Markov chain (switching S, r_0 ~ p0) given per-step
    likelihoods L (T, K), into ``post`` (T, K): the normalised forward a_t and backward
    b_t recursions of :meth:`Regimes.posteriors`, written as compiled loops rather than
    NumPy row operations per step."""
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


@dataclass(frozen=True)
class Regimes:
    """Per link (upper arm, forearm): variances ``q[i]`` (K_i x 3) and switching ``switch[i]``
    (K_i x K_i, rows summing to 1).

    ``kappa``: the velocity reversion (upper arm, forearm; 1/s^2) of the transition this
    noise goes with (:func:`~limbkin.model.transition.link_transition`; 0: constant
    acceleration); :func:`~limbkin.model.with_regimes` puts it on the model.

    ``name``: the key of the estimators' sd factors for this noise
    (:mod:`limbkin.calibration.sd_factors`).
    """

    q: tuple
    switch: tuple
    name: str = "custom"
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
        object.__setattr__(self, "kappa", check_kappa(self.kappa, "regimes: kappa"))
        # rows as given to 1e-6 (printed tables); used exactly normalised
        s = tuple(tuple(tuple(v / sum(r) for v in r) for r in link) for link in s)
        object.__setattr__(self, "switch", s)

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
        shrunk to almost nothing by their tiny variances while holding and would say "hold"
        whatever the limb did.  A step whose d_t is not finite (a reference with gaps)
        carries no evidence: its likelihood is 1 for every regime.
        Returns two arrays (T, K_i).

        The E step uses the point increments d_t^2, not E[d_t^2] = d_t^2 + Var(d_t) under
        the state's posterior: the point increments' pull towards the tight regimes is what
        pays where an arm holds still.

        Evidence: docs/negative-results.md ("The regime refinement").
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
                         ([f"kappa = [{self.kappa[0]:.8g}, {self.kappa[1]:.8g}]"] if any(self.kappa) else []))


#: Fitted by limbkin.model.fit_regimes(k=3) on simulated protocol, reaching and sinusoidal
#: training motion (tests/test_regimes.py re-fits and compares).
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
    name="human")

#: ``HUMAN``'s regimes with velocity reversion kappa = 10 / s^2 on both links
#: (:func:`~limbkin.model.transition.link_transition`): the variances and switching are HUMAN's
#: (fitted under constant acceleration); kappa was chosen on training runs, see
#: docs/negative-results.md ("Velocity reversion: the rate κ, and where to use it").
HUMAN_REVERTING = Regimes(q=HUMAN.q, switch=HUMAN.switch, name="human-reverting", kappa=(10.0, 10.0))



def from_dict(d: dict, where: str) -> Regimes:
    keys = {f"{p}_{link}" for p in ("q", "switch") for link in LINKS}
    extra = set(d) - keys - {"kappa"}
    moved = sorted(k for k in extra if k.startswith("sd_scale_"))
    if moved:
        raise InputError(f"{where}: '{moved[0]}': sd factors are not part of the motion model any "
                         f"more; pass them to the estimator (the sd_factors option)")
    if extra:
        raise InputError(f"{where}: unknown key '{sorted(extra)[0]}' (expected "
                         f"{', '.join(sorted(keys | {'kappa'}))})")
    missing = keys - set(d)
    if missing:
        raise InputError(f"{where}: missing key '{sorted(missing)[0]}'")
    try:
        return Regimes(q=(d["q_upper"], d["q_forearm"]), switch=(d["switch_upper"], d["switch_forearm"]),
                       name=where, kappa=d.get("kappa", (0.0, 0.0)))
    except (TypeError, ValueError) as e:
        raise InputError(f"{where}: expected arrays of numbers ({e})") from None
    except InputError as e:
        raise InputError(f"{where}: {e}") from None


#: Where the ``human-adl`` regimes are kept: written by ``experiments/human_adl.py``.
HUMAN_ADL_PATH = Path(__file__).with_name("human_adl.toml")


def _load(path: Path, name: str) -> Regimes:
    """The regime model in the ``[transition.regimes]`` table of ``path``, named ``name``."""
    doc = tomllib.loads(path.read_text())
    return replace(from_dict(doc["transition"]["regimes"], f"{path}: transition.regimes"), name=name)


def _builtin() -> dict:
    adl = _load(HUMAN_ADL_PATH, "human-adl")
    adl_rev = Regimes(q=adl.q, switch=adl.switch, name="human-adl-reverting", kappa=HUMAN_REVERTING.kappa)
    return {"human": HUMAN, "human-reverting": HUMAN_REVERTING, "human-adl": adl,
            "human-adl-reverting": adl_rev}


#: Built-in regime models by name (``[transition] regimes = "human"``, ``--transition human``).
#: ``human-adl``: fitted by :func:`limbkin.model.fit_regimes` on real human arm motion (the
#: 11 subjects of the UE-ADL recordings) and limbkin's protocol, reaching and sinusoidal
#: motion, the training cases of the generalisation protocol
#: (:mod:`limbkin.evaluation.protocol`, its fold without ``strokes``); ``human-adl-reverting``
#: is the same noise with HUMAN_REVERTING's velocity reversion.
BUILTIN = _builtin()
