"""Aggregation over repetitions: means and Student-t confidence intervals.

The quantiles come from scipy.special (``stdtrit``, ``ndtri``: the very functions behind
``scipy.stats.t.ppf`` and ``norm.ppf``, same numbers), which imports in a third of the time
scipy.stats takes: the report's figure workers need nothing else from scipy.
"""

from __future__ import annotations

import numpy as np
from scipy.special import ndtri, stdtrit


def mean_ci(values: np.ndarray, level: float = 0.95) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and ``level`` confidence half-width over axis 0, ignoring NaNs (ended repetitions).

    Args:
        values: ``(R, ...)``, one row per repetition.
    Returns:
        ``(mean, half_width, count)`` each of shape ``values.shape[1:]``; the half-width is
        ``t_{(1+level)/2, n-1} * s / sqrt(n)`` and NaN where fewer than two values exist.
    """
    values = np.asarray(values, dtype=float)
    finite = np.isfinite(values)
    count = finite.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        safe = np.where(finite, values, 0.0)
        mean = np.where(count > 0, safe.sum(axis=0) / np.maximum(count, 1), np.nan)
        dev = np.where(finite, values - mean, 0.0)
        var = (dev**2).sum(axis=0) / np.maximum(count - 1, 1)
        t = stdtrit(np.maximum(count - 1, 1), 0.5 + level / 2)
        half = np.where(count > 1, t * np.sqrt(var / np.maximum(count, 1)), np.nan)
    return mean, half, count


def welch_difference(a: np.ndarray, b: np.ndarray, level: float = 0.95) -> tuple[float, float]:
    """Difference of means ``mean(a) - mean(b)`` and its Welch ``level`` CI half-width."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    if a.size < 2 or b.size < 2:
        return float("nan"), float("nan")
    with np.errstate(over="ignore", invalid="ignore"):
        va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
        se2 = va + vb
        diff = float(a.mean() - b.mean())
        if se2 == 0:
            return diff, 0.0
        if not np.isfinite(se2):
            return diff, float("inf")
        dof = se2**2 / (va**2 / (a.size - 1) + vb**2 / (b.size - 1))
        return diff, float(stdtrit(dof, 0.5 + level / 2) * np.sqrt(se2))


def wilson_interval(successes: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Wilson score interval ``(low, high)`` of a success probability from ``successes`` of ``n``
    (Wilson 1927; well-behaved at 0 and n successes, unlike the normal approximation)."""
    if n <= 0:
        return float("nan"), float("nan")
    z = float(ndtri(0.5 + level / 2))
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return float(max(0.0, centre - half)), float(min(1.0, centre + half))
