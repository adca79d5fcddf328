"""Ball bouncing in MuJoCo: the physics (restitution, holding the pose, apex detection), the
designed movements, both task forms, the gymnasium environment and bad input."""

import warnings

import gymnasium
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from policysearch.experiments.registry import make_task
from policysearch.tasks.ball_bouncing import Q0, RACKET_CENTRE, TARGET, BallBouncing, BallBouncingPhysics, apex_mask
from policysearch.tasks.ball_bouncing_env import ENV_ID
from policysearch.tasks.ball_bouncing_steps import BallBouncingHits
from policysearch.tasks.mujoco_core import InstabilityWarning, ModelError, Simulation, load_model


@pytest.fixture(scope="module")
def task():
    return BallBouncing()


@pytest.fixture(scope="module")
def hits():
    return BallBouncingHits()


def racket_centres(physics, states):
    """World position of the racket centre site ``(T, 3)`` for full-physics states ``(T, nstate)``."""
    model = physics.sim.model
    data = mujoco.MjData(model)
    out = np.empty((len(states), 3))
    for t, state in enumerate(states):
        mujoco.mj_setState(model, data, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        mujoco.mj_kinematics(model, data)
        out[t] = data.site("racket_centre").xpos
    return out


def still_arm(task):
    """theta that cancels the designed oscillation: the arm is commanded to stay at Q0."""
    theta = -task.nominal.copy()
    theta[-2:] = 0.0
    return theta


# ---- the model ------------------------------------------------------------------------------------
def test_the_model_puts_ball_and_racket_where_the_thesis_does(task):
    state = task.physics.initial_state()
    assert np.allclose(task.physics.ball_position(state), TARGET)
    assert np.allclose(racket_centres(task.physics, state[None])[0], RACKET_CENTRE, atol=1e-9)
    assert np.allclose(task.physics.joints(state)[0], Q0)
    assert task.model_path.name == "ball_bouncing_z.xml" and task.model_path.is_file()
    assert task.steps_per_episode == 5000


@pytest.mark.parametrize("ball", ["z", "yz", "free"])
def test_a_ball_dropped_on_the_still_racket_rebounds_with_restitution_near_0_9(ball):
    physics = BallBouncingPhysics(ball)
    task = BallBouncing(ball=ball)
    states = task.simulate(still_arm(task)[None])[0]
    vz = physics.ball_velocity(states)[:, 2]
    first_contact = np.argmax(np.diff(vz) > 0.5)  # the velocity jumps up at the impact
    impact, rebound = vz[: first_contact + 1].min(), vz[first_contact: first_contact + 50].max()
    assert np.sqrt(2 * 9.81 * 0.175) == pytest.approx(-impact, rel=0.01)  # free fall of 0.175 m to the face
    assert 0.85 <= rebound / -impact <= 0.93


def test_the_arm_holds_its_start_pose_within_1_mm_with_zero_forcing(task):
    states = task.simulate(still_arm(task)[None])[0]
    drift = np.linalg.norm(racket_centres(task.physics, states[::50]) - RACKET_CENTRE, axis=1)
    assert drift.max() < 1e-3


def test_apexes_from_the_rollout_states_match_a_step_by_step_simulation(task):
    theta = np.zeros(task.dim)
    states = task.simulate(theta[None])[0]
    model = task.physics.sim.model
    data = mujoco.MjData(model)
    mujoco.mj_setState(model, data, task.physics.initial_state(), mujoco.mjtState.mjSTATE_FULLPHYSICS)
    controls = task.physics.controls(task.desired(theta[None]))[0]
    heights, velocities = [], []
    for t in range(task.n_steps):
        data.ctrl[:] = controls[t]
        mujoco.mj_step(model, data)
        mujoco.mj_kinematics(model, data)  # xpos of the state after the step, not before it
        heights.append(data.body("ball").xpos[2] - RACKET_CENTRE[2])
        velocities.append(data.qvel[task.physics.ball_qvel - 1 - model.nq][-1])
    stepwise = apex_mask(np.array(heights)[None], np.array(velocities)[None], task.min_apex_height)[0]
    rollout = task.apexes(states[None])[0]
    assert stepwise.sum() >= 25 and np.allclose(rollout[:, 2], np.array(heights)[stepwise][:25] + RACKET_CENTRE[2])


# ---- the episode-based task -------------------------------------------------------------------------
def test_the_designed_rhythmic_movement_keeps_a_1d_ball_up_for_25_apexes(task):
    apexes = task.apexes(task.simulate(np.zeros((1, task.dim))))[0]
    assert len(apexes) == 25
    assert np.all(np.abs(apexes[:, 2] - TARGET[2]) < 0.04)
    expected = np.sum(0.2 - 2.0 * np.abs(apexes[:, 2] - TARGET[2]))  # the documented return
    assert task.evaluate(np.zeros((1, task.dim)))[0] == pytest.approx(expected)
    assert 4.0 < expected < 5.0  # room to learn below the best return, 5


def test_the_still_arm_scores_fewer_apexes_than_the_designed_movement(task):
    returns = task.evaluate(np.stack([np.zeros(task.dim), still_arm(task)]))
    assert returns[0] > returns[1]


def test_rows_do_not_depend_on_their_batch_and_the_same_theta_gives_the_same_numbers(task):
    thetas = 0.02 * np.random.default_rng(3).standard_normal((5, task.dim))
    together = task.evaluate(thetas)
    assert np.array_equal(together, np.concatenate([task.evaluate(t[None]) for t in thetas]))
    assert np.array_equal(together, BallBouncing(threads=2).evaluate(thetas))


def test_an_unstable_simulation_gets_the_failure_return_and_a_warning(task):
    wild = np.zeros(task.dim)
    wild[:35] = 1e3  # joint targets of 1000 rad: the servos spin the arm up beyond any physics
    with pytest.warns(InstabilityWarning, match=r"became unstable .* \(1 episode\)"):
        returns = task.evaluate(np.stack([wild, np.zeros(task.dim)]))
    assert returns[0] == task.failure_return and returns[1] > 4


def test_a_parameter_vector_of_the_wrong_size_names_the_expected_size(task):
    with pytest.raises(ValueError, match=r"\(N, 37\)"):
        task.evaluate(np.zeros((2, 36)))


def test_the_registry_builds_both_task_forms_with_options():
    assert make_task("ball-bouncing", {"ball": "yz", "n_basis": 4}).dim == 7 * 4 + 2
    hits_task = make_task("ball-bouncing-hits", {"joints": ["elbow", "wrist_pitch"]})
    assert hits_task.action_dim == 2 * 5 + 1 and hits_task.dim == 7 * hits_task.action_dim
    with pytest.raises(ValueError, match="ball must be one of"):
        make_task("ball-bouncing", {"ball": "x"})


# ---- models: bad files --------------------------------------------------------------------------
def test_a_missing_model_file_is_named(tmp_path):
    with pytest.raises(ModelError, match=r"nothere\.xml does not exist"):
        load_model(tmp_path / "nothere.xml")


def test_a_malformed_model_names_the_file_and_mujocos_message(tmp_path):
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><geom type='sphere' size='-1'/></worldbody>")
    with pytest.raises(ModelError, match=r"bad\.xml: .*XML"):
        Simulation(bad)


# ---- the step-based task and its environment ------------------------------------------------------
def test_the_designed_hit_keeps_a_1d_ball_up_for_every_hit(hits):
    episodes = hits.run(lambda obs, t: np.zeros((obs.shape[0], hits.action_dim)), 2, np.random.default_rng(0))
    assert np.all(episodes.info["hits"] == 25) and episodes.truncated.all()
    assert np.all(episodes.rewards[:, :25] > 8.5)  # each hit close to the best, 10
    apex = episodes.observations[0, 1:, 2]  # apex height relative to TARGET
    assert np.all(np.abs(apex) < 0.15)  # the open-loop design drifts upwards, hit by hit


def test_the_designed_hit_bounces_a_2d_ball_at_least_5_times():
    task = BallBouncingHits(ball="yz")
    episodes = task.run(lambda obs, t: np.zeros((obs.shape[0], task.action_dim)), 1, np.random.default_rng(0))
    assert episodes.info["hits"][0] >= 5


def test_a_dropped_ball_ends_the_episode_as_terminated_with_no_hit_reward(hits):
    still = np.zeros(hits.action_dim)
    still[:-1] = -hits.nominal[:-1]  # no hitting movement: the ball dies on the racket
    episodes = hits.run(lambda obs, t: np.tile(still, (obs.shape[0], 1)), 1, np.random.default_rng(0))
    assert episodes.terminated[0] and episodes.lengths[0] < 25
    assert episodes.rewards[0, episodes.lengths[0] - 1] < 0  # the last step: u = 0 and the ball far off


def test_the_gymnasium_environment_passes_check_env_and_replays_the_step_task(hits):
    env = gymnasium.make(ENV_ID)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # unbounded observations: gymnasium's advice, not an error
        check_env(env.unwrapped)
    actions = 0.01 * np.random.default_rng(1).standard_normal((25, hits.action_dim))
    episodes = hits.run(lambda obs, t: actions[t][None], 1, np.random.default_rng(0))
    env_rewards = []
    obs, _ = env.reset(seed=0)
    for t in range(25):
        assert np.array_equal(obs, episodes.observations[0, t])
        obs, reward, terminated, truncated, _ = env.step(actions[t])
        env_rewards.append(reward)
        if terminated or truncated:
            break
    assert np.array_equal(np.array(env_rewards), episodes.rewards[0, : len(env_rewards)])


def test_velocity_noise_follows_the_episode_seeds():
    task = BallBouncingHits(ball="yz", velocity_noise=0.05, max_hits=4)
    thetas = np.zeros((3, task.dim))
    a, b = task.evaluate_seeded(thetas, [1, 2, 1]), task.evaluate_seeded(thetas, [1, 2, 1])
    assert np.array_equal(a, b) and a[0] == a[2] and a[0] != a[1]


# ---- in a run ---------------------------------------------------------------------------------------
class ExplodingBouncing(BallBouncing):
    """Samples far from the designed movement blow the simulation up (huge joint targets)."""

    def desired(self, thetas):
        trajectory = super().desired(thetas)
        wild = np.abs(np.asarray(thetas)).max(axis=1) > 0.05
        trajectory.position[wild] *= 1e3
        return trajectory


@pytest.mark.parametrize("backend", ["local", "processes"])
def test_unstable_episodes_are_counted_in_the_run_summary_on_every_backend(tmp_path, monkeypatch, backend):
    from policysearch.experiments import ExperimentConfig, Setting, registry, run

    monkeypatch.setitem(registry.TASKS, "exploding-bouncing", ExplodingBouncing)
    setting = Setting("s", task="exploding-bouncing", task_options={"n_steps": 400}, optimizer="reps",
                      optimizer_options={"n_samples": 10}, initial_std=0.05, iterations=2, repetitions=1)
    with pytest.warns(InstabilityWarning) as caught:
        result = run(ExperimentConfig("u", settings=(setting,)), tmp_path, show_progress=False, backend=backend,
                     workers=2)
    ((kind, count),) = result.task_warnings.items()
    assert "became unstable" in kind and count == sum(w.message.count for w in caught) > 0
    assert f"**{count}** episode" in result.summary_path.read_text()


def test_frames_of_a_bouncing_episode_show_the_ball_moving(hits):
    frames = list(BallBouncingHits(max_hits=2).frames(np.zeros(hits.dim), width=96, height=72, fps=10))
    assert len(frames) >= 7 and frames[0].shape == (72, 96, 3) and frames[0].dtype == np.uint8
    # the ball (orange: red and green well above blue; the red racket has little green) moves on screen
    orange = [np.argwhere((f[..., 0].astype(int) - f[..., 2] > 80) & (f[..., 1].astype(int) - f[..., 2] > 30))
              for f in frames]
    assert all(len(o) for o in orange[:3])
    assert np.ptp([o[:, 0].mean() for o in orange if len(o)]) > 2  # its height on screen changes
