"""Tasks never return NaN (overflow is -inf), and optimizer constructors name bad arguments."""

import gymnasium
import numpy as np
import pytest

from policysearch._validation import finite_or_minus_inf
from policysearch.experiments.registry import OPTIMIZERS
from policysearch.policies.controllers import LinearController
from policysearch.search import ContextualREPS, ContextualREPSConfig, DiagonalGaussian, FullGaussian
from policysearch.policies.explorers import GaussianActionNoise, HeldActionNoise, StateDependentExploration
from policysearch.search.step_based import StepENAC, StepREINFORCE
from policysearch.tasks import FUNCTIONS, BallThrow
from policysearch.tasks import ball_throw as ball_throw_module
from policysearch.tasks import gym_adapter as gym_adapter_module
from policysearch.tasks import functions as functions_module
from policysearch.tasks.cartpole import CartPoleBalance, initial_states, simulate
from policysearch.tasks.cartpole_env import ENV_ID
from policysearch.tasks.gym_adapter import GymEpisodicTask

HUGE = [1e150, 1e160, 1e200, 1e300, 1.7e308]


def _huge_batch(dim: int) -> np.ndarray:
    """Rows of every magnitude in HUGE, with all-positive, all-negative and alternating signs."""
    rows = []
    for v in HUGE:
        signs = np.ones(dim)
        alternating = np.where(np.arange(dim) % 2 == 0, 1.0, -1.0)
        rows += [v * signs, -v * signs, v * alternating]
    return np.array(rows)


def _moderate_batch(dim: int, scale: float, n: int = 8, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).normal(0.0, scale, (n, dim))


def _assert_finite_or_minus_inf(returns):
    returns = np.asarray(returns)
    assert not np.any(np.isnan(returns)), returns
    assert np.all(np.isfinite(returns) | (returns == -np.inf)), returns


def _unmapped(monkeypatch, module):
    """Make ``module`` skip the NaN -> -inf mapping: what it computed before the mapping existed."""
    monkeypatch.setattr(module, "finite_or_minus_inf", lambda returns: np.asarray(returns, dtype=float))


# ---- the shared helper --------------------------------------------------------------------------------
def test_finite_or_minus_inf_keeps_finite_bits_and_maps_the_rest():
    rng = np.random.default_rng(0)
    finite = np.concatenate([rng.normal(0, 1, 50) * 10.0 ** rng.integers(-300, 300, 50),
                             [0.0, -0.0, 5e-324, -5e-324, np.finfo(float).max, -np.finfo(float).max]])
    values = np.concatenate([finite, [np.nan, np.inf, -np.inf]])
    out = finite_or_minus_inf(values)
    assert out.dtype == np.float64 and out.shape == values.shape
    assert out[: finite.size].tobytes() == finite.tobytes()  # -0.0 and subnormals included
    assert np.all(out[finite.size :] == -np.inf)


# ---- the ball throw -------------------------------------------------------------------------------------
def test_ball_throw_huge_parameters_give_minus_inf_not_nan():
    task = BallThrow()
    thetas = _huge_batch(task.dim)
    returns = task.evaluate(thetas, None)
    _assert_finite_or_minus_inf(returns)
    assert returns[HUGE.index(1e160) * 3] == -np.inf  # was NaN: inf - inf in the torque quadratic form
    assert np.all(returns[3:] == -np.inf)  # everything from 1e160 on overflows the costs
    with np.errstate(all="ignore"):  # the time-stepped reference overflows step by step
        slow = task.rollout(thetas).returns
    _assert_finite_or_minus_inf(slow)
    np.testing.assert_array_equal(np.isfinite(returns), np.isfinite(slow))
    np.testing.assert_allclose(returns[np.isfinite(returns)], slow[np.isfinite(slow)], rtol=1e-9)


@pytest.mark.parametrize("options", [{}, {"release_step": 30}, {"kp": 400.0, "kd": 30.0}])
def test_ball_throw_finite_returns_are_bit_identical_to_the_unmapped_computation(monkeypatch, options):
    task = BallThrow(**options)
    thetas = np.vstack([_moderate_batch(task.dim, s, seed=i) for i, s in enumerate([1.0, 300.0, 3000.0, 1e140])])
    mixed = np.vstack([thetas, _huge_batch(task.dim)])
    fast, slow = task.evaluate(mixed, None), task.rollout(thetas).returns
    assert np.all(np.isfinite(fast[: len(thetas)]))
    assert fast[: len(thetas)].tobytes() == task.evaluate(thetas, None).tobytes()  # huge rows do not leak
    _unmapped(monkeypatch, ball_throw_module)
    assert task.evaluate(thetas, None).tobytes() == fast[: len(thetas)].tobytes()
    assert task.rollout(thetas).returns.tobytes() == slow.tobytes()


# ---- the test functions ---------------------------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(FUNCTIONS))
def test_functions_huge_parameters_give_minus_inf_not_nan(name):
    task = FUNCTIONS[name](10)
    returns = task.evaluate(_huge_batch(10))
    _assert_finite_or_minus_inf(returns)
    assert np.all(returns[3:] == -np.inf)  # x^2 overflows from 1e160 on


def test_rastrigin_at_the_float_limit_was_nan():
    # 2 pi x overflows, cos(inf) is NaN: the return must still be -inf
    assert FUNCTIONS["rastrigin"](10).evaluate(np.full((1, 10), 1.7e308))[0] == -np.inf


@pytest.mark.parametrize("name", sorted(FUNCTIONS))
def test_functions_finite_returns_are_bit_identical_to_the_unmapped_computation(monkeypatch, name):
    task = FUNCTIONS[name](7)
    thetas = np.vstack([_moderate_batch(7, s, seed=i) for i, s in enumerate([1e-3, 1.0, 1e3, 1e100, 1e150])])
    mapped = task.evaluate(thetas)
    _unmapped(monkeypatch, functions_module)
    raw = task.evaluate(thetas)
    finite = np.isfinite(raw)
    assert mapped[finite].tobytes() == raw[finite].tobytes()
    assert np.all(mapped[~finite] == -np.inf)


# ---- the cart-pole ----------------------------------------------------------------------------------------
def test_cartpole_huge_gains_give_finite_or_minus_inf_returns():
    task = CartPoleBalance()
    thetas = _huge_batch(task.dim)
    seeds = np.arange(len(thetas))
    returns = task.evaluate(thetas, np.random.default_rng(0))
    seeded = task.evaluate_seeded(thetas, seeds)
    for r in (returns, seeded):
        _assert_finite_or_minus_inf(r)
        assert np.all(np.isfinite(r[: HUGE.index(1e300) * 3]))  # the force is clipped: bang-bang control
        assert np.any(r[HUGE.index(1.7e308) * 3 :] == -np.inf)  # the controller's output overflows
    # a row is -inf exactly when its own episode meets a non-finite action on the reference path
    for theta, seed, got in zip(thetas, seeds, seeded):
        initial = initial_states(np.random.default_rng(int(seed)), 1)
        with np.errstate(over="ignore", invalid="ignore"):
            try:
                policy = lambda obs, t: task.controller(theta, obs)  # noqa: E731
                ref = simulate(policy, 1, None, task.config, initial=initial).returns[0]
            except ValueError as err:
                assert "non-finite actions" in str(err)
                ref = -np.inf
        assert got.tobytes() == np.float64(ref).tobytes()


def test_cartpole_overflowing_rows_do_not_change_the_others():
    task = CartPoleBalance()
    moderate = _moderate_batch(task.dim, 1.0, n=6)
    huge = np.full((2, task.dim), 1.7e308)
    mixed = np.vstack([moderate[:3], huge, moderate[3:]])
    seeds = np.arange(len(mixed))
    got = task.evaluate_seeded(mixed, seeds)
    assert np.all(got[3:5] == -np.inf)
    keep = np.r_[0:3, 5:8]
    np.testing.assert_array_equal(got[keep], task.evaluate_seeded(moderate, seeds[keep]))
    # and the reference path (simulate raises on non-finite actions) gives the same numbers
    initial = np.vstack([initial_states(np.random.default_rng(int(s)), 1) for s in seeds[keep]])
    ep = simulate(lambda obs, t: task.controller(moderate, obs), 6, None, task.config, initial=initial)
    assert got[keep].tobytes() == ep.returns.tobytes()


def test_simulate_still_rejects_non_finite_actions_of_a_user_policy():
    with pytest.raises(ValueError, match="non-finite actions"):
        simulate(lambda obs, t: np.full((3, 1), np.inf), 3, np.random.default_rng(0))


def test_gym_task_overflowing_controller_gives_minus_inf(monkeypatch):
    cartpole = GymEpisodicTask(ENV_ID, LinearController(), observation_fn=lambda o: o)
    pendulum = GymEpisodicTask("Pendulum-v1", LinearController(3, 1, bias=True))
    for task in (cartpole, pendulum):
        returns = task.evaluate(_huge_batch(task.dim), np.random.default_rng(0))
        _assert_finite_or_minus_inf(returns)
        assert returns[HUGE.index(1.7e308) * 3] == -np.inf
    # finite returns are those of the unmapped computation
    thetas = _moderate_batch(4, 1.0, n=3)
    mapped = pendulum.evaluate(thetas, np.random.default_rng(1))
    _unmapped(monkeypatch, gym_adapter_module)
    assert mapped.tobytes() == pendulum.evaluate(thetas, np.random.default_rng(1)).tobytes()


def test_gym_task_non_finite_env_rewards_become_minus_inf():
    class NanReward(gymnasium.Env):
        observation_space = gymnasium.spaces.Box(-1.0, 1.0, shape=(1,))
        action_space = gymnasium.spaces.Box(-1.0, 1.0, shape=(1,))

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            return np.zeros(1, dtype=np.float32), {}

        def step(self, action):
            return np.zeros(1, dtype=np.float32), float("nan"), True, False, {}

    task = GymEpisodicTask(NanReward, LinearController(1, 1))
    assert task.evaluate(np.zeros((2, 1)), np.random.default_rng(0)).tolist() == [-np.inf, -np.inf]


# ---- optimizer constructors ------------------------------------------------------------------------------
D = 10
STD_FORM = r"std must be a positive number or an array of shape \(10,\) of positive numbers, got "
MEAN_FORM = r"mean must be a finite array of shape \(d,\)"

BAD_STDS = [
    ("abc", STD_FORM + "'abc'"),
    (None, STD_FORM + "None"),
    ({"std": 1.0}, STD_FORM + r"\{'std': 1.0\}"),
    (np.ones(3), STD_FORM + r"shape \(3,\)"),
    (np.ones((10, 1)), STD_FORM + r"shape \(10, 1\)"),
    (np.ones(1), STD_FORM + r"shape \(1,\)"),
    ([[1.0, 2.0], [3.0]], STD_FORM),
    (np.nan, STD_FORM + "nan"),
    (np.inf, STD_FORM + "inf"),
    (-1.0, STD_FORM + r"-1\.0"),
    (0.0, STD_FORM + r"0\.0"),
    (np.r_[np.ones(9), 0.0], STD_FORM + r"0\.0 at index 9"),
    (np.r_[-np.ones(2), np.ones(8)], STD_FORM + r"-1\.0 at index 0 \(2 such entries\)"),
    (np.r_[np.ones(5), np.nan, np.ones(4)], STD_FORM + "nan at index 5"),
]
BAD_MEANS = [
    ("abc", MEAN_FORM + ", got 'abc'"),
    (np.zeros((2, 5)), MEAN_FORM + r", got shape \(2, 5\)"),
    (np.zeros(0), MEAN_FORM + r" with d >= 1, got shape \(0,\)"),
    ([[0.0, 1.0], [2.0]], MEAN_FORM),
    (np.r_[np.zeros(3), np.nan, np.zeros(6)], MEAN_FORM + ", got nan at index 3"),
    (np.full(10, np.inf), MEAN_FORM + r", got inf at index 0 \(10 such entries\)"),
    (None, MEAN_FORM + ", got None"),
]


def _message(excinfo) -> str:
    return str(excinfo.value)


@pytest.mark.parametrize("name", sorted(OPTIMIZERS))
@pytest.mark.parametrize("std, pattern", BAD_STDS)
def test_every_optimizer_names_a_bad_std(name, std, pattern):
    cls, config_cls = OPTIMIZERS[name]
    with pytest.raises(ValueError, match=pattern) as excinfo:
        cls(np.zeros(D), std, config_cls())
    assert "could not convert" not in _message(excinfo) and "\n" not in _message(excinfo)


@pytest.mark.parametrize("name", sorted(OPTIMIZERS))
@pytest.mark.parametrize("mean, pattern", BAD_MEANS)
def test_every_optimizer_names_a_bad_mean(name, mean, pattern):
    cls, config_cls = OPTIMIZERS[name]
    with pytest.raises(ValueError, match=pattern) as excinfo:
        cls(mean, 1.0, config_cls())
    assert "could not convert" not in _message(excinfo) and "\n" not in _message(excinfo)


@pytest.mark.parametrize("std, pattern", BAD_STDS)
def test_contextual_reps_and_diagonal_gaussian_name_a_bad_std(std, pattern):
    for make in (lambda: ContextualREPS(np.zeros(D), std, ContextualREPSConfig()),
                 lambda: DiagonalGaussian(np.zeros(D), std)):
        with pytest.raises(ValueError, match=pattern) as excinfo:
            make()
        assert "could not convert" not in _message(excinfo)


@pytest.mark.parametrize("mean, pattern", BAD_MEANS)
def test_contextual_reps_and_gaussians_name_a_bad_mean(mean, pattern):
    for make in (lambda: ContextualREPS(mean, 1.0, ContextualREPSConfig()), lambda: DiagonalGaussian(mean, 1.0),
                 lambda: FullGaussian(mean)):
        with pytest.raises(ValueError, match=pattern) as excinfo:
            make()
        assert "could not convert" not in _message(excinfo)


@pytest.mark.parametrize(
    "kwargs, pattern",
    [
        ({"cov": "abc"},
         r"cov must be a positive number, an array of shape \(3,\) of variances or a \(3, 3\) covariance, got 'abc'"),
        ({"cov": np.ones(2)}, r"cov must be .* got shape \(2,\)"),
        ({"cov": np.eye(2)}, r"cov must be .* got shape \(2, 2\)"),
        ({"cov": -1.0}, r"cov must be .* got variances with min -1\.0"),
        ({"cholesky": "abc"}, r"cholesky must be a lower-triangular array of shape \(3, 3\), got 'abc'"),
    ],
)
def test_full_gaussian_names_a_bad_cov_or_cholesky(kwargs, pattern):
    with pytest.raises(ValueError, match=pattern) as excinfo:
        FullGaussian(np.zeros(3), **kwargs)
    assert "could not convert" not in _message(excinfo)


@pytest.mark.parametrize("name", sorted(OPTIMIZERS))
def test_valid_starts_are_unchanged(name):
    # scalar std broadcast, array std kept, float dtype, and the inputs are copied
    cls, config_cls = OPTIMIZERS[name]
    mean, std = np.arange(D), np.linspace(0.5, 1.5, D)
    for given_std, expected in ((0.5, np.full(D, 0.5)), (std, std.copy()), (list(std), std.copy())):
        opt = cls(mean, given_std, config_cls())
        assert opt.mean.dtype == np.float64 and opt.mean.shape == (D,)
        np.testing.assert_array_equal(opt.mean, np.arange(D, dtype=float))
        np.testing.assert_allclose(opt.std, expected, rtol=1e-12)
    mean_in, std_in = np.arange(D, dtype=float), std.copy()
    opt = cls(mean_in, std_in, config_cls())
    mean_in[:] = 99.0
    std_in[:] = 99.0
    np.testing.assert_array_equal(opt.mean, np.arange(D, dtype=float))
    np.testing.assert_allclose(opt.std, std, rtol=1e-12)


def test_diagonal_gaussian_keeps_scalar_broadcast_and_one_dimensional_scalar_mean():
    dist = DiagonalGaussian(2.0, 0.5)
    assert dist.mean.tolist() == [2.0] and dist.std.tolist() == [0.5]
    dist = DiagonalGaussian([0, 1, 2], np.float32(0.25))
    assert dist.mean.dtype == dist.std.dtype == np.float64 and dist.std.tolist() == [0.25] * 3


# ---- step-based explorers and learners -----------------------------------------------------------------------
class _Linear:
    n_params = 2


@pytest.mark.parametrize(
    "make, pattern",
    [
        (lambda: GaussianActionNoise(2, "abc"),
         r"std must be a positive number or an array broadcastable to shape \(2,\) of positive numbers, got 'abc'"),
        (lambda: GaussianActionNoise(2, np.ones(3)), r"std must be .*shape \(2,\).* got shape \(3,\)"),
        (lambda: HeldActionNoise(1, None), r"std must be a positive number .*\(1,\).* got None"),
        (lambda: StateDependentExploration(3, 2, "abc"), r"std must be .*broadcastable to shape \(2, 3\).* got 'abc'"),
        (lambda: StateDependentExploration(3, 2, np.ones((3, 3))), r"std must be .*\(2, 3\).* got shape \(3, 3\)"),
        (lambda: StateDependentExploration(3, 2, [-1.0, 1.0]), r"std must be .*\(2,\).* got -1\.0 at index 0"),
        (lambda: StateDependentExploration(3, 2, [[1.0, 2.0], [3.0]]), r"std must be .*\(2, 3\)"),
    ],
)
def test_explorers_name_a_bad_std(make, pattern):
    with pytest.raises(ValueError, match=pattern) as excinfo:
        make()
    assert "could not convert" not in _message(excinfo)


def test_explorers_keep_their_valid_std_forms():
    np.testing.assert_array_equal(GaussianActionNoise(2, 0.5).std, [0.5, 0.5])
    np.testing.assert_array_equal(GaussianActionNoise(2, [0.5]).std, [0.5, 0.5])  # broadcast, as before
    np.testing.assert_allclose(StateDependentExploration(3, 2, [0.1, 0.2]).std, [[0.1] * 3, [0.2] * 3], rtol=1e-15)
    full = np.full((2, 3), 0.3)
    np.testing.assert_allclose(StateDependentExploration(3, 2, full).std, full, rtol=1e-15)


@pytest.mark.parametrize("cls", [StepREINFORCE, StepENAC])
@pytest.mark.parametrize(
    "params, shown", [("abc", "'abc'"), (np.zeros(3), r"shape \(3,\)"), ([np.nan, 0.0], "non-finite values")]
)
def test_step_learners_name_bad_initial_params(cls, params, shown):
    pattern = r"initial_params must be 2 finite numbers \(controller.n_params\), got " + shown
    with pytest.raises(ValueError, match=pattern) as excinfo:
        cls(_Linear(), params, GaussianActionNoise(1), n_episodes=8)
    assert "could not convert" not in _message(excinfo)
