"""Episodic likelihood-ratio policy gradient over a diagonal Gaussian ([HW] Problem 5.1).

Each iteration draws ``N`` parameter vectors ``theta_i ~ N(mu, diag sigma^2)``, receives
their returns ``R_i`` and ascends

    g = (1/N) sum_i grad_omega log pi(theta_i | omega) (R_i - b)            ([Wil92], on parameters)

with ``omega = mu`` (and ``sigma`` or ``log sigma`` if the std is learned). This is the
homework's Problem 5.1 and, with a per-parameter baseline, non-symmetric PGPE ([RS10]
eq. 21-22). The baselines and normalisations are those of ``search.baselines``. The natural
gradient multiplies by the inverse Fisher information, which is diagonal for a diagonal
Gaussian (``DiagonalGaussian.fisher_diagonal``). Derivations and results:
``docs/policy_gradients.md``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from policysearch._validation import check_choice, check_positive
from policysearch.search.base import (
    check_finite_state,
    check_nonfinite_policy,
    check_std_min,
    checked_tell,
    resolve_config,
    restore_progress,
    saved_state,
)
from policysearch.search.baselines import (
    BASELINES,
    NORMALIZATIONS,
    baseline,
    likelihood_ratio_gradient,
    normalize_gradient,
    normalize_returns,
)
from policysearch.search.gaussian import DiagonalGaussian

STD_PARAMETERIZATIONS = ("std", "log")


@dataclass(frozen=True)
class PolicyGradientConfig:
    """Hyperparameters; the defaults are the homework's part (c) settings."""

    learning_rate: float = 0.1  # [HW] c: alpha = 0.1
    n_samples: int = 50  # [HW] c: 50 rollouts per iteration
    baseline: str = "none"  # [HW] c: none; d: a baseline. "optimal" = [PS08], per component
    learn_std: bool = False  # [HW] c-e: fixed sigma; f: learned
    std_learning_rate: float | None = None  # None: same as learning_rate
    std_parameterization: str = "std"  # "std": gradient in sigma ([HW] b); "log": in log sigma (steps scale with sigma)
    std_min: float = 1e-6  # [HW] f suggests a floor; applied after every update
    max_std_change: float | None = None  # cap on |log(sigma_new / sigma_old)| per iteration; None = no cap
    natural: bool = False  # multiply by the inverse Fisher information (diagonal: DiagonalGaussian.fisher_diagonal)
    normalize: str = "none"  # off so the homework's alpha means what it says (docs/policy_gradients.md)
    nonfinite: str = "raise"  # or "penalty": NaN/inf returns replaced (see search.base)
    penalty: float | None = None  # for nonfinite="penalty"; None = worst finite return of the batch

    def __post_init__(self) -> None:
        check_positive("learning_rate", self.learning_rate)
        if self.std_learning_rate is not None:
            check_positive("std_learning_rate", self.std_learning_rate)
        if not isinstance(self.n_samples, (int, np.integer)) or self.n_samples < 2:
            raise ValueError(f"n_samples must be an integer >= 2, got {self.n_samples!r}")
        check_choice("baseline", self.baseline, BASELINES)
        check_choice("normalize", self.normalize, NORMALIZATIONS)
        check_choice("std_parameterization", self.std_parameterization, STD_PARAMETERIZATIONS)
        check_nonfinite_policy(self.nonfinite, self.penalty)
        check_positive("std_min", self.std_min)
        if self.max_std_change is not None:
            check_positive("max_std_change", self.max_std_change)


class PolicyGradient:
    """Ask/tell policy-gradient search; maximises returns.

    Args:
        mean: initial mean ``(d,)``.
        std: initial standard deviation, scalar or ``(d,)``.
        config: hyperparameters (``PolicyGradientConfig``); keyword overrides are accepted too.
    """

    def __init__(self, mean, std, config: PolicyGradientConfig | None = None, **overrides) -> None:
        self.config = resolve_config(PolicyGradientConfig, config, overrides)
        self.distribution = DiagonalGaussian(mean, std)
        check_std_min(self.distribution.std, self.config.std_min)
        self.iteration = 0
        self._asked: np.ndarray | None = None
        self.last_gradient: np.ndarray | None = None

    @property
    def mean(self) -> np.ndarray:
        """Current mean ``(d,)`` (a copy)."""
        return self.distribution.mean.copy()

    @property
    def std(self) -> np.ndarray:
        """Current standard deviations ``(d,)`` (a copy)."""
        return self.distribution.std.copy()

    def ask(self, rng: np.random.Generator) -> np.ndarray:
        """Draw ``(n_samples, d)`` parameter vectors from the current search distribution."""
        self._asked = self.distribution.sample(rng, self.config.n_samples)
        return self._asked.copy()

    def gradient(self, thetas: np.ndarray, returns: np.ndarray) -> np.ndarray:
        """Estimated (natural) gradient ``(d,)`` or, with a learned std, ``(2d,)`` [mean; std part]."""
        cfg, dist = self.config, self.distribution
        returns = normalize_returns(cfg.normalize, returns)
        thetas = dist._check(thetas)
        diff = thetas - dist.mean  # the scores' arithmetic as DiagonalGaussian.score_* does it
        scores = diff / dist.std**2
        if cfg.learn_std:
            if cfg.std_parameterization == "std":
                std_score = (diff**2 - dist.std**2) / dist.std**3
            else:
                std_score = (diff / dist.std) ** 2 - 1.0
            scores = np.hstack([scores, std_score])
        grad = likelihood_ratio_gradient(scores, returns, baseline(cfg.baseline, scores, returns))
        if cfg.natural:
            fisher = dist.fisher_diagonal(cfg.std_parameterization)
            grad = grad / fisher[: grad.size]  # F is diagonal for the diagonal Gaussian
        return normalize_gradient(cfg.normalize, grad)

    def tell(self, thetas, returns) -> None:
        """Ascend the gradient estimated from the returns ``(N,)`` of the asked ``thetas (N, d)``."""
        thetas, returns = checked_tell(self._asked, thetas, returns, self.config)
        cfg, d = self.config, self.distribution.dim
        old_mean, old_std = self.distribution.mean, self.distribution.std
        with np.errstate(over="ignore", invalid="ignore"):
            grad = self.gradient(thetas, returns)
            mean = old_mean + cfg.learning_rate * grad[:d]
            std = old_std
            if cfg.learn_std:
                rate = cfg.std_learning_rate or cfg.learning_rate
                if cfg.std_parameterization == "std":
                    std = old_std + rate * grad[d:]
                else:
                    std = old_std * np.exp(rate * grad[d:])
                if cfg.max_std_change is not None:  # trust region on exploration: raw returns span 1e5..1e1
                    cap = np.exp(cfg.max_std_change)
                    std = np.clip(std, old_std / cap, old_std * cap)
                std = np.maximum(std, cfg.std_min)
        check_finite_state("PolicyGradient", mean=mean, std=std)
        self.distribution = DiagonalGaussian._trusted(mean, np.broadcast_to(std, mean.shape).copy())
        self.last_gradient = grad
        self.iteration += 1
        self._asked = None

    def state_dict(self) -> dict:
        return saved_state(self, mean=self.distribution.mean, std=self.distribution.std, asked=self._asked)

    @classmethod
    def from_state_dict(cls, state: dict) -> "PolicyGradient":
        opt = cls(state["mean"], state["std"], PolicyGradientConfig(**state["config"]))
        restore_progress(opt, state, "asked")
        return opt
