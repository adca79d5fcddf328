"""Fitness shaping: rank-based utilities that make updates invariant to monotone transforms of R."""

from __future__ import annotations

import numpy as np


def rank_utilities(returns: np.ndarray) -> np.ndarray:
    """NES utilities ([WSG14] Table 1), aligned with ``returns`` ``(N,)``.

    Rank k = 1 is the best return: ``u_k = max(0, log(N/2 + 1) - log k) / sum - 1/N``, so the
    utilities sum to zero (the ``- 1/N`` is the uniform baseline of PyBrain ``rankingfunctions.py``,
    ``HansenRanking(uniformBaseline=True)``) and only the better half is pushed towards.
    Ties: stable order.
    """
    returns = np.asarray(returns, dtype=float)
    n = returns.shape[0]
    ranks = np.empty(n)
    ranks[np.argsort(-returns, kind="stable")] = np.arange(1, n + 1)
    raw = np.maximum(0.0, np.log(n / 2 + 1) - np.log(ranks))
    return raw / raw.sum() - 1.0 / n
