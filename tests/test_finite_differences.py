import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from policysearch.errors import NonFiniteError
from policysearch.search.finite_differences import FiniteDifferences, FiniteDifferencesConfig

THETA = np.array([1.0, -2.0, 0.5])


def sphere(thetas):
    return -np.sum(thetas**2, axis=1)


def _regress(opt, returns_fn, seed=0):
    thetas = opt.ask(np.random.default_rng(seed))
    return opt.gradient(thetas - opt.mean, returns_fn(thetas))


@pytest.mark.parametrize("distribution", ["gaussian", "uniform"])
@pytest.mark.parametrize("n_samples", [4, 7, 50])
def test_linear_returns_are_recovered_to_machine_precision(distribution, n_samples):
    # [RS10] eq. 10-13: J = c^T theta + c0 -> beta = (c, J(theta)) for any design with N >= d + 1
    c, c0 = np.array([0.3, -1.7, 2.5]), 4.2
    opt = FiniteDifferences(THETA, 0.7, n_samples=n_samples, distribution=distribution)
    grad, value = _regress(opt, lambda t: t @ c + c0)
    np.testing.assert_allclose(grad, c, rtol=0, atol=1e-12)
    assert value == pytest.approx(c @ THETA + c0, abs=1e-12)


def test_without_bias_column_an_offset_biases_the_gradient():
    c = np.array([0.3, -1.7, 2.5])
    opt = FiniteDifferences(THETA, 0.7, n_samples=10, bias_column=False)
    grad, value = _regress(opt, lambda t: (t - THETA) @ c)  # J(theta) = 0: exact
    np.testing.assert_allclose(grad, c, atol=1e-12)
    assert value is None
    grad, _ = _regress(opt, lambda t: (t - THETA) @ c + 5.0)  # J(theta) = 5: PyBrain's bias ([PyBrain] `.../finitedifference/fd.py`)
    assert np.max(np.abs(grad - c)) > 0.1


def test_sphere_gradient_with_many_gaussian_perturbations():
    # J = -||theta||^2, delta ~ N(0, eps^2 I): beta[:d] -> -2 theta, beta[d] -> -||theta||^2 - d eps^2
    opt = FiniteDifferences(THETA, 0.5, n_samples=20_000)
    grad, value = _regress(opt, sphere, seed=1)
    np.testing.assert_allclose(grad, -2 * THETA, rtol=0.03)
    assert value == pytest.approx(-THETA @ THETA - 3 * 0.25, rel=0.03)


def evals_to_norm(seed, d=5, budget=5000, target=1e-3, **config):
    """Evaluations until ||theta|| < target on the sphere from theta = 1; None if never."""
    rng = np.random.default_rng(seed)
    opt = FiniteDifferences(np.ones(d), 1.0, **config)
    evals = 0
    while evals < budget:
        if np.linalg.norm(opt.mean) < target:
            return evals
        thetas = opt.ask(rng)
        evals += len(thetas)
        opt.tell(thetas, sphere(thetas))
    return None


def test_converges_on_the_sphere():
    # measured: Gaussian, bias column, alpha 0.1, N = 12, eps0 = 1 decayed 0.99 per perturbation:
    # median 612 evaluations (540-672) over seeds 0-9; a fixed eps leaves an O(eps) noise floor
    results = [evals_to_norm(seed, decay=0.99) for seed in range(10)]
    reached = [r for r in results if r is not None and r <= 1000]
    assert len(reached) >= 9
    assert np.median(reached) <= 800


def test_fixed_scale_stalls_at_a_noise_floor():
    # the -||delta||^2 term is noise for the regression: with eps fixed at 1, ||theta|| stays ~ 0.1-1
    assert all(evals_to_norm(seed, budget=2000) is None for seed in range(3))


def test_default_batch_is_twice_the_number_of_unknowns():
    assert FiniteDifferences(np.zeros(5)).population_size == 12
    assert FiniteDifferences(np.zeros(5), n_samples=6).population_size == 6
    assert FiniteDifferences(np.zeros(5), bias_column=False, n_samples=5).population_size == 5
    with pytest.raises(ValueError, match=r"n_samples must be >= 6 \(d \+ 1\)"):
        FiniteDifferences(np.zeros(5), n_samples=5)
    with pytest.raises(ValueError, match=r"n_samples must be >= 5 \(d\)"):
        FiniteDifferences(np.zeros(5), n_samples=4, bias_column=False)


def test_pybrain_variant_fields():
    cfg = FiniteDifferencesConfig.pybrain()
    assert (cfg.distribution, cfg.decay, cfg.bias_column, cfg.n_samples, cfg.learning_rate) == (
        "uniform",
        0.999,
        False,
        10,
        0.1,
    )
    assert FiniteDifferencesConfig.pybrain(n_samples=20).n_samples == 20


def test_uniform_perturbations_decay_per_perturbation():
    opt = FiniteDifferences(np.zeros(2), 2.0, config=FiniteDifferencesConfig.pybrain())
    thetas = opt.ask(np.random.default_rng(0))
    bounds = 2.0 * 0.999 ** np.arange(10)
    assert np.all(np.abs(thetas) <= bounds[:, None])
    opt.tell(thetas, np.zeros(10))
    np.testing.assert_allclose(opt.std, 2.0 * 0.999**10, rtol=1e-14)
    many = FiniteDifferences(np.zeros(2), 2.0, distribution="uniform", n_samples=5000).ask(np.random.default_rng(1))
    assert np.abs(many).max() > 1.99  # half-width 2, not std 2


def test_normalized_gradient_steps_have_length_alpha():
    opt = FiniteDifferences(THETA, 0.01, normalize_gradient=True, learning_rate=0.05)
    rng = np.random.default_rng(2)
    thetas = opt.ask(rng)
    opt.tell(thetas, 1e6 * sphere(thetas))
    assert np.linalg.norm(opt.mean - THETA) == pytest.approx(0.05, rel=1e-12)
    np.testing.assert_allclose(opt.last_gradient, -THETA / np.linalg.norm(THETA), atol=0.02)


def test_step_is_alpha_times_the_regression_gradient():
    opt = FiniteDifferences(THETA, 0.3, learning_rate=0.1)
    thetas = opt.ask(np.random.default_rng(3))
    design = np.hstack([thetas - THETA, np.ones((len(thetas), 1))])
    beta = np.linalg.lstsq(design, sphere(thetas), rcond=None)[0]
    opt.tell(thetas, sphere(thetas))
    np.testing.assert_allclose(opt.mean, THETA + 0.1 * beta[:3], rtol=1e-12)
    assert opt.last_value == pytest.approx(beta[3])


@pytest.mark.parametrize(
    "options, message",
    [
        ({"learning_rate": 0.0}, "learning_rate"),
        ({"n_samples": 0}, "n_samples"),
        ({"distribution": "cauchy"}, "'gaussian', 'uniform'"),
        ({"bias_column": 1}, "bias_column must be True or False"),
        ({"decay": 0.0}, r"decay must be a number in \(0, 1\]"),
        ({"decay": 1.5}, "decay"),
        ({"normalize_gradient": "yes"}, "normalize_gradient"),
        ({"nonfinite": "ignore"}, "'raise', 'penalty'"),
    ],
)
def test_invalid_hyperparameters_fail_at_construction(options, message):
    with pytest.raises(ValueError, match=message):
        FiniteDifferencesConfig(**options)


def test_invalid_construction_arguments():
    with pytest.raises(ValueError, match="std"):
        FiniteDifferences(np.zeros(3), 0.0)
    with pytest.raises(ValueError, match="std"):
        FiniteDifferences(np.zeros(3), np.ones(2))
    with pytest.raises(ValueError, match="mean"):
        FiniteDifferences(np.full(3, np.nan))


def test_penalty_option_replaces_nonfinite_returns():
    opt = FiniteDifferences(THETA, n_samples=4, nonfinite="penalty")
    reference = FiniteDifferences(THETA, n_samples=4)
    thetas = opt.ask(np.random.default_rng(0))
    reference._asked, reference._deltas = thetas.copy(), opt._deltas.copy()
    opt.tell(thetas, np.array([-1.0, np.nan, -3.0, -np.inf]))
    reference.tell(thetas, np.array([-1.0, -3.0, -3.0, -3.0]))  # worst finite return
    np.testing.assert_array_equal(opt.mean, reference.mean)


def test_divergence_is_reported_not_silent():
    opt = FiniteDifferences(THETA, n_samples=4, learning_rate=1e300)
    thetas = opt.ask(np.random.default_rng(0))
    with pytest.raises(NonFiniteError, match="diverged"):
        opt.tell(thetas, 1e10 * sphere(thetas))


@pytest.mark.parametrize("config", [FiniteDifferencesConfig(decay=0.99), FiniteDifferencesConfig.pybrain()])
def test_resume_from_state_dict_is_bit_for_bit(config):
    def steps(opt, rng, n):
        for _ in range(n):
            thetas = opt.ask(rng)
            opt.tell(thetas, sphere(thetas))

    rng = np.random.default_rng(4)
    straight = FiniteDifferences(0.3 * THETA, 0.5, config)
    steps(straight, rng, 10)
    rng = np.random.default_rng(4)
    first = FiniteDifferences(0.3 * THETA, 0.5, config)
    steps(first, rng, 5)
    thetas = first.ask(rng)  # interrupt between ask and tell
    state = json.loads(json.dumps(first.state_dict(), default=lambda a: a.tolist()))
    rng_state = rng.bit_generator.state
    resumed = FiniteDifferences.from_state_dict(state)
    rng2 = np.random.default_rng()
    rng2.bit_generator.state = rng_state
    resumed.tell(thetas, sphere(thetas))
    steps(resumed, rng2, 4)
    np.testing.assert_array_equal(resumed.mean, straight.mean)
    np.testing.assert_array_equal(resumed.std, straight.std)
    assert resumed.iteration == 10


@settings(max_examples=60, deadline=None)
@given(
    exponent=st.integers(-12, 12),
    kind=st.sampled_from(["sphere", "constant", "outlier"]),
    dim=st.sampled_from([1, 4]),
    seed=st.integers(0, 2**16),
)
def test_numerics_under_scaled_constant_and_outlier_returns(exponent, kind, dim, seed):
    # d = 1 allows N = 2 (two unknowns with the bias column); d = 4 uses the default N = 10
    scale = 10.0**exponent
    opt = FiniteDifferences(np.ones(dim), 1.0, n_samples=2 if dim == 1 else None, normalize_gradient=exponent > 0)
    thetas = opt.ask(np.random.default_rng(seed))
    n = len(thetas)
    if kind == "sphere":
        returns = scale * sphere(thetas)
    elif kind == "constant":
        returns = np.full(n, scale)
    else:
        returns = scale * sphere(thetas)
        returns[0] -= 1e12 * scale
    opt.tell(thetas, returns)
    assert np.all(np.isfinite(opt.mean)) and np.all(np.isfinite(opt.last_gradient))
    assert np.all(opt.std > 0)
    if kind == "constant":
        np.testing.assert_allclose(opt.last_gradient, 0.0, atol=1e-9 * scale)
