"""policysearch._fastmath: numpy's reductions without their wrappers must give numpy's bits."""

import numpy as np
import pytest

from policysearch._fastmath import mean


@pytest.mark.parametrize("n", [1, 2, 7, 8, 9, 50, 128, 129, 1000])
def test_mean_is_numpy_mean_bit_for_bit(n):
    rng = np.random.default_rng(n)
    for k in (1, 3, 20):
        values = rng.normal(size=(n, k)) * 10.0 ** rng.uniform(-3, 8)
        assert np.array_equal(mean(values, axis=0), np.mean(values, axis=0))
        wide = values.T.copy()
        assert np.array_equal(mean(wide, axis=1), np.mean(wide, axis=1))
        assert mean(values[:, 0].copy()) == float(np.mean(values[:, 0]))
        assert mean(values) == float(np.mean(values))  # every element, as np.mean with no axis


def test_mean_of_non_finite_and_empty_arrays_is_numpys():
    with np.errstate(invalid="ignore"):
        assert np.isnan(mean(np.array([np.inf, -np.inf]))) and mean(np.array([np.inf, 1.0])) == np.inf
        assert np.isnan(mean(np.zeros(0)))
