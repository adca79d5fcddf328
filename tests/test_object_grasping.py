"""Object grasping ([RS10] §4.1.3) in MuJoCo: a scripted grasp lifts the object and ``successes``
agrees, the reflex closes exactly when the hand comes within ``R_REFLEX`` of the object (from the
recorded states), rewards recomputed from the recorded states and sensors, known observations at
the start, rows independent of the batch, the gymnasium environment step for step against the
batched task, instability, overflow and bad input."""

from __future__ import annotations

import warnings

import gymnasium
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from policysearch.tasks.mujoco_core import InstabilityWarning
from policysearch.tasks.object_grasping import (D_CAP, LIFT_CAP, LIFT_SUCCESS, LIFT_WEIGHT, N_CONTROL, OBJECT_REST,
                                                Q_GRASP, Q_START, R_REFLEX, SPAN, START_HEIGHT, SUBSTEPS,
                                                TABLE_WEIGHT, ObjectGrasping)
from policysearch.tasks.object_grasping_env import ENV_ID


@pytest.fixture(scope="module")
def task():
    return ObjectGrasping()


A_GRASP = (Q_GRASP - Q_START) / SPAN


def scripted(lift: bool = True, reach_steps: int = 25, scale: float = 1.0):
    """Joint-space script: move the targets from the start pose to ``scale`` times the way to the
    grasp pose in ``reach_steps``; once the gripper reads closed, back to the start pose (a lift of
    0.12 m) if ``lift``."""

    def policy(obs, t):
        a = np.repeat((scale * min(t / reach_steps, 1.0) * A_GRASP)[None], len(obs), axis=0)
        if lift:
            a[obs[:, 7] > 0.5] = 0.0
        return a

    return policy


def test_start_pose_and_known_observations(task):
    states, sensors = task.initial_states(2)
    obs = task.observe(sensors)
    np.testing.assert_allclose(obs[:, :8], 0.0, atol=1e-9)  # at Q_START, gripper open
    np.testing.assert_allclose(obs[:, 8:16], 0.0, atol=1e-12)  # at rest
    np.testing.assert_allclose(obs[:, 24:29], 0.0, atol=1e-9)  # no touch, start orientation
    np.testing.assert_allclose(obs[:, 29:32], [[0.0, 0.0, START_HEIGHT / 0.1]] * 2, atol=1e-3)  # Q_START: 4 decimals
    np.testing.assert_allclose(obs[:, 32:35], 0.0, atol=1e-6)
    assert not task.latched(states).any()
    # the hand points down at the object: the grasp site's x axis is world -z
    data = mujoco.MjData(task.sim.model)
    mujoco.mj_setState(task.sim.model, data, states[0], mujoco.mjtState.mjSTATE_FULLPHYSICS)
    mujoco.mj_forward(task.sim.model, data)
    np.testing.assert_allclose(data.site("grasp").xmat.reshape(3, 3)[:, 0], [0, 0, -1], atol=1e-3)
    np.testing.assert_allclose(data.body("object").xipos, OBJECT_REST, atol=1e-9)
    assert task.dim == 57 and task.controller.n_params == (35 + 7) * 1 + 1 + 7 + 7


def test_scripted_grasp_lifts_and_successes_agree(task):
    episodes = task.run(scripted(), 1)
    sensors, states = episodes.info["sensors"][0], episodes.info["states"][0]
    assert episodes.info["success"][0] and episodes.info["lift"][0] > 0.08
    assert task.gripped(states[-1:], sensors[-1:])[0]
    assert episodes.returns[0] > 1.0 + 0.5 * LIFT_WEIGHT  # lift reward capped for over half the episode
    held = scripted(lift=False)  # grasped, not lifted: no success, and a lower return
    no_lift = task.run(held, 1)
    assert not no_lift.info["success"][0] and task.latched(no_lift.info["states"][0, -1:])[0]
    assert no_lift.returns[0] < 1.0 < episodes.returns[0]
    theta0 = np.zeros(task.dim)
    assert task.successes(theta0)[0] == 0.0
    np.testing.assert_allclose(task.evaluate(theta0[None]), task.evaluate_seeded(theta0[None], [3]))


def test_reflex_closes_exactly_within_radius(task):
    # reach slowly to points short of, and at, the object: recompute the distance from every state
    policies = [scripted(lift=False, reach_steps=60, scale=s) for s in (0.6, 1.0)]
    model, data = task.sim.model, mujoco.MjData(task.sim.model)
    for policy, closes in zip(policies, (False, True)):
        episodes = task.run(policy, 1)
        states, sensors = episodes.info["states"][0], episodes.info["sensors"][0]
        latched = task.latched(states)
        near = task.distance(sensors) < R_REFLEX
        assert latched.any() == closes
        np.testing.assert_array_equal(latched, np.logical_or.accumulate(near))  # the latch
        if closes:  # the first close reading; its distance, recomputed from one physics step before the
            t = int(np.argmax(near))  # state (the sensors of mj_step's last step), is below the radius
            ctrl = task.controls(episodes.actions[0, t - 1 : t], latched[t - 1 : t])
            before = task.sim.rollout(states[t - 1 : t], np.repeat(ctrl[:, None], SUBSTEPS - 1, axis=1))[0, -1]
            mujoco.mj_setState(model, data, before, mujoco.mjtState.mjSTATE_FULLPHYSICS)
            mujoco.mj_forward(model, data)
            d = np.linalg.norm(data.site("grasp").xpos - data.body("object").xipos)
            np.testing.assert_allclose(d, task.distance(sensors[t : t + 1])[0], atol=1e-12)
            assert d < R_REFLEX <= task.distance(sensors[t - 1 : t])[0]
            assert sensors[t + 5, 7] > 0.015  # the pads then close on the object's 0.03 m radius


def test_rewards_recomputed_from_the_recorded_states(task):
    rng = np.random.default_rng(1)
    thetas = rng.normal(0.0, 0.3, (4, task.dim))
    policy, _ = task.controller.greedy(np.vstack([thetas]))
    episodes = task.simulate(policy, 4)
    lifted = task.run(scripted(), 1)
    push = 2.0 * A_GRASP
    push[0] = 0.4  # beside the object and down: the fingers hit the table
    table = task.run(lambda obs, t: np.repeat(push[None], len(obs), axis=0), 1)
    assert (table.info["sensors"][0, :, 36] > 0).sum() > 10
    for ep in (episodes, lifted, table):
        states, sensors = ep.info["states"][:, 1:], ep.info["sensors"][:, 1:]
        for n in range(len(states)):
            s = sensors[n]
            d = np.linalg.norm(s[:, 30:33] - s[:, 33:36], axis=1)
            grip = (states[n, :, task._latch] > 0.5) & (s[:, 24] > 0.01) & (s[:, 25] > 0.01)
            height = np.clip(s[:, 35] - OBJECT_REST[2], 0.0, LIFT_CAP)
            expected = (1 - np.minimum(d, D_CAP) / D_CAP + grip * LIFT_WEIGHT * height / LIFT_CAP
                        - TABLE_WEIGHT * (s[:, 36] > 0)) / N_CONTROL
            np.testing.assert_allclose(ep.rewards[n], expected, rtol=1e-12, atol=1e-15)
            np.testing.assert_allclose(ep.returns[n], ep.rewards[n].sum(), rtol=1e-12)
    assert lifted.info["lift"][0] >= LIFT_SUCCESS


def test_rows_do_not_depend_on_the_batch(task):
    thetas = np.random.default_rng(2).normal(0.0, 0.2, (3, task.dim))
    batch = task.evaluate(thetas, np.random.default_rng(0))
    single = np.array([task.evaluate(thetas[i : i + 1], None)[0] for i in range(3)])
    np.testing.assert_array_equal(batch, single)
    np.testing.assert_array_equal(task.evaluate_seeded(thetas, [1, 2, 3]), batch)  # deterministic: seeds ignored


def test_environment_matches_the_task_step_for_step(task):
    env = gymnasium.make(ENV_ID)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # gymnasium's notes on unbounded observation spaces
        check_env(env.unwrapped, skip_render_check=True)
    episodes = task.run(scripted(), 1)
    obs, info = env.reset(seed=0)
    rewards, t, done = [], 0, False
    while not done:
        np.testing.assert_array_equal(obs, episodes.observations[0, t])
        obs, reward, terminated, truncated, info = env.step(episodes.actions[0, t])
        np.testing.assert_array_equal(info["state"], episodes.info["states"][0, t + 1])
        rewards.append(reward)
        t, done = t + 1, terminated or truncated
    assert t == N_CONTROL and truncated and info["success"] and info["latched"]
    np.testing.assert_allclose(np.array(rewards) / N_CONTROL, episodes.rewards[0], rtol=1e-14)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(7))
    env.reset(seed=1)
    with pytest.raises(ValueError, match="7 finite numbers"):
        env.step([0.0] * 6 + [np.nan])


def test_an_unstable_simulation_ends_its_episode_as_a_failure(task, monkeypatch):
    real = task.sim.rollout

    def blow_up_row_one(states, controls, sensors=False):
        out, readings = real(states, controls, sensors=True)
        if len(out) > 1:
            out[1, -1, 5] = np.nan
        return out, readings

    monkeypatch.setattr(task.sim, "rollout", blow_up_row_one)
    with pytest.warns(InstabilityWarning):
        episodes = task.run(scripted(), 2)
    assert episodes.terminated[1] and episodes.lengths[1] == 1 and not episodes.info["success"][1]
    assert episodes.returns[1] == 0.0 and episodes.info["success"][0]
    assert np.all(np.isfinite(episodes.info["states"]))


def test_a_controller_output_that_overflows_scores_minus_inf(monkeypatch):
    task = ObjectGrasping()
    real = task.controller.step

    def overflowing(params, obs, state):
        out, nxt = real(params, obs, state)
        out[1, 3] = np.nan
        return out, nxt

    monkeypatch.setattr(task.controller, "step", overflowing)
    returns = task.evaluate(np.zeros((3, task.dim)), None)
    assert returns[1] == -np.inf and np.all(np.isfinite(returns[[0, 2]]))
    np.testing.assert_array_equal(task.successes(np.zeros((3, task.dim))), 0.0)


def test_bad_input_is_named(task):
    with pytest.raises(ValueError, match="hidden"):
        ObjectGrasping(hidden=0)
    with pytest.raises(ValueError, match=r"shape \(2, 7\)"):
        task.run(lambda obs, t: np.zeros((len(obs), 6)), 2)
    with pytest.raises(ValueError, match="non-finite actions"):
        task.run(lambda obs, t: np.full((len(obs), 7), np.nan), 2)
    with pytest.raises(ValueError, match="thetas must have shape"):
        task.evaluate(np.zeros((2, 56)), None)
    with pytest.raises(ValueError, match="non-finite"):
        task.evaluate(np.full((1, 57), np.nan), None)
    with pytest.raises(ValueError, match="seeds"):
        task.evaluate_seeded(np.zeros((2, 57)), [1])


def test_xnes_learns_a_lift_from_zero(task):
    # a short run on a fixed seed: from theta = 0 (hovering, return 0.4) to gripping and lifting
    from policysearch.experiments.registry import make_optimizer

    optimizer = make_optimizer("xnes", {}, task.dim, 0.0, 0.2)
    rng = np.random.default_rng(0)
    for _ in range(18):  # 16 episodes each
        thetas = optimizer.ask(rng)
        optimizer.tell(thetas, task.evaluate(thetas, rng))
    theta0 = task.evaluate(np.zeros((1, task.dim)), None)[0]
    learned = task.evaluate(optimizer.mean[None], None)[0]
    assert learned > theta0 + 1.0, (theta0, learned)  # beyond any grip without a lift (at most about 1.3)
