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

from policysearch._fastmath import mean as fast_mean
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
from policysearch.search.gaussian import DiagonalGaussian, fisher_diagonal
from policysearch.search.stacking import OptimizerStack
from policysearch.search.stopping import StoppingConfig, StoppingRules

STD_PARAMETERIZATIONS = ("std", "log")


@dataclass(frozen=True)
class PolicyGradientConfig(StoppingConfig):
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
        super().__post_init__()  # the stopping-rule fields (search.stopping)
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


class PolicyGradient(StoppingRules):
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
        self._init_stopping(self.distribution.std)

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
        scores = _scores(cfg, dist._check(thetas) - dist.mean, dist.std)
        grad = likelihood_ratio_gradient(scores, returns, baseline(cfg.baseline, scores, returns))
        if cfg.natural:
            fisher = dist.fisher_diagonal(cfg.std_parameterization)
            grad = grad / fisher[: grad.size]  # F is diagonal for the diagonal Gaussian
        return normalize_gradient(cfg.normalize, grad)

    def tell(self, thetas, returns) -> None:
        """Ascend the gradient estimated from the returns ``(N,)`` of the asked ``thetas (N, d)``."""
        thetas, returns = checked_tell(self._asked, thetas, returns, self.config)
        with np.errstate(over="ignore", invalid="ignore"):
            grad = self.gradient(thetas, returns)
            mean, std = _step(self.config, self.distribution.mean, self.distribution.std, grad)
        self._accept(mean, std, grad, returns)

    def _accept(self, mean: np.ndarray, std: np.ndarray, grad: np.ndarray, returns: np.ndarray) -> None:
        check_finite_state("PolicyGradient", mean=mean, std=std)
        # a fixed std may be a scalar; np.broadcast_to costs ~5 us where the shapes already match
        std = std.copy() if std.shape == mean.shape else np.broadcast_to(std, mean.shape).copy()
        self.distribution = DiagonalGaussian._trusted(mean, std)
        self.last_gradient = grad
        self.iteration += 1
        self._asked = None
        self._told(returns)

    @staticmethod
    def stacked(optimizers: list) -> "PolicyGradientStack | None":
        """A ``PolicyGradientStack`` of ``optimizers`` (the runner's lock-step fast path), or None where
        their updates do not batch (configs or dimensions differ, samples pending)."""
        first = optimizers[0]
        if len(optimizers) < 2 or not _batchable(first.config, first.distribution.dim) or any(
                o.config != first.config or o.distribution.dim != first.distribution.dim or o._asked is not None
                for o in optimizers):
            return None
        return PolicyGradientStack(optimizers)

    def state_dict(self) -> dict:
        return saved_state(self, mean=self.distribution.mean, std=self.distribution.std, asked=self._asked,
                           **self._stopping_state())

    @classmethod
    def from_state_dict(cls, state: dict) -> "PolicyGradient":
        opt = cls(state["mean"], state["std"], PolicyGradientConfig(**state["config"]))
        restore_progress(opt, state, "asked")
        opt._restore_stopping(state)
        return opt


def _batchable(cfg: PolicyGradientConfig, dim: int) -> bool:
    """Do a batch's updates give each optimizer's own numbers? Not where the update reduces
    differently in a batch (the norms of the normalisations)."""
    return cfg.normalize == "none" and (2 if cfg.learn_std else 1) * dim >= 2


def _baselines(kind: str, scores: np.ndarray, returns: np.ndarray) -> np.ndarray:
    """``baseline(kind, ...)`` of ``R`` batches at once, ``scores (R, N, K)``, ``returns (R, N)``: ``(R, 1, 1)``,
    or ``(R, 1, K)`` for ``"optimal"`` (the same sums: a matrix-vector product per batch, as its ``weight.T @ R``)."""
    if kind == "none":
        return np.zeros((returns.shape[0], 1, 1))
    mean_returns = fast_mean(returns, axis=1)
    if kind == "mean":
        return mean_returns[:, None, None]
    weight = scores**2
    total = np.add.reduce(weight, axis=1)  # (R, K)
    out = np.repeat(mean_returns[:, None], total.shape[1], axis=1)  # where a component's weights are all 0
    weighted = (weight.transpose(0, 2, 1) @ returns[:, :, None])[:, :, 0]  # (R, K)
    return np.divide(weighted, total, out=out, where=total > 0)[:, None, :]


def _stacked_update(cfg: PolicyGradientConfig, means: np.ndarray, stds: np.ndarray, thetas: np.ndarray,
                    returns: np.ndarray):
    """``(new means, new stds, gradients)`` of ``R`` optimizers' tells at once, each row bit for bit its
    own ``tell``'s: ``means``, ``stds`` ``(R, d)``, ``thetas (R, N, d)``, ``returns (R, N)``; gradients ``(R, K)``."""
    with np.errstate(over="ignore", invalid="ignore"):
        scores = _scores(cfg, thetas - means[:, None, :], stds[:, None, :])  # (R, N, K)
        grads = fast_mean(scores * (returns[:, :, None] - _baselines(cfg.baseline, scores, returns)), axis=1)
        if cfg.natural:
            grads = grads / fisher_diagonal(stds, cfg.std_parameterization)[:, : grads.shape[1]]
        new_means, new_stds = _step(cfg, means, stds, grads)
    return new_means, new_stds, grads


class PolicyGradientStack(OptimizerStack):
    """``PolicyGradient`` repetitions as a stack (``search.stacking``): means and stds ``(R, d)``."""

    def __init__(self, optimizers: list) -> None:
        super().__init__(optimizers)
        self.normals_shape = (self.config.n_samples, self.optimizers[0].distribution.dim)
        self.means = np.stack([o.distribution.mean for o in self.optimizers])
        self.stds = np.stack([o.distribution.std for o in self.optimizers])
        self._gradients: list = [None] * self.size  # each row's last gradient

    def _sample(self, rows, z: np.ndarray) -> np.ndarray:  # DiagonalGaussian.sample's mu + sigma z
        return self.gather(self.means, rows)[:, None, :] + self.gather(self.stds, rows)[:, None, :] * z

    def _update(self, rows: list[int], positions, returns: np.ndarray):
        every = positions is None
        thetas = self._asked if every else self._asked[positions]
        means, stds = self.gather(self.means, None if every else rows), self.gather(self.stds, None if every else rows)
        new_means, new_stds, grads = _stacked_update(self.config, means, stds, thetas, returns)
        ok = self.finite_rows(returns, new_means, new_stds)  # tell's nonfinite policy, _accept's check
        for i in self._store(rows, positions, ok, means=new_means, stds=new_stds):
            self._gradients[rows[i]] = grads[i]
        return ok

    def _write_back(self, row: int, opt, copy: bool = False) -> None:
        mean, std, gradient = self.means[row], self.stds[row], self._gradients[row]
        opt.distribution = DiagonalGaussian._trusted(mean.copy() if copy else mean, std.copy() if copy else std)
        if gradient is not None:
            opt.last_gradient = gradient.copy() if copy else gradient


def _scores(cfg: PolicyGradientConfig, diff: np.ndarray, std: np.ndarray) -> np.ndarray:
    """``grad log pi`` per sample ``(..., N, d or 2d)`` from ``diff = theta - mu`` and ``sigma``
    (broadcast against it), with ``DiagonalGaussian.score_*``'s arithmetic."""
    scores = diff / std**2
    if not cfg.learn_std:
        return scores
    if cfg.std_parameterization == "std":
        std_score = (diff**2 - std**2) / std**3
    else:
        std_score = (diff / std) ** 2 - 1.0
    return np.concatenate([scores, std_score], axis=-1)


def _step(cfg: PolicyGradientConfig, mean: np.ndarray, std: np.ndarray, grad: np.ndarray):
    """The ascent step ``(new mean, new std)`` along ``grad (..., d or 2d)`` from ``mean``, ``std (..., d)``."""
    d = mean.shape[-1]
    new_mean, new_std = mean + cfg.learning_rate * grad[..., :d], std
    if cfg.learn_std:
        rate = cfg.std_learning_rate or cfg.learning_rate
        if cfg.std_parameterization == "std":
            new_std = std + rate * grad[..., d:]
        else:
            new_std = std * np.exp(rate * grad[..., d:])
        if cfg.max_std_change is not None:  # trust region on exploration: raw returns span 1e5..1e1
            cap = np.exp(cfg.max_std_change)
            new_std = np.clip(new_std, std / cap, std * cap)
        new_std = np.maximum(new_std, cfg.std_min)
    return new_mean, new_std
