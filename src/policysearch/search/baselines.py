"""Baselines and normalisations of likelihood-ratio (REINFORCE, [Wil92]) gradient estimates.

Shared by the episodic ``PolicyGradient`` (scores of the parameter distribution, one per
rollout) and meant for the step-based learners (episode-summed action scores). With scores
``s_i = grad log pi_i`` ``(N, K)`` and returns ``R_i`` ``(N,)``:

    g = (1/N) sum_i s_i (R_i - b)                                  likelihood_ratio_gradient

A constant baseline ``b`` leaves the estimate unbiased because ``E[grad log pi] = 0`` ([Wil92]);
the two that are computed from the batch itself add an O(1/N) bias, accepted in practice:

* ``"none"``: ``b = 0``;
* ``"mean"``: ``b = mean(R)``;
* ``"optimal"``: the variance-minimising baseline of each gradient component ``k`` ([PS08]),
  ``b_k = sum_i s_ik^2 R_i / sum_i s_ik^2``, and ``mean(R)`` where ``sum_i s_ik^2 = 0``.

Normalisations (``NORMALIZATIONS``), both off by default so that a learning rate means what
its source says: ``"standardize-returns"`` replaces ``R`` by ``(R - mean R) / std R`` before the
estimate (``normalize_returns``), ``"gradient-norm"`` rescales the estimate to unit length
(``normalize_gradient``).
"""

from __future__ import annotations

import numpy as np

from policysearch._fastmath import mean

BASELINES = ("none", "mean", "optimal")
NORMALIZATIONS = ("none", "gradient-norm", "standardize-returns")


def baseline(kind: str, scores: np.ndarray, returns: np.ndarray) -> float | np.ndarray:
    """The baseline ``b`` of ``kind`` (one of ``BASELINES``) for ``scores (N, K)`` and ``returns (N,)``.

    Returns a float for ``"none"`` and ``"mean"``, ``(K,)`` for ``"optimal"`` (per component).
    """
    if kind == "none":
        return 0.0
    if kind == "mean":
        return mean(returns)
    if kind != "optimal":
        raise ValueError(f"baseline must be one of {', '.join(map(repr, BASELINES))}; got {kind!r}")
    weight = scores**2
    total = weight.sum(axis=0)
    return np.divide(weight.T @ returns, total, out=np.full(total.shape, np.mean(returns)), where=total > 0)


def likelihood_ratio_gradient(scores: np.ndarray, returns: np.ndarray, b: float | np.ndarray) -> np.ndarray:
    """``(1/N) sum_i s_i (R_i - b)`` for ``scores (N, K)``, ``returns (N,)`` and ``b`` scalar or ``(K,)``: ``(K,)``."""
    return mean(scores * (returns[:, None] - b), axis=0)


def normalize_returns(kind: str, returns: np.ndarray) -> np.ndarray:
    """``(R - mean R) / std R`` (``/ 1`` if all are equal) if ``kind == "standardize-returns"``, else ``returns``."""
    if kind != "standardize-returns":
        return returns
    spread = returns.std()
    return (returns - returns.mean()) / (spread if spread > 0 else 1.0)


def normalize_gradient(kind: str, grad: np.ndarray) -> np.ndarray:
    """``grad / ||grad||`` (unchanged if the norm is 0) if ``kind == "gradient-norm"``, else ``grad``."""
    if kind != "gradient-norm":
        return grad
    norm = np.linalg.norm(grad)
    return grad / norm if norm > 0 else grad
