"""Biped robust standing ([RS10] §4.1.2), rebuilt in MuJoCo (``models/biped_standing.xml``).

An 11-DoF biped (1.8 m, 39 kg; waist pitch and per leg hip yaw, roll, pitch, knee, ankle) must
keep standing while its torso is pushed. A Jordan network (``JordanController(41, hidden, 11)``,
[RS10]'s controller for this task) acts at 100 Hz (2 physics steps of 5 ms) for 5 s (500 control
steps).

* **Action** ``a (11,)`` in [-1, 1] (clipped), in the PyBrain order waist, hip yaw l/r, hip roll
  l/r, hip pitch l/r, knee l/r, ankle l/r: the target angle ``q* = low + (a + 1)/2 (high - low)``
  of each joint's range (PyBrain's mapping); the ranges are symmetric about the standing pose, so
  ``a = 0`` stands upright and ``theta = 0`` (outputs tanh(0) = 0) is the constant standing posture.
  Each joint's servo gives ``clip(kp (q* - q) - kv qdot, +-100 s)`` N m with ``kp = 1600 s`` and
  ``kv = 160 s``, ``s`` the PyBrain joint scales (0.2 waist and hip yaw, 0.5 hip roll and ankle,
  2.0 hip pitch and knee) times maxPower 100. *Departures*: PyBrain's ``tanh(16 (q* - q - qdot))
  100 s`` computed outside the simulator flips between its limits (unstable), so MuJoCo position
  servos integrate it (implicitfast) with the tanh replaced by a clipped ramp of the same slope
  and maximum torque; 5 ms physics steps (2 ms gave the same push outcomes at 2.5 times the
  cost); and ``kv = kp / 10``: PyBrain's ``kv = kp`` at 5 ms steps rocks standing still in a
  numerical limit cycle (sole loads 134-222 N; still at 2 ms, at 2.5 times the cost), and it
  makes the target a slow velocity command (1 s time constant). Learning beat the fixed posture
  by as much with ``kv = kp`` (one PGPE run as below: 47 -> 74 of 100 fresh push sequences).
  The symmetric ranges let the knees overextend (to -1 rad), the price of a mid-range standing
  pose with straight legs.
* **Pushes** (our variant: PyBrain's robust standing tilted gravity, [RS10]'s figure shows heavy
  weights thrown at the robot): ``N_PUSHES`` = 4 horizontal forces on the torso centre at
  ``PUSH_TIMES`` = 1, 2, 3, 4 s, each for ``PUSH_DURATION`` = 0.1 s, in a direction ``U(0, 2 pi)``
  and of a magnitude ``U(*push_force)`` N (default 40-120 N: 4-12 N s). A push sequence is
  ``(N_PUSHES, 2)``: direction (rad, from world +x towards +y) and force (N); ``push_sequences(rng,
  n)`` draws them, so paired parameter vectors evaluated with one seed meet the same pushes.
* **Observation** ``o (41,)`` from the model's sensors, with fixed physical scales (scales
  measured from the data's spread would blow up near-zero policies): joint angles (deviations from
  the standing pose) / 0.1 rad (11), joint velocities / 1 rad/s (11), servo torques / (100 s) (11),
  each sole's touch ``(f - m g / 2) / 200`` N (2), the head's roll, pitch, yaw / 0.2 rad (3) and
  its accelerometer ``(acc - g) / 5`` m/s^2 (3, head frame). All are 0 when standing at rest.
  MuJoCo computes sensors in the forward pass before a step's integration, so the readings are
  those of the state 5 ms before the observed control step's state (one physics step late).
* **Reward** per control step ([RS10]/PyBrain: the head height over the episode length): the head
  centre's height ``min(z_head, upright)`` in m, capped at its height standing at rest; the return
  is the mean over the 500 steps (``Episodes.rewards`` hold ``r_t / 500``), at most ~1.68 m.
* **Fall** (ends the episode, ``terminated``): the head below ``FALL_HEIGHT`` = 1.2 m (tipped
  ~45 deg: no recovery without stepping; it also saves the rest of the episode's simulation).
  The remaining steps score 0, the head's height of a robot lying on the floor, roughly. An
  unstable simulation ends its episode the same way (``InstabilityWarning``).
* **Success** (``successes``, the final-policy test): no fall and the head above 90% of the
  upright height at the end, over ``test_pushes``: ``N_TEST`` = 10 push sequences drawn once
  with ``push_sequences(default_rng(TEST_SEED), 10)``.

Measured when the task was built (2-core AMD EPYC; one learning run each): ``theta = 0`` stands
through 5 of the 10 test sequences and 50 of 100 fresh ones (mean return 1.40 m). PGPE from
``theta = 0`` (std 0.02, five antithetic pairs per update meeting the same pushes, learning rate
0.2, 2000 episodes): 9/10 and 78/100 (1.56 m); step-based REINFORCE (Gaussian action noise 0.01,
20 episodes per update, mean baseline, gradient-norm steps of 0.02, 2000 episodes): 8/10 and
83/100 (1.58 m). Per-step action noise of 0.03 or more shakes the stiff hip and knee servos off
their feet without any push (parameter perturbations of std 0.1 likewise), so exploration must
be small.

``BipedStanding`` is a step task (``run``, for REINFORCE-style learners: episodes of any policy)
and an episodic task (``evaluate``/``evaluate_seeded``: one episode of the deterministic Jordan
controller per parameter vector, its state carried from step to step).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from policysearch._validation import as_batch, check_int
from policysearch.policies.recurrent import JordanController
from policysearch.tasks.base import Episodes, check_seeds
from policysearch.tasks.mujoco_core import Simulation, state_frames, unstable, warn_unstable

MODEL = "biped_standing.xml"
JOINTS = ("waist", "hip_yaw_l", "hip_yaw_r", "hip_roll_l", "hip_roll_r", "hip_pitch_l", "hip_pitch_r",
          "knee_l", "knee_r", "ankle_l", "ankle_r")  # the actuators' (PyBrain's) order
JOINT_SCALES = np.array([0.2, 0.2, 0.2, 0.5, 0.5, 2.0, 2.0, 2.0, 2.0, 0.5, 0.5])  # PyBrain's, of maxPower
MAX_POWER = 100.0  # N m
HALF_RANGES = np.array([0.5, 0.5, 0.5, 0.5, 0.5, 1.0, 1.0, 1.0, 1.0, 0.5, 0.5])  # rad: joint ranges +-, the model's
SUBSTEPS = 2  # physics steps of 5 ms per control step: 100 Hz
N_CONTROL = 500  # control steps: 5 s
CONTROL_DT = 0.01  # s
N_PUSHES = 4
PUSH_TIMES = np.array([1.0, 2.0, 3.0, 4.0])  # s: push onsets
PUSH_DURATION = 0.1  # s
PUSH_FORCE = (40.0, 120.0)  # N: magnitudes ~ U(40, 120)
FALL_HEIGHT = 1.2  # m: head centre below this is a fall
SUCCESS_FRACTION = 0.9  # of the upright head height, at the end
TEST_SEED, N_TEST = 20100, 10  # the success test's push sequences: push_sequences(default_rng(TEST_SEED), 10)
OBSERVATION_DIM, ACTION_DIM = 41, 11
GRAVITY = 9.81  # m/s^2
ANGLE_SCALE, VELOCITY_SCALE, TOUCH_SCALE, EULER_SCALE, ACC_SCALE = 0.1, 1.0, 200.0, 0.2, 5.0  # rad, rad/s, N, rad, m/s^2
TORSO_HEIGHT, HEAD_OFFSET = 0.13, 0.63  # m: waist above the pelvis frame, head centre above the waist (the model)

_PUSH_STEPS = int(round(PUSH_DURATION / CONTROL_DT))
_PUSH_START = np.round(PUSH_TIMES / CONTROL_DT).astype(int)


def quat_to_euler(quat: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw ``(..., 3)`` in rad (rotations about x, y, z; z-y-x order) of unit
    quaternions ``(..., 4)`` ``(w, x, y, z)``."""
    quat = np.asarray(quat, dtype=float)
    w, x, y, z = quat[..., 0], quat[..., 1], quat[..., 2], quat[..., 3]
    out = np.empty(quat.shape[:-1] + (3,))
    out[..., 0] = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    out[..., 1] = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    out[..., 2] = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return out


class BipedStanding:
    """Step task and episodic task (module docstring).

    Args:
        hidden: hidden units of the Jordan controller (``JordanController(41, hidden, 11)``).
        push_force: ``(low, high)`` N, the range of the push magnitudes.
        threads: MuJoCo threads per batch (numbers do not depend on it).
    """

    observation_dim = OBSERVATION_DIM
    action_dim = ACTION_DIM

    def __init__(self, hidden: int = 20, push_force=PUSH_FORCE, threads: int = 1) -> None:
        check_int("hidden", hidden, 1)
        self.hidden = int(hidden)
        try:
            low, high = (float(f) for f in push_force)
        except (TypeError, ValueError):
            raise ValueError(f"push_force must be (low, high) in N with 0 <= low <= high <= 1000, got {push_force!r}") from None
        if not 0 <= low <= high <= 1000:
            raise ValueError(f"push_force must be (low, high) in N with 0 <= low <= high <= 1000, got {push_force!r}")
        self.push_force = (low, high)
        self.sim = Simulation(MODEL, threads=threads, chunk=64)
        self.controller = JordanController(OBSERVATION_DIM, self.hidden, ACTION_DIM, bias=True, output="tanh")
        self.dim = int(self.controller.n_params)
        model = self.sim.model
        self.mass = float(model.body_subtreemass[1])  # kg: the whole robot
        self._root_q = self.sim.qpos_index("root")
        self._waist_q = self.sim.qpos_index("waist")
        # the rest state: a = 0 held for 1 s from the model's pose (the soles settle into the floor)
        ctrl = np.zeros((1, 100 * SUBSTEPS, model.nu))
        states, readings = self.sim.rollout(self.sim.state()[None], ctrl, sensors=True)
        self._rest, self._rest_sensors = states[0, -1].copy(), readings[0, -1].copy()
        self._rest[0] = 0.0  # time
        self.upright = float(self.head_height(self._rest[None])[0])  # m: the reward's cap
        self.test_pushes = self.push_sequences(np.random.default_rng(TEST_SEED), N_TEST)

    def __repr__(self) -> str:
        return f"BipedStanding(hidden={self.hidden}, push_force={self.push_force})"

    # ---- states, observations ----------------------------------------------------------------
    def initial_states(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """``(states (n, nstate), sensor readings (n, nsensordata))``: standing at rest at ``a = 0``."""
        check_int("n", n, 1)
        return np.repeat(self._rest[None], n, axis=0), np.repeat(self._rest_sensors[None], n, axis=0)

    def push_sequences(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``(n, N_PUSHES, 2)`` pushes in one draw: direction ``U(0, 2 pi)`` rad, force ``U(*push_force)`` N."""
        check_int("n", n, 1)
        draws = rng.uniform(size=(n, N_PUSHES, 2))
        low, high = self.push_force
        return np.stack([2 * np.pi * draws[..., 0], low + (high - low) * draws[..., 1]], axis=-1)

    @staticmethod
    def push_forces(pushes: np.ndarray, t: int) -> np.ndarray:
        """Horizontal force ``(N, 2)`` in N (world x, y) on the torso during control step ``t`` of push
        sequences ``(N, N_PUSHES, 2)``."""
        forces = np.zeros((len(pushes), 2))
        for k in np.flatnonzero((_PUSH_START <= t) & (t < _PUSH_START + _PUSH_STEPS)):  # at most one
            direction, force = pushes[:, k, 0], pushes[:, k, 1]
            forces += force[:, None] * np.column_stack([np.cos(direction), np.sin(direction)])
        return forces

    def observe(self, sensors: np.ndarray) -> np.ndarray:
        """Controller inputs ``(N, 41)`` of sensor readings ``(N, nsensordata)`` (module docstring)."""
        obs = np.empty((len(sensors), OBSERVATION_DIM))
        obs[:, 0:11] = sensors[:, 0:11] / ANGLE_SCALE  # the standing pose is q = 0
        obs[:, 11:22] = sensors[:, 11:22] / VELOCITY_SCALE
        obs[:, 22:33] = sensors[:, 22:33] / (MAX_POWER * JOINT_SCALES)
        obs[:, 33:35] = (sensors[:, 33:35] - self.mass * GRAVITY / 2) / TOUCH_SCALE
        obs[:, 35:38] = quat_to_euler(sensors[:, 35:39]) / EULER_SCALE
        obs[:, 38:41] = (sensors[:, 39:42] - (0.0, 0.0, GRAVITY)) / ACC_SCALE
        return obs

    def head_height(self, states: np.ndarray) -> np.ndarray:
        """Height ``(N,)`` in m of the head centre: the pelvis frame's pose and the waist angle
        (the model's geometry: waist ``TORSO_HEIGHT`` above the pelvis frame, head ``HEAD_OFFSET``
        above the waist along the torso)."""
        q = self._root_q
        pos, quat, waist = states[:, q : q + 3], states[:, q + 3 : q + 7], states[:, self._waist_q]
        w, x, y, z = quat.T
        # third row of the pelvis rotation matrix: world z of the pelvis axes
        r20, r22 = 2 * (x * z - w * y), 1 - 2 * (x * x + y * y)
        # head in pelvis coordinates: (0, 0, TORSO_HEIGHT) + R_y(waist) (0, 0, HEAD_OFFSET)
        hx, hz = HEAD_OFFSET * np.sin(waist), TORSO_HEIGHT + HEAD_OFFSET * np.cos(waist)
        return pos[:, 2] + r20 * hx + r22 * hz

    @staticmethod
    def controls(actions: np.ndarray, forces: np.ndarray) -> np.ndarray:
        """MuJoCo ``ctrl (N, 13)``: target angles ``clip(a, -1, 1) * HALF_RANGES`` rad of controller
        outputs ``(N, 11)`` (the mid-range map, ranges symmetric about 0), then the push ``(N, 2)`` N."""
        with np.errstate(invalid="ignore"):
            return np.hstack([np.clip(actions, -1.0, 1.0) * HALF_RANGES, forces])

    # ---- episodes ----------------------------------------------------------------------------
    def control_step(self, states: np.ndarray, actions: np.ndarray, t: int, forces: np.ndarray):
        """One 100 Hz control step (``SUBSTEPS`` physics steps) of states ``(N, nstate)`` under
        controller outputs ``(N, 11)`` and push forces ``(N, 2)`` N (``push_forces``), at control
        step ``t`` (0-based; the time is in the states).

        Returns ``(next states (N, nstate), sensor readings (N, nsensordata), reward (N,), ended (N,)
        bool, unstable (N,) bool)``: the reward is the capped head height in m (0 for an unstable
        row); ``ended`` is a fall or an unstable simulation, whose row keeps its last finite state
        (and the readings of the rest state, finite).
        """
        ctrl = np.repeat(self.controls(actions, forces)[:, None], SUBSTEPS, axis=1)
        after, readings = self.sim.rollout(states, ctrl, sensors=True)
        blown = unstable(after) | ~np.isfinite(readings[:, -1]).all(axis=1)
        next_states = np.where(blown[:, None], states, after[:, -1])
        sensors = np.where(blown[:, None], self._rest_sensors, readings[:, -1])
        head = self.head_height(next_states)
        ended = (head < FALL_HEIGHT) | blown
        reward = np.where(blown, 0.0, np.minimum(head, self.upright))
        return next_states, sensors, reward, ended, blown

    def simulate(self, policy: Callable, pushes: np.ndarray, record: bool = True):
        """Closed-loop episodes under push sequences ``pushes (N, N_PUSHES, 2)``: ``policy(obs (N, 41),
        t) -> (N, 11)`` once per control step, with every row (rows of ended episodes are ignored).

        Returns ``Episodes`` (``info``: ``"states" (N, 501, nstate)`` after each control step, the
        initial one first, ``"head" (N, 501)`` m and ``"success" (N,)``), or with ``record=False``
        the returns ``(N,)``. Non-finite actions of live episodes raise ``ValueError``; an unstable
        simulation ends its episode as a fall would (an ``InstabilityWarning`` counts them).
        """
        pushes = as_batch("pushes", pushes, (N_PUSHES, 2), allow_single=False)
        n = len(pushes)
        states, sensors = self.initial_states(n)
        live = np.ones(n, dtype=bool)
        terminated, broken = np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)
        rewards = np.zeros((n, N_CONTROL))
        if record:
            observations = np.zeros((n, N_CONTROL, OBSERVATION_DIM))
            actions = np.zeros((n, N_CONTROL, ACTION_DIM))
            alive = np.zeros((n, N_CONTROL), dtype=bool)
            trajectory = np.empty((n, N_CONTROL + 1, self.sim.nstate))
            trajectory[:, 0] = states
        for t in range(N_CONTROL):
            obs = self.observe(sensors)
            act = np.asarray(policy(obs, t), dtype=float)
            if act.shape != (n, ACTION_DIM):
                raise ValueError(f"policy must return actions of shape ({n}, {ACTION_DIM}), got {act.shape} at step {t}")
            bad = live & ~np.isfinite(act).all(axis=1)
            if bad.any():
                raise ValueError(f"policy returned non-finite actions for {int(bad.sum())} live episodes at step {t}")
            if record:
                observations[live, t], actions[live, t], alive[live, t] = obs[live], act[live], True
            rows = np.flatnonzero(live)
            forces = self.push_forces(pushes[rows], t)
            states[rows], sensors[rows], reward, fell, blown = self.control_step(states[rows], act[rows], t, forces)
            rewards[rows, t] = reward / N_CONTROL
            broken[rows] |= blown
            terminated[rows] |= fell
            live[rows] &= ~fell
            if record:
                trajectory[:, t + 1] = states
            if not live.any():
                if record:
                    trajectory[:, t + 2 :] = states[:, None]
                break
        warn_unstable(int(broken.sum()), "biped standing")
        returns = rewards.sum(axis=1)
        if not record:
            return returns
        head = self.head_height(trajectory.reshape(-1, self.sim.nstate)).reshape(n, N_CONTROL + 1)
        success = ~terminated & (head[:, -1] > SUCCESS_FRACTION * self.upright)
        return Episodes(observations, actions, rewards, alive, terminated, ~terminated, returns,
                        {"states": trajectory, "head": head, "success": success})

    def run(self, policy: Callable, n_episodes: int, rng: np.random.Generator, pushes=None) -> Episodes:
        """Step task: ``n_episodes`` episodes of ``policy`` under ``pushes (N, N_PUSHES, 2)``
        (default: drawn with ``push_sequences(rng, N)``)."""
        check_int("n_episodes", n_episodes, 1)
        if pushes is None:
            pushes = self.push_sequences(rng, n_episodes)
        pushes = as_batch("pushes", pushes, (N_PUSHES, 2), allow_single=False)
        if len(pushes) != n_episodes:
            raise ValueError(f"pushes must have shape ({n_episodes}, {N_PUSHES}, 2), got {pushes.shape}")
        return self.simulate(policy, pushes)

    def _greedy_returns(self, thetas: np.ndarray, pushes: np.ndarray) -> np.ndarray:
        """Returns ``(N,)`` of the deterministic controllers; -inf for a row whose output overflowed."""
        policy, overflowed = self.controller.greedy(thetas)
        returns = self.simulate(policy, pushes, record=False)
        return np.where(overflowed, -np.inf, returns)

    def evaluate(self, thetas: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Episodic task: returns ``(N,)`` (mean capped head height, m) of one deterministic episode
        per row of ``thetas (N, dim)`` under pushes drawn with ``push_sequences(rng, N)``; -inf for a
        row whose controller output overflows to NaN; never NaN."""
        thetas = as_batch("thetas", thetas, (self.dim,), allow_single=False)
        return self._greedy_returns(thetas, self.push_sequences(rng, len(thetas)))

    def evaluate_seeded(self, thetas: np.ndarray, seeds) -> np.ndarray:
        """Returns ``(N,)``; row ``i`` meets the pushes ``push_sequences(default_rng(seeds[i]), 1)``."""
        thetas = as_batch("thetas", thetas, (self.dim,), allow_single=False)
        seeds = check_seeds(seeds, len(thetas))
        pushes = np.concatenate([self.push_sequences(np.random.default_rng(int(s)), 1) for s in seeds])
        return self._greedy_returns(thetas, pushes)

    def baselines(self) -> dict:
        """Hand-made policies the final-policy test scores beside the learners': ``theta = 0``, the
        constant standing posture (the learners' start)."""
        return {"constant standing posture (theta = 0)": np.zeros(self.dim)}

    def successes(self, thetas) -> np.ndarray:
        """Fraction ``(N,)`` of the ``N_TEST`` test push sequences (``test_pushes``) through which the
        deterministic controller of each row of ``thetas (N, dim)`` keeps standing (module docstring)."""
        thetas = as_batch("thetas", thetas, (self.dim,))
        k = len(self.test_pushes)
        rows = np.repeat(thetas, k, axis=0)
        policy, overflowed = self.controller.greedy(rows)
        episodes = self.simulate(policy, np.tile(self.test_pushes, (len(thetas), 1, 1)))
        return np.where(overflowed, False, episodes.info["success"]).reshape(len(thetas), k).mean(axis=1)

    # ---- pictures ----------------------------------------------------------------------------
    def episode_states(self, theta, pushes=None) -> np.ndarray:
        """States ``(501, nstate)`` of one deterministic episode of ``theta (dim,)`` under ``pushes
        (N_PUSHES, 2)`` (default: the first test sequence)."""
        theta = as_batch("theta", theta, (self.dim,))
        pushes = self.test_pushes[:1] if pushes is None else as_batch("pushes", pushes, (N_PUSHES, 2))
        return self.simulate(self.controller.greedy(theta)[0], pushes).info["states"][0]

    def frames(self, theta, *, width: int = 640, height: int = 480, fps: float = 30):
        """Video frames (uint8 ``(height, width, 3)``) of the first test push sequence, in real time."""
        states = self.episode_states(theta)
        return state_frames(self.sim.model_path, states, CONTROL_DT, width=width, height=height, fps=fps,
                            camera="side")

    def trace(self, theta):
        """``(time (501,) s, head height (501,) m, ylabel, note)`` over one episode of the first test
        push sequence (for trace figures)."""
        states = self.episode_states(theta)
        time = np.arange(len(states)) * CONTROL_DT
        head = self.head_height(states)
        standing = bool(head.min() >= FALL_HEIGHT and head[-1] > SUCCESS_FRACTION * self.upright)
        note = f"{'stood' if standing else 'fell'}: final head height {head[-1]:.2f} m of {self.upright:.2f} m"
        return time, head, "head height (m)", note
