import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import logsumexp

import policysearch.search.reps as reps_module
from policysearch.errors import NonFiniteError
from policysearch.search.gaussian import weighted_ml
from policysearch.search.contextual_reps import (
    ContextualREPS,
    ContextualREPSConfig,
    context_features,
    contextual_reps_weights,
)
from policysearch.search.reps import REPS, REPSConfig, reps_weights


def sphere(thetas):
    return -np.sum(thetas**2, axis=1)


def normalised(returns):
    returns = np.asarray(returns, dtype=float)
    return (returns - returns.min()) / (returns.max() - returns.min())


def kl_to_uniform(w, n):
    nz = w[w > 0]
    return float(np.sum(nz * np.log(n * nz)))


def dual(eta, r, eps):  # g(eta) of [PMA10], written independently of the module
    return eta * eps + eta * (logsumexp(r / eta) - np.log(r.size))


def jsonable(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, dict):
        return {k: jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    return value


def json_round_trip(state):
    return json.loads(json.dumps(jsonable(state)))


# --- the dual ([PMA10]; [bolero] `reps.py`, known answers docs/optimizers.md) -----------------


def test_two_sample_known_answer():
    w, eta, kl = reps_weights([0.0, 1.0], 0.1)
    assert w[1] == pytest.approx(0.71979, abs=1e-5) and w[0] == pytest.approx(0.28021, abs=1e-5)
    assert abs(eta - 1.05995) < 1e-3
    assert abs(kl - 0.1) < 1e-5
    # min-max normalisation: any affine map of the returns gives the same answer (eta on the [0, 1] scale)
    w2, eta2, kl2 = reps_weights([-3e9, -3e9 + 7.0], 0.1)
    np.testing.assert_allclose(w2, w, rtol=1e-9)
    assert eta2 == pytest.approx(eta, rel=1e-9)


def test_weights_are_the_softmax_of_the_returned_temperature():
    returns = np.random.default_rng(0).normal(size=30)
    w, eta, _ = reps_weights(returns, 0.5)
    z = np.exp((normalised(returns) - 1.0) / eta)
    np.testing.assert_allclose(w, z / z.sum(), rtol=1e-12)


def test_bound_inactive_when_epsilon_exceeds_log_n():
    w, eta, kl = reps_weights([0.0, 1.0, 0.5], np.log(3) + 0.1)
    assert eta == 1e-8
    assert kl <= np.log(3) + 0.1
    assert w[1] == pytest.approx(1.0)


def test_constant_returns_give_uniform_weights():
    w, eta, kl = reps_weights(np.full(7, 4.2), 1.0)
    np.testing.assert_array_equal(w, np.full(7, 1 / 7))
    assert eta == np.inf and kl == 0.0


def test_fallback_root_finding_when_lbfgsb_stops_early(monkeypatch):
    # an L-BFGS-B "solution" that misses the KL bound
    monkeypatch.setattr(reps_module, "lbfgsb", lambda *args, **kwargs: np.array([1.0]))
    w, eta, kl = reps_weights([0.0, 1.0], 0.1)
    assert abs(eta - 1.05995) < 1e-3 and abs(kl - 0.1) < 1e-5
    returns = np.random.default_rng(1).normal(size=50) ** 3
    for eps in (1e-3, 0.3, 2.0, 3.5):
        _, eta, kl = reps_weights(returns, eps)
        assert abs(kl - eps) < 1e-5 * eps


@settings(max_examples=150, deadline=None)
@given(
    raw=st.lists(st.floats(-1.0, 1.0), min_size=1, max_size=60),
    pattern=st.sampled_from(["random", "constant", "outlier"]),
    log_scale=st.floats(-12, 12),
    eps=st.floats(1e-3, 5.0),
)
def test_dual_property(raw, pattern, log_scale, eps):
    returns = np.array(raw)
    if pattern == "constant":
        returns = np.full(returns.size, 0.3)
    elif pattern == "outlier":
        returns = np.zeros(returns.size)
        returns[len(raw) // 2] = 1.0
    returns = returns * 10.0**log_scale
    w, eta, kl = reps_weights(returns, eps)
    assert np.all(np.isfinite(w)) and np.all(w >= 0) and w.sum() == pytest.approx(1.0, abs=1e-12)
    assert kl == pytest.approx(kl_to_uniform(w, w.size), abs=1e-9)
    if not np.isfinite(eta):  # equal returns
        assert np.ptp(returns) == 0 and kl == 0.0
        return
    if eta == 1e-8:
        assert kl <= eps + 1e-9  # the bound cannot be met: all weight on the best
        return
    assert abs(kl - eps) < 1e-5  # KL = eps at an interior eta ([PMA10]); implies the 5 % for eps >= 2e-4
    assert abs(kl - eps) <= 0.05 * eps
    r = normalised(returns) - 1.0  # shifted by max r: g - max r is O(eta), so the difference quotient is accurate
    h = 1e-5 * eta
    slope = (dual(eta + h, r, eps) - dual(eta - h, r, eps)) / (2 * h)
    assert abs(slope) < 1e-4  # g'(eta*) = eps - KL = 0 at an interior optimum


def test_bad_dual_arguments():
    with pytest.raises(ValueError, match="epsilon"):
        reps_weights([0.0, 1.0], 0.0)
    with pytest.raises(ValueError, match="finite"):
        reps_weights([0.0, np.nan], 1.0)
    with pytest.raises(ValueError, match=r"\(N,\)"):
        reps_weights(np.zeros((2, 2)), 1.0)


# --- the REPS optimizer -----------------------------------------------------------------------


def test_update_is_the_weighted_ml_fit_with_relative_regularization():
    opt = REPS(np.array([1.0, -2.0, 0.5]), np.array([0.5, 2.0, 1.0]), n_samples=20, epsilon=0.5, regularization=1e-3)
    old_scale = np.mean(opt.std**2)
    thetas = opt.ask(np.random.default_rng(0))
    returns = sphere(thetas)
    opt.tell(thetas, returns)
    w, eta, kl = reps_weights(returns, 0.5)
    mean, cov = weighted_ml(thetas, w, 1e-3 * old_scale)
    np.testing.assert_allclose(opt.mean, mean, rtol=1e-12)
    np.testing.assert_allclose(opt.cov, cov, rtol=1e-10, atol=1e-14)
    assert opt.last_eta == eta and opt.last_kl == pytest.approx(0.5, abs=1e-6)


def test_diagonal_option():
    opt = REPS(np.zeros(3), 1.0, n_samples=10, diagonal=True)
    rng = np.random.default_rng(1)
    for _ in range(3):
        thetas = opt.ask(rng)
        opt.tell(thetas, sphere(thetas - 1.0))
    cov = opt.cov
    np.testing.assert_array_equal(cov, np.diag(np.diag(cov)))


def test_reuse_pools_the_last_k_batches_without_importance_weights():
    opt = REPS(np.zeros(2), 1.0, n_samples=6, reuse_iterations=2, epsilon=0.5)
    rng = np.random.default_rng(2)
    batches = []
    for _ in range(4):
        thetas = opt.ask(rng)
        returns = sphere(thetas - 0.5)
        before = opt.std.copy()
        opt.tell(thetas, returns)
        batches.append((thetas, returns))
    pool_t = np.vstack([batches[3][0], batches[2][0], batches[1][0]])
    pool_r = np.concatenate([batches[3][1], batches[2][1], batches[1][1]])
    w, _, _ = reps_weights(pool_r, 0.5)
    np.testing.assert_allclose(opt.last_weights, w)
    mean, _ = weighted_ml(pool_t, w, 1e-10 * np.mean(before**2))
    np.testing.assert_allclose(opt.mean, mean, rtol=1e-12)


def _evals_to_target(d, n, seed, target=1e-10, budget=1000, **config):
    rng = np.random.default_rng(seed)
    opt = REPS(np.ones(d), 1.0, n_samples=n, **config)
    evals = 0
    while evals < budget:
        thetas = opt.ask(rng)
        evals += n
        if np.min(-sphere(thetas)) < target:
            return evals
        opt.tell(thetas, sphere(thetas))
    return None


@pytest.mark.slow
def test_sphere_2d_known_answer():
    # known answer (docs/optimizers.md): eps = 1, N = 25, sigma0 = 1, x0 = 1: <= 1000 evaluations
    # to 1e-10 in >= 8/10 seeds
    # (an independent implementation measured median 437; this implementation: 10/10, median 325, range 275-350)
    results = [_evals_to_target(2, 25, seed, epsilon=1.0) for seed in range(10)]
    done = [r for r in results if r is not None]
    assert len(done) >= 8
    assert np.median(done) <= 600


@pytest.mark.slow
def test_sphere_5d_mean_improves():
    # [ALP15], docs/optimizers.md: in d = 5 premature convergence is expected, so check improvement of the mean only
    # (measured: f(mean) after 20 updates of N = 50, 10 seeds: median 1.2e-5, worst 0.0495 from f(x0) = 5)
    finals = []
    for seed in range(10):
        rng = np.random.default_rng(seed)
        opt = REPS(np.ones(5), 1.0, n_samples=50)
        for _ in range(20):
            thetas = opt.ask(rng)
            opt.tell(thetas, sphere(thetas))
        finals.append(-sphere(opt.mean[None])[0])
    assert max(finals) < 5e-2 * 5.0  # from f(x0) = 5
    assert np.median(finals) < 1e-3


@pytest.mark.slow
@settings(max_examples=60, deadline=None)
@given(
    log_scale=st.floats(-12, 12),
    pattern=st.sampled_from(["random", "constant", "outlier"]),
    n=st.sampled_from([2, 3, 10]),
    eps=st.sampled_from([0.3, 1.0]),
    diagonal=st.booleans(),
    seed=st.integers(0, 2**16),
)
def test_numerics_any_return_scale(log_scale, pattern, n, eps, diagonal, seed):
    rng = np.random.default_rng(seed)
    opt = REPS(np.ones(3), 1.0, n_samples=n, epsilon=eps, diagonal=diagonal)
    for _ in range(3):
        thetas = opt.ask(rng)
        if pattern == "random":
            returns = sphere(thetas)
        elif pattern == "constant":
            returns = np.full(n, -1.0)
        else:
            returns = np.zeros(n)
            returns[0] = 1.0
        opt.tell(thetas, returns * 10.0**log_scale)
        assert np.all(np.isfinite(opt.mean)) and np.all(np.isfinite(opt.cov))
        assert np.all(np.linalg.eigvalsh(opt.cov) > 0) and np.all(opt.std > 0)
        if np.isfinite(opt.last_eta) and opt.last_eta > 1e-8:
            assert abs(opt.last_kl - eps) <= 0.05 * eps


@pytest.mark.parametrize(
    "options, message",
    [
        ({"epsilon": 0.0}, "epsilon"),
        ({"epsilon": -1.0}, "epsilon"),
        ({"n_samples": 1}, "n_samples must be an integer >= 2"),
        ({"n_samples": 2.5}, "n_samples"),
        ({"reuse_iterations": -1}, "reuse_iterations must be an integer >= 0"),
        ({"regularization": 0.0}, "regularization"),
        ({"eta_min": 0.0}, "eta_min"),
        ({"diagonal": "yes"}, "diagonal must be True or False"),
        ({"nonfinite": "ignore"}, "'raise', 'penalty'"),
    ],
)
def test_invalid_hyperparameters_fail_at_construction(options, message):
    with pytest.raises(ValueError, match=message):
        REPSConfig(**options)


def test_invalid_initial_std():
    with pytest.raises(ValueError, match="std"):
        REPS(np.zeros(3), -1.0)


def test_penalty_option_replaces_nonfinite_returns():
    opt = REPS(np.zeros(3), 1.0, n_samples=4, nonfinite="penalty", epsilon=0.5)
    thetas = opt.ask(np.random.default_rng(0))
    reference = REPS(np.zeros(3), 1.0, n_samples=4, epsilon=0.5)
    reference._asked = thetas.copy()
    opt.tell(thetas, np.array([-1.0, np.nan, -3.0, -np.inf]))
    reference.tell(thetas, np.array([-1.0, -3.0, -3.0, -3.0]))  # worst finite return
    np.testing.assert_array_equal(opt.mean, reference.mean)
    np.testing.assert_array_equal(opt.cov, reference.cov)


def _steps(opt, rng, n):
    for _ in range(n):
        thetas = opt.ask(rng)
        opt.tell(thetas, sphere(thetas - 0.3))


def test_resume_from_state_dict_is_bit_for_bit():
    config = REPSConfig(n_samples=8, epsilon=0.7, reuse_iterations=2)
    rng = np.random.default_rng(4)
    straight = REPS(np.ones(3), 1.0, config)
    _steps(straight, rng, 10)

    rng = np.random.default_rng(4)
    first = REPS(np.ones(3), 1.0, config)
    _steps(first, rng, 5)
    state, rng_state = json_round_trip(first.state_dict()), rng.bit_generator.state
    resumed = REPS.from_state_dict(state)
    rng2 = np.random.default_rng()
    rng2.bit_generator.state = rng_state
    _steps(resumed, rng2, 5)
    np.testing.assert_array_equal(resumed.mean, straight.mean)
    np.testing.assert_array_equal(resumed.distribution.cholesky, straight.distribution.cholesky)
    assert resumed.iteration == 10 and resumed.last_eta == straight.last_eta


# --- contextual REPS ([DNP13]; [bolero] `creps.py`) -------------------------------------------


def test_bolero_baseline_case():
    # bolero test_creps.py (bolero maximises too, so R keeps its sign): R = 10 (x - 0.3)^2 lies in the
    # span of the quadratic features, the baseline fits it exactly and eta hits eta_min.
    x = np.linspace(0, 1, 11)
    phi = context_features("quadratic", x[:, None])
    returns = 10 * (x - 0.3) ** 2
    w, eta, kl, baseline = contextual_reps_weights(returns, phi, 1.0, eta_min=1e-6)
    assert eta == 1e-6
    assert np.all(w >= 0) and w.sum() == pytest.approx(1.0, abs=1e-12)
    assert kl <= 1.0
    assert np.all(baseline >= normalised(returns) - 1e-9)  # bolero: S^T v >= R
    np.testing.assert_allclose(baseline, normalised(returns), atol=1e-8)


def test_contextual_dual_kkt_when_the_bound_is_active():
    # linear features cannot represent the quadratic return: the bound binds
    x = np.linspace(0, 1, 11)
    returns = 10 * (x - 0.3) ** 2
    for phi in (context_features("linear", x[:, None]), np.random.default_rng(0).normal(size=(11, 2))):
        for eps in (0.1, 1.0):
            w, eta, kl, baseline = contextual_reps_weights(returns, phi, eps, eta_min=1e-6)
            assert eta > 1e-6 and abs(kl - eps) < 1e-5  # dg/deta = 0
            np.testing.assert_allclose(w @ phi, phi.mean(axis=0), atol=1e-8)  # dg/dv = 0: feature matching
            advantage = normalised(returns) - baseline
            z = np.exp(advantage / eta)
            np.testing.assert_allclose(w, z / z.sum(), rtol=1e-8)


@settings(max_examples=80, deadline=None)
@given(
    n=st.integers(2, 60),
    n_context=st.sampled_from([1, 2]),
    features=st.sampled_from(["linear", "quadratic"]),
    log_scale=st.floats(-12, 12),
    eps=st.floats(1e-3, 5.0),
    seed=st.integers(0, 2**16),
)
def test_contextual_dual_property(n, n_context, features, log_scale, eps, seed):
    rng = np.random.default_rng(seed)
    contexts = rng.uniform(-1, 1, (n, n_context))
    phi = context_features(features, contexts)
    returns = rng.standard_cauchy(n) * 10.0**log_scale
    w, eta, kl, _ = contextual_reps_weights(returns, phi, eps)
    assert np.all(w >= 0) and w.sum() == pytest.approx(1.0, abs=1e-12)
    assert kl == pytest.approx(kl_to_uniform(w, n), abs=1e-8)
    assert kl <= eps * (1 + 1e-6)
    if eta > 1e-8:  # interior: both parts of the gradient of g(eta, v) vanish
        assert abs(kl - eps) < 1e-5
        np.testing.assert_allclose(w @ phi, phi.mean(axis=0), atol=1e-7)


def test_contextual_guard_keeps_the_bound(monkeypatch):
    # if the root search were misled (here: brentq returns its lower bracket end), the solver
    # falls back to the greediest evaluated temperature whose weights satisfy KL <= epsilon
    monkeypatch.setattr(reps_module, "brentq", lambda f, a, b, **kwargs: a)
    x = np.linspace(0, 1, 11)
    w, eta, kl, _ = contextual_reps_weights(10 * (x - 0.3) ** 2, context_features("linear", x[:, None]), 0.5)
    assert 0 < kl <= 0.5 and eta > 1e-8


def _contextual_task(contexts, thetas):
    return -np.sum((thetas - np.hstack([2 * contexts, -contexts])) ** 2, axis=1)


def test_contextual_learning():
    # R(s, theta) = -||theta - (2s, -s)||^2, s ~ U(-1, 1), N = 50 per update, 30 updates.
    # Measured over 10 seeds: max error on s in [-1, 1] median 1e-3, worst 0.048 (one seed).
    errors = []
    grid = np.linspace(-1, 1, 5)[:, None]
    for seed in range(5):
        rng = np.random.default_rng(seed)
        opt = ContextualREPS(np.zeros(2), 1.0, n_context=1)
        for _ in range(30):
            contexts = rng.uniform(-1, 1, (50, 1))
            thetas = opt.ask(rng, contexts)
            opt.tell(thetas, _contextual_task(contexts, thetas))
            assert opt.last_eta == 1e-8 or abs(opt.last_kl - 1.0) < 1e-5
        errors.append(np.abs(opt.mean_for(grid) - np.hstack([2 * grid, -grid])).max())
    assert max(errors) < 0.1
    assert np.median(errors) < 0.01


def test_contextual_update_is_weighted_ridge_regression():
    opt = ContextualREPS(np.array([0.5, -1.0]), 0.7, n_context=2, ridge=1e-2, epsilon=0.5)
    rng = np.random.default_rng(3)
    contexts = rng.uniform(-1, 1, (30, 2))
    thetas = opt.ask(rng, contexts)
    np.testing.assert_allclose(opt.mean_for(contexts[0]), [0.5, -1.0])
    returns = -np.sum((thetas - contexts) ** 2, axis=1)
    opt.tell(thetas, returns)
    w, _, _, _ = contextual_reps_weights(returns, context_features("quadratic", contexts), 0.5)
    phi = np.hstack([np.ones((30, 1)), contexts])
    D = np.diag(w)
    W = np.linalg.solve(phi.T @ D @ phi + 1e-2 * np.eye(3), phi.T @ D @ thetas)
    np.testing.assert_allclose(opt.W, W, rtol=1e-8, atol=1e-12)
    e = thetas - phi @ W
    np.testing.assert_allclose(opt.cov, (w[:, None] * e).T @ e + 1e-10 * 0.49 * np.eye(2), rtol=1e-8)
    assert opt.mean_for(contexts).shape == (30, 2) and opt.mean_for(contexts[0]).shape == (2,)


@settings(max_examples=30, deadline=None)
@given(
    log_scale=st.floats(-12, 12),
    pattern=st.sampled_from(["random", "constant", "outlier"]),
    n=st.sampled_from([2, 3, 10]),
    seed=st.integers(0, 2**16),
)
def test_contextual_numerics_any_return_scale(log_scale, pattern, n, seed):
    rng = np.random.default_rng(seed)
    opt = ContextualREPS(np.ones(2), 1.0, n_context=1, epsilon=0.5)
    for _ in range(3):
        contexts = rng.uniform(-1, 1, (n, 1))
        thetas = opt.ask(rng, contexts)
        task = _contextual_task(contexts, thetas)
        returns = {"random": task, "constant": np.ones(n), "outlier": np.eye(n)[0]}[pattern]
        opt.tell(thetas, returns * 10.0**log_scale)
        assert np.all(np.isfinite(opt.W)) and np.all(np.linalg.eigvalsh(opt.cov) > 0)
        assert np.all(opt.last_weights >= 0) and opt.last_weights.sum() == pytest.approx(1.0)
        if np.isfinite(opt.last_eta) and opt.last_eta > 1e-8:
            assert abs(opt.last_kl - 0.5) <= 0.05 * 0.5


def test_contextual_checks_and_errors():
    with pytest.raises(ValueError, match="'constant', 'linear', 'quadratic'"):
        ContextualREPSConfig(context_features="cubic")
    with pytest.raises(ValueError, match="n_context"):
        ContextualREPSConfig(n_context=0)
    with pytest.raises(ValueError, match="ridge"):
        ContextualREPSConfig(ridge=0.0)
    opt = ContextualREPS(np.zeros(2), 1.0, n_context=2)
    with pytest.raises(ValueError, match="before ask"):
        opt.tell(np.zeros((3, 2)), np.zeros(3))
    with pytest.raises(ValueError, match=r"\(N, 2\)"):
        opt.ask(np.random.default_rng(0), np.zeros((3, 3)))
    thetas = opt.ask(np.random.default_rng(0), np.zeros((3, 2)))
    with pytest.raises(ValueError, match="differ"):
        opt.tell(thetas + 1, np.zeros(3))
    with pytest.raises(NonFiniteError):
        opt.tell(thetas, np.array([0.0, np.inf, 1.0]))


def test_contextual_resume_with_callable_features():
    def features(contexts):
        return np.hstack([np.ones((len(contexts), 1)), np.sin(contexts)])

    def steps(opt, rng, n):
        for _ in range(n):
            contexts = rng.uniform(-1, 1, (20, 1))
            thetas = opt.ask(rng, contexts)
            opt.tell(thetas, _contextual_task(contexts, thetas))

    config = ContextualREPSConfig(policy_features=features, epsilon=0.8)
    rng = np.random.default_rng(5)
    straight = ContextualREPS(np.zeros(2), 1.0, config)
    steps(straight, rng, 6)
    rng = np.random.default_rng(5)
    first = ContextualREPS(np.zeros(2), 1.0, config)
    steps(first, rng, 3)
    state, rng_state = json_round_trip(first.state_dict()), rng.bit_generator.state
    assert state["config"]["policy_features"] is None
    resumed = ContextualREPS.from_state_dict(state, policy_features=features)
    rng2 = np.random.default_rng()
    rng2.bit_generator.state = rng_state
    steps(resumed, rng2, 3)
    np.testing.assert_array_equal(resumed.W, straight.W)
    np.testing.assert_array_equal(resumed.noise.cholesky, straight.noise.cholesky)
