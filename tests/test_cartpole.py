import warnings
from dataclasses import replace

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from scipy.integrate import solve_ivp
from scipy.linalg import solve_continuous_are

from policysearch.policies.controllers import LinearController, MLPController
from policysearch.tasks.base import EpisodicTask
from policysearch.tasks.cartpole import (
    CartPoleBalance,
    CartPoleConfig,
    cartpole_derivatives,
    initial_states,
    lqr_weights,
    observe,
    rk4_step,
    simulate,
    step_reward,
    upright_linearisation,
)
from policysearch.tasks.cartpole_env import ENV_ID, CartPoleBalanceEnv
from policysearch.tasks.gym_adapter import GymEpisodicTask

CFG = CartPoleConfig()
COMPAT = CartPoleConfig(pybrain2010_compat=True)
LINEAR = LinearController()


def _deriv1(x, force, cfg=CFG):
    return cartpole_derivatives(np.asarray(x, float)[None], np.array([float(force)]), cfg)[0]


def _linear_policy(w):
    return lambda obs, t: LINEAR(w, obs)


# ---- constants and validation ------------------------------------------------------------------
def test_defaults_are_the_spec_constants():
    c = CFG
    assert (c.gravity, c.pole_half_length, c.pole_mass, c.cart_mass, c.dt) == (9.81, 0.5, 0.1, 1.0, 0.02)
    assert (c.force_scale, c.force_limit, c.n_steps) == (50.0, 50.0, 200)
    assert (c.angle_limit, c.position_limit, c.centre_angle, c.centre_position) == (0.7, 2.4, 0.05, 0.05)
    assert (c.init_angle, c.init_position, c.pybrain2010_compat) == (0.2, 0.5, False)


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("pole_mass", -0.1, "pole_mass must be a finite number > 0"),
        ("dt", 0.0, "dt must be a finite number > 0"),
        ("n_steps", 0, "n_steps must be an integer >= 1"),
        ("n_steps", 200.0, "n_steps must be an integer >= 1"),
        ("init_angle", -0.2, "init_angle must be a finite number >= 0"),
        ("gravity", float("nan"), "gravity must be a finite number >= 0"),
        ("pybrain2010_compat", 1, "pybrain2010_compat must be True or False"),
    ],
)
def test_invalid_config(field, value, message):
    with pytest.raises(ValueError, match=message):
        CartPoleConfig(**{field: value})


# ---- dynamics: known answers of the [BSA83] equations of motion (analytic) -------------------
@pytest.mark.parametrize("cfg", [CFG, COMPAT], ids=["correct", "compat"])
def test_rest_stays_at_rest(cfg):
    x = np.zeros((3, 4))
    np.testing.assert_array_equal(cartpole_derivatives(x, np.zeros(3), cfg), 0.0)
    for _ in range(500):
        x = rk4_step(x, np.zeros(3), cfg)
    np.testing.assert_array_equal(x, 0.0)


@pytest.mark.parametrize("theta", [1e-4, -3e-4, 9e-4])
def test_small_angle_linearisation(theta):
    g, l, mp, mc = 9.81, 0.5, 0.1, 1.0
    expected = g * theta * (mc + mp) / (l * (4 / 3 * (mc + mp) - mp))  # small-angle limit of the [BSA83] equations
    theta_acc = _deriv1([theta, 0.0, 0.3, 0.0], 0.0)[1]
    # relative error of the linearisation is O(theta^2) <= 1e-6 here
    np.testing.assert_allclose(theta_acc, expected, rtol=2 * theta**2 + 1e-14)
    # the full linearisation, including the force input, matches finite differences of the ODE
    a_mat, b_vec = upright_linearisation(CFG)
    h = 1e-7
    jac = np.column_stack([(_deriv1(h * e, 0.0) - _deriv1(-h * e, 0.0)) / (2 * h) for e in np.eye(4)])
    np.testing.assert_allclose(jac, a_mat, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose((_deriv1(np.zeros(4), h) - _deriv1(np.zeros(4), -h)) / (2 * h), b_vec, rtol=1e-7, atol=1e-9)


def _exact_step(x0, force, cfg=CFG, horizon=None):
    """solve_ivp of the same ODE over one control period (rtol 1e-10, atol 1e-12)."""
    fun = lambda t, y: _deriv1(y, force, cfg)
    sol = solve_ivp(fun, (0.0, cfg.dt if horizon is None else horizon), x0, rtol=1e-10, atol=1e-12)
    return sol.y[:, -1]


def _rk4_substeps(x0, force, cfg, k):
    sub, x = replace(cfg, dt=cfg.dt / k), np.asarray(x0, float)[None]
    for _ in range(k):
        x = rk4_step(x, np.array([force]), sub)
    return x[0]


def _states_and_forces(n, seed):
    rng = np.random.default_rng(seed)
    states = rng.uniform(-1, 1, (n, 4)) * [0.7, 5.0, 2.4, 5.0]  # the whole region an episode can visit
    return states, rng.uniform(-50, 50, n)


@pytest.mark.parametrize("cfg", [CFG, COMPAT], ids=["correct", "compat"])
def test_rk4_against_solve_ivp(cfg):
    states, forces = _states_and_forces(12, seed=5)
    one_step = rk4_step(states, forces, cfg)
    for x0, force, rk in zip(states, forces, one_step):
        exact = _exact_step(x0, force, cfg)
        # RK4 converges to the ODE's solution: 64 substeps of dt/64 agree with solve_ivp to 1e-10
        np.testing.assert_allclose(_rk4_substeps(x0, force, cfg, 64), exact, rtol=0, atol=1e-10)
        # one step of dt = 0.02 has RK4's O(dt^5) local error, not 1e-8: measured <= 1.7e-5 at |F| <= 50
        np.testing.assert_allclose(rk, exact, rtol=0, atol=3e-5)
        # ... and it is fifth order: halving the single step divides its error by about 2^5
        half = rk4_step(x0[None], np.array([force]), replace(cfg, dt=cfg.dt / 2))[0]
        err_full = np.max(np.abs(rk - exact))
        err_half = np.max(np.abs(half - _exact_step(x0, force, cfg, horizon=cfg.dt / 2)))
        assert 20 < err_full / err_half < 45


def test_one_rk4_step_without_force_near_upright_agrees_to_1e7():
    # one RK4 step agreeing with solve_ivp to 1e-8 only holds near rest without force; measured max 2e-8 here
    rng = np.random.default_rng(9)
    for x0 in rng.uniform(-1, 1, (10, 4)) * [0.2, 0.0, 0.5, 0.0]:
        np.testing.assert_allclose(rk4_step(x0[None], np.zeros(1))[0], _exact_step(x0, 0.0), rtol=0, atol=1e-7)


def test_compat_flag_changes_the_dynamics_as_described():
    g, l, mp, mc = 9.81, 0.5, 0.1, 1.0
    x = np.array([0.3, -1.2, 0.4, 2.0])
    theta, theta_dot, s_dot = x[0], x[1], x[3]
    force = 7.0
    sn, cs = np.sin(theta), np.cos(theta)

    def expected(pole_sq, cart_sq, c):
        tacc = (g * sn * (mc + mp) - (force + mp * l * pole_sq * sn) * cs) / (c * l * (mc + mp) - mp * l * cs**2)
        return np.array([theta_dot, tacc, s_dot, (force - mp * l * (tacc * cs - cart_sq * sn)) / (mc + mp)])

    np.testing.assert_allclose(_deriv1(x, force, CFG), expected(theta_dot**2, theta_dot**2, 4 / 3), rtol=1e-14)
    # compat: theta^2 in the numerator, 4/3 -> 1, s_dot^2 in the cart equation (PyBrain 2010 code)
    np.testing.assert_allclose(_deriv1(x, force, COMPAT), expected(theta**2, s_dot**2, 1.0), rtol=1e-14)
    # the denominator alone: at theta = 0 with a force, theta'' = -F / D with D = l((c)(mc+mp) - mp)
    np.testing.assert_allclose(_deriv1(np.zeros(4), 10.0, COMPAT)[1], -10.0 / (l * mc), rtol=1e-14)
    np.testing.assert_allclose(_deriv1(np.zeros(4), 10.0, CFG)[1], -10.0 / (l * (4 / 3 * 1.1 - 0.1)), rtol=1e-14)
    # the velocity terms alone: same theta, theta_dot = s_dot = 0 vs nonzero
    still = np.array([0.3, 0.0, 0.0, 0.0])
    moving = np.array([0.3, 0.0, 0.0, 3.0])
    assert _deriv1(moving, 0.0, COMPAT)[3] != _deriv1(still, 0.0, COMPAT)[3]  # s_dot^2 enters s''
    np.testing.assert_array_equal(_deriv1(moving, 0.0, CFG)[[1, 3]], _deriv1(still, 0.0, CFG)[[1, 3]])
    # and whole episodes differ
    w = lqr_weights(CFG)
    a = simulate(_linear_policy(w), 20, np.random.default_rng(0), CFG)
    b = simulate(_linear_policy(w), 20, np.random.default_rng(0), COMPAT)
    np.testing.assert_array_equal(a.info["states"][:, 0], b.info["states"][:, 0])
    assert np.max(np.abs(a.info["states"][:, 50] - b.info["states"][:, 50])) > 1e-3


def test_observation_scaling_is_not_clipped():
    x = np.array([[0.6, 5.0, -2.3, -7.0]])
    np.testing.assert_allclose(observe(x), [[0.2, 5 / np.pi, -2.3 / np.pi, -7 / np.pi]], rtol=1e-15)
    assert np.max(np.abs(observe(x))) > 1  # no clipping to [-1, 1]


def test_initial_states_distribution_and_draw_order():
    x = initial_states(np.random.default_rng(3), 5000)
    assert x.shape == (5000, 4)
    assert np.all(np.abs(x[:, 0]) <= 0.2) and np.all(np.abs(x[:, 2]) <= 0.5)
    assert np.all(x[:, [1, 3]] == 0)
    assert x[:, 0].min() < -0.19 and x[:, 0].max() > 0.19 and x[:, 2].min() < -0.49 and x[:, 2].max() > 0.49
    u = np.random.default_rng(3).uniform(size=(5000, 2))  # one call, columns [theta, s]
    np.testing.assert_allclose(x[:, [0, 2]], (2 * u - 1) * [0.2, 0.5], rtol=0, atol=1e-15)


# ---- reward and termination ([PyBrain] `balancetask.py`, docs/cartpole.md) ----------------------
def test_reward_and_termination_hand_built_states():
    states = np.array(
        [
            [0.01, 9.0, -0.04, 9.0],  # centre box (velocities do not matter)
            [0.05, 0.0, 0.0, 0.0],  # on the box edge: strict inequality -> -1
            [0.01, 0.0, 0.06, 0.0],  # angle in, position out -> -1
            [0.7, 0.0, 2.4, 0.0],  # on the limits: not failed
            [-0.71, 0.0, 0.0, 0.0],  # pole fell
            [0.0, 0.0, 2.41, 0.0],  # cart out
            [0.0, 0.0, -3.0, 0.0],
        ]
    )
    rewards, failed = step_reward(states, 50, CFG)
    np.testing.assert_array_equal(rewards, [0, -1, -1, -1, -300, -300, -300])  # -2 (200 - 50)
    np.testing.assert_array_equal(failed, [False, False, False, False, True, True, True])
    rewards, _ = step_reward(states[4:5], 200, CFG)
    assert rewards[0] == 0.0  # failing on the last step costs -2 (N - N) = 0, as coded in PyBrain


def test_episode_bookkeeping_for_a_failing_policy():
    push = lambda obs, t: np.ones((obs.shape[0], 1))  # full force: the pole falls
    ep = simulate(push, 8, np.random.default_rng(1))
    lengths = ep.lengths
    assert np.all(lengths < 200) and np.all(lengths > 0)
    for i, n in enumerate(lengths):
        assert ep.alive[i, :n].all() and not ep.alive[i, n:].any()
        assert ep.rewards[i, n - 1] == -2 * (200 - n)  # failure reward on the failing step
        assert np.all(ep.rewards[i, : n - 1] >= -1) and np.all(ep.rewards[i, n:] == 0)
        assert np.all(ep.observations[i, n:] == 0) and np.all(ep.actions[i, n:] == 0)
        np.testing.assert_array_equal(ep.info["states"][i, n:], np.broadcast_to(ep.info["states"][i, n], ep.info["states"][i, n:].shape))
        _, failed = step_reward(ep.info["states"][i, n : n + 1], n, CFG)
        assert failed[0]
    np.testing.assert_array_equal(ep.returns, ep.rewards.sum(axis=1))
    np.testing.assert_array_equal(ep.observations[:, 0], observe(ep.info["states"][:, 0]))
    # force is clipped: a = 1 and a = 10 give identical episodes
    ep10 = simulate(lambda obs, t: np.full((obs.shape[0], 1), 10.0), 8, np.random.default_rng(1))
    np.testing.assert_array_equal(ep10.info["states"], ep.info["states"])


def test_policy_output_errors():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match=r"shape \(3, 1\)"):
        simulate(lambda obs, t: np.zeros(3), 3, rng)
    with pytest.raises(ValueError, match="non-finite actions"):
        simulate(lambda obs, t: np.full((3, 1), np.nan), 3, rng)
    with pytest.raises(ValueError, match=r"initial must have shape \(3, 4\)"):
        simulate(lambda obs, t: np.zeros((3, 1)), 3, rng, initial=np.zeros((2, 4)))

    # NaN actions in rows of ended episodes are ignored
    def policy(obs, t):
        a = np.where(np.abs(obs[:, :1]) * 3 > 0.5, np.nan, 1.0)
        return a

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ep = simulate(lambda obs, t: np.ones((2, 1)) if t < 40 else policy(obs, t), 2, rng)
    assert np.all(ep.lengths < 40)


# ---- the episodic task -----------------------------------------------------------------------------
class _CountingController:
    n_inputs, n_outputs, n_params = 4, 1, 4

    def __init__(self):
        self.batch_sizes = []

    def __call__(self, params, obs):
        self.batch_sizes.append(obs.shape[0])
        return LINEAR(params, obs)


def test_evaluate_is_batched_and_equals_run():
    ctrl = _CountingController()
    task = CartPoleBalance(controller=ctrl)
    assert isinstance(task, EpisodicTask) and task.dim == 4
    thetas = np.random.default_rng(0).normal(0.0, 1.0, (64, 4))
    returns = task.evaluate(thetas, np.random.default_rng(7))
    assert returns.shape == (64,)
    assert len(ctrl.batch_sizes) <= 200 and set(ctrl.batch_sizes) == {64}  # one call per step, not per episode
    ep = task.run(lambda obs, t: LINEAR(thetas, obs), 64, np.random.default_rng(7))
    np.testing.assert_array_equal(returns, ep.returns)


def test_lqr_controller_balances_every_initial_state():
    # LQR found independently here (numerical linearisation of the ODE), then mapped to o-scaling
    h = 1e-7
    a_mat = np.column_stack([(_deriv1(h * e, 0.0) - _deriv1(-h * e, 0.0)) / (2 * h) for e in np.eye(4)])
    b_mat = ((_deriv1(np.zeros(4), h) - _deriv1(np.zeros(4), -h)) / (2 * h))[:, None]
    q, r = np.diag([10.0, 1.0, 10.0, 1.0]), np.array([[0.05]])
    gain = np.linalg.solve(r, b_mat.T @ solve_continuous_are(a_mat, b_mat, q, r))[0]
    w = -gain * np.array([3.0, np.pi, np.pi, np.pi]) / 50.0
    np.testing.assert_allclose(w, lqr_weights(CFG), rtol=1e-6)

    task = CartPoleBalance()
    returns = task.evaluate(np.tile(w, (100, 1)), np.random.default_rng(11))
    assert np.all(returns >= -200)
    ep = task.run(_linear_policy(w), 100, np.random.default_rng(11))
    np.testing.assert_array_equal(ep.returns, returns)
    assert ep.alive.all()  # no failure at all, not even on the last step
    assert np.median(returns) > -100  # it also drives the cart into the centre box


def test_task_rejects_bad_thetas_and_controllers():
    task = CartPoleBalance()
    with pytest.raises(ValueError, match=r"thetas must have shape \(N, 4\)"):
        task.evaluate(np.zeros(4), np.random.default_rng(0))
    with pytest.raises(ValueError, match="non-finite"):
        task.evaluate(np.full((2, 4), np.nan), np.random.default_rng(0))
    with pytest.raises(ValueError, match="4 inputs to 1 output"):
        CartPoleBalance(controller=LinearController(3, 1))
    mlp = CartPoleBalance(controller=MLPController(4, 5, 1))
    assert mlp.dim == 31 and mlp.evaluate(np.zeros((3, 31)), np.random.default_rng(0)).shape == (3,)
    assert CartPoleBalance(n_steps=50).config.n_steps == 50


# ---- the gymnasium environment --------------------------------------------------------------------
def test_env_passes_the_gymnasium_checker():
    assert ENV_ID in gymnasium.registry
    env = gymnasium.make(ENV_ID)
    compat = gymnasium.make(ENV_ID, pybrain2010_compat=True)
    assert isinstance(env.unwrapped, CartPoleBalanceEnv) and compat.unwrapped.config.pybrain2010_compat
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
        check_env(compat.unwrapped)
    # the only complaints are about the unbounded observation space, which the interface asks for
    assert caught and all("infinity" in str(w.message) for w in caught)


def test_env_reset_is_reproducible_and_matches_initial_states():
    env = CartPoleBalanceEnv()
    o1, i1 = env.reset(seed=42)
    env.step(np.array([0.3]))
    o2, _ = env.reset(seed=42)
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(i1["state"], initial_states(np.random.default_rng(42), 1)[0])
    o3, _ = env.reset(seed=43)
    assert not np.array_equal(o1, o3)
    _, info = env.reset(options={"initial_state": [0.1, 0.0, -0.2, 0.0]})
    np.testing.assert_array_equal(info["state"], [0.1, 0.0, -0.2, 0.0])


@pytest.mark.parametrize("action", [np.zeros(2), np.zeros((1, 1)), 0.5, np.array([np.nan]), np.array([np.inf])])
def test_env_bad_actions(action):
    env = CartPoleBalanceEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(1,\)|finite"):
        env.step(action)


def test_env_step_order_errors():
    env = CartPoleBalanceEnv(n_steps=2)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(1))
    env.reset(seed=0)
    env.step(np.zeros(1))
    _, _, terminated, truncated, _ = env.step(np.zeros(1))
    assert truncated and not terminated
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(1))
    with pytest.raises(ValueError, match="render_mode"):
        CartPoleBalanceEnv(render_mode="human")


def _env_rollout(env, w, seed):
    obs, info = env.reset(seed=seed)
    initial, observations, rewards = info["state"], [obs], []
    while True:
        obs, reward, terminated, truncated, _ = env.step(LINEAR(w, obs[None])[0])
        rewards.append(reward)
        if terminated or truncated:
            return initial, np.array(observations), np.array(rewards), terminated
        observations.append(obs)


@pytest.mark.parametrize("cfg", [CFG, COMPAT], ids=["correct", "compat"])
@pytest.mark.parametrize("kind", ["stabilising", "failing"])
def test_batched_simulator_and_env_agree_bit_for_bit(cfg, kind):
    w = lqr_weights(cfg) if kind == "stabilising" else np.array([0.8, 0.3, -0.5, 0.2])
    env = gymnasium.make(ENV_ID, config=cfg)
    seeds = [0, 1, 2, 3, 17, 123]
    runs = [_env_rollout(env, w, s) for s in seeds]
    ep = simulate(_linear_policy(w), len(seeds), None, cfg, initial=np.array([r[0] for r in runs]))
    for i, (_, observations, rewards, terminated) in enumerate(runs):
        n = len(rewards)
        assert ep.lengths[i] == n
        assert terminated == (n < 200 or step_reward(ep.info["states"][i, n : n + 1], n, cfg)[1][0])
        np.testing.assert_array_equal(ep.observations[i, :n], observations)
        np.testing.assert_array_equal(ep.rewards[i, :n], rewards)
        assert ep.returns[i] == sum(rewards)
    if kind == "failing":
        assert np.all(ep.lengths < 200)
    else:
        assert np.all(ep.lengths == 200)
    # seeding the batch with the same seed gives the env's initial state
    single = simulate(_linear_policy(w), 1, np.random.default_rng(17), cfg)
    np.testing.assert_array_equal(single.observations[0, : len(runs[4][1])], runs[4][1])


# ---- the generic gymnasium adapter --------------------------------------------------------------
def test_gym_task_on_pendulum():
    task = GymEpisodicTask("Pendulum-v1", LinearController(3, 1, bias=True))
    assert isinstance(task, EpisodicTask) and task.dim == 4
    thetas = np.random.default_rng(0).normal(0.0, 1.0, (5, 4))
    r1 = task.evaluate(thetas, np.random.default_rng(3))
    r2 = task.evaluate(thetas, np.random.default_rng(3))
    assert r1.shape == (5,) and np.all(np.isfinite(r1)) and np.all(r1 <= 0)
    np.testing.assert_array_equal(r1, r2)
    assert not np.array_equal(r1, task.evaluate(thetas, np.random.default_rng(4)))

    # the zero controller's return equals a rollout written out by hand
    zero = task.evaluate(np.zeros((2, 4)), np.random.default_rng(5))
    seeds = np.random.default_rng(5).integers(0, 2**31, size=2)
    env = gymnasium.make("Pendulum-v1")
    for got, seed in zip(zero, seeds):
        env.reset(seed=int(seed))
        total, steps, done = 0.0, 0, False
        while not done:
            _, reward, terminated, truncated, _ = env.step(np.zeros(1, dtype=np.float32))
            total += float(reward)
            steps += 1
            done = terminated or truncated
        assert steps == 200 and got == total

    short = GymEpisodicTask("Pendulum-v1", LinearController(3, 1, bias=True), n_steps=10)
    assert np.all(short.evaluate(np.zeros((2, 4)), np.random.default_rng(5)) > zero)  # fewer (negative) rewards


def test_gym_task_on_the_cartpole_env_equals_the_batched_task():
    w = np.tile(lqr_weights(CFG), (4, 1)) + np.random.default_rng(0).normal(0.0, 0.5, (4, 4))
    task = GymEpisodicTask(ENV_ID, LinearController(), observation_fn=lambda o: o)
    got = task.evaluate(w, np.random.default_rng(2))
    seeds = np.random.default_rng(2).integers(0, 2**31, size=4)
    initial = np.vstack([initial_states(np.random.default_rng(int(s)), 1) for s in seeds])
    ep = simulate(lambda obs, t: LINEAR(w, obs), 4, None, CFG, initial=initial)
    np.testing.assert_array_equal(got, ep.returns)  # action clipping to [-1, 1] = force clipping


def test_gym_task_errors():
    with pytest.raises(ValueError, match="2 outputs"):
        GymEpisodicTask("Pendulum-v1", LinearController(3, 2))
    with pytest.raises(ValueError, match="environment id or a callable"):
        GymEpisodicTask(3, LinearController(3, 1))
    with pytest.raises(ValueError, match="n_steps"):
        GymEpisodicTask("Pendulum-v1", LinearController(3, 1), n_steps=0)
    with pytest.raises(ValueError, match="action space must be a Box"):
        GymEpisodicTask("CartPole-v1", LinearController(4, 1))
    task = GymEpisodicTask(lambda: gymnasium.make("Pendulum-v1"), LinearController(3, 1))
    with pytest.raises(ValueError, match=r"thetas must have shape \(N, 3\)"):
        task.evaluate(np.zeros((2, 4)), np.random.default_rng(0))
