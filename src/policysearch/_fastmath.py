"""numpy reductions without their Python layers, bit for bit: ``np.mean`` is the ufunc sum
and one division behind ~8 us of argument handling, a real share of an optimizer iteration on
these small batches (~100-200 us)."""

from __future__ import annotations

import numpy as np


def mean(values: np.ndarray, axis: int | None = None):
    """``np.mean(values, axis)`` of a float array: the same pairwise sum and IEEE division. A float
    for ``axis=None`` (NaN for an empty array, as numpy), else an array."""
    if axis is None:
        values = values.ravel()
        return float(np.add.reduce(values)) / values.size if values.size else float("nan")
    return np.add.reduce(values, axis=axis) / values.shape[axis]
