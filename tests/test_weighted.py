import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from policysearch.search.gaussian import weighted_ml
from policysearch.search.weighted import PIBB, RWR, PIBBConfig, PoWER, PoWERConfig, RWRConfig, exponential_weights


def sphere(thetas):
    return -np.sum(thetas**2, axis=1)


def jsonable(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, dict):
        return {k: jsonable(v) for k, v in value.items()}
    return value


def _evals_to_target(cls, seed, target, budget, d=2, std=1.0, **config):
    rng = np.random.default_rng(seed)
    opt = cls(np.ones(d), std, **config)
    evals = 0
    while evals < budget:
        thetas = opt.ask(rng)
        evals += len(thetas)
        if np.min(-sphere(thetas)) < target:
            return evals
        opt.tell(thetas, sphere(thetas))
    return None


def _successes(cls, target, budget, **config):
    results = [_evals_to_target(cls, seed, target, budget, **config) for seed in range(10)]
    return [r for r in results if r is not None]


# --- RWR --------------------------------------------------------------------------------------


def test_rwr_weights_and_update():
    returns = np.array([-3.0, -1.0, -2.5, -0.2])
    w = exponential_weights(returns, 0.7)
    expected = np.exp(0.7 * (returns - returns.max()))
    np.testing.assert_allclose(w, expected / expected.sum(), rtol=1e-12)
    w_std = exponential_weights(returns, 0.7, from_std=True)
    expected = np.exp(0.7 * (returns - returns.max()) / returns.std())
    np.testing.assert_allclose(w_std, expected / expected.sum(), rtol=1e-12)
    # beta_from_std is invariant to the return scale; a fixed beta is not (it must be tuned)
    np.testing.assert_allclose(exponential_weights(1e6 * returns, 0.7, from_std=True), w_std, rtol=1e-10)
    assert not np.allclose(exponential_weights(1e6 * returns, 0.7), w)

    opt = RWR(np.array([1.0, -1.0, 0.0]), np.array([1.0, 0.5, 2.0]), n_samples=12, regularization=1e-4)
    scale = np.mean(opt.std**2)
    thetas = opt.ask(np.random.default_rng(0))
    opt.tell(thetas, sphere(thetas))
    mean, cov = weighted_ml(thetas, exponential_weights(sphere(thetas), 0.7), 1e-4 * scale)
    np.testing.assert_allclose(opt.mean, mean, rtol=1e-12)
    np.testing.assert_allclose(opt.cov, cov, rtol=1e-10)


def test_rwr_sphere():
    # fixed beta = 0.7 (mushroom-rl), N = 100: 10/10 reach f < 1e-2, measured median 200 evals (100-400);
    # it stalls near the optimum where return differences << 1/beta (0/10 reach 1e-10 in 2e4)
    done = _successes(RWR, 1e-2, 2000)
    assert len(done) == 10 and np.median(done) <= 600
    # beta_from_std, N = 25: 10/10 reach 1e-10, measured median 950 evals (700-1025)
    done = _successes(RWR, 1e-10, 2500, beta_from_std=True, n_samples=25)
    assert len(done) >= 9 and np.median(done) <= 1500


# --- PoWER ------------------------------------------------------------------------------------


def test_power_update_and_memory():
    opt = PoWER(np.zeros(2), 0.5, n_samples=4, n_best=3, beta=2.0)
    rng = np.random.default_rng(1)
    seen_t, seen_r = [], []
    cov0 = opt.cov.copy()
    for _ in range(3):
        theta = opt.mean.copy()
        thetas = opt.ask(rng)
        returns = sphere(thetas - 1.0)
        opt.tell(thetas, returns)
        seen_t.append(thetas)
        seen_r.append(returns)
        all_t, all_r = np.vstack(seen_t), np.concatenate(seen_r)
        best = np.argsort(-all_r)[:3]
        np.testing.assert_array_equal(np.sort(opt.memory_returns), np.sort(all_r[best]))
        r_prime = np.exp(2.0 * (all_r[best] - all_r[best].max()))
        expected = theta + (r_prime @ (all_t[best] - theta)) / r_prime.sum()  # Kober & Peters, episodic
        np.testing.assert_allclose(opt.mean, expected, rtol=1e-12)
        np.testing.assert_array_equal(opt.cov, cov0)  # constant exploration


def test_power_sphere():
    # constant sigma = 0.1, one rollout per update, 500 rollouts, 10 seeds:
    # measured f(mean) median 2.1e-5, worst 1.1e-4, i.e. far below the exploration scale d sigma^2 = 0.02
    finals = []
    for seed in range(10):
        rng = np.random.default_rng(seed)
        opt = PoWER(np.ones(2), 0.1)
        for _ in range(500):
            thetas = opt.ask(rng)
            opt.tell(thetas, sphere(thetas))
        finals.append(-sphere(opt.mean[None])[0])
    assert np.median(finals) < 1e-4
    assert max(finals) < 1e-3


# --- PI^BB / CEM ------------------------------------------------------------------------------


def test_pibb_weights():
    returns = np.array([-4.0, -1.0, -2.0, -3.0, -1.5, -0.5])
    costs = -returns
    opt = PIBB(np.zeros(2), 1.0, n_samples=6)
    p = np.exp(-10 * (costs - costs.min()) / (costs.max() - costs.min()))
    np.testing.assert_allclose(opt.weights(returns), p / p.sum(), rtol=1e-12)
    np.testing.assert_allclose(opt.weights(1e-12 * returns + 7.0), p / p.sum(), rtol=1e-3)  # affine invariant
    np.testing.assert_array_equal(opt.weights(np.full(6, 2.0)), np.full(6, 1 / 6))
    cem = PIBB(np.zeros(2), 1.0, n_samples=6, weighting="cem", elite_fraction=0.5)
    np.testing.assert_array_equal(cem.weights(returns), [0, 1 / 3, 0, 0, 1 / 3, 1 / 3])


def test_pibb_update_around_the_old_mean_with_low_pass():
    opt = PIBB(np.array([0.5, -0.5, 1.0]), np.array([1.0, 2.0, 0.5]), n_samples=10, rho=0.3, regularization=1e-3)
    old_mean, old_cov, scale = opt.mean.copy(), opt.cov.copy(), np.mean(opt.std**2)
    thetas = opt.ask(np.random.default_rng(2))
    returns = sphere(thetas)
    opt.tell(thetas, returns)
    p = PIBB(np.zeros(3), 1.0).weights(returns)
    np.testing.assert_allclose(opt.mean, p @ thetas, rtol=1e-12)
    e = thetas - old_mean
    expected = 0.7 * old_cov + 0.3 * ((p[:, None] * e).T @ e + 1e-3 * scale * np.eye(3))
    np.testing.assert_allclose(opt.cov, expected, rtol=1e-10)


def test_pibb_rho_zero_and_std_floor():
    opt = PIBB(np.ones(2), 1.0, rho=0.0)
    rng = np.random.default_rng(3)
    for _ in range(5):
        thetas = opt.ask(rng)
        opt.tell(thetas, sphere(thetas))
    np.testing.assert_allclose(opt.cov, np.eye(2), atol=1e-12)  # mean-only update
    opt = PIBB(np.ones(3), 1.0, rho=1.0, std_min=0.05)
    for _ in range(40):
        thetas = opt.ask(rng)
        opt.tell(thetas, sphere(thetas))
        assert np.all(np.diag(opt.cov) >= 0.05**2 * (1 - 1e-12))
        assert np.all(np.linalg.eigvalsh(opt.cov) > 0)
    assert np.min(opt.std) == pytest.approx(0.05, rel=1e-3)  # the floor binds


def test_pibb_sphere():
    # defaults (N = 15, h = 10, rho = 0.5), d = 2 from x0 = 1, sigma0 = 1, target 1e-10, 10 seeds.
    # Measured: PI^BB median 705 evals (630-765); rho = 1: 285 (225-540); CEM (elite 0.5): 810 (705-855)
    done = _successes(PIBB, 1e-10, 1500)
    assert len(done) == 10 and np.median(done) <= 1000
    done = _successes(PIBB, 1e-10, 1500, rho=1.0)
    assert len(done) >= 9 and np.median(done) <= 600
    done = _successes(PIBB, 1e-10, 1500, weighting="cem")
    assert len(done) >= 9 and np.median(done) <= 1200


# --- conventions shared by the three ----------------------------------------------------------

ALGORITHMS = [(RWR, {"n_samples": 8}), (PoWER, {"n_samples": 3, "n_best": 4}), (PIBB, {"n_samples": 8})]


@pytest.mark.parametrize(
    "config, options, message",
    [
        (RWRConfig, {"beta": 0.0}, "beta"),
        (RWRConfig, {"n_samples": 0}, "n_samples must be an integer >= 1"),
        (RWRConfig, {"regularization": -1.0}, "regularization"),
        (RWRConfig, {"beta_from_std": 1}, "beta_from_std must be True or False"),
        (RWRConfig, {"nonfinite": "ignore"}, "'raise', 'penalty'"),
        (PoWERConfig, {"n_best": 0}, "n_best must be an integer >= 1"),
        (PoWERConfig, {"beta": -1.0}, "beta"),
        (PIBBConfig, {"weighting": "cma"}, "'exponential', 'cem'"),
        (PIBBConfig, {"eliteness": 0.0}, "eliteness"),
        (PIBBConfig, {"elite_fraction": 0.0}, r"elite_fraction must be in \(0, 1\]"),
        (PIBBConfig, {"rho": 1.5}, r"rho must be in \[0, 1\]"),
        (PIBBConfig, {"std_min": 0.0}, "std_min"),
        (PIBBConfig, {"diagonal": "no"}, "diagonal must be True or False"),
    ],
)
def test_invalid_hyperparameters_fail_at_construction(config, options, message):
    with pytest.raises(ValueError, match=message):
        config(**options)


@pytest.mark.parametrize("cls, config", ALGORITHMS)
def test_invalid_initial_std(cls, config):
    with pytest.raises(ValueError, match="std"):
        cls(np.zeros(3), -1.0, **config)


@pytest.mark.parametrize("cls, config", ALGORITHMS)
def test_penalty_option_replaces_nonfinite_returns(cls, config):
    n = config["n_samples"]
    opt = cls(np.zeros(3), 1.0, nonfinite="penalty", **config)
    thetas = opt.ask(np.random.default_rng(0))
    reference = cls(np.zeros(3), 1.0, **config)
    reference._asked = thetas.copy()
    returns = sphere(thetas)
    bad = returns.copy()
    bad[0] = np.nan
    worst = returns[1:].min()
    opt.tell(thetas, bad)
    reference.tell(thetas, np.r_[worst, returns[1:]])
    np.testing.assert_array_equal(opt.mean, reference.mean)
    np.testing.assert_array_equal(opt.cov, reference.cov)
    assert n == len(returns)


@pytest.mark.parametrize("cls, config", ALGORITHMS)
def test_resume_from_state_dict_is_bit_for_bit(cls, config):
    def steps(opt, rng, n):
        for _ in range(n):
            thetas = opt.ask(rng)
            opt.tell(thetas, sphere(thetas - 0.3))

    rng = np.random.default_rng(4)
    straight = cls(np.ones(3), 1.0, **config)
    steps(straight, rng, 10)
    rng = np.random.default_rng(4)
    first = cls(np.ones(3), 1.0, **config)
    steps(first, rng, 5)
    state, rng_state = json.loads(json.dumps(jsonable(first.state_dict()))), rng.bit_generator.state
    resumed = cls.from_state_dict(state)
    rng2 = np.random.default_rng()
    rng2.bit_generator.state = rng_state
    steps(resumed, rng2, 5)
    np.testing.assert_array_equal(resumed.mean, straight.mean)
    np.testing.assert_array_equal(resumed.distribution.cholesky, straight.distribution.cholesky)
    assert resumed.iteration == 10


@settings(max_examples=40, deadline=None)
@given(
    log_scale=st.floats(-12, 12),
    pattern=st.sampled_from(["random", "constant", "outlier"]),
    n=st.sampled_from([2, 3, 10]),
    which=st.sampled_from(["rwr", "rwr-std", "power", "power-std", "pibb", "cem", "pibb-diag"]),
    seed=st.integers(0, 2**16),
)
def test_numerics_any_return_scale(log_scale, pattern, n, which, seed):
    opt = {
        "rwr": lambda: RWR(np.ones(3), 1.0, n_samples=n),
        "rwr-std": lambda: RWR(np.ones(3), 1.0, n_samples=n, beta_from_std=True),
        "power": lambda: PoWER(np.ones(3), 1.0, n_samples=n, n_best=3),
        "power-std": lambda: PoWER(np.ones(3), 1.0, n_samples=n, beta_from_std=True),
        "pibb": lambda: PIBB(np.ones(3), 1.0, n_samples=n, rho=1.0),
        "cem": lambda: PIBB(np.ones(3), 1.0, n_samples=n, weighting="cem"),
        "pibb-diag": lambda: PIBB(np.ones(3), 1.0, n_samples=n, diagonal=True, std_min=1e-3),
    }[which]()
    rng = np.random.default_rng(seed)
    for _ in range(3):
        thetas = opt.ask(rng)
        returns = {"random": sphere(thetas), "constant": np.full(n, -2.0), "outlier": np.eye(n)[0]}[pattern]
        opt.tell(thetas, returns * 10.0**log_scale)
        assert np.all(np.isfinite(opt.mean)) and np.all(np.isfinite(opt.cov))
        assert np.all(np.linalg.eigvalsh(opt.cov) > 0) and np.all(opt.std > 0)
        assert np.all(opt.last_weights >= 0) and opt.last_weights.sum() == pytest.approx(1.0)
