import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from policysearch.errors import NonFiniteError
from policysearch.search.pgpe import LITERATURE_INITIAL_STD, PGPE, PGPEConfig

MU = np.array([1.0, -2.0, 0.5])
SIGMA = np.array([0.5, 1.5, 1.0])


def sphere(thetas):
    return -np.sum(thetas**2, axis=1)


def evals_to_target(d, seed, budget=2000, target=1e-6, **config):
    """Evaluations until the best sample so far has f = ||x||^2 < target (docs/optimizers.md); None if never."""
    rng = np.random.default_rng(seed)
    opt = PGPE(np.ones(d), 1.0, **config)
    evals, best = 0, np.inf
    while evals < budget:
        thetas = opt.ask(rng)
        f = -sphere(thetas)
        evals += len(f)
        best = min(best, float(f.min()))
        if best < target:
            return evals
        opt.tell(thetas, -f)
    return None


def test_known_answer_sphere_d5():
    # measured with an independent implementation (docs/optimizers.md): d = 5 reaches f_best < 1e-6
    # within 2000 evaluations in >= 8/10 seeds (median 732)
    results = [evals_to_target(5, seed) for seed in range(10)]
    reached = [r for r in results if r is not None]
    assert len(reached) >= 8
    assert 550 <= np.median(reached) <= 950


@pytest.mark.parametrize("d, spec_median", [(2, 361), (10, 1132)])
def test_known_answer_medians_match_the_spec(d, spec_median):
    results = [evals_to_target(d, seed, budget=4000) for seed in range(10)]
    assert all(r is not None for r in results)
    assert abs(np.median(results) - spec_median) <= 0.25 * spec_median


def test_plain_variant_also_converges():
    # plain PGPE ([SOG10]) with 2 i.i.d. samples per update (same evaluations as one symmetric pair)
    results = [evals_to_target(5, seed, symmetric=False) for seed in range(10)]
    assert sum(r is not None for r in results) >= 8


def test_ask_returns_antithetic_pairs():
    opt = PGPE(np.zeros(4), 2.0)
    rows = opt.ask(np.random.default_rng(0))
    assert rows.shape == (2, 4)
    np.testing.assert_array_equal(rows[0] + rows[1], 0.0)  # exact at mu = 0
    opt = PGPE(MU, SIGMA, n_pairs=3)
    rows = opt.ask(np.random.default_rng(1))
    assert rows.shape == (6, 3)
    plus, minus = rows[:3], rows[3:]  # [plus_1..n, minus_1..n]
    np.testing.assert_allclose(plus + minus, np.tile(2 * MU, (3, 1)), rtol=0, atol=8 * np.spacing(np.abs(rows).max()))
    assert not np.allclose(plus[0], plus[1])


def test_plain_variant_asks_independent_samples():
    opt = PGPE(MU, SIGMA, symmetric=False, n_pairs=2)
    rows = opt.ask(np.random.default_rng(0))
    assert rows.shape == (4, 3)
    assert not np.allclose(rows[:2] + rows[2:], 2 * MU)


def _told(opt, rng, returns_fn):
    thetas = opt.ask(rng)
    opt.tell(thetas, returns_fn(thetas))
    return thetas


def test_first_update_only_sets_the_baseline():
    opt = PGPE(MU, SIGMA)
    thetas = _told(opt, np.random.default_rng(0), sphere)
    np.testing.assert_array_equal(opt.mean, MU)
    np.testing.assert_array_equal(opt.std, SIGMA)
    assert opt.baseline == pytest.approx(np.mean(sphere(thetas)))
    assert opt.best == pytest.approx(np.max(sphere(thetas)))
    assert opt.iteration == 1


def test_one_step_matches_the_spec_equations():
    opt = PGPE(MU, SIGMA, learning_rate=0.3, sigma_learning_rate=0.2)
    rng = np.random.default_rng(2)
    _told(opt, rng, lambda t: np.array([-5.0, -7.0]))  # b = -6, m = -5
    thetas = opt.ask(rng)
    eps = thetas[0] - MU
    r_plus, r_minus = -1.0, -4.0  # m becomes -1: the best includes this batch
    opt.tell(thetas, np.array([r_plus, r_minus]))
    m, b, rbar = -1.0, -6.0, -2.5
    fakt = (r_plus - r_minus) / (2 * m - r_plus - r_minus)
    c = (rbar - b) / (m - b)
    np.testing.assert_allclose(opt.mean, MU + 0.3 * fakt * eps, rtol=1e-12)
    np.testing.assert_allclose(opt.std, SIGMA + 0.2 * c * (eps**2 - SIGMA**2) / SIGMA, rtol=1e-12)
    assert opt.baseline == pytest.approx(0.9 * b + 0.1 * rbar)
    assert opt.best == m


def test_sigma_is_only_updated_for_improvements():
    opt = PGPE(MU, SIGMA)
    rng = np.random.default_rng(3)
    _told(opt, rng, lambda t: np.array([0.0, -2.0]))  # b = -1
    thetas = opt.ask(rng)
    opt.tell(thetas, np.array([-1.5, -2.5]))  # rbar = -2 < b: c < 0
    np.testing.assert_array_equal(opt.std, SIGMA)
    assert not np.array_equal(opt.mean, MU)


def test_several_pairs_average_the_per_pair_steps():
    opt = PGPE(MU, SIGMA, n_pairs=3)
    rng = np.random.default_rng(4)
    _told(opt, rng, sphere)
    b, best = opt.baseline, opt.best
    thetas = opt.ask(rng)
    returns = sphere(thetas)
    opt.tell(thetas, returns)
    eps, plus, minus = thetas[:3] - MU, returns[:3], returns[3:]
    m = max(best, returns.max())
    fakt = (plus - minus) / (2 * m - plus - minus)
    c = np.maximum((plus + minus) / 2 - b, 0) / (m - b)
    np.testing.assert_allclose(opt.mean, MU + 0.2 * np.mean(fakt[:, None] * eps, axis=0), rtol=1e-10)
    expected_std = SIGMA + 0.1 * np.mean(c[:, None] * (eps**2 - SIGMA**2) / SIGMA, axis=0)
    np.testing.assert_allclose(opt.std, expected_std, rtol=1e-10)
    assert opt.baseline == pytest.approx(0.9 * b + 0.1 * np.mean((plus + minus) / 2))


def test_constant_returns_leave_the_distribution_unchanged():
    opt = PGPE(MU, SIGMA)
    rng = np.random.default_rng(5)
    for _ in range(5):
        _told(opt, rng, lambda t: np.full(2, 3.0))  # zero normalisers: r+ = r-, m = b
    np.testing.assert_array_equal(opt.mean, MU)
    np.testing.assert_array_equal(opt.std, SIGMA)


@pytest.mark.parametrize("symmetric", [True, False])
def test_updates_are_invariant_to_affine_return_transforms(symmetric):
    def trajectory(scale, shift):
        opt = PGPE(MU, SIGMA, symmetric=symmetric)
        rng = np.random.default_rng(6)
        for _ in range(30):
            _told(opt, rng, lambda t: scale * sphere(t) + shift)
        return opt.mean, opt.std

    mean, std = trajectory(1.0, 0.0)
    for scale, shift in [(1e-9, 0.0), (1e9, -3e9), (7.0, 1e3)]:
        other_mean, other_std = trajectory(scale, shift)
        np.testing.assert_allclose(other_mean, mean, rtol=1e-5, atol=1e-8)
        np.testing.assert_allclose(other_std, std, rtol=1e-5)


def test_std_floor_defaults_to_1e_8_of_the_initial_std_and_is_respected():
    opt = PGPE(MU, SIGMA)
    np.testing.assert_array_equal(opt.std_min, 1e-8 * SIGMA)
    opt = PGPE(MU, SIGMA, sigma_learning_rate=1e3, std_min=0.2, symmetric=False)
    rng = np.random.default_rng(7)
    for _ in range(20):
        _told(opt, rng, sphere)
    assert np.all(opt.std >= 0.2)
    assert np.any(opt.std == 0.2)  # the floor binds


def test_weight_decay_shrinks_mu_by_mu_sigma():
    opt = PGPE(MU, SIGMA, weight_decay=0.01)
    rng = np.random.default_rng(8)
    for _ in range(2):
        _told(opt, rng, lambda t: np.zeros(2))
    np.testing.assert_allclose(opt.mean, MU - 0.2 * 0.01 * MU * SIGMA, rtol=1e-12)


def test_constructor_std_wins_over_the_literature_default():
    assert LITERATURE_INITIAL_STD == 2.0
    np.testing.assert_array_equal(PGPE(np.zeros(3), 0.5).std, 0.5)
    config = PGPEConfig()
    assert (config.learning_rate, config.sigma_learning_rate, config.n_pairs) == (0.2, 0.1, 1)
    assert PGPE(np.zeros(3), 1.0, n_pairs=4).population_size == 8


@pytest.mark.parametrize(
    "options, message",
    [
        ({"learning_rate": 0.0}, "learning_rate"),
        ({"sigma_learning_rate": -1.0}, "sigma_learning_rate"),
        ({"n_pairs": 0}, "n_pairs must be an integer >= 1"),
        ({"n_pairs": 1.5}, "n_pairs"),
        ({"symmetric": "yes"}, "symmetric must be True or False"),
        ({"weight_decay": -0.1}, "weight_decay must be a finite number >= 0"),
        ({"std_min": 0.0}, "std_min"),
        ({"nonfinite": "ignore"}, "'raise', 'penalty'"),
    ],
)
def test_invalid_hyperparameters_fail_at_construction(options, message):
    with pytest.raises(ValueError, match=message):
        PGPEConfig(**options)


def test_invalid_initial_std():
    with pytest.raises(ValueError, match="std"):
        PGPE(np.zeros(3), -1.0)
    with pytest.raises(ValueError, match="std_min"):
        PGPE(np.zeros(3), 0.1, std_min=0.5)


def test_penalty_option_replaces_nonfinite_returns():
    rng = np.random.default_rng(9)
    opt = PGPE(MU, SIGMA, n_pairs=2, nonfinite="penalty")
    reference = PGPE(MU, SIGMA, n_pairs=2)
    for returns in ([-1.0, -2.0, -3.0, -4.0], [-1.0, np.nan, -3.0, -np.inf]):
        thetas = opt.ask(rng)
        reference._asked, reference._eps = thetas.copy(), opt._eps.copy()
        opt.tell(thetas, np.array(returns))
        reference.tell(thetas, np.nan_to_num(np.array(returns), nan=-3.0, neginf=-3.0))  # worst finite
    np.testing.assert_array_equal(opt.mean, reference.mean)
    np.testing.assert_array_equal(opt.std, reference.std)


def test_divergence_is_reported_not_silent():
    opt = PGPE(MU, 1e10, learning_rate=1e300)
    rng = np.random.default_rng(0)
    _told(opt, rng, sphere)
    with pytest.raises(NonFiniteError, match="diverged"):
        _told(opt, rng, lambda t: np.array([1.0, 0.0]))  # factor 1: the step is 1e300 * eps


def _json_round_trip(state):
    return json.loads(json.dumps(state, default=lambda a: a.tolist()))


@pytest.mark.parametrize("options", [{}, {"symmetric": False, "n_pairs": 3}])
def test_resume_from_state_dict_is_bit_for_bit(options):
    def steps(opt, rng, n):
        for _ in range(n):
            _told(opt, rng, sphere)

    rng = np.random.default_rng(10)
    straight = PGPE(MU, SIGMA, **options)
    steps(straight, rng, 12)
    rng = np.random.default_rng(10)
    first = PGPE(MU, SIGMA, **options)
    steps(first, rng, 6)
    thetas = first.ask(rng)  # interrupt between ask and tell
    state, rng_state = _json_round_trip(first.state_dict()), rng.bit_generator.state
    resumed = PGPE.from_state_dict(state)
    rng2 = np.random.default_rng()
    rng2.bit_generator.state = rng_state
    resumed.tell(thetas, sphere(thetas))
    steps(resumed, rng2, 5)
    np.testing.assert_array_equal(resumed.mean, straight.mean)
    np.testing.assert_array_equal(resumed.std, straight.std)
    np.testing.assert_array_equal(resumed.std_min, straight.std_min)
    assert (resumed.baseline, resumed.best, resumed.iteration) == (straight.baseline, straight.best, 12)


@settings(max_examples=60, deadline=None)
@given(
    exponent=st.integers(-12, 12),
    kind=st.sampled_from(["sphere", "constant", "outlier"]),
    symmetric=st.booleans(),
    seed=st.integers(0, 2**16),
)
def test_numerics_under_scaled_constant_and_outlier_returns(exponent, kind, symmetric, seed):
    scale = 10.0**exponent
    rng = np.random.default_rng(seed)
    opt = PGPE(MU, SIGMA, symmetric=symmetric)  # N = 2 samples per update
    for k in range(15):
        thetas = opt.ask(rng)
        if kind == "sphere":
            returns = scale * sphere(thetas)
        elif kind == "constant":
            returns = np.full(2, scale)
        else:
            returns = scale * sphere(thetas) - (1e12 * scale if k == 7 else 0.0) * np.array([1.0, 0.0])
        opt.tell(thetas, returns)
        assert np.all(np.isfinite(opt.mean)) and np.all(np.isfinite(opt.std))
        assert np.all(opt.std >= opt.std_min) and np.all(opt.std > 0)
        assert np.isfinite(opt.baseline)
