import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import expm
from scipy.stats import special_ortho_group

from policysearch.errors import NonFiniteError
from policysearch.search.nes import SNES, XNES, SNESConfig, XNESConfig
from policysearch.search.shaping import rank_utilities


def sphere(x):
    return np.sum(x**2, axis=1)


def rosenbrock(x):
    return np.sum(100.0 * (x[:, 1:] - x[:, :-1] ** 2) ** 2 + (1.0 - x[:, :-1]) ** 2, axis=1)


def evals_to_target(opt, f, seed, budget, target=1e-10):
    """Evaluations (population_size per generation) until a generation's best sample has f < target."""
    rng, evals = np.random.default_rng(seed), 0
    while evals < budget:
        thetas = opt.ask(rng)
        costs = f(thetas)
        evals += len(thetas)
        if costs.min() < target:
            return evals
        opt.tell(thetas, -costs)
    return None


def steps(opt, rng, n, transform=lambda r: r, f=sphere):
    means = []
    for _ in range(n):
        thetas = opt.ask(rng)
        opt.tell(thetas, transform(-f(thetas)))
        means.append(opt.mean)
    return np.array(means)


# measured with an independent implementation (docs/optimizers.md): 1872 [1792-1936],
# 2320 [2250-2470], 549 [408-990]; thresholds in >= 8/10 seeds
@pytest.mark.parametrize(
    "cls, f, d, x0, std0, budget",
    [
        (XNES, sphere, 5, 1.0, 1.0, 3000),
        (SNES, sphere, 10, 1.0, 1.0, 3500),
        (XNES, rosenbrock, 2, 0.0, 0.5, 1500),
    ],
    ids=["xnes-sphere-5d", "snes-sphere-10d", "xnes-rosenbrock-2d"],
)
def test_known_answer_evaluations(cls, f, d, x0, std0, budget):
    results = [evals_to_target(cls(np.full(d, x0), std0), f, seed, budget) for seed in range(10)]
    assert sum(r is not None for r in results) >= 8, results


def test_defaults_resolved_from_dimension():
    x = XNES(np.zeros(5), 1.0)
    assert x.population_size == 8  # 4 + floor(3 ln 5)
    assert x.eta_sigma == x.eta_B == pytest.approx(0.6 * (3 + np.log(5)) / (5 * np.sqrt(5)))  # PyBrain's form
    s = SNES(np.zeros(10), 1.0)
    assert s.population_size == 10
    assert s.eta_sigma == pytest.approx(0.6 * (3 + np.log(10)) / (3 * np.sqrt(10)))
    assert XNES(np.zeros(1), 1.0).population_size == 4
    assert XNES(np.zeros(5), 1.0, population_size=2, eta_B=0.5).population_size == 2
    assert XNES(np.zeros(5), 1.0, eta_B=0.5).eta_B == 0.5


def test_initial_std_gives_diagonal_covariance_with_unit_det_b():
    std = np.array([0.5, 2.0, 3.0])
    opt = XNES(np.zeros(3), std)
    assert opt.sigma == pytest.approx(np.prod(std) ** (1 / 3))
    assert np.linalg.det(opt.B) == pytest.approx(1.0)
    np.testing.assert_allclose(opt.cov, np.diag(std**2))
    np.testing.assert_allclose(opt.std, std)


def test_xnes_step_matches_the_update_equations():
    # the xNES update ([GSYS10]; [WSG14] Alg. 5) written out with scipy's general expm as an independent oracle
    rng = np.random.default_rng(1)
    opt = XNES(np.array([1.0, -1.0, 2.0]), np.array([0.5, 1.0, 2.0]), eta_mu=0.7)
    mu, sigma, b, d = opt.mean, opt.sigma, opt.B.copy(), 3
    thetas = opt.ask(rng)
    z = np.linalg.solve(sigma * b, (thetas - mu).T).T
    returns = -sphere(thetas)
    opt.tell(thetas, returns)
    u = rank_utilities(returns)
    g_m = sum(uk * (np.outer(zk, zk) - np.eye(d)) for uk, zk in zip(u, z))
    g_sigma = np.trace(g_m) / d
    eta = 3 * (3 + np.log(d)) / (5 * d * np.sqrt(d))
    np.testing.assert_allclose(opt.mean, mu + 0.7 * sigma * b @ (u @ z), rtol=1e-12)
    assert opt.sigma == pytest.approx(sigma * np.exp(eta * g_sigma / 2), rel=1e-12)
    np.testing.assert_allclose(opt.B, b @ expm(eta * (g_m - g_sigma * np.eye(d)) / 2), rtol=1e-10, atol=1e-12)


def test_snes_step_matches_the_update_equations():
    rng = np.random.default_rng(2)
    opt = SNES(np.array([1.0, -1.0]), np.array([0.5, 2.0]), eta_sigma=0.3)
    mu, sigma = opt.mean, opt.std
    thetas = opt.ask(rng)
    z = (thetas - mu) / sigma
    returns = -sphere(thetas)
    opt.tell(thetas, returns)
    u = rank_utilities(returns)
    np.testing.assert_allclose(opt.mean, mu + sigma * (u @ z), rtol=1e-12)
    np.testing.assert_allclose(opt.std, sigma * np.exp(0.15 * (u @ (z**2 - 1))), rtol=1e-12)


def test_one_dimensional_xnes_is_snes():
    xnes = XNES(np.array([3.0]), 2.0)
    snes = SNES(np.array([3.0]), 2.0, eta_sigma=xnes.eta_sigma)
    np.testing.assert_allclose(
        steps(xnes, np.random.default_rng(3), 30), steps(snes, np.random.default_rng(3), 30), rtol=1e-10
    )
    np.testing.assert_allclose(xnes.std, snes.std, rtol=1e-10)


def test_xnes_is_rotation_invariant():
    # minimising f(Q y) from Q^T mu0 with A0 = Q^T A is the same run in rotated coordinates
    q = special_ortho_group.rvs(4, random_state=5)

    def ellipsoid(x):
        return np.sum(np.array([1.0, 10.0, 100.0, 1000.0]) * x**2, axis=1)

    plain = XNES(np.ones(4), 0.5)
    rotated = XNES.from_state_dict({**plain.state_dict(), "mean": q.T @ plain.mean, "B": q.T @ plain.B})
    means = steps(plain, np.random.default_rng(0), 40, f=ellipsoid)
    means_rot = steps(rotated, np.random.default_rng(0), 40, f=lambda y: ellipsoid(y @ q.T))
    np.testing.assert_allclose(means_rot @ q.T, means, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(q @ rotated.cov @ q.T, plain.cov, rtol=1e-8, atol=1e-14)


@pytest.mark.parametrize("cls", [XNES, SNES])
def test_monotone_transform_of_returns_gives_identical_run(cls):
    # shaping uses ranks only ([WSG14] Table 1 utilities); sphere costs stay well above exp's resolution here
    plain = steps(cls(np.ones(3), 1.0), np.random.default_rng(7), 25)
    for transform in (np.exp, lambda r: r**3 - 5.0, lambda r: 1e9 * r):
        np.testing.assert_array_equal(steps(cls(np.ones(3), 1.0), np.random.default_rng(7), 25, transform), plain)


def test_det_b_stays_one_over_a_long_run():
    opt = XNES(np.full(6, 2.0), np.array([0.1, 0.3, 1.0, 3.0, 10.0, 30.0]))
    steps(opt, np.random.default_rng(8), 500, f=rosenbrock)
    assert abs(np.linalg.slogdet(opt.B)[1]) < 1e-12


def test_converges_on_rotated_ellipsoid_where_snes_is_slower():
    # full covariance learns the rotated, ill-conditioned shape; a target separable SNES cannot meet
    q = special_ortho_group.rvs(3, random_state=1)

    def f(x):
        return np.sum(np.array([1.0, 1e2, 1e4]) * (x @ q.T) ** 2, axis=1)

    assert evals_to_target(XNES(np.ones(3), 1.0), f, 0, 6000) is not None
    assert evals_to_target(SNES(np.ones(3), 1.0), f, 0, 6000) is None


@pytest.mark.parametrize(
    "cls, options, message",
    [
        (XNESConfig, {"population_size": 1}, "population_size.*integer >= 2"),
        (XNESConfig, {"population_size": 4.5}, "population_size"),
        (XNESConfig, {"population_size": True}, "population_size"),
        (XNESConfig, {"eta_mu": 0.0}, "eta_mu"),
        (XNESConfig, {"eta_sigma": -1.0}, "eta_sigma.*> 0"),
        (XNESConfig, {"eta_B": float("nan")}, "eta_B"),
        (XNESConfig, {"nonfinite": "ignore"}, "'raise', 'penalty'"),
        (SNESConfig, {"population_size": 0}, "population_size"),
        (SNESConfig, {"eta_sigma": 0.0}, "eta_sigma"),
        (SNESConfig, {"eta_mu": -2.0}, "eta_mu"),
        (SNESConfig, {"nonfinite": "skip"}, "'raise', 'penalty'"),
    ],
)
def test_invalid_hyperparameters_fail_at_construction(cls, options, message):
    with pytest.raises(ValueError, match=message):
        cls(**options)


@pytest.mark.parametrize("cls", [XNES, SNES])
def test_invalid_start(cls):
    with pytest.raises(ValueError, match="std"):
        cls(np.zeros(3), -1.0)
    with pytest.raises(ValueError, match="std"):
        cls(np.zeros(3), np.ones(2))
    with pytest.raises(ValueError, match="eta_mu"):
        cls(np.zeros(3), 1.0, eta_mu=-1.0)


@pytest.mark.parametrize("cls", [XNES, SNES])
def test_penalty_option_replaces_nonfinite_returns(cls):
    opt = cls(np.ones(3), 1.0, population_size=4, nonfinite="penalty", penalty=-100.0)
    reference = cls(np.ones(3), 1.0, population_size=4)
    thetas = opt.ask(np.random.default_rng(0))
    reference.ask(np.random.default_rng(0))
    opt.tell(thetas, np.array([-1.0, np.nan, -3.0, np.inf]))
    reference.tell(thetas, np.array([-1.0, -100.0, -3.0, -100.0]))
    np.testing.assert_array_equal(opt.mean, reference.mean)
    np.testing.assert_array_equal(opt.std, reference.std)
    assert not np.array_equal(opt.mean, np.ones(3))


def test_divergence_is_reported_not_silent():
    opt = XNES(np.full(2, 1e300), 1e300, eta_mu=1e10)
    thetas = opt.ask(np.random.default_rng(0))
    with pytest.raises(NonFiniteError, match="diverged"):
        opt.tell(thetas, np.arange(len(thetas), dtype=float))


def _json_round_trip(state):
    return json.loads(json.dumps(state, default=lambda a: a.tolist()))


@pytest.mark.parametrize("cls", [XNES, SNES])
@pytest.mark.parametrize("pending_ask", [False, True])
def test_resume_from_state_dict_is_bit_for_bit(cls, pending_ask):
    std0 = np.array([0.5, 1.0, 2.0, 0.7])
    straight = cls(np.ones(4), std0)
    steps(straight, np.random.default_rng(4), 12, f=rosenbrock)

    rng = np.random.default_rng(4)
    first = cls(np.ones(4), std0)
    steps(first, rng, 6, f=rosenbrock)
    thetas = first.ask(rng) if pending_ask else None
    resumed = cls.from_state_dict(_json_round_trip(first.state_dict()))
    rng2 = np.random.default_rng()
    rng2.bit_generator.state = rng.bit_generator.state
    if pending_ask:
        resumed.tell(thetas, -rosenbrock(thetas))
    steps(resumed, rng2, 6 - pending_ask, f=rosenbrock)
    np.testing.assert_array_equal(resumed.mean, straight.mean)
    np.testing.assert_array_equal(resumed.std, straight.std)
    if cls is XNES:
        np.testing.assert_array_equal(resumed.B, straight.B)
        assert resumed.sigma == straight.sigma
    assert resumed.iteration == straight.iteration == 12


@settings(max_examples=60, deadline=None)
@given(
    cls=st.sampled_from([XNES, SNES]),
    dim=st.integers(1, 6),
    population=st.integers(2, 12),
    log_scale=st.floats(-12, 12),
    kind=st.sampled_from(["random", "constant", "outlier"]),
    seed=st.integers(0, 2**32 - 1),
)
def test_numerics_survive_any_return_scale(cls, dim, population, log_scale, kind, seed):
    rng = np.random.default_rng(seed)
    opt = cls(rng.normal(size=dim), np.exp(rng.uniform(-1, 1, size=dim)), population_size=population)
    scale = 10.0**log_scale
    for _ in range(20):
        thetas = opt.ask(rng)
        if kind == "random":
            returns = scale * rng.normal(size=population)
        elif kind == "constant":
            returns = np.full(population, scale)
        else:
            returns = np.full(population, -scale)
            returns[rng.integers(population)] = scale * 1e6
        opt.tell(thetas, returns)
        assert np.all(np.isfinite(opt.mean)) and np.all(np.isfinite(opt.std)) and np.all(opt.std > 0)
        if cls is XNES:
            assert np.all(np.linalg.eigvalsh(opt.cov) > 0)
            assert abs(np.linalg.slogdet(opt.B)[1]) < 1e-10
