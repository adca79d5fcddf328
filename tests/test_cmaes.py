import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import gammaln
from scipy.stats import special_ortho_group

from policysearch.errors import NonFiniteError
from policysearch.search.cmaes import CMAES, CMAESConfig

TARGET = 1e-10


def sphere(x):
    return np.sum(x**2, axis=1)


def rosenbrock(x):
    return np.sum(100.0 * (x[:, 1:] - x[:, :-1] ** 2) ** 2 + (1.0 - x[:, :-1]) ** 2, axis=1)


def evals_to_target(opt, f, seed, budget):
    """Evaluations until a generation's best sample has f < TARGET (None if the budget runs out)."""
    rng, evals = np.random.default_rng(seed), 0
    while evals < budget:
        thetas = opt.ask(rng)
        costs = f(thetas)
        evals += len(thetas)
        if costs.min() < TARGET:
            return evals
        opt.tell(thetas, -costs)  # we maximise R = -f
    return None


def pycma_evals_to_target(f, x0, sigma0, popsize, seed, budget, active):
    """The same count for pycma's CMAEvolutionStrategy; pycma minimises f (the boundary adaptation)."""
    import cma  # pycma: a test-only dependency (the `test` extra); missing -> this test fails loudly

    options = {"verbose": -9, "seed": seed + 1, "tolfun": 0, "tolx": 0, "popsize": popsize, "CMA_active": active}
    es, evals = cma.CMAEvolutionStrategy(x0, sigma0, options), 0
    while evals < budget:
        xs = es.ask()
        costs = f(np.asarray(xs))
        evals += len(xs)
        if costs.min() < TARGET:
            return evals
        es.tell(xs, costs.tolist())
    return None


def median_evals(counts):
    return float(np.median([math.inf if c is None else c for c in counts]))


def steps(opt, rng, n, f=sphere, transform=lambda r: r):
    for _ in range(n):
        thetas = opt.ask(rng)
        opt.tell(thetas, transform(-f(thetas)))


# ---- known answers -----------------------------------------------------------------------


@pytest.mark.parametrize("active", [False, True])
@pytest.mark.parametrize("f, x0, sigma0", [(sphere, 1.0, 1.0), (rosenbrock, 0.0, 0.5)], ids=["sphere", "rosenbrock"])
def test_evaluations_within_115_percent_of_pycma_at_d10(f, x0, sigma0, active):
    # Issue's acceptance criterion: median evaluations to f < 1e-10 over 10 seeds, d = 10, same
    # lambda and sigma0. Like with like: our positive-weights variant (active=False, as [pycma] `cma/purecma.py`) against
    # pycma with CMA_active=False, our default active=True against pycma's default CMA_active=True. A run stuck in
    # Rosenbrock's local minimum (about 1 in 10) counts as infinitely many evaluations.
    d, budget = 10, (4_000 if f is sphere else 12_000)  # about 2x the medians
    start = np.full(d, x0)
    opt = CMAES(start, sigma0, active=active)
    ours = [evals_to_target(CMAES(start, sigma0, active=active), f, s, budget) for s in range(10)]
    ref = [pycma_evals_to_target(f, start, sigma0, opt.population_size, s, budget, active) for s in range(10)]
    assert median_evals(ours) <= 1.15 * median_evals(ref), (ours, ref)


@pytest.mark.parametrize(
    "f, d, x0, sigma0, spec_median, min_success",
    [
        (sphere, 2, 1.0, 1.0, 348, 10),
        (sphere, 5, 1.0, 1.0, 876, 10),
        (rosenbrock, 2, 0.0, 0.5, 591, 10),
        (rosenbrock, 5, 0.0, 0.5, 2356, 8),  # Rosenbrock d >= 4 has a local minimum some runs find
    ],
)
def test_known_answer_evaluations(f, d, x0, sigma0, spec_median, min_success):
    # measured with [pycma]'s `cma/purecma.py` (medians over 10 seeds, docs/optimizers.md); purecma
    # differs in d_sigma and the sigma update, so only generous bounds: median in [0.6, 1.25] x
    # purecma's, successes within 3x purecma's median.
    counts = [evals_to_target(CMAES(np.full(d, x0), sigma0), f, s, 3 * spec_median) for s in range(10)]
    assert sum(c is not None for c in counts) >= min_success, counts
    assert 0.6 * spec_median <= median_evals(counts) <= 1.25 * spec_median, counts


def test_learns_the_inverse_hessian_of_a_rotated_ellipsoid():
    # On f = x^T H x the adapted C approaches H^{-1} up to scale: cond(C H) small while cond(H) = 1e6.
    d = 5
    rotation = special_ortho_group.rvs(d, random_state=1)
    hessian = rotation @ np.diag(1e6 ** (np.arange(d) / (d - 1))) @ rotation.T
    opt = CMAES(np.ones(d), 1.0)
    assert evals_to_target(opt, lambda x: np.einsum("ni,ij,nj->n", x, hessian, x), 0, 6000) is not None
    root = np.linalg.cholesky(opt.C)
    eig = np.linalg.eigvalsh(root.T @ hessian @ root)
    assert eig.max() / eig.min() < 10
    assert np.linalg.cond(opt.C) > 1e4


# ---- analytic checks ---------------------------------------------------------------------------


def test_default_parameters_follow_the_tutorial_table():
    n = 10
    assert CMAES(np.zeros(n), 1.0).config.active  # Table 1 includes the negative weights
    opt = CMAES(np.zeros(n), 1.0, active=False)  # positive part, written out below
    assert (opt.population_size, opt.mu) == (10, 5)  # 4 + floor(3 ln 10) = 10
    raw = np.log(5.5) - np.log(np.arange(1, 6))
    np.testing.assert_allclose(opt.weights, np.concatenate([raw / raw.sum(), np.zeros(5)]), rtol=1e-15)
    mu_eff = 1 / np.sum((raw / raw.sum()) ** 2)
    assert opt.mu_eff == pytest.approx(mu_eff, rel=1e-15) and opt.mu_eff == pytest.approx(3.1672, abs=1e-4)
    assert opt.c_sigma == pytest.approx((mu_eff + 2) / (n + mu_eff + 5), rel=1e-14)
    assert opt.d_sigma == pytest.approx(1 + opt.c_sigma, rel=1e-14)  # sqrt((mu_eff-1)/11) < 1
    assert opt.c_c == pytest.approx((4 + mu_eff / n) / (n + 4 + 2 * mu_eff / n), rel=1e-14)
    assert opt.c_1 == pytest.approx(2 / (11.3**2 + mu_eff), rel=1e-14)
    assert opt.c_mu == pytest.approx(2 * (mu_eff - 2 + 1 / mu_eff) / (144 + mu_eff), rel=1e-14)
    assert opt.eigen_interval == 1
    big = CMAES(np.zeros(2), 1.0, population_size=400)  # d_sigma's max(0, ...) term is active
    expected = 1 + 2 * (math.sqrt((big.mu_eff - 1) / 3) - 1) + big.c_sigma
    assert big.d_sigma == pytest.approx(expected, rel=1e-14)
    assert big.c_mu == pytest.approx(1 - big.c_1)  # min(1 - c_1, ...) binds
    lazy = CMAES(np.zeros(1000), 1.0)
    assert lazy.eigen_interval == int(1 / (10 * 1000 * (lazy.c_1 + lazy.c_mu))) > 1


def test_active_weights_follow_the_tutorial():
    opt = CMAES(np.zeros(10), 1.0, active=True)
    w = opt.weights
    assert np.all(w[:5] > 0) and np.all(w[5:] < 0) and np.all(np.diff(w) < 0)
    assert w[:5].sum() == pytest.approx(1.0)
    raw = np.log(5.5) - np.log(np.arange(6, 11))
    mu_eff_minus = raw.sum() ** 2 / np.sum(raw**2)
    alpha = min(
        1 + opt.c_1 / opt.c_mu, 1 + 2 * mu_eff_minus / (opt.mu_eff + 2), (1 - opt.c_1 - opt.c_mu) / (10 * opt.c_mu)
    )
    assert -w[5:].sum() == pytest.approx(alpha)


def test_expected_norm_of_a_standard_normal():
    # E|N(0, I)| = sqrt(2) Gamma((n+1)/2) / Gamma(n/2); the tutorial's series is within 1e-3 for all n
    for n in (1, 2, 3, 5, 10, 100):
        exact = math.sqrt(2) * math.exp(gammaln((n + 1) / 2) - gammaln(n / 2))
        assert CMAES(np.zeros(n), 1.0).chi_n == pytest.approx(exact, rel=1e-3 if n < 10 else 2e-4)


def test_first_generation_update_by_hand():
    # From C = I, p = 0: every quantity of the tutorial's eq. 41-47 written out for one generation.
    n, rng = 4, np.random.default_rng(0)
    opt = CMAES(np.arange(n, dtype=float), 0.3, population_size=8, active=False)
    thetas = opt.ask(rng)
    returns = rng.standard_normal(8)
    opt.tell(thetas, returns)
    order = np.argsort(-returns)[:4]  # maximisation: the four largest returns
    y = (thetas[order] - np.arange(n)) / 0.3
    w = opt.weights[:4]
    y_w = w @ y
    np.testing.assert_allclose(opt.mean, np.arange(n) + 0.3 * y_w, rtol=1e-14)
    p_sigma = math.sqrt(opt.c_sigma * (2 - opt.c_sigma) * opt.mu_eff) * y_w
    np.testing.assert_allclose(opt.p_sigma, p_sigma, rtol=1e-13)
    norm = np.linalg.norm(p_sigma)
    assert opt.sigma == pytest.approx(0.3 * math.exp(opt.c_sigma / opt.d_sigma * (norm / opt.chi_n - 1)), rel=1e-13)
    h = norm / math.sqrt(1 - (1 - opt.c_sigma) ** 2) < (1.4 + 2 / 5) * opt.chi_n
    p_c = h * math.sqrt(opt.c_c * (2 - opt.c_c) * opt.mu_eff) * y_w
    np.testing.assert_allclose(opt.p_c, p_c, rtol=1e-13)
    C = (1 + opt.c_1 * (1 - h) * opt.c_c * (2 - opt.c_c) - opt.c_1 - opt.c_mu) * np.eye(n)
    C += opt.c_1 * np.outer(p_c, p_c) + opt.c_mu * sum(wi * np.outer(yi, yi) for wi, yi in zip(w, y))
    np.testing.assert_allclose(opt.C, C, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(opt.B @ np.diag(opt.D**2) @ opt.B.T, opt.C, atol=1e-12)  # decomposed
    np.testing.assert_allclose(opt.cov, opt.sigma**2 * opt.C)
    np.testing.assert_allclose(opt.std, opt.sigma * np.sqrt(np.diag(opt.C)))


def test_vector_std_gives_geometric_mean_sigma_and_unit_det_c():
    std = np.array([0.5, 2.0, 8.0])
    opt = CMAES(np.zeros(3), std)
    assert opt.sigma == pytest.approx(2.0)
    assert np.linalg.det(opt.C) == pytest.approx(1.0)
    np.testing.assert_allclose(opt.std, std)
    np.testing.assert_allclose(opt.cov, np.diag(std**2))
    samples = opt.ask(np.random.default_rng(0))
    assert samples.shape == (opt.population_size, 3)
    np.testing.assert_allclose(CMAES(np.zeros(3), 1.5).cov, 2.25 * np.eye(3))


@pytest.mark.parametrize("active", [False, True])
def test_monotone_transform_of_returns_gives_identical_run(active):
    a, b = CMAES(np.ones(5), 1.0, active=active), CMAES(np.ones(5), 1.0, active=active)
    steps(a, np.random.default_rng(3), 20)
    steps(b, np.random.default_rng(3), 20, transform=lambda r: 1e9 * np.tanh(r / 1e3) + 7.0)
    np.testing.assert_array_equal(a.mean, b.mean)
    np.testing.assert_array_equal(a.C, b.C)
    assert a.sigma == b.sigma


def test_minimising_instead_of_maximising_moves_the_other_way():
    up, down = CMAES(np.ones(3), 0.5), CMAES(np.ones(3), 0.5)
    steps(up, np.random.default_rng(0), 30)
    steps(down, np.random.default_rng(0), 30, transform=lambda r: -r)
    assert np.sum(up.mean**2) < 1e-2 < 1.0 < np.sum(down.mean**2)


def test_lazy_eigendecomposition_refreshes_on_schedule():
    opt = CMAES(np.ones(4), 1.0, eigen_interval=3)
    rng = np.random.default_rng(1)
    for it in range(1, 10):
        b_before = opt.B.copy()
        steps(opt, rng, 1)
        assert opt.eigen_iteration == 3 * (it // 3)
        if it % 3:
            np.testing.assert_array_equal(opt.B, b_before)  # stale between refreshes
        else:
            np.testing.assert_allclose((opt.B * opt.D**2) @ opt.B.T, opt.C, atol=1e-12)


def test_eigenvalue_floor_keeps_c_positive_definite():
    opt = CMAES(np.zeros(3), 1.0, eigen_interval=1)
    q = special_ortho_group.rvs(3, random_state=0)
    opt.C = q @ np.diag([1.0, 1e-3, -1e-18]) @ q.T  # round-off made C indefinite
    opt._decompose()
    assert np.all(opt.D > 0)
    assert np.linalg.eigvalsh(opt.C).min() > 0
    np.linalg.cholesky(opt.C)
    np.testing.assert_array_equal(opt.C, opt.C.T)
    steps(opt, np.random.default_rng(0), 3)
    assert np.all(np.isfinite(opt.mean))


# ---- bad input ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "options, message",
    [
        ({"population_size": 1}, "population_size must be None or an integer >= 2"),
        ({"population_size": 4.5}, "population_size"),
        ({"mu": 0}, "mu must be None or an integer >= 1"),
        ({"population_size": 6, "mu": 4}, r"mu must be <= population_size // 2 = 3"),
        ({"c_sigma": 0.0}, r"c_sigma must be None or a number in \(0, 1\]"),
        ({"c_c": 1.5}, r"c_c must be None or a number in \(0, 1\]"),
        ({"c_1": -0.1}, r"c_1 must be None or a number in \[0, 1\]"),
        ({"c_1": 0.6, "c_mu": 0.6}, "c_1 \\+ c_mu must be <= 1"),
        ({"d_sigma": 0.0}, "d_sigma"),
        ({"eigen_interval": 0}, "eigen_interval"),
        ({"active": "yes"}, "active must be True or False"),
        ({"nonfinite": "ignore"}, "'raise', 'penalty'"),
    ],
)
def test_invalid_hyperparameters_fail_at_construction(options, message):
    with pytest.raises(ValueError, match=message):
        CMAESConfig(**options)


def test_invalid_combinations_resolved_for_the_dimension_fail_at_construction():
    with pytest.raises(ValueError, match=r"mu must be <= population_size // 2 = 3"):
        CMAES(np.zeros(3), 1.0, mu=5)  # lambda = 4 + floor(3 ln 3) = 7
    with pytest.raises(ValueError, match="c_1 \\+ c_mu"):
        CMAES(np.zeros(2), 1.0, c_mu=0.95)  # default c_1 for n = 2 is about 0.16


@pytest.mark.parametrize(
    "mean, std, message",
    [
        (np.zeros(3), -1.0, "std must be a positive number or an array of shape"),
        (np.zeros(3), [1.0, 0.0, 1.0], "std must be a positive number or an array of shape"),
        (np.zeros(3), np.ones(2), r"std must be a positive number or an array of shape \(3,\)"),
        ([0.0, np.nan], 1.0, r"mean must be a finite array of shape \(d,\)"),
        (np.zeros((2, 2)), 1.0, r"mean must be a finite array of shape \(d,\)"),
    ],
)
def test_invalid_start(mean, std, message):
    with pytest.raises(ValueError, match=message):
        CMAES(mean, std)


def test_penalty_option_replaces_nonfinite_returns():
    opt = CMAES(np.ones(3), 1.0, population_size=6, nonfinite="penalty")
    reference = CMAES(np.ones(3), 1.0, population_size=6)
    thetas = opt.ask(np.random.default_rng(0))
    reference.ask(np.random.default_rng(0))
    opt.tell(thetas, np.array([-1.0, np.nan, -3.0, -np.inf, 0.5, -2.0]))
    reference.tell(thetas, np.array([-1.0, -3.0, -3.0, -3.0, 0.5, -2.0]))  # worst finite return
    np.testing.assert_array_equal(opt.mean, reference.mean)
    np.testing.assert_array_equal(opt.C, reference.C)
    fixed = CMAES(np.ones(3), 1.0, population_size=6, nonfinite="penalty", penalty=10.0)
    thetas = fixed.ask(np.random.default_rng(0))
    fixed.tell(thetas, np.array([-1.0, np.nan, -3.0, -4.0, -5.0, -6.0]))  # NaN -> 10: now the best
    np.testing.assert_allclose(fixed.mean, fixed.weights[:3] @ thetas[[1, 0, 2]])


def test_divergence_is_reported_not_silent():
    # maximising max|x_i| (finite for any finite x): sigma grows until the samples overflow
    opt = CMAES(np.zeros(3), 1e300)
    with pytest.raises(NonFiniteError, match="CMAES diverged"):
        steps(opt, np.random.default_rng(0), 1000, f=lambda x: -np.max(np.abs(x), axis=1))
    assert 0 < opt.iteration < 1000


# ---- resume ------------------------------------------------------------------------------------


def _json_round_trip(state):
    return json.loads(json.dumps(state, default=lambda a: a.tolist()))


@pytest.mark.parametrize("active", [False, True])
@pytest.mark.parametrize("pending_ask", [False, True])
def test_resume_from_state_dict_is_bit_for_bit(active, pending_ask):
    # eigen_interval = 3 and a break after 5 generations: B, D are 2 generations stale at the break.
    config = CMAESConfig(active=active, eigen_interval=3)
    start, std = np.array([0.0, 0.5, -0.5, 1.0]), np.array([0.5, 1.0, 0.25, 2.0])

    rng = np.random.default_rng(7)
    straight = CMAES(start, std, config)
    steps(straight, rng, 12, f=rosenbrock)

    rng = np.random.default_rng(7)
    first = CMAES(start, std, config)
    steps(first, rng, 5, f=rosenbrock)
    asked = first.ask(rng) if pending_ask else None
    state, rng_state = _json_round_trip(first.state_dict()), rng.bit_generator.state
    assert state["eigen_iteration"] == 3
    resumed = CMAES.from_state_dict(state)
    rng2 = np.random.default_rng()
    rng2.bit_generator.state = rng_state
    if pending_ask:
        resumed.tell(asked, -rosenbrock(asked))
        steps(resumed, rng2, 6, f=rosenbrock)
    else:
        steps(resumed, rng2, 7, f=rosenbrock)
    for key in ("mean", "C", "B", "D", "p_sigma", "p_c", "std"):
        np.testing.assert_array_equal(getattr(resumed, key), getattr(straight, key), err_msg=key)
    assert resumed.sigma == straight.sigma
    assert (resumed.iteration, resumed.eigen_iteration) == (straight.iteration, straight.eigen_iteration) == (12, 12)


# ---- numerics ----------------------------------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(
    dim=st.integers(1, 6),
    population=st.sampled_from([2, None, 20]),
    log_scale=st.floats(-12, 12),
    kind=st.sampled_from(["random", "constant", "outlier"]),
    active=st.booleans(),
    seed=st.integers(0, 2**16),
)
def test_numerics_survive_any_return_scale(dim, population, log_scale, kind, active, seed):
    start = np.random.default_rng(seed).standard_normal(dim)
    opt = CMAES(start, 0.7, population_size=population, active=active)
    unscaled = CMAES(start, 0.7, population_size=population, active=active)  # same run on unscaled returns
    rng, rng_unscaled, returns_rng = (np.random.default_rng(seed + k) for k in (1, 1, 2))
    scale = 10.0**log_scale
    for _ in range(8):
        thetas = opt.ask(rng)
        n = len(thetas)
        if kind == "constant":
            returns = np.ones(n)
        else:
            returns = returns_rng.standard_normal(n)
            if kind == "outlier":
                returns[returns_rng.integers(n)] = 1e12
        opt.tell(thetas, returns * scale)
        if kind != "constant" or log_scale == 0:  # rank-based: a positive scale changes nothing
            thetas_unscaled = unscaled.ask(rng_unscaled)
            np.testing.assert_array_equal(thetas_unscaled, thetas)
            unscaled.tell(thetas_unscaled, returns)
        assert np.all(np.isfinite(opt.mean)) and np.isfinite(opt.sigma) and opt.sigma > 0
        assert np.all(np.isfinite(opt.C)) and np.all(opt.D > 0)
        np.testing.assert_array_equal(opt.C, opt.C.T)
        assert np.linalg.eigvalsh(opt.C).min() > 0
        np.linalg.cholesky(opt.cov)
