"""Ball catching ([RS10] §4.1.4) in MuJoCo: kinematics against MuJoCo's own, rewards recomputed
from the recorded states, known policies (open hand, fist, a two-weight catch), the gymnasium
environment step for step against the batched task, and bad input."""

from __future__ import annotations

import warnings

import gymnasium
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from policysearch.tasks.ball_catching import (CATCH_TEST_RELEASES, FLOOR_REWARD, HOLD_RADIUS, N_CONTROL,
                                              POSITION_SCALE, Q0, RELEASE_HEIGHT, BallCatching, palm_position)
from policysearch.tasks.ball_catching_env import ENV_ID
from policysearch.tasks.mujoco_core import InstabilityWarning


@pytest.fixture(scope="module")
def task():
    return BallCatching()


def catching_weights(gain: float = 2.0, close_at: float = 1.0) -> np.ndarray:
    """A linear policy that closes the hand as the ball comes within 0.2 close_at m above the palm:
    grip = gain (close_at - relative height / 0.2 m); everything else zero."""
    weights = np.zeros((4, 15))
    weights[3, 10], weights[3, 14] = -gain, gain * close_at
    return weights.ravel()


def test_palm_kinematics_match_mujoco(task):
    model = task.sim.model
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = Q0 + rng.uniform(-1.0, 1.0, 3)
        data.qpos[:3] = q
        mujoco.mj_forward(model, data)
        np.testing.assert_allclose(palm_position(q), data.site("palm").xpos, atol=1e-9)


def test_release_and_observation(task):
    offsets = np.array([[0.03, -0.02], [0.0, 0.0]])
    states = task.initial_states(offsets)
    obs = task.observe(states)
    expected = np.column_stack([offsets, np.full(2, RELEASE_HEIGHT)]) / POSITION_SCALE
    np.testing.assert_allclose(obs[:, 8:11], expected, atol=1e-6)  # the palm site sits at Q0's palm centre
    np.testing.assert_allclose(obs[:, :8], 0.0, atol=1e-12)  # at Q0 and at rest
    np.testing.assert_array_equal(obs[:, 14], 1.0)  # the bias input
    draws = task.release_offsets(np.random.default_rng(1), 1000)
    assert np.abs(draws).max() <= 0.05 and np.abs(draws).max() > 0.049


def test_rewards_recomputed_from_the_recorded_states(task):
    # an open hand drops most balls: recompute every step's reward from the states and the floor rule
    episodes = task.run(lambda obs, t: np.zeros((len(obs), 4)), 6, np.random.default_rng(2))
    states = episodes.info["states"]
    assert episodes.terminated.any()
    for n in range(6):
        steps = int(episodes.lengths[n])
        distance = task.ball_distance(states[n, 1 : steps + 1])
        floor = task.on_floor(states[n, 1 : steps + 1])
        assert floor[-1] == episodes.terminated[n] and not floor[:-1].any()
        per_step = np.where(floor, FLOOR_REWARD, -np.minimum(distance, 3.0))
        expected = (per_step.sum() + FLOOR_REWARD * (N_CONTROL - steps) * episodes.terminated[n]) / N_CONTROL
        np.testing.assert_allclose(episodes.returns[n], expected, rtol=1e-12)
        np.testing.assert_allclose(episodes.rewards[n].sum(), episodes.returns[n], rtol=1e-12)


def test_known_policies(task):
    open_hand, fist, catch = np.zeros(60), np.zeros(60), catching_weights()
    fist[3 * 15 + 14] = 1.0  # grip = 1 from the start: a closed fist the ball bounces off
    scores = task.catches(np.stack([open_hand, fist, catch]))
    assert scores[0] <= 0.25 and scores[1] <= 0.25 and scores[2] == 1.0, scores
    returns = task.evaluate(np.stack([open_hand, catch] * 10), np.random.default_rng(3)).reshape(10, 2)
    assert np.all(returns[:, 1] > -0.1) and np.all(returns[:, 1] < -0.07)  # the resting ball is 0.06 m away
    assert np.mean(returns[:, 0]) < -0.9  # dropped balls pay -3 per step


def test_rows_do_not_depend_on_the_batch(task):
    thetas = np.stack([catching_weights(g, c) for g, c in ((2.0, 1.0), (3.0, 0.8), (1.0, 1.4))])
    seeds = np.array([5, 6, 7])
    batch = task.evaluate_seeded(thetas, seeds)
    single = np.array([task.evaluate_seeded(thetas[i : i + 1], seeds[i : i + 1])[0] for i in range(3)])
    np.testing.assert_array_equal(batch, single)
    np.testing.assert_array_equal(task.evaluate(thetas, np.random.default_rng(9)),
                                  task.evaluate(thetas, np.random.default_rng(9)))


def test_environment_matches_the_task_step_for_step(task):
    env = gymnasium.make(ENV_ID)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # gymnasium's own notes on unbounded observation spaces
        check_env(env.unwrapped, skip_render_check=True)
    rng = np.random.default_rng(4)
    actions = rng.normal(0.0, 0.5, (N_CONTROL, 4))
    actions[12:, 3] = 1.0  # close at 0.24 s: a catch
    episodes = task.run(lambda obs, t: np.repeat(actions[t][None], len(obs), 0), 1, None, offsets=[[0.02, 0.01]])
    obs, info = env.reset(seed=0, options={"offset": (0.02, 0.01)})
    rewards, t, done = [], 0, False
    while not done:
        np.testing.assert_array_equal(obs, episodes.observations[0, t])
        obs, reward, terminated, truncated, info = env.step(actions[t])
        np.testing.assert_array_equal(info["state"], episodes.info["states"][0, t + 1])
        rewards.append(reward)
        t, done = t + 1, terminated or truncated
    assert t == episodes.lengths[0] and terminated == episodes.terminated[0]
    np.testing.assert_allclose(np.array(rewards) / N_CONTROL, episodes.rewards[0, :t], rtol=1e-15)
    assert info["caught"] == episodes.info["caught"][0]
    with pytest.raises(RuntimeError, match="reset"):
        env.step(actions[0])
    env.reset(seed=1)
    with pytest.raises(ValueError, match="4 finite numbers"):
        env.step([0.0, np.nan, 0.0, 0.0])


def test_an_unstable_simulation_ends_its_episode_as_a_failure(task, monkeypatch):
    real = task.sim.rollout

    def blow_up_row_one(states, controls):
        out = real(states, controls)
        if len(out) > 1:
            out[1, -1, 5] = np.nan
        return out

    monkeypatch.setattr(task.sim, "rollout", blow_up_row_one)
    with pytest.warns(InstabilityWarning):
        episodes = task.run(lambda obs, t: np.zeros((len(obs), 4)), 2, None, offsets=np.zeros((2, 2)))
    assert episodes.terminated[1] and episodes.lengths[1] == 1
    np.testing.assert_allclose(episodes.returns[1], FLOOR_REWARD)
    assert np.all(np.isfinite(episodes.info["states"]))


def test_bad_input_is_named(task):
    with pytest.raises(ValueError, match="controller must be one of"):
        BallCatching(controller="rnn")
    with pytest.raises(ValueError, match="release_noise"):
        BallCatching(release_noise=-0.1)
    with pytest.raises(ValueError, match=r"shape \(2, 4\)"):
        task.run(lambda obs, t: np.zeros((len(obs), 3)), 2, np.random.default_rng(0))
    with pytest.raises(ValueError, match="non-finite actions"):
        task.run(lambda obs, t: np.full((len(obs), 4), np.nan), 2, np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"thetas must have shape"):
        task.evaluate(np.zeros((2, 59)), np.random.default_rng(0))
    with pytest.raises(ValueError, match="non-finite"):
        task.evaluate(np.full((1, 60), np.nan), np.random.default_rng(0))



def test_a_controller_output_that_overflows_scores_minus_inf(monkeypatch):
    task = BallCatching()
    real = task.controller.__call__

    class Overflowing(type(task.controller)):
        def __call__(self, params, obs):  # huge weights: inf - inf in row 1, inf in row 2
            out = real(params, obs)
            out[1, 3], out[2, 0] = np.nan, np.inf
            return out

    monkeypatch.setattr(task, "controller", Overflowing(15, 4))
    thetas = np.tile(catching_weights(), (3, 1))
    returns = task.evaluate(thetas, np.random.default_rng(0))
    assert returns[1] == -np.inf and np.all(np.isfinite(returns[[0, 2]]))  # inf saturates (a torque of 1)
    assert returns[0] > -0.1
    np.testing.assert_array_equal(task.catches(thetas), [8 / 9, 1, 1])  # rows 1, 2 of 27: theta 0 at releases 1, 2


def test_mlp_controller_and_hold_radius():
    task = BallCatching(controller="mlp", hidden=3)
    assert task.dim == 15 * 3 + 3 + 3 * 4 + 4
    assert task.catches(np.zeros(task.dim))[0] <= 0.25
    assert HOLD_RADIUS > 0.06 and len(CATCH_TEST_RELEASES) == 9
