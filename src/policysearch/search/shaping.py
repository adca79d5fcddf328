"""Fitness shaping: rank-based utilities that make updates invariant to monotone transforms of R."""

from __future__ import annotations

import numpy as np


def rank_utilities(returns: np.ndarray) -> np.ndarray:
    """NES utilities ([WSG14] Table 1), aligned with ``returns`` ``(N,)`` (or ``(R, N)``: row by row).

    Rank k = 1 is the best return: ``u_k = max(0, log(N/2 + 1) - log k) / sum - 1/N``, so the
    utilities sum to zero (the ``- 1/N`` is the uniform baseline of PyBrain ``rankingfunctions.py``,
    ``HansenRanking(uniformBaseline=True)``) and only the better half is pushed towards.
    Ties: stable order.
    """
    returns = np.asarray(returns, dtype=float)
    n = returns.shape[-1]
    order, ranks = np.argsort(-returns, axis=-1, kind="stable"), np.empty(returns.shape)
    if returns.ndim == 1:
        ranks[order] = np.arange(1, n + 1)
    else:  # (R, N): each row its own ranking, with the numbers of one row alone
        np.put_along_axis(ranks, order, np.broadcast_to(np.arange(1.0, n + 1), returns.shape), axis=-1)
    raw = np.maximum(0.0, np.log(n / 2 + 1) - np.log(ranks))
    return raw / np.add.reduce(raw, axis=-1, keepdims=True) - 1.0 / n
