"""Episodic REPS ([PMA10]; the episodic form of [DNP13]); contextual REPS is ``contextual_reps.py``.

Each update re-weights the ``N`` samples by ``w_i ∝ exp(R_i / eta)``, the solution of

    max_p sum_i p_i R_i   s.t.   KL(p || uniform) <= epsilon,  sum_i p_i = 1        ([PMA10])

where the temperature ``eta`` minimises the convex dual ``g(eta)``, and fits the new Gaussian
to the weighted samples by maximum likelihood ([TH] eq. 2.14-2.15). Measured known answers and the premature convergence with few samples:
``docs/optimizers.md``.

Returns are min-max normalised to [0, 1] before the dual (bolero), so ``eta`` is reported on
that scale: the temperature on the raw returns is ``eta * (max R - min R)``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from policysearch._validation import check_int, check_positive
from policysearch.search.base import check_nonfinite_policy
from policysearch.search.gaussian import weighted_ml
from policysearch.search.lbfgsb import lbfgsb
from policysearch.search.stopping import StoppingConfig
from policysearch.search.weighted import WeightedMLSearch

_KL_RTOL = 1e-6  # dual solutions must meet KL = epsilon to this relative accuracy (tests ask 1e-5 absolute)


def unit_interval(returns: np.ndarray) -> np.ndarray | None:
    """``(R - min R) / (max R - min R)`` (bolero), or None if all returns are equal."""
    top = float(np.max(np.abs(returns)))
    if top == 0.0:
        return None
    scaled = returns / top  # first to |R| <= 1 so that max - min cannot overflow
    span = scaled.max() - scaled.min()
    return None if span == 0.0 else (scaled - scaled.min()) / span


def _shifted_log_sum(a: np.ndarray) -> tuple[float, np.ndarray, float]:
    """``(max a, a - max a, log sum exp(a - max a))`` for a vector ``a (N,)``: what ``logsumexp`` and
    ``kl_and_weights`` share."""
    top = float(a.max())
    shifted = a - top
    return top, shifted, float(np.log(np.exp(shifted).sum()))


def logsumexp(a: np.ndarray) -> float:
    """``log sum exp(a)`` for a vector, stable (scipy's is ~20x slower on small arrays)."""
    top, _, log_sum = _shifted_log_sum(a)
    return top + log_sum


def _kl_from_shifted(a: np.ndarray, log_sum: float) -> tuple[float, np.ndarray]:
    """``kl_and_weights`` from ``a - max a`` ``(N,)`` and its ``log sum exp``."""
    w = np.exp(a - log_sum)
    w /= w.sum()
    return float(max(w @ a - log_sum + np.log(a.size), 0.0)), w  # KL = sum w log(N w) >= 0


def kl_and_weights(a: np.ndarray) -> tuple[float, np.ndarray]:
    """For log-weights ``a (N,)``: ``(KL(w || uniform), w)`` with ``w = softmax(a)``."""
    # shifted first: with |a| ~ 1e8 (tiny eta) the unshifted sums lose all digits of KL
    _, a, log_sum = _shifted_log_sum(a)
    return _kl_from_shifted(a, log_sum)


def root_in_log_eta(slope: Callable[[float], float], eta_min: float, start: float = 1.0) -> float:
    """Root of the non-decreasing ``slope(eta) = g'(eta) = epsilon - KL`` (g is convex), or ``eta_min``.

    Brackets by factors of 10 from ``start`` (upwards while g' < 0, downwards while g' >= 0)
    and solves with brentq in ``log eta``, where KL is smooth and eta spans many decades.
    Returns ``eta_min`` when ``slope(eta_min) >= 0``: the bound is inactive.
    """
    if not (np.isfinite(start) and start > 0):  # a diverged warm start: from inf the bracket would never move
        start = 1.0
    t_min, step = float(np.log(eta_min)), float(np.log(10.0))
    cache: dict[float, float] = {}

    def at(t: float) -> float:  # memoised on t so that brentq sees the values the bracket saw
        if t not in cache:
            cache[t] = slope(eta_min if t == t_min else float(np.exp(t)))
        return cache[t]

    lo = hi = max(float(np.log(start)), t_min)
    if at(hi) < 0.0:
        while at(hi) < 0.0:  # g' -> epsilon > 0 as eta -> inf, so this ends
            lo, hi = hi, hi + step
    else:
        while at(lo) >= 0.0:
            if lo <= t_min:
                return eta_min
            lo, hi = max(lo - step, t_min), lo
    t = brentq(at, lo, hi, xtol=1e-14, rtol=1e-15, maxiter=500)
    return float(np.exp(min(max(t, lo), hi))) if t > t_min else eta_min


def reps_weights(returns, epsilon: float, eta_min: float = 1e-8) -> tuple[np.ndarray, float, float]:
    """Solve the episodic REPS dual ([PMA10]) for returns ``(N,)``.

    Returns ``(weights (N,), eta, kl)``: normalised weights ``w_i ∝ exp(r_i / eta)`` of the
    min-max normalised returns ``r``, the temperature on that scale, and ``KL(w || uniform)``.
    ``kl == epsilon`` (to 1e-6 relative) unless ``eta == eta_min``, where ``kl <= epsilon``.
    Equal returns give uniform weights, ``eta = inf`` and ``kl = 0``.
    """
    returns = np.asarray(returns, dtype=float)
    if returns.ndim != 1 or returns.size == 0 or not np.all(np.isfinite(returns)):
        raise ValueError(f"returns must be a non-empty finite vector (N,), got shape {returns.shape}")
    epsilon, eta_min = check_positive("epsilon", epsilon), check_positive("eta_min", eta_min)
    r = unit_interval(returns)
    if r is None:
        return np.full(returns.size, 1.0 / returns.size), float("inf"), 0.0
    shifted = r - r.max()

    log_n = np.log(r.size)

    def dual(x):  # g(eta) - max r and g'(eta) in the stable form with Z_i = exp((r_i - max r) / eta)
        eta = float(x[0])
        # the terms logsumexp and kl_and_weights compute, in their order; max(shifted / eta) is 0, so
        # their shift by the maximum would change no bit and is left out
        a = shifted / eta
        log_sum = float(np.log(np.exp(a).sum()))
        return eta * epsilon + eta * (log_sum - log_n), np.array([epsilon - _kl_from_shifted(a, log_sum)[0]])

    # L-BFGS-B (as bolero and mushroom-rl) with the analytic gradient g' = epsilon - KL(w || u); tight
    # tolerances make the fallback below rare (with scipy's defaults it was needed in ~3/4 of random cases).
    x = lbfgsb(dual, [1.0], [(eta_min, None)], ftol=1e-15, gtol=1e-12)  # minimize's L-BFGS-B, bit for bit
    eta = float(np.clip(x[0], eta_min, None))
    kl, w = kl_and_weights(shifted / eta)
    at_bound = eta <= eta_min and kl <= epsilon
    if not (at_bound or abs(kl - epsilon) <= _KL_RTOL * epsilon):
        # Fallback (a guard of ours): g is convex in eta, so g'(eta) = epsilon - KL has one root; bracket and brentq.
        eta = root_in_log_eta(lambda e: epsilon - kl_and_weights(shifted / e)[0], eta_min, start=eta)
        kl, w = kl_and_weights(shifted / eta)
    return w, eta, kl


@dataclass(frozen=True)
class REPSConfig(StoppingConfig):
    """Hyperparameters of episodic REPS."""

    epsilon: float = 1.0  # [TH] episode-based default (best 0.9); bolero 2.0, mushroom-rl LQR example 0.5
    n_samples: int = 50  # [TH]: 50 samples per iteration
    reuse_iterations: int = 0  # [TH]: no reuse (detrimental there); k > 0 pools the last k batches, no IS weights
    regularization: float = 1e-10  # relative lambda: lambda * tr(Sigma_old) / d added to diag(Sigma')
    diagonal: bool = False  # full covariance ([TH] eq. 2.14-2.15); True keeps diag(Sigma') only
    eta_min: float = 1e-8  # bolero min_eta
    nonfinite: str = "raise"  # or "penalty": NaN/inf returns replaced (see search.base)
    penalty: float | None = None  # for nonfinite="penalty"; None = worst finite return of the batch

    def __post_init__(self) -> None:
        super().__post_init__()  # the stopping-rule fields (search.stopping)
        check_positive("epsilon", self.epsilon)
        check_int("n_samples", self.n_samples, 2)
        check_int("reuse_iterations", self.reuse_iterations, 0)
        check_positive("regularization", self.regularization)
        check_positive("eta_min", self.eta_min)
        if not isinstance(self.diagonal, bool):
            raise ValueError(f"diagonal must be True or False, got {self.diagonal!r}")
        check_nonfinite_policy(self.nonfinite, self.penalty)


class REPS(WeightedMLSearch):
    """Ask/tell episodic REPS over a full-covariance Gaussian; maximises returns.

    With ``epsilon >= log N`` the bound never binds: all weight goes to the best sample and
    the covariance collapses to the regulariser, so keep ``epsilon < log(N)`` (N pooled samples).

    Args:
        mean: initial mean ``(d,)``.
        std: initial standard deviation, scalar or ``(d,)``; initial ``Sigma = diag(std^2)``.
        config: ``REPSConfig``; keyword overrides are accepted too.
    """

    Config = REPSConfig
    name = "REPS"

    def __init__(self, mean, std, config: REPSConfig | None = None, **overrides) -> None:
        super().__init__(mean, std, config, **overrides)
        self._history: list[tuple[np.ndarray, np.ndarray]] = []  # last reuse_iterations batches
        self.last_eta: float | None = None
        self.last_kl: float | None = None

    def _update(self, thetas: np.ndarray, returns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Re-weight the asked batch (plus reused batches) by the dual's weights ([PMA10]) and refit."""
        cfg = self.config
        pool_thetas = np.vstack([thetas] + [t for t, _ in self._history])
        pool_returns = np.concatenate([returns] + [r for _, r in self._history])
        weights, eta, kl = reps_weights(pool_returns, cfg.epsilon, cfg.eta_min)
        if cfg.reuse_iterations > 0:  # plain pooling, no importance weights ([TH])
            self._history = [(thetas, returns)] + self._history[: cfg.reuse_iterations - 1]
        self.last_eta, self.last_kl, self.last_weights = eta, kl, weights
        return weighted_ml(pool_thetas, weights, self._regularization(), cfg.diagonal)  # [TH] eq. 2.14-2.15

    def state_dict(self) -> dict:
        state = super().state_dict()
        state["history"] = [[t.copy(), r.copy()] for t, r in self._history]
        state.update(last_eta=self.last_eta, last_kl=self.last_kl)
        return state

    @classmethod
    def from_state_dict(cls, state: dict) -> "REPS":
        opt = super().from_state_dict(state)
        opt._history = [(np.array(t, dtype=float), np.array(r, dtype=float)) for t, r in state["history"]]
        opt.last_eta, opt.last_kl = state["last_eta"], state["last_kl"]
        return opt
