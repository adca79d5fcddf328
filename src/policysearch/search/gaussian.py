"""Gaussian search distributions over policy parameters: diagonal, and full covariance with a
Cholesky factor, plus the weighted ML fit of [TH] eq. 2.14-2.15.

``pi(theta | mu, sigma) = prod_j N(theta_j | mu_j, sigma_j^2)``. All methods are batched:
``thetas`` is ``(N, d)`` and per-sample results are ``(N,)`` or ``(N, d)``.
"""

from __future__ import annotations

import numpy as np

from policysearch._validation import all_finite, as_batch, as_float_array, check_mean, check_mean_std


def solve_triangular(*args, **kwargs):
    """scipy.linalg's, imported on first use: a diagonal Gaussian (the policy gradient's) never needs it."""
    from scipy.linalg import solve_triangular as solve

    return solve(*args, **kwargs)

_LOG_2PI = np.log(2.0 * np.pi)


class DiagonalGaussian:
    """Independent Gaussians with mean ``mu (d,)`` and standard deviation ``sigma (d,)``."""

    def __init__(self, mean, std) -> None:
        self.mean, self.std = check_mean_std(mean, std)  # copies; a scalar std is broadcast

    @classmethod
    def _trusted(cls, mean: np.ndarray, std: np.ndarray) -> "DiagonalGaussian":
        """From a finite float mean ``(d,)`` and positive std ``(d,)`` that an optimizer's update
        just made (and checked): kept as they are, unchecked (the checks cost ~20 us a call)."""
        self = cls.__new__(cls)
        self.mean, self.std = mean, std
        return self

    @property
    def dim(self) -> int:
        return self.mean.shape[0]

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` draws ``theta = mu + sigma * z``, shape ``(n, d)``."""
        return self.mean + self.std * rng.standard_normal((n, self.dim))

    def _check(self, thetas) -> np.ndarray:
        return as_batch("thetas", thetas, (self.dim,))

    def log_prob(self, thetas) -> np.ndarray:
        """``log pi(theta)`` for ``(N, d)`` -> ``(N,)``."""
        z = (self._check(thetas) - self.mean) / self.std
        return -0.5 * np.sum(z**2, axis=1) - np.sum(np.log(self.std)) - 0.5 * self.dim * _LOG_2PI

    def score_mean(self, thetas) -> np.ndarray:
        """``d log pi / d mu = (theta - mu) / sigma^2``, ``(N, d)``."""
        return (self._check(thetas) - self.mean) / self.std**2

    def score_std(self, thetas) -> np.ndarray:
        """``d log pi / d sigma = ((theta - mu)^2 - sigma^2) / sigma^3`` ([RS10] eq. 22), ``(N, d)``."""
        diff = self._check(thetas) - self.mean
        return (diff**2 - self.std**2) / self.std**3

    def score_log_std(self, thetas) -> np.ndarray:
        """``d log pi / d log sigma = (theta - mu)^2 / sigma^2 - 1``, ``(N, d)``."""
        z = (self._check(thetas) - self.mean) / self.std
        return z**2 - 1.0

    def fisher_diagonal(self, std_parameterization: str = "std") -> np.ndarray:
        """Diagonal of the (block-diagonal) Fisher information, ``(2d,)``: mean part then std part.

        ``F_mumu = 1/sigma^2``; ``F_sigmasigma = 2/sigma^2``; ``F_ss = 2`` for ``s = log sigma``.
        """
        return fisher_diagonal(self.std, std_parameterization)

    def entropy(self) -> float:
        return float(np.sum(np.log(self.std)) + 0.5 * self.dim * (1.0 + _LOG_2PI))


def fisher_diagonal(std: np.ndarray, std_parameterization: str = "std") -> np.ndarray:
    """``DiagonalGaussian.fisher_diagonal`` of stds ``(..., d)`` (several Gaussians at once): ``(..., 2d)``."""
    std_part = 2.0 / std**2 if std_parameterization == "std" else np.full(std.shape, 2.0)
    return np.concatenate([1.0 / std**2, std_part], axis=-1)


def _cholesky(cov: np.ndarray) -> np.ndarray:
    """Lower Cholesky factor of a symmetrised ``cov``, adding jitter (x10 per retry) if needed.

    The jitter is a numerical guard that makes a covariance which rounding left slightly
    indefinite factorisable: none at first, then ``1e-12`` times the mean variance, ten times more
    per retry, up to ``1e-2`` times.
    """
    cov = 0.5 * (cov + cov.T)
    if not all_finite(cov):
        raise ValueError("covariance contains non-finite values")
    scale = max(float(np.trace(cov)) / cov.shape[0], np.finfo(float).tiny)
    jitter = 0.0
    for _ in range(12):
        try:
            # cov + 0.0 is bit for bit cov + 0.0 * I (-0.0 becomes +0.0 either way), without building I
            return np.linalg.cholesky(cov + jitter if jitter == 0.0 else cov + jitter * np.eye(cov.shape[0]))
        except np.linalg.LinAlgError:
            jitter = 1e-12 * scale if jitter == 0.0 else jitter * 10.0
    raise ValueError("covariance is not positive definite, even with jitter up to 1e-2 x its mean variance")


class FullGaussian:
    """Multivariate Gaussian ``N(mu, Sigma)`` with ``Sigma = A A^T``, A lower-triangular.

    Args:
        mean: ``(d,)``.
        cov: ``(d, d)`` covariance, or a scalar / ``(d,)`` variances; ignored if ``cholesky``.
        cholesky: lower-triangular factor ``A`` ``(d, d)`` with positive diagonal.
    """

    def __init__(self, mean, cov=None, cholesky=None) -> None:
        mean = check_mean(mean)
        d = mean.shape[0]
        if cholesky is not None:
            factor = np.tril(as_float_array("cholesky", cholesky, f"a lower-triangular array of shape ({d}, {d})"))
            if factor.shape != (d, d):
                raise ValueError(f"cholesky must have shape ({d}, {d}), got {factor.shape}")
            if not np.all(np.isfinite(factor)) or np.any(np.diag(factor) <= 0):
                raise ValueError("cholesky factor must be finite with a positive diagonal")
        else:
            cov_form = f"a positive number, an array of shape ({d},) of variances or a ({d}, {d}) covariance"
            cov = as_float_array("cov", 1.0 if cov is None else cov, cov_form)
            if cov.ndim < 2:
                try:
                    variances = np.broadcast_to(cov, (d,))
                except ValueError:
                    raise ValueError(f"cov must be {cov_form}, got shape {cov.shape}") from None
                if np.any(variances <= 0) or not np.all(np.isfinite(variances)):
                    raise ValueError(f"cov must be {cov_form}, got variances with min {float(np.min(variances))!r}")
                cov = np.diag(variances)
            if cov.shape != (d, d):
                raise ValueError(f"cov must be {cov_form}, got shape {cov.shape}")
            factor = _cholesky(cov)
        self.mean, self.cholesky = mean, factor

    @classmethod
    def _trusted(cls, mean: np.ndarray, cholesky: np.ndarray) -> "FullGaussian":
        """``N(mean, A A^T)`` from a finite mean ``(d,)`` and a factor ``A (d, d)`` that a valid
        ``FullGaussian`` already holds (an optimizer's own arrays): kept as they are, unchecked."""
        self = cls.__new__(cls)
        self.mean, self.cholesky = mean, cholesky
        return self

    @classmethod
    def from_mean_std(cls, mean, std) -> "FullGaussian":
        """``N(mean, diag(std^2))`` from an optimizer's start, validated by ``check_mean_std``.

        ``std`` is a positive number (broadcast to ``(d,)``) or ``d`` positive numbers.
        """
        mean, std = check_mean_std(mean, std)
        return cls(mean, std**2)

    @property
    def dim(self) -> int:
        return self.mean.shape[0]

    @property
    def cov(self) -> np.ndarray:
        return self.cholesky @ self.cholesky.T

    @property
    def std(self) -> np.ndarray:
        """Marginal standard deviations ``sqrt(diag Sigma)``, ``(d,)``."""
        return np.sqrt(np.add.reduce(self.cholesky**2, axis=1))  # np.sum without its wrapper

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` draws ``mu + A z``, ``(n, d)``."""
        return self.mean + rng.standard_normal((n, self.dim)) @ self.cholesky.T

    def whiten(self, thetas) -> np.ndarray:
        """``z = A^{-1} (theta - mu)`` by triangular solve, ``(N, d)``."""
        diff = as_batch("thetas", thetas, (self.dim,)) - self.mean
        return solve_triangular(self.cholesky, diff.T, lower=True).T

    def log_det_cov(self) -> float:
        return float(2.0 * np.sum(np.log(np.diag(self.cholesky))))

    def log_prob(self, thetas) -> np.ndarray:
        """``-z^T z / 2 - sum log A_jj - d/2 log 2 pi``, ``(N,)``."""
        z = self.whiten(thetas)
        return -0.5 * np.sum(z**2, axis=1) - 0.5 * self.log_det_cov() - 0.5 * self.dim * _LOG_2PI

    def score_mean(self, thetas) -> np.ndarray:
        """``Sigma^{-1} (theta - mu) = A^{-T} z``, ``(N, d)``."""
        z = self.whiten(thetas)
        return solve_triangular(self.cholesky, z.T, lower=True, trans="T").T

    def score_cholesky(self, thetas) -> np.ndarray:
        """``d log pi / d A = tril(A^{-T} (z z^T - I))`` per sample, ``(N, d, d)``."""
        z = self.whiten(thetas)
        outer = z[:, :, None] * z[:, None, :] - np.eye(self.dim)
        inv_t = solve_triangular(self.cholesky, np.eye(self.dim), lower=True).T  # A^{-T}
        return np.tril(inv_t @ outer)

    def entropy(self) -> float:
        return float(0.5 * self.log_det_cov() + 0.5 * self.dim * (1.0 + _LOG_2PI))

    def kl(self, other: "FullGaussian") -> float:
        """``KL(self || other)`` in nats."""
        if other.dim != self.dim:
            raise ValueError(f"KL needs equal dimensions, got {self.dim} and {other.dim}")
        m = solve_triangular(other.cholesky, self.cholesky, lower=True)  # A2^{-1} A1
        diff = solve_triangular(other.cholesky, other.mean - self.mean, lower=True)
        trace = float(np.sum(m**2))
        return 0.5 * (trace + float(diff @ diff) - self.dim + other.log_det_cov() - self.log_det_cov())


def weighted_ml(thetas: np.ndarray, weights: np.ndarray, regularization: float = 1e-10, diagonal: bool = False, center=None):
    """Weighted maximum-likelihood Gaussian fit ([TH] eq. 2.14-2.15).

    Args:
        thetas: samples ``(N, d)``.
        weights: non-negative ``(N,)``; normalised here.
        regularization: ``lambda`` added to the diagonal (times the mean variance scale 1).
        diagonal: keep only ``diag(Sigma)``.
        center: covariance around this point ``(d,)`` instead of the new mean (PI^BB uses the old mean).

    Returns:
        ``(mean (d,), cov (d, d))``.
    """
    weights = np.asarray(weights, dtype=float)
    total = weights.sum()
    if not np.isfinite(total) or total <= 0 or np.any(weights < 0):
        raise ValueError("weights must be non-negative with a positive finite sum")
    w = weights / total
    mean = w @ thetas
    diff = thetas - (mean if center is None else center)
    cov = (w[:, None] * diff).T @ diff
    if diagonal:
        cov = np.diag(np.diag(cov))
    cov = 0.5 * (cov + cov.T) + regularization * np.eye(thetas.shape[1])
    return mean, cov
