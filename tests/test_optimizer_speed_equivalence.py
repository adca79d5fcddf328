"""The per-update fast paths (issue 16) give bit for bit what the code before them gave, and the
same errors for bad input."""

from __future__ import annotations

import numpy as np
import pytest

from policysearch._validation import all_finite, as_batch, check_mean, check_std, finite_or_minus_inf
from policysearch.errors import NonFiniteError
from policysearch.search import PoWER
from policysearch.search.base import check_finite_state, check_tell, handle_nonfinite
from policysearch.search.gaussian import FullGaussian, _cholesky
from policysearch.search.reps import kl_and_weights, logsumexp, reps_weights
from policysearch.tasks.functions import Ellipsoid


def _old_logsumexp(a):
    top = float(np.max(a))
    return top + float(np.log(np.sum(np.exp(a - top))))


def _old_kl_and_weights(a):
    a = a - np.max(a)
    log_sum = float(np.log(np.sum(np.exp(a))))
    w = np.exp(a - log_sum)
    w /= w.sum()
    return float(max(w @ a - log_sum + np.log(a.size), 0.0)), w


def test_check_mean_and_std_fast_paths_copy_and_still_reject_bad_values():
    mean, std = np.array([1.0, -2.0, 3.0]), np.array([0.5, 1.0, 2.0])
    for fast, slow in ((check_mean(mean), check_mean(mean.tolist())), (check_std(std, (3,)), check_std(std.tolist(), (3,)))):
        assert fast.tobytes() == slow.tobytes() and fast.dtype == slow.dtype
    assert check_mean(mean) is not mean and check_std(std, (3,)) is not std
    fortran = np.asfortranarray(np.arange(1.0, 7.0).reshape(2, 3))
    assert check_std(fortran, (2, 3)).flags.f_contiguous  # the layout np.array keeps
    with pytest.raises(ValueError, match=r"mean must be a finite array of shape \(d,\), got nan at index 1"):
        check_mean(np.array([0.0, np.nan]))
    with pytest.raises(ValueError, match=r"std must be a positive number or an array of shape \(2,\).*got -1.0 at index 1"):
        check_std(np.array([1.0, -1.0]), (2,))
    with pytest.raises(ValueError, match=r"got shape \(3,\)"):
        check_std(np.ones(3), (2,))


def test_batch_and_returns_checks():
    assert all_finite(np.ones((2, 2))) and not all_finite(np.array([1.0, np.inf]))
    with pytest.raises(ValueError, match=r"thetas must have shape \(N, 2\), got \(3,\)"):
        as_batch("thetas", np.ones(3), (2,))
    returns = np.array([1.0, -0.0, 2.0])
    out = finite_or_minus_inf(returns)
    assert out is not returns and out.tobytes() == returns.tobytes()
    assert finite_or_minus_inf([1.0, np.nan, np.inf]).tolist() == [1.0, -np.inf, -np.inf]
    asked = np.arange(6.0).reshape(3, 2)
    with pytest.raises(ValueError, match="differ from the samples"):
        check_tell(asked, asked + 1e-12, np.zeros(3))
    with pytest.raises(NonFiniteError):
        handle_nonfinite(np.array([1.0, np.nan]), "raise", None)
    assert handle_nonfinite(np.array([1.0, np.nan]), "penalty", None).tolist() == [1.0, 1.0]
    with pytest.raises(NonFiniteError, match="mean"):
        check_finite_state("X", mean=np.array([np.inf]), sigma=np.array(1.0))


@pytest.mark.parametrize("values", [[1.0, 2.0], [1e200, -1e200], [np.inf], [-np.inf, 1.0], [np.nan], [1e300, np.nan], [],
                                    [[1.0, 5e-324], [np.inf, 0.0]], 7.0, np.nan])
def test_all_finite_and_the_tell_checks_agree_with_their_exact_tests(values):
    """The dot-product shortcut (a finite sum of squares) never decides wrongly: squares that overflow
    go to the exact test; the byte comparison of ``check_tell`` keeps ``==``'s answer for -0.0."""
    arr = np.asarray(values, dtype=float)
    assert all_finite(arr) == bool(np.all(np.isfinite(arr)))
    if not np.all(np.isfinite(arr)):
        with pytest.raises(NonFiniteError, match="diverged: std became"):
            check_finite_state("X", mean=np.zeros(2), std=arr)
    else:
        check_finite_state("X", mean=np.zeros(2), std=arr)
    asked = np.array([[0.0, 1.0], [2.0, 3.0]])
    assert check_tell(asked, asked * -1.0 + 2 * asked, np.zeros(2))[0].tobytes() == asked.tobytes()
    negative_zero = asked.copy()
    negative_zero[0, 0] = -0.0  # other bytes, equal values: accepted as before
    assert check_tell(asked, negative_zero, np.zeros(2))[0][0, 0] == 0.0


def test_reps_dual_terms_are_the_old_ones_bit_for_bit():
    rng = np.random.default_rng(3)
    for scale in (1e-3, 1.0, 1e8):
        a = scale * rng.standard_normal(40)
        assert logsumexp(a) == _old_logsumexp(a)
        kl, w = kl_and_weights(a)
        old_kl, old_w = _old_kl_and_weights(a)
        assert kl == old_kl and w.tobytes() == old_w.tobytes()
    w, eta, kl = reps_weights(rng.standard_normal(50), 1.0)
    assert abs(kl - 1.0) <= 1e-6 and np.isclose(w.sum(), 1.0)


def test_cholesky_without_jitter_is_the_factor_of_cov_plus_zero_identity():
    rng = np.random.default_rng(0)
    m = rng.standard_normal((6, 6))
    cov = m @ m.T
    cov[0, 1] = cov[1, 0] = -0.0
    expected = np.linalg.cholesky(0.5 * (cov + cov.T) + 0.0 * np.eye(6))
    assert _cholesky(cov).tobytes() == expected.tobytes()


def test_power_keeps_its_factor_and_moves_the_mean_as_before():
    rng = np.random.default_rng(1)
    opt = PoWER(np.zeros(4), np.array([1.0, 2.0, 0.5, 3.0]), n_best=3)
    for _ in range(6):
        factor, theta = opt.distribution.cholesky.copy(), opt.mean
        thetas = opt.ask(rng)
        opt.tell(thetas, -np.sum(thetas**2, axis=1))
        weights = opt.last_weights
        assert opt.mean.tobytes() == (theta + weights @ (opt.memory_thetas - theta)).tobytes()
        assert opt.distribution.cholesky.tobytes() == factor.tobytes()
    restored = PoWER.from_state_dict(opt.state_dict())
    thetas = opt.ask(np.random.default_rng(5))
    assert np.array_equal(thetas, restored.ask(np.random.default_rng(5)))
    opt.tell(thetas, -np.sum(thetas**2, axis=1))
    restored.tell(thetas, -np.sum(thetas**2, axis=1))
    assert opt.mean.tobytes() == restored.mean.tobytes()
    assert isinstance(opt.distribution, FullGaussian) and np.array_equal(opt.cov, restored.cov)


def test_ellipsoid_scales_are_computed_once_and_read_only():
    f = Ellipsoid(5)
    assert f.scales is f.scales and not f.scales.flags.writeable
    assert f.scales.tobytes() == (1e6 ** (np.arange(5) / 4)).tobytes()
    x = np.random.default_rng(2).standard_normal((3, 5))
    assert f.evaluate(x).tobytes() == (-np.einsum("ni,i->n", x**2, 1e6 ** (np.arange(5) / 4))).tobytes()
