import numpy as np
import pytest
from scipy import stats

from policysearch.search import DiagonalGaussian

MU = np.array([0.5, -2.0, 3.0])
SIGMA = np.array([0.7, 2.0, 1.3])


def test_log_prob_matches_scipy():
    dist = DiagonalGaussian(MU, SIGMA)
    x = np.random.default_rng(0).normal(size=(7, 3))
    expected = stats.multivariate_normal(MU, np.diag(SIGMA**2)).logpdf(x)
    np.testing.assert_allclose(dist.log_prob(x), expected, rtol=1e-12)


def _fd(f, x, i, h=1e-6):
    up, down = x.copy(), x.copy()
    up[i] += h
    down[i] -= h
    return (f(up) - f(down)) / (2 * h)


def test_scores_equal_finite_differences_of_log_prob():
    x = np.random.default_rng(1).normal(size=(5, 3)) * 2
    dist = DiagonalGaussian(MU, SIGMA)
    for j in range(3):
        d_mu = _fd(lambda m: DiagonalGaussian(m, SIGMA).log_prob(x), MU, j)
        d_sigma = _fd(lambda s: DiagonalGaussian(MU, s).log_prob(x), SIGMA, j)
        d_log = _fd(lambda ls: DiagonalGaussian(MU, np.exp(ls)).log_prob(x), np.log(SIGMA), j)
        np.testing.assert_allclose(dist.score_mean(x)[:, j], d_mu, rtol=1e-6, atol=1e-8)
        np.testing.assert_allclose(dist.score_std(x)[:, j], d_sigma, rtol=1e-6, atol=1e-8)
        np.testing.assert_allclose(dist.score_log_std(x)[:, j], d_log, rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize("parameterization", ["std", "log"])
def test_score_identities_monte_carlo(parameterization):
    # E[score] = 0 and E[score score^T] = F (block diagonal), within 3 standard errors (analytic; docs/policy_gradients.md)
    dist = DiagonalGaussian(MU, SIGMA)
    x = dist.sample(np.random.default_rng(2), 100_000)
    other = dist.score_std(x) if parameterization == "std" else dist.score_log_std(x)
    scores = np.hstack([dist.score_mean(x), other])
    se = scores.std(axis=0) / np.sqrt(len(x))
    assert np.all(np.abs(scores.mean(axis=0)) < 3 * se)
    outer = scores.T @ scores / len(x)
    fisher = np.diag(dist.fisher_diagonal(parameterization))
    products = scores[:, :, None] * scores[:, None, :]
    se_outer = products.std(axis=0) / np.sqrt(len(x))
    assert np.all(np.abs(outer - fisher) < 3 * se_outer + 1e-12)


def test_invalid_parameters():
    with pytest.raises(ValueError, match="std"):
        DiagonalGaussian(np.zeros(3), [1.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="shape"):
        DiagonalGaussian(np.zeros(3), np.ones(2))
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        DiagonalGaussian(np.zeros(3), 1.0).log_prob(np.zeros((2, 4)))
