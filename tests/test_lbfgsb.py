"""search.lbfgsb drives scipy's L-BFGS-B routine without minimize's wrappers: the same bits."""

import numpy as np
import pytest
from scipy.optimize import minimize

from policysearch.search import lbfgsb as module
from policysearch.search.lbfgsb import lbfgsb
from policysearch.search.reps import reps_weights


def _problem(rng, n):
    """A smooth strictly convex ``f(x) -> (f, grad)`` in ``n`` dimensions."""
    a = rng.standard_normal((n, n))
    a = a @ a.T + 0.1 * np.eye(n)
    b = rng.standard_normal(n)

    def f(x):
        return float(0.5 * x @ a @ x - b @ x + np.sum(np.exp(0.3 * x))), a @ x - b + 0.3 * np.exp(0.3 * x)

    return f


def _cases(seed, count):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        n = int(rng.integers(1, 7))
        bounds = [(None if rng.random() < 0.5 else -0.4, None if rng.random() < 0.5 else 0.6) for _ in range(n)]
        options = {"ftol": float(10.0 ** rng.uniform(-15, -6)), "gtol": float(10.0 ** rng.uniform(-12, -4)),
                   "maxiter": int(rng.integers(1, 40)), "maxcor": int(rng.integers(2, 30))}
        yield _problem(rng, n), 3 * rng.standard_normal(n), bounds, options


def test_the_direct_driver_gives_minimizes_iterates_bit_for_bit():
    assert module.DIRECT  # the installed scipy (>= 1.15) takes the direct path, so this compares two codes
    mismatches = []
    for k, (f, x0, bounds, options) in enumerate(_cases(0, 200)):
        expected = minimize(f, x0, jac=True, method="L-BFGS-B", bounds=bounds, options=options).x
        got = lbfgsb(f, x0, bounds, **options)
        if not np.array_equal(expected, got):
            mismatches.append((k, expected, got))
    assert mismatches == []


def test_an_x0_outside_its_bounds_starts_clipped_as_in_minimize():
    f = _problem(np.random.default_rng(3), 2)
    bounds = [(0.0, 1.0), (None, -2.0)]
    expected = minimize(f, [5.0, 4.0], jac=True, method="L-BFGS-B", bounds=bounds, options={"ftol": 1e-12, "gtol": 1e-9}).x
    got = lbfgsb(f, [5.0, 4.0], bounds, ftol=1e-12, gtol=1e-9)
    assert np.array_equal(expected, got) and 0.0 <= got[0] <= 1.0 and got[1] <= -2.0


def test_the_reps_dual_solves_to_the_same_temperature_through_minimize(monkeypatch):
    rng = np.random.default_rng(7)
    batches = [-(rng.standard_normal(50) ** 2) * 10.0 ** rng.uniform(-3, 6) for _ in range(40)]
    direct = [reps_weights(r, epsilon) for r in batches for epsilon in (0.1, 1.0, 2.5)]
    monkeypatch.setattr(module, "DIRECT", False)  # the fallback for another scipy: minimize itself
    through_minimize = [reps_weights(r, epsilon) for r in batches for epsilon in (0.1, 1.0, 2.5)]
    for (w, eta, kl), (w2, eta2, kl2) in zip(direct, through_minimize):
        assert eta == eta2 and kl == kl2 and np.array_equal(w, w2)


@pytest.mark.parametrize("maxiter", [1, 2, 5])
def test_maxiter_stops_where_minimize_stops(maxiter):
    f = _problem(np.random.default_rng(11), 5)
    expected = minimize(f, np.full(5, 3.0), jac=True, method="L-BFGS-B", bounds=[(None, None)] * 5,
                        options={"ftol": 1e-15, "gtol": 1e-12, "maxiter": maxiter}).x
    got = lbfgsb(f, np.full(5, 3.0), [(None, None)] * 5, ftol=1e-15, gtol=1e-12, maxiter=maxiter)
    assert np.array_equal(expected, got)
    assert not np.allclose(got, lbfgsb(f, np.full(5, 3.0), [(None, None)] * 5, ftol=1e-15, gtol=1e-12))


def test_a_scipy_whose_routine_takes_other_arguments_falls_back_to_minimize(monkeypatch):
    def changed(*args):
        raise TypeError("setulb() takes 18 positional arguments but 17 were given")

    monkeypatch.setattr(module, "_setulb", changed)
    monkeypatch.setattr(module, "DIRECT", True)  # restored after the test
    f = _problem(np.random.default_rng(2), 3)
    expected = minimize(f, np.ones(3), jac=True, method="L-BFGS-B", bounds=[(None, None)] * 3,
                        options={"ftol": 1e-12, "gtol": 1e-9}).x
    assert np.array_equal(lbfgsb(f, np.ones(3), [(None, None)] * 3, ftol=1e-12, gtol=1e-9), expected)
    assert module.DIRECT is False


def test_a_type_error_of_the_function_itself_reaches_the_caller():
    def broken(x):
        raise TypeError("my function's own bug")

    with pytest.raises(TypeError, match="own bug"):
        lbfgsb(broken, np.ones(2), [(None, None)] * 2, ftol=1e-12, gtol=1e-9)
    assert module.DIRECT
