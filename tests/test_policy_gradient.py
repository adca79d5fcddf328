import numpy as np
import pytest

from policysearch.errors import NonFiniteError
from policysearch.search import PolicyGradient, PolicyGradientConfig
from policysearch.tasks import BallThrow

MU = np.array([1.0, -2.0, 0.5])
SIGMA = np.array([0.5, 1.5, 1.0])


def sphere(thetas):
    return -np.sum(thetas**2, axis=1)


def _estimate(n=200_000, seed=0, offset=0.0, **config):
    opt = PolicyGradient(MU, SIGMA, n_samples=n, **config)
    rng = np.random.default_rng(seed)
    thetas = opt.ask(rng)
    return opt.gradient(thetas, sphere(thetas) + offset)


@pytest.mark.parametrize("baseline", ["none", "mean", "optimal"])
def test_quadratic_oracle_mean_and_std(baseline):
    # J(mu, sigma) = -sum(mu^2 + sigma^2): dJ/dmu = -2 mu, dJ/dsigma = -2 sigma exactly (analytic)
    grad = _estimate(baseline=baseline, learn_std=True)
    expected = np.concatenate([-2 * MU, -2 * SIGMA])
    np.testing.assert_allclose(grad, expected, atol=0.05 * np.abs(expected).max())


def test_log_std_and_natural_gradients():
    grad = _estimate(baseline="mean", learn_std=True, std_parameterization="log")
    np.testing.assert_allclose(grad[3:], -2 * SIGMA**2, rtol=0.05)  # dJ/dlog sigma = sigma dJ/dsigma
    nat = _estimate(baseline="mean", learn_std=True, natural=True)
    # F^-1 g: sigma^2 (-2 mu) for the mean, (sigma^2 / 2)(-2 sigma) for the std
    np.testing.assert_allclose(nat, np.concatenate([-2 * SIGMA**2 * MU, -SIGMA**3]), rtol=0.05, atol=0.02)


def test_baseline_reduces_gradient_variance():
    # returns with a large constant offset: the baseline removes its contribution to the variance
    def spread(baseline):
        grads = [_estimate(n=200, seed=s, offset=-1000.0, baseline=baseline) for s in range(200)]
        return np.var(grads, axis=0).sum()

    none, mean, optimal = spread("none"), spread("mean"), spread("optimal")
    assert mean < none / 100
    assert optimal < none / 100


def test_optimal_baseline_formula():
    opt = PolicyGradient(MU, SIGMA, n_samples=8, baseline="optimal")
    thetas = opt.ask(np.random.default_rng(3))
    returns = sphere(thetas)
    s = (thetas - MU) / SIGMA**2
    b = (s**2 * returns[:, None]).sum(0) / (s**2).sum(0)
    np.testing.assert_allclose(opt.gradient(thetas, returns), np.mean(s * (returns[:, None] - b), axis=0), rtol=1e-12)


def test_learns_the_ball_throw():
    # stated return: homework (e) settings reach an average return above -50 (from -2.1e5) in 60 iterations
    task = BallThrow()
    finals = []
    for seed in range(3):
        rng = np.random.default_rng(seed)
        opt = PolicyGradient(np.zeros(10), 5.0, learning_rate=0.4, baseline="mean")
        for _ in range(60):
            thetas = opt.ask(rng)
            returns = task.evaluate(thetas, rng)
            opt.tell(thetas, returns)
        finals.append(task.evaluate(opt.mean[None], rng)[0])
    assert min(finals) > -50


def test_resume_from_state_dict_is_bit_for_bit():
    def steps(opt, rng, n):
        for _ in range(n):
            thetas = opt.ask(rng)
            opt.tell(thetas, sphere(thetas))

    rng = np.random.default_rng(4)
    straight = PolicyGradient(MU, SIGMA, n_samples=10, baseline="mean", learn_std=True, learning_rate=0.05)
    steps(straight, rng, 10)

    rng = np.random.default_rng(4)
    first = PolicyGradient(MU, SIGMA, n_samples=10, baseline="mean", learn_std=True, learning_rate=0.05)
    steps(first, rng, 5)
    state, rng_state = first.state_dict(), rng.bit_generator.state
    resumed = PolicyGradient.from_state_dict(state)
    rng2 = np.random.default_rng()
    rng2.bit_generator.state = rng_state
    steps(resumed, rng2, 5)
    np.testing.assert_array_equal(resumed.mean, straight.mean)
    np.testing.assert_array_equal(resumed.std, straight.std)
    assert resumed.iteration == 10


def test_std_trust_region_caps_the_change_per_iteration():
    opt = PolicyGradient(MU, SIGMA, n_samples=20, learn_std=True, std_learning_rate=1e3, max_std_change=0.1)
    rng = np.random.default_rng(6)
    for _ in range(5):
        before = opt.std.copy()
        thetas = opt.ask(rng)
        opt.tell(thetas, sphere(thetas) * 1e5)
        ratio = opt.std / before
        assert np.all(ratio <= np.exp(0.1) * (1 + 1e-12)) and np.all(ratio >= np.exp(-0.1) * (1 - 1e-12))
        assert np.any(np.isclose(ratio, np.exp(-0.1)) | np.isclose(ratio, np.exp(0.1)))  # the cap binds


def test_std_floor_is_respected():
    opt = PolicyGradient(MU, SIGMA, n_samples=20, learn_std=True, learning_rate=10.0, std_min=0.3)
    rng = np.random.default_rng(5)
    for _ in range(10):
        thetas = opt.ask(rng)
        opt.tell(thetas, sphere(thetas))
    assert np.all(opt.std >= 0.3)


@pytest.mark.parametrize(
    "options, message",
    [
        ({"learning_rate": 0.0}, "learning_rate"),
        ({"learning_rate": -1.0}, "learning_rate"),
        ({"baseline": "median"}, "'none', 'mean', 'optimal'"),
        ({"normalize": "yes"}, "normalize"),
        ({"n_samples": 1}, "n_samples"),
        ({"std_min": 0.0}, "std_min"),
        ({"nonfinite": "ignore"}, "'raise', 'penalty'"),
    ],
)
def test_invalid_hyperparameters_fail_at_construction(options, message):
    with pytest.raises(ValueError, match=message):
        PolicyGradientConfig(**options)


def test_invalid_initial_std():
    with pytest.raises(ValueError, match="std"):
        PolicyGradient(np.zeros(3), -1.0)


def test_penalty_option_replaces_nonfinite_returns():
    opt = PolicyGradient(MU, SIGMA, n_samples=4, nonfinite="penalty", baseline="mean")
    thetas = opt.ask(np.random.default_rng(0))
    reference = PolicyGradient(MU, SIGMA, n_samples=4, baseline="mean")
    reference._asked = thetas.copy()
    opt.tell(thetas, np.array([-1.0, np.nan, -3.0, -np.inf]))
    reference.tell(thetas, np.array([-1.0, -3.0, -3.0, -3.0]))  # worst finite return
    np.testing.assert_array_equal(opt.mean, reference.mean)


def test_divergence_is_reported_not_silent():
    opt = PolicyGradient(MU, SIGMA, n_samples=4, learning_rate=1e300)
    thetas = opt.ask(np.random.default_rng(0))
    with pytest.raises(NonFiniteError, match="diverged"):
        opt.tell(thetas, sphere(thetas) * 1e10)
