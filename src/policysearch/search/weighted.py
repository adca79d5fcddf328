"""Reward-weighted updates of a Gaussian search distribution (episodic forms as in [DNP13]).

* ``RWR`` ([PS07]): reward-weighted regression, ``w_i = exp(beta (R_i - max R))`` then the
  weighted ML fit (``weighted_ml``, [TH] eq. 2.14-2.15). No KL control: ``beta`` sets the
  greediness and must suit the return scale.
* ``PoWER`` ([KP09]): episodic PoWER with constant exploration; the mean moves to the
  transformed-return weighted average of the ``n_best`` best rollouts seen so far.
* ``PIBB``: PI^BB (Stulp & Sigaud 2012) weights ``P_i = exp(-h (S_i - min S) / (max S - min S))``
  of the costs ``S = -R`` ([SS12]; or CEM's uniform weights on the elite), new mean, and the
  covariance re-estimated around the *old* mean with a low-pass filter (PI²-CMA, [SS12]; dmpbbo
  ``UpdaterCovarAdaptation``).

All weights are normalised to sum 1. Equal returns give equal weights and the update proceeds
(as dmpbbo's ``costs_to_weights``): the distribution is re-estimated from the samples alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from policysearch._fastmath import mean
from policysearch._validation import check_choice, check_int, check_positive
from policysearch.search.base import (
    check_finite_state,
    check_nonfinite_policy,
    check_std_min,
    checked_tell,
    resolve_config,
    restore_progress,
    saved_state,
)
from policysearch.search.gaussian import FullGaussian, weighted_ml
from policysearch.search.weighted_stacks import PIBBStack, PoWERStack
from policysearch.search.stopping import StoppingConfig, StoppingRules, full_condition_exceeds

WEIGHTINGS = ("exponential", "cem")


def _check_common(config) -> None:
    """Fields every config here shares."""
    check_int("n_samples", config.n_samples, 1)
    check_nonfinite_policy(config.nonfinite, config.penalty)
    for name in ("diagonal", "beta_from_std"):
        if hasattr(config, name) and not isinstance(getattr(config, name), bool):
            raise ValueError(f"{name} must be True or False, got {getattr(config, name)!r}")
    if hasattr(config, "regularization"):
        check_positive("regularization", config.regularization)


def exponential_weights(returns: np.ndarray, beta: float, from_std: bool = False) -> np.ndarray:
    """``exp(beta (R_i - max R))`` (or with ``R`` divided by its std first), normalised, ``(N,) -> (N,)``."""
    top = float(np.max(np.abs(returns)))
    if top == 0.0:
        return np.full(returns.size, 1.0 / returns.size)
    diff = returns / top - np.max(returns / top)  # in [-2, 0]: scaled first so that no difference overflows
    spread = float(np.std(diff)) if from_std else 1.0 / top
    with np.errstate(over="ignore"):  # -inf beyond the float range: weight 0 (the best keeps 0 -> 1)
        exponent = beta * (diff / spread) if spread > 0 else np.zeros_like(diff)
    w = np.exp(exponent)  # the best sample has weight 1, so the sum is >= 1
    return w / w.sum()


class WeightedMLSearch(StoppingRules):
    """Shared by the sample-weighting methods (RWR, PoWER, PI^BB, REPS): a ``FullGaussian``,
    ask/tell checks, the refit that each method's ``_update`` computes, state for bit-for-bit
    resume. ``mean``, ``std`` and ``cov`` return copies."""

    Config: type = object
    name = ""

    def __init__(self, mean, std, config=None, **overrides) -> None:
        self.config = resolve_config(self.Config, config, overrides)
        self.distribution = FullGaussian.from_mean_std(mean, std)
        self.iteration = 0
        self._asked: np.ndarray | None = None
        self.last_weights: np.ndarray | None = None
        self._init_stopping(self.distribution.std)

    @property
    def mean(self) -> np.ndarray:
        """Current mean ``(d,)`` (a copy)."""
        return self.distribution.mean.copy()

    @property
    def std(self) -> np.ndarray:
        """Marginal standard deviations ``sqrt(diag Sigma)`` ``(d,)`` (a new array)."""
        return self.distribution.std

    @property
    def cov(self) -> np.ndarray:
        """Covariance ``Sigma`` ``(d, d)`` (a new array)."""
        return self.distribution.cov

    def ask(self, rng: np.random.Generator) -> np.ndarray:
        """Draw ``(n_samples, d)`` parameter vectors from the search distribution."""
        self._asked = self.distribution.sample(rng, self.config.n_samples)
        return self._asked.copy()

    def tell(self, thetas, returns) -> None:
        """Update from the returns ``(N,)`` of the asked ``thetas (N, d)``."""
        thetas, returns = checked_tell(self._asked, thetas, returns, self.config)
        mean, cov = self._update(thetas, returns)
        check_finite_state(self.name, mean=mean, cov=cov)
        self.distribution = self._refit(mean, cov)
        self.iteration += 1
        self._asked = None
        self._told(returns)

    def _condition_exceeds(self, limit: float, smallest: float, largest: float) -> bool:
        return full_condition_exceeds(self, limit, smallest, largest, lambda: self.distribution.cholesky)  # cov = L L^T

    def _refit(self, mean: np.ndarray, cov: np.ndarray) -> FullGaussian:
        """The next search distribution from the update's finite ``mean (d,)`` and ``cov (d, d)``."""
        return FullGaussian(mean, cov)

    def _update(self, thetas: np.ndarray, returns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def _regularization(self) -> float:
        """``lambda * tr(Sigma)/d``: the regulariser of the weighted ML fit, relative to the current spread."""
        return self.config.regularization * mean(self.distribution.std**2)

    def state_dict(self) -> dict:
        return saved_state(self, mean=self.distribution.mean, cholesky=self.distribution.cholesky, asked=self._asked,
                           **self._stopping_state())

    @classmethod
    def from_state_dict(cls, state: dict):
        opt = cls(state["mean"], 1.0, cls.Config(**state["config"]))
        opt.distribution = FullGaussian(state["mean"], cholesky=state["cholesky"])
        restore_progress(opt, state, "asked")
        opt._restore_stopping(state)
        return opt


@dataclass(frozen=True)
class RWRConfig(StoppingConfig):
    """Hyperparameters of episodic reward-weighted regression."""

    beta: float = 0.7  # mushroom-rl examples/lqr_bbo.py; tune it to the return scale (or beta_from_std)
    beta_from_std: bool = False  # True: R / std(R) first, so beta is scale-free (a standardised temperature)
    n_samples: int = 100  # mushroom-rl examples/lqr_bbo.py: 100 episodes per fit
    regularization: float = 1e-10  # lambda on diag(Sigma'), relative to tr(Sigma)/d of the sampling distribution
    diagonal: bool = False  # full covariance; True keeps diag(Sigma') only
    nonfinite: str = "raise"  # or "penalty": NaN/inf returns replaced (see search.base)
    penalty: float | None = None  # for nonfinite="penalty"; None = worst finite return of the batch

    def __post_init__(self) -> None:
        super().__post_init__()  # the stopping-rule fields (search.stopping)
        check_positive("beta", self.beta)
        _check_common(self)


class RWR(WeightedMLSearch):
    """Reward-weighted regression over a full-covariance Gaussian ([PS07])."""

    Config = RWRConfig
    name = "RWR"

    def _update(self, thetas, returns):
        cfg = self.config
        self.last_weights = exponential_weights(returns, cfg.beta, cfg.beta_from_std)
        return weighted_ml(thetas, self.last_weights, self._regularization(), cfg.diagonal)  # [TH] eq. 2.14-2.15


@dataclass(frozen=True)
class PoWERConfig(StoppingConfig):
    """Hyperparameters of episodic PoWER with constant exploration."""

    n_samples: int = 1  # [KP09] example code: one new rollout per update
    n_best: int = 10  # [KP09]: reuse the (about) 10 best rollouts seen so far
    beta: float = 1.0  # R' = exp(beta (R - max R)) > 0 (our transform; PoWER needs R' >= 0); scale-dependent
    beta_from_std: bool = False  # True: divide R by the std of the n_best returns first
    nonfinite: str = "raise"
    penalty: float | None = None

    def __post_init__(self) -> None:
        super().__post_init__()  # the stopping-rule fields (search.stopping)
        check_int("n_best", self.n_best, 1)
        check_positive("beta", self.beta)
        _check_common(self)


class PoWER(WeightedMLSearch):
    """Episodic PoWER ([KP09]); exploration std stays ``std``.

    The "importance sampling" of PoWER is the reuse of the ``n_best`` best rollouts of all
    iterations, with their raw returns (no likelihood ratios), so it assumes a stationary,
    noise-free return: a lucky noisy rollout stays in the memory.
    """

    Config = PoWERConfig
    name = "PoWER"

    def __init__(self, mean, std, config=None, **overrides) -> None:
        super().__init__(mean, std, config, **overrides)
        self.memory_thetas = np.empty((0, self.distribution.dim))  # (<= n_best, d)
        self.memory_returns = np.empty(0)
        self._cov_of: tuple | None = None  # (factor A, A A^T): Sigma is constant, so computed once per factor

    def _refit(self, mean, cov) -> FullGaussian:
        # constant exploration: the factor stays (it was validated when set; refactoring A A^T only to
        # throw the result away was most of PoWER's update), the mean was checked finite by tell
        return FullGaussian._trusted(mean, self.distribution.cholesky)

    def _constant_cov(self) -> np.ndarray:
        """``Sigma = A A^T`` ``(d, d)`` of the current factor, computed when the factor changes (a restore)."""
        factor = self.distribution.cholesky
        if self._cov_of is None or self._cov_of[0] is not factor:
            self._cov_of = (factor, self.distribution.cov)
        return self._cov_of[1]

    def _update(self, thetas, returns):
        cfg, theta = self.config, self.mean
        pool_thetas = np.vstack([self.memory_thetas, thetas])
        pool_returns = np.concatenate([self.memory_returns, returns])
        best = np.argsort(-pool_returns, kind="stable")[: cfg.n_best]
        self.memory_thetas, self.memory_returns = pool_thetas[best], pool_returns[best]
        weights = exponential_weights(self.memory_returns, cfg.beta, cfg.beta_from_std)  # R' / sum R'
        self.last_weights = weights
        # theta <- theta + sum_i (theta_i - theta) R'_i / sum_i R'_i  ([KP09], episodic form)
        mean = theta + weights @ (self.memory_thetas - theta)
        return mean, self._constant_cov()

    @staticmethod
    def stacked(optimizers: list) -> "PoWERStack | None":
        """A ``PoWERStack`` of ``optimizers`` (the runner's lock-step fast path, ``search.stacking``) once
        their memories are full (``n_best`` rollouts, a size that then stays), or None (memories still
        growing, beta_from_std, configs or dimensions that differ, samples pending)."""
        first = optimizers[0]
        if len(optimizers) < 2 or first.config.beta_from_std or any(
                o.config != first.config or o.distribution.dim != first.distribution.dim or o._asked is not None
                or o.memory_returns.shape[0] != o.config.n_best for o in optimizers):
            return None
        return PoWERStack(optimizers)

    def state_dict(self) -> dict:
        state = super().state_dict()
        state.update(memory_thetas=self.memory_thetas.copy(), memory_returns=self.memory_returns.copy())
        return state

    @classmethod
    def from_state_dict(cls, state: dict) -> "PoWER":
        opt = super().from_state_dict(state)
        opt.memory_thetas = np.array(state["memory_thetas"], dtype=float).reshape(-1, opt.distribution.dim)
        opt.memory_returns = np.array(state["memory_returns"], dtype=float)
        return opt


@dataclass(frozen=True)
class PIBBConfig(StoppingConfig):
    """Hyperparameters of PI^BB (and CEM-style weighting with ``weighting="cem"``)."""

    n_samples: int = 15  # dmpbbo demoOptimizationTask.cpp: 15 samples per update
    weighting: str = "exponential"  # PI^BB weights (dmpbbo "PI-BB"); "cem": uniform on the elite
    eliteness: float = 10.0  # h ([SS12]; dmpbbo costs_to_weights eliteness = 10)
    elite_fraction: float = 0.5  # for "cem": bolero CEMOptimizer elite_frac = 0.5
    rho: float = 0.5  # low-pass Sigma <- (1-rho) Sigma + rho Sigma'; dmpbbo demoOptimizationTask.cpp 0.5
    std_min: float | None = None  # floor on sqrt(diag Sigma) (dmpbbo diagonal_min); None = none
    regularization: float = 1e-10  # relative lambda added to Sigma', as in RWR
    diagonal: bool = False
    nonfinite: str = "raise"
    penalty: float | None = None

    def __post_init__(self) -> None:
        super().__post_init__()  # the stopping-rule fields (search.stopping)
        check_choice("weighting", self.weighting, WEIGHTINGS)
        check_positive("eliteness", self.eliteness)
        if not 0.0 < self.elite_fraction <= 1.0:
            raise ValueError(f"elite_fraction must be in (0, 1], got {self.elite_fraction!r}")
        if not 0.0 <= self.rho <= 1.0:
            raise ValueError(f"rho must be in [0, 1] (0: mean-only update, 1: no low-pass), got {self.rho!r}")
        if self.std_min is not None:
            check_positive("std_min", self.std_min)
        _check_common(self)


class PIBB(WeightedMLSearch):
    """PI^BB (Stulp & Sigaud 2012; PI²-CMA's covariance update, [SS12]) / CEM-style reward-weighted
    averaging with covariance adaptation."""

    Config = PIBBConfig
    name = "PIBB"

    def __init__(self, mean, std, config=None, **overrides) -> None:
        super().__init__(mean, std, config, **overrides)
        if self.config.std_min is not None:
            check_std_min(self.std, self.config.std_min)

    def weights(self, returns: np.ndarray) -> np.ndarray:
        """Normalised sample weights ``(N,)`` from returns ``(N,)``."""
        cfg, n = self.config, returns.size
        if cfg.weighting == "cem":
            elite = np.argsort(-returns, kind="stable")[: max(1, int(cfg.elite_fraction * n))]
            weights = np.zeros(n)
            weights[elite] = 1.0
        else:
            top = float(np.maximum.reduce(np.abs(returns)))  # np.max without its wrapper
            scaled = returns / top if top > 0 else returns  # max - min cannot overflow
            span = float(scaled.max() - scaled.min())
            if span == 0.0:
                weights = np.ones(n)  # dmpbbo: equal costs, equal weights
            else:  # P_i = exp(-h (S_i - min S) / (max S - min S)), S = -R  ([SS12])
                weights = np.exp(-cfg.eliteness * (scaled.max() - scaled) / span)
        return weights / weights.sum()

    @staticmethod
    def stacked(optimizers: list) -> "PIBBStack | None":
        """A ``PIBBStack`` of ``optimizers`` (the runner's lock-step fast path, ``search.stacking``) for
        the exponential weighting, or None (CEM's, configs or dimensions that differ, samples pending)."""
        first = optimizers[0]
        if len(optimizers) < 2 or first.config.weighting != "exponential" or any(
                o.config != first.config or o.distribution.dim != first.distribution.dim or o._asked is not None
                for o in optimizers):
            return None
        return PIBBStack(optimizers)

    def _update(self, thetas, returns):
        cfg, old = self.config, self.distribution
        self.last_weights = self.weights(returns)
        mean = self.last_weights @ thetas  # mu' = sum P_i theta_i / sum P_i
        # Sigma' = sum P_i (theta_i - mu_old)(theta_i - mu_old)^T around the old mean (PI^2-CMA)
        _, sample_cov = weighted_ml(thetas, self.last_weights, self._regularization(), cfg.diagonal, center=old.mean)
        cov = (1.0 - cfg.rho) * old.cov + cfg.rho * sample_cov
        if cfg.std_min is not None:  # raising diagonal entries adds a PSD matrix: Sigma stays PD
            np.fill_diagonal(cov, np.maximum(np.diag(cov), cfg.std_min**2))
        return mean, cov
