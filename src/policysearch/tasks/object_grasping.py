"""Object grasping with a 7-DoF arm and a reflex gripper ([RS10] §4.1.3, the CCRL robot), rebuilt
in MuJoCo (``models/object_grasping.xml``).

[RS10] §4.1.3: a robot arm with 8 joints, 7 of them learned, must grasp an object that always
stands at the same place at the very edge of a table; grasping itself is a reflex (the hand
closes once it is close enough to the object's centre of gravity). The controller is a Jordan
network 35-1-7 on a 35-D observation (angles, angular velocities and forces of the 8 joints,
2 hand pressure sensors, hand orientation, hand position, object position).

Rebuild (``ObjectGrasping``):

* **Robot**: shoulder (yaw, pitch, roll), elbow, wrist (pitch, yaw, roll); links 0.3 / 0.3 / 0.1 m;
  a two-pad parallel gripper is the 8th joint. The arm runs on MuJoCo position servos (gravity
  compensated; PyBrain's saturated PD ``tanh(16(q* - q - 0.9 q' s)) 100 s`` is a servo too): action
  ``a (7,)`` in ``[-1, 1]`` (clipped) sets the targets ``q* = Q_START + SPAN a`` (rad; ``SPAN`` =
  0.5 rad on every joint), so ``a = 0`` holds the start pose. The controller acts at 50 Hz
  (``SUBSTEPS`` = 5 physics steps of 4 ms) for 2 s (``N_CONTROL`` = 100 steps); PyBrain's 1500
  steps of 2 ms (3 s) are cut for cost (about 10-16 ms per batched episode on one core).
* **Reflex** (part of ``control_step``): after each control step, once the grasp point between the
  pads is within ``R_REFLEX`` = 0.03 m of the object's centre of mass, the gripper closes and stays
  closed (a latch, kept as the activation of the model's force-free actuator "reflex_latch", so it
  is part of the state). The pads are 0.1 m long, so at that distance the object is between them,
  not at their tips (a wider radius closes on the object at the pad tips and squeezes it out, as a
  prototype found). Departure: PyBrain's hand opens again when it moves away; the latch keeps it
  closed, so a lift needs only the arm to move up after closing.
* **Start**: the hand hovers ``START_HEIGHT`` = 0.12 m straight above the object's centre, pointing
  down, gripper open. Departure: the CCRL arm starts beside the table; from there the hand must
  go round the table edge, a detour a single hidden unit cannot represent (every output is
  monotone in the hidden unit). From above, the reach is a descent the servos make from the start
  state towards constant targets, and the lift a change of the targets that the closing gripper's
  inputs (its joint, its force, the pad pressures, all zero before) or the fed-back outputs switch.
* **Observation** ``o (35,)``, fixed physical scales: the 8 joint angles (arm: rad from
  ``Q_START``; gripper: m / 0.02 m, about 1 when closed on the object), the 8 velocities (arm /
  5 rad/s, gripper / 0.2 m/s), the 8 actuator forces / their force limits, the 2 pad pressures
  / 2 N, the hand's orientation (xyz Euler angles in rad of its rotation from the start
  orientation: no gimbal lock near the start), the hand's (grasp point's) position and the
  object's centre of mass, both in m from the object's rest position / 0.1 m. These are MuJoCo's
  sensor readings of the control step's last physics step (computed at that step's start, 4 ms
  before the step's end state, as ``mj_step`` does); the reflex and the rewards use them too.
* **Reward** per control step (the return is their sum over the episode): the reach
  ``(1 - min(d, D_CAP) / D_CAP) / N_CONTROL`` with ``d`` the grasp-point-to-object distance
  (``D_CAP`` = 0.2 m; PyBrain: ``(25 - d) / T``), a graded lift
  ``LIFT_WEIGHT clip(z - z_rest, 0, LIFT_CAP) / LIFT_CAP / N_CONTROL`` paid only while the gripper
  is closed and both pads touch the object (``LIFT_WEIGHT`` = 5, ``LIFT_CAP`` = 0.05 m), and
  ``-TABLE_WEIGHT / N_CONTROL`` per step with any arm-table contact (``TABLE_WEIGHT`` = 0.5;
  PyBrain's -0.1 per contact and step, unscaled, is 30 times its reach reward). Departure: PyBrain's
  variant pays a +1000 cliff for a grip; the graded, grip-gated lift leads from a grip to a lift,
  and the gate keeps the lift reward from being earned by tipping or pushing the object (a
  squeeze can still slide it a few mm up between the pads: worth up to about 0.3, and no success).
  Returns: no motion (theta = 0) 0.40; a reach and grip without lifting 0.9-1 (up to about 1.3 with
  such a squeeze); a grip lifted 5 cm or more within 0.3 s about 5.5 (the tests' slower scripted grasp: 4.4).
* **Success** (``successes``): at the episode's end the gripper holds the object (closed, both pads
  touching) at least ``LIFT_SUCCESS`` = 0.05 m above its rest height.

The object always starts at the same place, so the task is deterministic (``deterministic =
True``; ``evaluate`` ignores its generator, ``evaluate_seeded`` its seeds). Controller:
``JordanController(35, hidden, 7)`` with biases (57 parameters at ``hidden = 1``: the paper's 48
fits no natural wiring); its output is fed back, its state carried from step to step.

Learnability, measured when the task was built (2-core VM, CLI ``policysearch run``, from theta =
0): PGPE ``--std 0.2 --learning-rate 1.0 --samples 10``, 1500 episodes: 3 of 3 repetitions lift
(final means' returns 5.58-5.63); PGPE with PyBrain's defaults and ``--std 0.5`` (one pair, rate
0.2), 2000 episodes: 3 of 3 (5.51-5.56); xNES ``--std 0.2`` (population 16), 1600 episodes: 3 of 3
(5.59-5.64). PGPE's antithetic pairs cannot see the lift at theta = 0 (it is bilinear in the
hidden unit's input and output weights, the same for +eps and -eps): it appears once the reach
has made those weights non-zero (PGPE at rate 0.2 with 5 pairs and ``--std`` 0.1-0.2 still only
gripped after 3000 episodes).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from policysearch._validation import as_batch, check_int
from policysearch.policies.recurrent import JordanController
from policysearch.tasks.base import Episodes, check_seeds
from policysearch.tasks.mujoco_core import Simulation, state_frames, unstable, warn_unstable

MODEL = "object_grasping.xml"
ARM = ("shoulder_yaw", "shoulder_pitch", "shoulder_roll", "elbow", "wrist_pitch", "wrist_yaw", "wrist_roll")
JOINTS = ARM + ("grip",)
# rad: the hand 0.12 m above the object's centre, pointing down (planar IK of the model's links)
Q_START = np.array([0.0, 0.8264, 0.0, -1.4315, -0.9657, 0.0, 0.0])
Q_GRASP = np.array([0.0, 0.5547, 0.0, -1.4180, -0.7075, 0.0, 0.0])  # the grasp point at the object's centre
SPAN = np.full(7, 0.5)  # rad of target per unit action
GRIP_STROKE = 0.045  # m: the gripper servo's closed target (0 is open)
OBJECT_REST = np.array([0.45, 0.0, 0.81])  # m: object centre of mass at rest (table top 0.75 + 0.06)
START_HEIGHT = 0.12  # m: grasp point above the object's centre at the start
R_REFLEX = 0.03  # m
SUBSTEPS = 5  # physics steps (4 ms) per control step: 50 Hz
N_CONTROL = 100  # control steps: 2 s
D_CAP = 0.2  # m
LIFT_WEIGHT, LIFT_CAP = 5.0, 0.05  # return units, m
TABLE_WEIGHT = 0.5
LIFT_SUCCESS = 0.05  # m above rest, held at the end
TOUCH_THRESHOLD = 0.01  # N: a pad touches
VELOCITY_SCALE = np.array([5.0] * 7 + [0.2])  # rad/s, m/s
FORCE_SCALE = np.array([80.0, 80.0, 80.0, 60.0, 20.0, 20.0, 20.0, 12.0])  # N m, N: the servos' limits
TOUCH_SCALE, POSITION_SCALE = 2.0, 0.1  # N, m
GRIP_SCALE = 0.02  # m: the gripper closed on the object reads about 1
OBSERVATION_DIM, ACTION_DIM = 35, 7
# sensordata columns (the model's <sensor> order)
_Q, _QD, _FRC, _TOUCH, _QUAT, _HAND, _OBJ, _TABLE = (slice(0, 8), slice(8, 16), slice(16, 24), slice(24, 26),
                                                      slice(26, 30), slice(30, 33), slice(33, 36), 36)


def _quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(N, 3, 3)`` of unit quaternions ``(N, 4)`` (w, x, y, z)."""
    w, x, y, z = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], -2)


class ObjectGrasping:
    """Step task and episodic task (module docstring).

    Args:
        hidden: hidden units of the Jordan controller ([RS10]: 1).
        threads: MuJoCo threads per batch (numbers do not depend on it).
    """

    observation_dim = OBSERVATION_DIM
    action_dim = ACTION_DIM
    deterministic = True

    def __init__(self, hidden: int = 1, threads: int = 1) -> None:
        check_int("hidden", hidden, 1)
        self.hidden = int(hidden)
        self.sim = Simulation(MODEL, threads=threads, chunk=64)
        self.controller = JordanController(OBSERVATION_DIM, self.hidden, ACTION_DIM, bias=True, output="tanh")
        self.dim = int(self.controller.n_params)
        model = self.sim.model
        self._latch = 1 + model.nq + model.nv  # act[0], the latch actuator's activation, in the full-physics state
        self._object_q = self.sim.qpos_index("object")
        qpos = model.qpos0.copy()
        qpos[[self.sim.qpos_index(j) - 1 for j in ARM]] = Q_START
        self._start = self.sim.state(qpos=qpos, ctrl=np.append(Q_START, [0.0, 0.0]))
        self._start_sensors = self._sensors_of(self._start)
        self._r_start = _quat_to_matrix(self._start_sensors[None, _QUAT])[0]

    def __repr__(self) -> str:
        return f"ObjectGrasping(hidden={self.hidden})"

    def _sensors_of(self, state: np.ndarray) -> np.ndarray:
        """Sensor readings ``(nsensordata,)`` of one state (``mj_forward``)."""
        import mujoco

        data = self.sim.datas[0]
        mujoco.mj_setState(self.sim.model, data, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        mujoco.mj_forward(self.sim.model, data)
        return data.sensordata.copy()

    # ---- states, observations, rewards -------------------------------------------------------
    def initial_states(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """``(states (n, nstate), sensors (n, nsensordata))`` at the start: arm at ``Q_START`` at rest,
        gripper open and unlatched, object at rest on the table."""
        check_int("n", n, 0)
        return np.repeat(self._start[None], n, axis=0), np.repeat(self._start_sensors[None], n, axis=0)

    def latched(self, states: np.ndarray) -> np.ndarray:
        """Rows ``(N,)`` whose reflex has closed the gripper."""
        return states[:, self._latch] > 0.5

    def observe(self, sensors: np.ndarray) -> np.ndarray:
        """Controller inputs ``(N, 35)`` of sensor readings ``(N, nsensordata)`` (module docstring)."""
        obs = np.empty((len(sensors), OBSERVATION_DIM))
        obs[:, 0:7] = sensors[:, 0:7] - Q_START
        obs[:, 7] = sensors[:, 7] / GRIP_SCALE
        obs[:, 8:16] = sensors[:, _QD] / VELOCITY_SCALE
        obs[:, 16:24] = sensors[:, _FRC] / FORCE_SCALE
        obs[:, 24:26] = sensors[:, _TOUCH] / TOUCH_SCALE
        r = np.einsum("ji,njk->nik", self._r_start, _quat_to_matrix(sensors[:, _QUAT]))  # from the start orientation
        obs[:, 26] = np.arctan2(-r[:, 1, 2], r[:, 2, 2])  # xyz Euler angles: R = Rx Ry Rz
        obs[:, 27] = np.arcsin(np.clip(r[:, 0, 2], -1.0, 1.0))
        obs[:, 28] = np.arctan2(-r[:, 0, 1], r[:, 0, 0])
        obs[:, 29:32] = (sensors[:, _HAND] - OBJECT_REST) / POSITION_SCALE
        obs[:, 32:35] = (sensors[:, _OBJ] - OBJECT_REST) / POSITION_SCALE
        return obs

    @staticmethod
    def distance(sensors: np.ndarray) -> np.ndarray:
        """Grasp point to object centre of mass, m, ``(N,)``."""
        return np.linalg.norm(sensors[:, _HAND] - sensors[:, _OBJ], axis=1)

    @staticmethod
    def lift(sensors: np.ndarray) -> np.ndarray:
        """Object centre of mass above its rest height, m, ``(N,)``."""
        return sensors[:, _OBJ][:, 2] - OBJECT_REST[2]

    def gripped(self, states: np.ndarray, sensors: np.ndarray) -> np.ndarray:
        """Rows ``(N,)`` with the gripper closed and both pads touching."""
        return self.latched(states) & np.all(sensors[:, _TOUCH] > TOUCH_THRESHOLD, axis=1)

    def reward(self, states: np.ndarray, sensors: np.ndarray) -> np.ndarray:
        """One control step's reward ``(N,)`` (module docstring; already divided by ``N_CONTROL``) of the
        step's end states and sensor readings."""
        reach = 1.0 - np.minimum(self.distance(sensors), D_CAP) / D_CAP
        lift = np.where(self.gripped(states, sensors),
                        LIFT_WEIGHT * np.clip(self.lift(sensors), 0.0, LIFT_CAP) / LIFT_CAP, 0.0)
        table = TABLE_WEIGHT * (sensors[:, _TABLE] > 0)
        return (reach + lift - table) / N_CONTROL

    @staticmethod
    def controls(actions: np.ndarray, latched: np.ndarray) -> np.ndarray:
        """MuJoCo ``ctrl (N, 9)``: arm targets ``Q_START + SPAN clip(a, -1, 1)`` (rad) and the gripper's
        target, closed where the reflex has latched, and the latch actuator's 0."""
        ctrl = np.zeros((len(actions), 9))  # column 8: the latch actuator's (always 0)
        with np.errstate(invalid="ignore"):
            ctrl[:, :7] = Q_START + SPAN * np.clip(actions, -1.0, 1.0)
        ctrl[:, 7] = np.where(latched, GRIP_STROKE, 0.0)
        return ctrl

    # ---- episodes ----------------------------------------------------------------------------
    def control_step(self, states: np.ndarray, actions: np.ndarray, t: int):
        """One 50 Hz control step of states ``(N, nstate)`` under controller outputs ``(N, 7)`` at
        control step ``t`` (0-based), the reflex included.

        Returns ``(next states (N, nstate), sensors (N, nsensordata), reward (N,), unstable (N,) bool)``.
        The gripper's target is the latch of ``states``; the next states carry the latch updated with
        the step's end distance (``< R_REFLEX`` closes it for good). An unstable row keeps its last
        finite state and gets reward 0: its episode ends there as a failure.
        """
        ctrl = np.repeat(self.controls(actions, self.latched(states))[:, None], SUBSTEPS, axis=1)
        after, readings = self.sim.rollout(states, ctrl, sensors=True)
        blown = unstable(after) | ~np.all(np.isfinite(readings[:, -1]), axis=1)
        next_states = np.where(blown[:, None], states, after[:, -1])
        sensors = readings[:, -1].copy()
        if blown.any():
            sensors[blown] = self._start_sensors  # finite placeholders; the row's episode ends
        next_states[:, self._latch] = np.where(self.latched(states) | (self.distance(sensors) < R_REFLEX) & ~blown,
                                               1.0, next_states[:, self._latch])
        reward = np.where(blown, 0.0, self.reward(next_states, sensors))
        return next_states, sensors, reward, blown

    def simulate(self, policy: Callable, n: int, record: bool = True):
        """``n`` closed-loop episodes: ``policy(obs (n, 35), t) -> (n, 7)`` once per control step
        with every row (rows of ended episodes are ignored).

        Returns ``Episodes`` (``info``: ``"states" (n, 101, nstate)`` and ``"sensors" (n, 101,
        nsensordata)`` after each control step, the initial ones first; ``"success" (n,)``,
        ``"lift" (n,)`` m at the end), or with ``record=False`` the returns ``(n,)``. Non-finite actions
        of live episodes raise ``ValueError``; an unstable simulation ends its episode as a failure
        (``terminated``, the return so far; an ``InstabilityWarning`` counts them).
        """
        states, sensors = self.initial_states(n)
        live = np.ones(n, dtype=bool)
        broken = np.zeros(n, dtype=bool)
        rewards = np.zeros((n, N_CONTROL))
        if record:
            observations = np.zeros((n, N_CONTROL, OBSERVATION_DIM))
            actions = np.zeros((n, N_CONTROL, ACTION_DIM))
            alive = np.zeros((n, N_CONTROL), dtype=bool)
            trajectory = np.empty((n, N_CONTROL + 1, self.sim.nstate))
            readings = np.empty((n, N_CONTROL + 1, self.sim.model.nsensordata))
            trajectory[:, 0], readings[:, 0] = states, sensors
        for t in range(N_CONTROL):
            obs = self.observe(sensors)
            act = np.asarray(policy(obs, t), dtype=float)
            if act.shape != (n, ACTION_DIM):
                raise ValueError(f"policy must return actions of shape ({n}, {ACTION_DIM}), got {act.shape} "
                                 f"at step {t}")
            bad = live & ~np.isfinite(act).all(axis=1)
            if bad.any():
                raise ValueError(f"policy returned non-finite actions for {int(bad.sum())} live episodes at step {t}")
            if record:
                observations[live, t], actions[live, t], alive[live, t] = obs[live], act[live], True
            rows = np.flatnonzero(live)
            states[rows], sensors[rows], rewards[rows, t], blown = self.control_step(states[rows], act[rows], t)
            broken[rows] |= blown
            live[rows] &= ~blown
            if record:
                trajectory[:, t + 1], readings[:, t + 1] = states, sensors
            if not live.any():
                break
        if record and t + 1 < N_CONTROL:
            trajectory[:, t + 2 :], readings[:, t + 2 :] = states[:, None], sensors[:, None]
        warn_unstable(int(broken.sum()), "object grasping")
        returns = rewards.sum(axis=1)
        if not record:
            return returns
        success = ~broken & self.held(states, sensors)
        return Episodes(observations, actions, rewards, alive, broken, ~broken, returns,
                        {"states": trajectory, "sensors": readings, "success": success, "lift": self.lift(sensors)})

    def held(self, states: np.ndarray, sensors: np.ndarray) -> np.ndarray:
        """Rows ``(N,)`` that grip the object ``LIFT_SUCCESS`` or more above its rest height."""
        return self.gripped(states, sensors) & (self.lift(sensors) >= LIFT_SUCCESS)

    def run(self, policy: Callable, n_episodes: int, rng: np.random.Generator | None = None) -> Episodes:
        """Step task: ``n_episodes`` episodes of ``policy`` (``rng`` is unused: the start is fixed)."""
        check_int("n_episodes", n_episodes, 1)
        return self.simulate(policy, n_episodes)

    def _greedy_returns(self, thetas: np.ndarray) -> np.ndarray:
        policy, overflowed = self.controller.greedy(thetas)
        returns = self.simulate(policy, len(thetas), record=False)
        return np.where(overflowed, -np.inf, returns)

    def evaluate(self, thetas: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """Episodic task: returns ``(N,)`` of one deterministic episode per row of ``thetas (N, dim)``
        (``rng`` unused: the task is deterministic). Finite, or -inf for a row whose controller output
        overflowed to NaN; never NaN."""
        thetas = as_batch("thetas", thetas, (self.dim,), allow_single=False)
        return self._greedy_returns(thetas)

    def evaluate_seeded(self, thetas: np.ndarray, seeds) -> np.ndarray:
        """Returns ``(N,)``; the seeds (one per row) are checked and ignored (deterministic task)."""
        thetas = as_batch("thetas", thetas, (self.dim,), allow_single=False)
        check_seeds(seeds, len(thetas))
        return self._greedy_returns(thetas)

    def baselines(self) -> dict:
        """Hand-made policies the final-policy test scores beside the learners': ``theta = 0``, the
        holding the start pose (the learners' start)."""
        return {"holding the start pose (theta = 0)": np.zeros(self.dim)}

    def successes(self, thetas) -> np.ndarray:
        """``(N,)``: 1.0 where the deterministic controller of the row of ``thetas (N, dim)`` holds the
        object lifted at the episode's end (the one test episode), else 0.0."""
        thetas = as_batch("thetas", thetas, (self.dim,))
        policy, overflowed = self.controller.greedy(thetas)
        episodes = self.simulate(policy, len(thetas))
        return np.where(overflowed, False, episodes.info["success"]).astype(float)

    # ---- pictures ----------------------------------------------------------------------------
    def episode_states(self, theta) -> np.ndarray:
        """States ``(101, nstate)`` of one deterministic episode of ``theta (dim,)``."""
        theta = as_batch("theta", theta, (self.dim,))
        return self.simulate(self.controller.greedy(theta)[0], 1).info["states"][0]

    def frames(self, theta, *, width: int = 640, height: int = 480, fps: float = 30):
        """Video frames (uint8 ``(height, width, 3)``) of one episode, in real time (camera "side")."""
        states = self.episode_states(theta)
        return state_frames(self.sim.model_path, states, SUBSTEPS * self.sim.timestep, width=width, height=height,
                            fps=fps, camera="side")

    def trace(self, theta):
        """``(time (101,) s, object height above the table (101,) m: its centre above its rest height, ylabel,
        note)`` of one deterministic episode (for trace figures)."""
        theta = as_batch("theta", theta, (self.dim,))
        policy, _ = self.controller.greedy(theta)
        episodes = self.simulate(policy, 1)
        time = np.arange(N_CONTROL + 1) * SUBSTEPS * self.sim.timestep
        height = self.lift(episodes.info["sensors"][0])
        note = f"{'lifted' if episodes.info['success'][0] else 'not lifted'}: final height {height[-1]:.3f} m"
        return time, height, "object height above the table (m)", note
