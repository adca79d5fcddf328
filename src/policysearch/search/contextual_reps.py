"""Contextual REPS ([DNP13]; bolero ``creps.py``): episodic REPS (``reps.py``) with a
context-dependent baseline ``v^T phi(s)`` in the dual and a linear-Gaussian upper-level policy
``theta ~ N(W^T phi_pi(s), Sigma)`` fitted by weighted ridge regression."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from policysearch._validation import as_batch, check_int, check_positive
from policysearch.search.base import (
    check_finite_state,
    check_nonfinite_policy,
    checked_tell,
    resolve_config,
    restore_progress,
    saved_state,
)
from policysearch.search.gaussian import FullGaussian, weighted_ml
from policysearch.search.reps import kl_and_weights, logsumexp, root_in_log_eta, unit_interval


FEATURES = ("constant", "linear", "quadratic")


def context_features(name: str, contexts: np.ndarray) -> np.ndarray:
    """Named features of contexts ``(N, n)``: ``[1]``, ``[1, s]`` or ``[1, s, s_j s_k (j <= k)]``, ``(N, m)``."""
    ones = np.ones((contexts.shape[0], 1))
    if name == "constant":
        return ones
    if name == "linear":
        return np.hstack([ones, contexts])
    rows, cols = np.triu_indices(contexts.shape[1])
    return np.hstack([ones, contexts, contexts[:, rows] * contexts[:, cols]])


def _fit_baseline(r: np.ndarray, psi: np.ndarray, eta: float, v: np.ndarray, tol: float = 1e-10) -> np.ndarray:
    """``argmin_v eta log sum_i exp((r_i - psi_i^T v) / eta)`` by damped Newton (convex; at most 100 steps)."""
    def value(x):
        return eta * logsumexp((r - psi @ x) / eta)

    for _ in range(100 if psi.shape[1] else 0):
        a = (r - psi @ v) / eta
        p = np.exp(a - logsumexp(a))
        grad = -psi.T @ p  # dg/dv = phi_hat - sum_i p_i phi_i ([DNP13]), centred features
        if np.linalg.norm(grad) <= tol:
            break
        hess = ((psi.T * p) @ psi - np.outer(grad, grad)) / eta
        lam, vecs = np.linalg.eigh(hess)
        lam = np.maximum(lam, 0.0) + np.linalg.norm(grad)  # regularised Newton: hess is singular if p is one-hot
        lam = np.maximum(lam, 1e-12 * lam.max())
        step = -vecs @ ((vecs.T @ grad) / lam)
        step *= min(1.0, 1.0 / np.linalg.norm(step))  # baselines live on the [0, 1] scale of r
        t, current, slope = 1.0, value(v), float(grad @ step)
        while t > 1e-12 and value(v + t * step) > current + 1e-4 * t * slope:  # Armijo backtracking
            t *= 0.5
        if t <= 1e-12:
            break
        v = v + t * step
    return v


def contextual_reps_weights(returns, features, epsilon: float, eta_min: float = 1e-8):
    """Solve the contextual REPS dual ``g(eta, v)`` ([DNP13]) for returns ``(N,)`` and features ``(N, m)``.

    ``g`` is jointly convex, so ``G(eta) = min_v g(eta, v)`` is convex with
    ``G'(eta) = epsilon - KL(w || uniform)`` at the inner optimum: a root search on ``eta``
    around an inner regularised-Newton solve for ``v`` is robust where a joint L-BFGS-B
    (bolero) can stop early. Returns ``(weights (N,), eta, kl, baseline (N,))`` with ``baseline``
    ``= v^T phi(s_i)`` on the normalised returns, its free constant fixed so ``r_i <= baseline_i``.
    """
    returns = np.asarray(returns, dtype=float)
    if returns.ndim != 1 or returns.size == 0 or not np.all(np.isfinite(returns)):
        raise ValueError(f"returns must be a non-empty finite vector (N,), got shape {returns.shape}")
    features = as_batch("features", features, (np.shape(features)[-1],), allow_single=False)
    if features.shape[0] != returns.size:
        raise ValueError(f"features must have one row per return, got {features.shape[0]} rows for {returns.size}")
    epsilon, eta_min = check_positive("epsilon", epsilon), check_positive("eta_min", eta_min)
    n = returns.size
    r = unit_interval(returns)
    if r is None:
        return np.full(n, 1.0 / n), float("inf"), 0.0, np.zeros(n)
    # v^T phi_hat - v^T phi_i = -v^T psi_i with centred psi: the constant feature drops out exactly.
    psi = features - features.mean(axis=0)
    # Whiten (SVD): the baseline spans the same functions, collinear features (N small) drop out
    # and the inner Newton problem is well-scaled at uniform weights.
    u, sing, _ = np.linalg.svd(psi, full_matrices=False)
    psi = u[:, sing > 1e-8 * max(sing.max(initial=0.0), np.finfo(float).tiny)] * np.sqrt(n)
    fitted = psi @ (psi.T @ r) / n  # least squares (psi^T psi = n I)
    if np.max(np.abs(r - r.mean() - fitted)) <= 1e-12:
        # the baseline can fit R exactly (e.g. N <= number of features): all advantages are equal,
        # KL = 0 for every eta, and g(eta) = eta eps + const is minimal at eta_min (bolero test_creps.py).
        return np.full(n, 1.0 / n), eta_min, 0.0, fitted + np.max(r - fitted)
    v = np.zeros(psi.shape[1])
    solved: dict[float, tuple[float, np.ndarray, np.ndarray]] = {}

    def solve(eta: float) -> tuple[float, np.ndarray, np.ndarray]:
        """``(KL, v*, log-weights)`` at ``eta``, warm-started from the previous ``v``."""
        nonlocal v
        if eta not in solved:
            v = _fit_baseline(r, psi, eta, v)
            a = (r - psi @ v) / eta
            solved[eta] = (kl_and_weights(a)[0], v.copy(), a)
        return solved[eta]

    eta = root_in_log_eta(lambda e: epsilon - solve(e)[0], eta_min)
    kl, v, a = solve(eta)
    if abs(kl - epsilon) > 1e-5 * epsilon and not (eta == eta_min and kl <= epsilon):
        # Guard: if an inexact inner solve misled the root search, keep the greediest solution
        # found that satisfies the bound (there is one: the upper end of the bracket).
        eta = min(e for e, (k, _, _) in solved.items() if k <= epsilon)
        kl, v, a = solved[eta]
    _, w = kl_and_weights(a)
    fitted = psi @ v
    return w, eta, kl, fitted + np.max(r - fitted)


def _check_features(name: str, value) -> None:
    if not (callable(value) or value in FEATURES):
        raise ValueError(f"{name} must be a callable or one of {', '.join(map(repr, FEATURES))}; got {value!r}")


@dataclass(frozen=True)
class ContextualREPSConfig:
    """Hyperparameters of contextual REPS; features are a name or a callable ``(N, n) -> (N, m)``."""

    n_context: int = 1  # dimension of the context s
    epsilon: float = 1.0  # [TH] default as for REPS; bolero CREPSOptimizer 2.0
    context_features: str | Callable = "quadratic"  # baseline v^T phi(s); bolero test_creps.py uses quadratic
    policy_features: str | Callable = "linear"  # mean W^T [1, s]: linear-Gaussian upper-level policy
    ridge: float = 1e-4  # bolero CREPSOptimizer gamma (weighted ridge regression of W)
    regularization: float = 1e-10  # relative lambda on Sigma's diagonal, as REPSConfig
    diagonal: bool = False
    eta_min: float = 1e-8  # bolero min_eta
    nonfinite: str = "raise"
    penalty: float | None = None

    def __post_init__(self) -> None:
        check_int("n_context", self.n_context, 1)
        check_positive("epsilon", self.epsilon)
        _check_features("context_features", self.context_features)
        _check_features("policy_features", self.policy_features)
        check_positive("ridge", self.ridge)  # > 0 keeps the regression solvable when few weights are non-zero
        check_positive("regularization", self.regularization)
        check_positive("eta_min", self.eta_min)
        if not isinstance(self.diagonal, bool):
            raise ValueError(f"diagonal must be True or False, got {self.diagonal!r}")
        check_nonfinite_policy(self.nonfinite, self.penalty)


class ContextualREPS:
    """Ask/tell contextual REPS with the upper-level policy ``theta ~ N(W^T phi_pi(s), Sigma)``.

    Args:
        mean: initial mean ``(d,)`` for every context (the constant feature's row of ``W``;
            a callable ``policy_features`` must put the constant 1 first).
        std: initial standard deviation, scalar or ``(d,)``.
        config: ``ContextualREPSConfig``; keyword overrides are accepted too.
    """

    def __init__(self, mean, std, config: ContextualREPSConfig | None = None, **overrides) -> None:
        self.config = resolve_config(ContextualREPSConfig, config, overrides)
        initial = FullGaussian.from_mean_std(mean, std)
        k = self._features("policy_features", np.zeros((1, self.config.n_context))).shape[1]
        self.W = np.zeros((k, initial.dim))  # (n_policy_features, d)
        self.W[0] = initial.mean
        self.noise = FullGaussian(np.zeros(initial.dim), cholesky=initial.cholesky)  # Sigma
        self.iteration = 0
        self._asked: np.ndarray | None = None
        self._contexts: np.ndarray | None = None
        self.last_eta: float | None = None
        self.last_kl: float | None = None
        self.last_weights: np.ndarray | None = None

    def _features(self, which: str, contexts: np.ndarray) -> np.ndarray:
        chosen = getattr(self.config, which)
        phi = chosen(contexts) if callable(chosen) else context_features(chosen, contexts)
        return as_batch(which, phi, (np.shape(phi)[-1],), allow_single=False)

    @property
    def std(self) -> np.ndarray:
        """Marginal standard deviations of the policy noise ``sqrt(diag Sigma)`` ``(d,)`` (a new array)."""
        return self.noise.std

    @property
    def cov(self) -> np.ndarray:
        """Policy noise covariance ``Sigma`` ``(d, d)`` (a new array)."""
        return self.noise.cov

    def mean_for(self, context) -> np.ndarray:
        """Policy mean ``W^T phi_pi(s)``: ``(n_context,) -> (d,)`` or ``(M, n_context) -> (M, d)``."""
        single = np.ndim(context) == 1
        contexts = as_batch("context", context, (self.config.n_context,))
        means = self._features("policy_features", contexts) @ self.W
        return means[0] if single else means

    def ask(self, rng: np.random.Generator, contexts) -> np.ndarray:
        """One ``theta_i ~ N(W^T phi_pi(s_i), Sigma)`` per context ``(N, n_context)`` -> ``(N, d)``."""
        contexts = as_batch("contexts", contexts, (self.config.n_context,))
        self._asked = self.mean_for(contexts) + self.noise.sample(rng, contexts.shape[0])
        self._contexts = contexts
        return self._asked.copy()

    def tell(self, thetas, returns) -> None:
        """Update from the returns ``(N,)`` of the asked ``thetas (N, d)`` in the contexts given to ask."""
        thetas, returns = checked_tell(self._asked, thetas, returns, self.config)
        cfg = self.config
        phi = self._features("context_features", self._contexts)
        weights, eta, kl, _ = contextual_reps_weights(returns, phi, cfg.epsilon, cfg.eta_min)
        # W = (Phi^T D Phi + ridge I)^-1 Phi^T D Theta, Sigma = sum w_i e_i e_i^T ([DNP13]), w sums to 1
        features = self._features("policy_features", self._contexts)
        weighted = features.T * weights
        W = np.linalg.solve(weighted @ features + cfg.ridge * np.eye(features.shape[1]), weighted @ thetas)
        scale = float(np.mean(self.noise.std**2))
        origin = np.zeros(thetas.shape[1])
        _, cov = weighted_ml(thetas - features @ W, weights, cfg.regularization * scale, cfg.diagonal, center=origin)
        check_finite_state("ContextualREPS", W=W, cov=cov)
        self.W, self.noise = W, FullGaussian(np.zeros(thetas.shape[1]), cov)
        self.last_eta, self.last_kl, self.last_weights = eta, kl, weights
        self.iteration += 1
        self._asked = self._contexts = None

    def state_dict(self) -> dict:
        """Plain data; callable features are stored as None and must be passed to ``from_state_dict``."""
        state = saved_state(
            self, W=self.W, cholesky=self.noise.cholesky, asked=self._asked, contexts=self._contexts,
            last_eta=self.last_eta, last_kl=self.last_kl,
        )
        for key in ("context_features", "policy_features"):
            state["config"][key] = None if callable(state["config"][key]) else state["config"][key]
        return state

    @classmethod
    def from_state_dict(cls, state: dict, **features) -> "ContextualREPS":
        config = dict(state["config"])
        config.update({key: value for key, value in features.items() if value is not None})
        W = np.array(state["W"], dtype=float)
        opt = cls(W[0], 1.0, ContextualREPSConfig(**config))
        opt.W = W
        opt.noise = FullGaussian(np.zeros(W.shape[1]), cholesky=state["cholesky"])
        restore_progress(opt, state, "asked", "contexts")
        opt.last_eta, opt.last_kl = state["last_eta"], state["last_kl"]
        return opt
