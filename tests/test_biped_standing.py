"""Biped robust standing ([RS10] §4.1.2) in MuJoCo: the standing pose at a = 0 (head height, foot
loads), the head's kinematics and orientation against MuJoCo's, a push's impulse, observations
at rest, rewards recomputed from the recorded states, batch independence, the gymnasium
environment step for step against the batched task, failures and bad input."""

from __future__ import annotations

import warnings

import gymnasium
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from policysearch.tasks.biped_standing import (ACTION_DIM, FALL_HEIGHT, N_CONTROL, N_PUSHES, PUSH_DURATION,
                                               PUSH_TIMES, SUBSTEPS, TOUCH_SCALE, BipedStanding, quat_to_euler)
from policysearch.tasks.biped_standing_env import ENV_ID
from policysearch.tasks.mujoco_core import InstabilityWarning

if ENV_ID not in gymnasium.registry:  # policysearch.tasks registers it; the test does not depend on that
    gymnasium.register(ENV_ID, entry_point="policysearch.tasks.biped_standing_env:BipedStandingEnv")


@pytest.fixture(scope="module")
def task():
    return BipedStanding()


def stand(obs, t):
    return np.zeros((len(obs), ACTION_DIM))


def test_the_standing_pose_holds_without_pushes(task):
    assert task.dim == (41 + 11) * 20 + 20 + 20 * 11 + 11 == 1291
    assert task.mass == pytest.approx(39.0)
    episodes = task.run(stand, 1, None, pushes=np.zeros((1, N_PUSHES, 2)))
    head = episodes.info["head"][0]
    assert episodes.truncated[0] and episodes.info["success"][0]
    assert np.all(np.abs(head - 1.68) < 0.002), (head.min(), head.max())  # the model's head centre, settled
    np.testing.assert_allclose(episodes.returns[0], task.upright, rtol=1e-6)  # never above the cap
    # each sole carries half the weight: touch = m g / 2 = 191.3 N, observed as (touch - m g / 2) / 200
    loads = episodes.observations[0, -1, 33:35] * TOUCH_SCALE + 39.0 * 9.81 / 2
    np.testing.assert_allclose(loads, 39.0 * 9.81 / 2, rtol=1e-3)
    assert np.abs(episodes.info["states"][0, -1, 1:3]).max() < 0.01  # the pelvis has not drifted (m)


def test_head_height_and_orientation_match_mujoco(task):
    model = task.sim.model
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    for _ in range(5):
        data.qpos[:] = model.qpos0
        data.qpos[:3] = rng.uniform(-0.5, 0.5, 3)
        quat = rng.normal(size=4)
        data.qpos[3:7] = quat / np.linalg.norm(quat)
        data.qpos[7:] = rng.uniform(-0.5, 0.5, model.nq - 7)
        mujoco.mj_forward(model, data)
        state = np.empty(task.sim.nstate)
        mujoco.mj_getState(model, data, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        np.testing.assert_allclose(task.head_height(state[None])[0], data.site("head").xpos[2], atol=1e-12)
        roll, pitch, yaw = quat_to_euler(data.sensor("head_quat").data)
        rx, ry, rz = (np.array([[1, 0, 0], [0, np.cos(roll), -np.sin(roll)], [0, np.sin(roll), np.cos(roll)]]),
                      np.array([[np.cos(pitch), 0, np.sin(pitch)], [0, 1, 0], [-np.sin(pitch), 0, np.cos(pitch)]]),
                      np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]]))
        np.testing.assert_allclose(rz @ ry @ rx, data.site("head").xmat.reshape(3, 3), atol=1e-12)


def test_a_push_changes_the_momentum_by_its_impulse(task):
    # weightless and off the floor: only the push changes the robot's momentum; F dt = 80 N x 0.1 s
    model = mujoco.MjModel.from_xml_path(str(task.sim.model_path))  # a copy: the task's model stays as it is
    model.opt.gravity[:] = 0.0
    data = mujoco.MjData(model)
    data.qpos[2] += 1.0
    pushes = np.array([[[np.pi / 3, 80.0]] + [[0.0, 0.0]] * (N_PUSHES - 1)])
    momentum = []
    for t in range(int(PUSH_TIMES[0] * 100) - 2, int((PUSH_TIMES[0] + PUSH_DURATION) * 100) + 2):
        data.ctrl[:] = task.controls(np.zeros((1, ACTION_DIM)), task.push_forces(pushes, t))[0]
        mujoco.mj_step(model, data, SUBSTEPS)
        mujoco.mj_forward(model, data)
        mujoco.mj_subtreeVel(model, data)
        momentum.append(task.mass * data.subtree_linvel[1].copy())
    change = momentum[-1] - momentum[0]
    # to 1e-4 of the impulse: the implicit integration of the servos' damping is not exactly momentum-conserving
    # (a push one control step too long or short would be 10% off)
    np.testing.assert_allclose(change, [80 * 0.1 * np.cos(np.pi / 3), 80 * 0.1 * np.sin(np.pi / 3), 0.0], atol=1e-3)
    assert np.abs(momentum[0]).max() < 1e-9  # at rest before the push


def test_observations_at_rest(task):
    states, sensors = task.initial_states(2)
    obs = task.observe(sensors)
    assert obs.shape == (2, 41)
    assert np.abs(obs).max() < 0.02, np.abs(obs).max(axis=0)  # deviations from the standing pose, scaled touch, acc
    np.testing.assert_array_equal(obs[0], obs[1])
    assert np.abs(task.head_height(states) - task.upright).max() == 0.0


def test_rewards_recomputed_from_the_recorded_states(task):
    rng = np.random.default_rng(2)
    pushes = task.push_sequences(rng, 6)
    pushes[:3, :, 1] = 250.0  # strong pushes: falls
    episodes = task.run(stand, 6, None, pushes=pushes)
    assert episodes.terminated[:3].all() and episodes.truncated.any()
    for n in range(6):
        steps = int(episodes.lengths[n])
        head = task.head_height(episodes.info["states"][n, 1 : steps + 1])
        fell = head < FALL_HEIGHT
        assert fell[-1] == episodes.terminated[n] and not fell[:-1].any()
        expected = np.minimum(head, task.upright).sum() / N_CONTROL  # the steps after a fall score 0
        np.testing.assert_allclose(episodes.returns[n], expected, rtol=1e-12)
        np.testing.assert_allclose(episodes.rewards[n].sum(), episodes.returns[n], rtol=1e-12)
    # the falls come after the first push, the survivors' return is near the upright height
    assert np.all(episodes.lengths[:3] > 100) and np.all(episodes.returns[:3] < 1.5)


def test_rows_do_not_depend_on_the_batch(task):
    thetas = np.random.default_rng(3).normal(0.0, 0.02, (3, task.dim))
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
    actions = rng.normal(0.0, 0.1, (N_CONTROL, ACTION_DIM))
    pushes = task.push_sequences(rng, 1)
    episodes = task.run(lambda obs, t: np.repeat(actions[t][None], len(obs), 0), 1, None, pushes=pushes)
    obs, info = env.reset(seed=0, options={"pushes": pushes[0]})
    rewards, t, done = [], 0, False
    while not done:
        np.testing.assert_array_equal(obs, episodes.observations[0, t])
        obs, reward, terminated, truncated, info = env.step(actions[t])
        np.testing.assert_array_equal(info["state"], episodes.info["states"][0, t + 1])
        rewards.append(reward)
        t, done = t + 1, terminated or truncated
    assert t == episodes.lengths[0] and terminated == episodes.terminated[0]
    np.testing.assert_allclose(np.array(rewards) / N_CONTROL, episodes.rewards[0, :t], rtol=1e-15)
    assert info["success"] == episodes.info["success"][0]
    with pytest.raises(RuntimeError, match="reset"):
        env.step(actions[0])
    env.reset(seed=1)
    with pytest.raises(ValueError, match="11 finite numbers"):
        env.step(np.full(ACTION_DIM, np.nan))
    with pytest.raises(ValueError, match=r"\(4, 2\) array"):
        env.reset(options={"pushes": np.zeros(4)})


def test_an_unstable_simulation_ends_its_episode_as_a_failure(task, monkeypatch):
    real = task.sim.rollout

    def blow_up_row_one(states, controls, sensors=False):
        out, readings = real(states, controls, sensors=True)
        if len(out) > 1:
            out[1, -1, 5] = np.nan
        return out, readings

    monkeypatch.setattr(task.sim, "rollout", blow_up_row_one)
    with pytest.warns(InstabilityWarning):
        episodes = task.run(stand, 2, None, pushes=np.zeros((2, N_PUSHES, 2)))
    assert episodes.terminated[1] and episodes.lengths[1] == 1 and episodes.returns[1] == 0.0
    assert episodes.truncated[0]
    assert np.all(np.isfinite(episodes.info["states"]))


def test_a_controller_output_that_overflows_scores_minus_inf(task, monkeypatch):
    real = task.controller.step

    def overflowing(params, obs, state):  # huge weights: inf - inf in row 1
        out, _ = real(params, obs, state)
        out[1, 3] = np.nan
        return out, out

    monkeypatch.setattr(task.controller, "step", overflowing)
    returns = task.evaluate(np.zeros((3, task.dim)), np.random.default_rng(0))
    assert returns[1] == -np.inf and np.all(np.isfinite(returns[[0, 2]]))


def test_bad_input_is_named(task):
    with pytest.raises(ValueError, match="push_force"):
        BipedStanding(push_force=(200.0, 100.0))
    with pytest.raises(ValueError, match="push_force"):
        BipedStanding(push_force=50.0)
    with pytest.raises(ValueError, match="hidden"):
        BipedStanding(hidden=0)
    with pytest.raises(ValueError, match=r"shape \(2, 11\)"):
        task.run(lambda obs, t: np.zeros((len(obs), 10)), 2, np.random.default_rng(0))
    with pytest.raises(ValueError, match="non-finite actions"):
        task.run(lambda obs, t: np.full((len(obs), 11), np.nan), 2, np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"pushes must have shape \(N, 4, 2\)"):
        task.run(stand, 2, None, pushes=np.zeros((2, 3, 2)))
    with pytest.raises(ValueError, match=r"thetas must have shape"):
        task.evaluate(np.zeros((2, 1290)), np.random.default_rng(0))
    with pytest.raises(ValueError, match="seeds must be"):
        task.evaluate_seeded(np.zeros((2, 1291)), [1])


def test_the_success_test_and_the_push_draws(task):
    assert task.test_pushes.shape == (10, N_PUSHES, 2)
    draws = task.push_sequences(np.random.default_rng(1), 500)
    assert draws[..., 0].min() >= 0 and draws[..., 0].max() < 2 * np.pi
    assert draws[..., 1].min() >= 40.0 and draws[..., 1].max() <= 120.0
    forces = [task.push_forces(draws[:1], t) for t in range(N_CONTROL)]
    active = [t for t, f in enumerate(forces) if np.any(f)]
    assert active == [t for start in (100, 200, 300, 400) for t in range(start, start + 10)]
    np.testing.assert_allclose(np.linalg.norm(forces[100][0]), draws[0, 0, 1])


def test_the_test_pushes_topple_the_fixed_posture_sometimes(task):
    # the final-policy test can tell learned feedback from the constant standing posture (theta = 0)
    assert 0.2 <= task.successes(np.zeros(task.dim))[0] <= 0.8


def test_pgpe_improves_on_the_fixed_posture():
    # five PGPE updates (std 0.02, five antithetic pairs meeting the same five push sequences) from
    # theta = 0 raise the mean head height on those pushes (a fixed posture falls in two of them)
    from policysearch.experiments.registry import make_optimizer

    task = BipedStanding()
    pushes = task.push_sequences(np.random.default_rng(101), 5)
    rng = np.random.default_rng(1)
    learner = make_optimizer("pgpe", {"n_pairs": 5, "learning_rate": 0.2}, task.dim, 0.0, 0.02)
    before = task._greedy_returns(np.zeros((5, task.dim)), pushes).mean()
    for _ in range(5):
        thetas = learner.ask(rng)
        learner.tell(thetas, task._greedy_returns(thetas, np.concatenate([pushes, pushes])))
    after = task._greedy_returns(np.repeat(learner.mean[None], 5, axis=0), pushes).mean()
    assert before < 1.5 and after > before + 0.05, (before, after)
