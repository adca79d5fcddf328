"""Stacks (``search.stacking``) of the sample-weighting methods: PI^BB and PoWER, each step of their
``tell`` batched over a setting's repetitions with each repetition's own numbers."""

from __future__ import annotations

import numpy as np

from policysearch._fastmath import mean
from policysearch.search.gaussian import FullGaussian
from policysearch.search.stacking import OptimizerStack


class _FullGaussianStack(OptimizerStack):
    """The repetitions of a ``WeightedMLSearch`` (a ``FullGaussian`` each): means ``(R, d)``, Cholesky
    factors ``(R, d, d)`` and each row's last sample weights."""

    def __init__(self, optimizers: list) -> None:
        super().__init__(optimizers)
        opts = self.optimizers
        self.normals_shape = (self.config.n_samples, opts[0].distribution.dim)
        self.means = np.stack([o.distribution.mean for o in opts])
        self.factors = np.stack([o.distribution.cholesky for o in opts])
        self._weights: list = [None] * self.size

    def _sample(self, rows, z: np.ndarray) -> np.ndarray:  # FullGaussian.sample's mu + z A^T
        return self.gather(self.means, rows)[:, None, :] + z @ self.gather(self.factors, rows).transpose(0, 2, 1)

    def marginal_stds(self, rows) -> np.ndarray:
        return np.sqrt(np.add.reduce(self.gather(self.factors, rows) ** 2, axis=2))  # FullGaussian.std

    def _write_back(self, row: int, opt, copy: bool = False) -> None:
        mean_, factor, weights = self.means[row], self.factors[row], self._weights[row]
        opt.distribution = FullGaussian._trusted(mean_.copy() if copy else mean_, factor.copy() if copy else factor)
        if weights is not None:
            opt.last_weights = weights.copy() if copy else weights


class PIBBStack(_FullGaussianStack):
    """``PIBB`` repetitions (exponential weighting) as a stack; each step of ``PIBB.tell`` batched. A
    covariance whose factorisation needs jitter (or fails) leaves its row to its own ``tell``."""

    def _update(self, rows: list[int], positions, returns: np.ndarray):
        cfg, sel = self.config, None if positions is None else rows
        means, factors = self.gather(self.means, sel), self.gather(self.factors, sel)
        thetas = self._asked if positions is None else self._asked[positions]
        eye, diagonal = np.eye(means.shape[1]), np.arange(means.shape[1])
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            weights = _exponential_pibb_weights(returns, cfg.eliteness)
            new_means = (weights[:, None, :] @ thetas)[:, 0, :]
            total = np.add.reduce(weights, axis=1)  # weighted_ml, around the old mean
            w = weights / total[:, None]
            diff = thetas - means[:, None, :]
            sample_cov = (w[:, :, None] * diff).transpose(0, 2, 1) @ diff
            if cfg.diagonal:
                sample_cov, kept_diagonal = np.zeros_like(sample_cov), sample_cov[:, diagonal, diagonal]
                sample_cov[:, diagonal, diagonal] = kept_diagonal
            regularization = cfg.regularization * mean(self.marginal_stds(sel) ** 2, axis=1)  # _regularization
            sample_cov = 0.5 * (sample_cov + sample_cov.transpose(0, 2, 1)) + regularization[:, None, None] * eye
            cov = (1.0 - cfg.rho) * (factors @ factors.transpose(0, 2, 1)) + cfg.rho * sample_cov
            if cfg.std_min is not None:
                cov[:, diagonal, diagonal] = np.maximum(cov[:, diagonal, diagonal], cfg.std_min**2)
            symmetric = 0.5 * (cov + cov.transpose(0, 2, 1))  # _cholesky's
        ok = (self.finite_rows(returns, new_means, cov, symmetric, weights) & np.isfinite(total) & (total > 0)
              & (weights >= 0).all(axis=1))
        new_factors = _factors_without_jitter(symmetric, ok)
        for i in self._store(rows, positions, ok, means=new_means, factors=new_factors):
            self._weights[rows[i]] = weights[i]
        return ok


def _exponential_pibb_weights(returns: np.ndarray, eliteness: float) -> np.ndarray:
    """``PIBB.weights`` (exponential) of ``R`` batches of returns ``(R, N)`` at once, row by row the same numbers."""
    top = np.maximum.reduce(np.abs(returns), axis=1)[:, None]
    scaled = np.where(top > 0, returns / top, returns)
    highest = np.maximum.reduce(scaled, axis=1)[:, None]
    span = highest - np.minimum.reduce(scaled, axis=1)[:, None]
    weights = np.where(span == 0.0, 1.0, np.exp(-eliteness * (highest - scaled) / span))
    return weights / np.add.reduce(weights, axis=1)[:, None]


def _factors_without_jitter(symmetric: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """Cholesky factors ``(R, d, d)`` of the symmetrised covariances (``_cholesky`` without its jitter);
    a row that needs jitter (or is not ``ok``) gets ``ok[row] = False``, in place, and zeros."""
    try:
        return np.linalg.cholesky(symmetric + 0.0) if ok.all() else _rowwise_factors(symmetric, ok)
    except np.linalg.LinAlgError:
        return _rowwise_factors(symmetric, ok)


def _rowwise_factors(symmetric: np.ndarray, ok: np.ndarray) -> np.ndarray:
    factors = np.zeros_like(symmetric)
    for i in np.flatnonzero(ok).tolist():
        try:
            factors[i] = np.linalg.cholesky(symmetric[i] + 0.0)
        except np.linalg.LinAlgError:
            ok[i] = False
    return factors


class PoWERStack(_FullGaussianStack):
    """``PoWER`` repetitions as a stack, with the (constant) factors and the full memories of the best
    ``n_best`` rollouts ``(R, n_best, d)``, ``(R, n_best)``."""

    def __init__(self, optimizers: list) -> None:
        super().__init__(optimizers)
        self.memory_thetas = np.stack([o.memory_thetas for o in self.optimizers])
        self.memory_returns = np.stack([o.memory_returns for o in self.optimizers])

    def _update(self, rows: list[int], positions, returns: np.ndarray):
        sel, n_best = None if positions is None else rows, self.config.n_best
        thetas = self._asked if positions is None else self._asked[positions]
        means = self.gather(self.means, sel)
        pool_thetas = np.concatenate((self.gather(self.memory_thetas, sel), thetas), axis=1)
        pool_returns = np.concatenate((self.gather(self.memory_returns, sel), returns), axis=1)
        best = np.argsort(-pool_returns, axis=1, kind="stable")[:, :n_best]  # PoWER._update, row by row
        memory_thetas = np.take_along_axis(pool_thetas, best[:, :, None], axis=1)
        memory_returns = np.take_along_axis(pool_returns, best, axis=1)
        with np.errstate(over="ignore", invalid="ignore"):
            weights = _exponential_weights(memory_returns, self.config.beta)
            new_means = means + (weights[:, None, :] @ (memory_thetas - means[:, None, :]))[:, 0, :]
        ok = self.finite_rows(returns, new_means)  # tell's nonfinite policy, the mean's check (Sigma is constant)
        kept = self._store(rows, positions, ok, means=new_means, memory_thetas=memory_thetas,
                           memory_returns=memory_returns)
        for i in kept:
            self._weights[rows[i]] = weights[i]
        return ok

    def _write_back(self, row: int, opt, copy: bool = False) -> None:
        factor = opt.distribution.cholesky  # constant: PoWER._refit keeps it, and so _constant_cov's cache
        super()._write_back(row, opt, copy)
        opt.distribution = FullGaussian._trusted(opt.distribution.mean, factor)
        thetas, returns = self.memory_thetas[row], self.memory_returns[row]
        opt.memory_thetas, opt.memory_returns = (thetas.copy(), returns.copy()) if copy else (thetas, returns)


def _exponential_weights(returns: np.ndarray, beta: float) -> np.ndarray:
    """``exponential_weights(returns, beta)`` of ``R`` batches ``(R, M)`` at once, row by row the same numbers."""
    top = np.maximum.reduce(np.abs(returns), axis=1)[:, None]
    scaled = returns / top
    diff = scaled - np.maximum.reduce(scaled, axis=1)[:, None]
    spread = 1.0 / top
    exponent = np.where(spread > 0, beta * (diff / spread), 0.0)
    w = np.exp(exponent)
    w = w / np.add.reduce(w, axis=1)[:, None]
    return np.where(top == 0.0, 1.0 / returns.shape[1], w)
