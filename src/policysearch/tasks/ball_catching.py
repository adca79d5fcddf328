"""Ball catching with a 3-DoF arm and a four-finger hand ([RS10] §4.1.4), rebuilt in MuJoCo
(``models/ball_catching.xml``).

A ball is released ``RELEASE_HEIGHT`` = 0.4 m above the palm of an arm held palm-up, with
``U(-0.05, 0.05)`` m noise in x and y. A controller acts at 50 Hz (10 physics steps of 2 ms) for
2 s (100 control steps): three arm torques and one grip command.

* **Action** ``a (4,)``: the arm's motor controls ``clip(a[:3], -1, 1)`` (gears 20, 10, 5 N m:
  shoulder, elbow, wrist) and the grip ``clip(a[3], 0, 1)``, the fraction of the closed finger
  angle (1.5 rad) every finger joint's servo targets; ``a[3] <= 0`` keeps the hand open. The arm's
  passive springs and gravity compensation hold the catch posture ``Q0`` at zero torque (the
  model's comment), so zero outputs let the ball drop onto an open, level palm.
* **Observation** ``o (15,)``: arm angles minus ``Q0`` (rad, 3), the grip joint's angle (rad, 1),
  those four velocities / 5 rad/s, the ball's position relative to the palm centre / 0.2 m (3),
  the ball's velocity / 3 m/s (3), and a constant 1, the bias input: the linear controller
  ``a = W o`` then has offsets, and SDE's exploration function ``Theta_hat o`` too ([RS10] eq. 24).
* **Reward** per control step ([RS10] §4.1.4): ``-3`` from the step the ball touches the floor
  on (the episode ends there as a failure: ``terminated``; the paper's system cannot recover),
  else ``-min(||ball - palm||, 3)``, the distance in metres (the paper gives no units; we keep
  its numbers, so the cap never binds and the floor costs 3 m-equivalents per step). The
  return is the paper's mean ``R = (1/100) sum_t r_t``: ``Episodes.rewards`` hold ``r_t / 100``
  (the failure step holds the rest of the episode's -3s), so that returns sum them. Never closing
  the hand scores about -1.2, a held catch about -0.09 (the ball rests 0.06 m from the palm
  centre; the fall itself is penalised): the paper's "close to -1" best is in its units.
* **Catch**: the ball did not touch the floor and ends within ``HOLD_RADIUS`` of the palm centre.

``BallCatching`` is a step task (``run``: episodes of any policy, as ``Episodes``) and an episodic
task (``evaluate``: one episode of the deterministic controller per parameter vector), as the
cart-pole is; ``catches`` replays parameter vectors on ``CATCH_TEST_RELEASES``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from policysearch._validation import as_batch, check_choice, check_int
from policysearch.policies.controllers import LinearController, MLPController
from policysearch.tasks.base import Episodes, check_seeds
from policysearch.tasks.mujoco_core import Simulation, state_frames, unstable, warn_unstable

MODEL = "ball_catching.xml"
Q0 = np.array([0.785, -1.571, 0.785])  # rad: shoulder, elbow, wrist at the catch posture (palm up)
SHOULDER = np.array([0.0, 1.0])  # m: (x, z) of the shoulder hinge
LINKS = np.array([0.3, 0.3, 0.1])  # m: upper arm, forearm, wrist to palm centre (the model's geometry)
CLOSED_GRIP = 1.5  # rad: every finger joint's target at a[3] = 1 (the model's grip ctrlrange)
BALL_RADIUS = 0.05  # m
RELEASE_HEIGHT = 0.4  # m above the palm centre at Q0
RELEASE_NOISE = 0.05  # m: x and y offsets ~ U(-0.05, 0.05)
SUBSTEPS = 10  # physics steps per control step: 50 Hz
N_CONTROL = 100  # control steps: 2 s
DISTANCE_CAP = 3.0  # [RS10]: -min(distance, 3)
FLOOR_REWARD = -3.0  # [RS10]: per step once the ball has hit the ground
FLOOR_CONTACT_HEIGHT = BALL_RADIUS + 0.005  # m: ball centre this low touches the floor (z = 0)
HOLD_RADIUS = 0.1  # m: a caught ball ends this close to the palm centre (it rests at 0.06)
JOINT_VELOCITY_SCALE, POSITION_SCALE, BALL_VELOCITY_SCALE = 5.0, 0.2, 3.0  # rad/s, m, m/s
OBSERVATION_DIM = 15  # 14 measurements and the constant bias input
ACTION_DIM = 4
# the catch test: a 3 x 3 grid over the release noise's square
CATCH_TEST_RELEASES = np.array([(x, y) for x in (-0.04, 0.0, 0.04) for y in (-0.04, 0.0, 0.04)])

_ARM = ("shoulder", "elbow", "wrist")


def palm_position(arm_angles: np.ndarray) -> np.ndarray:
    """Palm centre ``(..., 3)`` in m (world x, y, z) of arm angles ``(..., 3)`` in rad: the planar
    chain's forward kinematics (links along ``(cos phi, 0, sin phi)``, ``phi`` the summed angles)."""
    phi = np.cumsum(arm_angles, axis=-1)
    x = SHOULDER[0] + (LINKS * np.cos(phi)).sum(-1)
    z = SHOULDER[1] + (LINKS * np.sin(phi)).sum(-1)
    return np.stack([x, np.zeros_like(x), z], axis=-1)


class BallCatching:
    """Step task and episodic task (module docstring).

    Args:
        controller: ``"linear"`` (``LinearController(15, 4)``, 60 parameters; the observation's
            constant input is its bias) or ``"mlp"`` (``MLPController(15, hidden, 4)``: one tanh
            hidden layer; the paper gives no architecture).
        hidden: hidden units of the ``"mlp"`` controller.
        release_noise: half-width of the uniform x/y release offsets, m.
        threads: MuJoCo threads per batch (numbers do not depend on it).
    """

    observation_dim = OBSERVATION_DIM
    action_dim = ACTION_DIM

    def __init__(self, controller: str = "linear", hidden: int = 8, release_noise: float = RELEASE_NOISE,
                 threads: int = 1) -> None:
        self.controller_name = check_choice("controller", controller, ("linear", "mlp"))
        check_int("hidden", hidden, 1)
        self.hidden = int(hidden)
        if isinstance(release_noise, bool) or not isinstance(release_noise, (int, float)) or not 0 <= release_noise <= 0.2:
            raise ValueError(f"release_noise must be a number of metres in [0, 0.2], got {release_noise!r}")
        self.release_noise = float(release_noise)
        self.sim = Simulation(MODEL, threads=threads, chunk=64)
        self.controller = (LinearController(OBSERVATION_DIM, ACTION_DIM, bias=False) if controller == "linear"
                           else MLPController(OBSERVATION_DIM, self.hidden, ACTION_DIM, bias=True))
        self.dim = int(self.controller.n_params)
        self._arm_q = np.array([self.sim.qpos_index(j) for j in _ARM])
        self._arm_v = np.array([self.sim.qvel_index(j) for j in _ARM])
        self._grip_q, self._grip_v = self.sim.qpos_index("finger1_base"), self.sim.qvel_index("finger1_base")
        self._ball_q, self._ball_v = self.sim.qpos_index("ball"), self.sim.qvel_index("ball")
        self._rest = self.sim.state(qpos=self._qpos(np.zeros(2)))

    def __repr__(self) -> str:
        return (f"BallCatching(controller={self.controller_name!r}, hidden={self.hidden}, "
                f"release_noise={self.release_noise})")

    def _qpos(self, offset: np.ndarray) -> np.ndarray:
        qpos = self.sim.model.qpos0.copy()
        qpos[:3] = Q0
        ball = self._ball_q - 1
        qpos[ball : ball + 3] = palm_position(Q0) + [offset[0], offset[1], RELEASE_HEIGHT]
        qpos[ball + 3 : ball + 7] = (1.0, 0.0, 0.0, 0.0)
        return qpos

    def initial_states(self, offsets: np.ndarray) -> np.ndarray:
        """Full-physics states ``(N, nstate)``: the arm at ``Q0`` at rest, the ball released at
        ``offsets (N, 2)`` (m, x and y) from the point ``RELEASE_HEIGHT`` above the palm."""
        offsets = as_batch("offsets", offsets, (2,), allow_single=False)
        states = np.repeat(self._rest[None], len(offsets), axis=0)
        states[:, self._ball_q : self._ball_q + 2] += offsets  # the rest state has offset 0
        return states

    def release_offsets(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``(n, 2)`` release offsets ``U(-release_noise, release_noise)`` in one draw."""
        return rng.uniform(-self.release_noise, self.release_noise, size=(n, 2))

    def observe(self, states: np.ndarray) -> np.ndarray:
        """Controller inputs ``(N, 15)`` of states ``(N, nstate)`` (module docstring)."""
        arm = states[:, self._arm_q]
        ball = states[:, self._ball_q : self._ball_q + 3]
        obs = np.empty((len(states), OBSERVATION_DIM))
        obs[:, 0:3] = arm - Q0
        obs[:, 3] = states[:, self._grip_q]
        obs[:, 4:7] = states[:, self._arm_v] / JOINT_VELOCITY_SCALE
        obs[:, 7] = states[:, self._grip_v] / JOINT_VELOCITY_SCALE
        obs[:, 8:11] = (ball - palm_position(arm)) / POSITION_SCALE
        obs[:, 11:14] = states[:, self._ball_v : self._ball_v + 3] / BALL_VELOCITY_SCALE
        obs[:, 14] = 1.0
        return obs

    def ball_distance(self, states: np.ndarray) -> np.ndarray:
        """``||ball - palm centre||`` in m, ``(N,)``."""
        ball = states[:, self._ball_q : self._ball_q + 3]
        return np.linalg.norm(ball - palm_position(states[:, self._arm_q]), axis=1)

    def on_floor(self, states: np.ndarray) -> np.ndarray:
        """Rows ``(N,)`` whose ball touches the floor."""
        return states[:, self._ball_q + 2] <= FLOOR_CONTACT_HEIGHT

    @staticmethod
    def controls(actions: np.ndarray) -> np.ndarray:
        """MuJoCo ``ctrl (N, 4)`` of controller outputs ``(N, 4)``: torques clipped to +-1, the
        grip fraction to [0, 1] of the closed angle."""
        with np.errstate(invalid="ignore"):
            ctrl = np.empty_like(actions)
            ctrl[:, :3] = np.clip(actions[:, :3], -1.0, 1.0)
            ctrl[:, 3] = CLOSED_GRIP * np.clip(actions[:, 3], 0.0, 1.0)
        return ctrl

    # ---- episodes ----------------------------------------------------------------------------
    def control_step(self, states: np.ndarray, actions: np.ndarray, t: int):
        """One 50 Hz control step (``SUBSTEPS`` physics steps) of states ``(N, nstate)`` under
        controller outputs ``(N, 4)``, at control step ``t`` (0-based).

        Returns ``(next states (N, nstate), reward (N,), ended (N,) bool, unstable (N,) bool)``: the
        [RS10] reward of the step (``-min(distance, 3)``, or for a floor contact ``-3`` times this and
        every later step); ``ended`` is a floor contact or an unstable simulation, whose row keeps
        its last finite state.
        """
        ctrl = np.repeat(self.controls(actions)[:, None], SUBSTEPS, axis=1)
        after = self.sim.rollout(states, ctrl)
        blown = unstable(after)
        next_states = np.where(blown[:, None], states, after[:, -1])
        ended = self.on_floor(next_states) | blown
        distance = np.minimum(self.ball_distance(next_states), DISTANCE_CAP)
        reward = np.where(ended, FLOOR_REWARD * (N_CONTROL - t), -distance)
        return next_states, reward, ended, blown

    def simulate(self, policy: Callable, offsets: np.ndarray, record: bool = True):
        """Closed-loop episodes from the releases ``offsets (N, 2)``: ``policy(obs (N, 15), t) ->
        (N, 4)`` once per control step, with every row (rows of ended episodes are ignored).

        Returns ``Episodes`` (``info``: ``"states" (N, 101, nstate)`` after each control step,
        the initial one first, and ``"caught" (N,)``), or with ``record=False`` the returns ``(N,)``.
        Non-finite actions of live episodes raise ``ValueError``; an unstable simulation ends its
        episode as a floor contact would (an ``InstabilityWarning`` counts them).
        """
        states = self.initial_states(offsets)
        n = len(states)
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
            obs = self.observe(states)
            act = np.asarray(policy(obs, t), dtype=float)
            if act.shape != (n, ACTION_DIM):
                raise ValueError(f"policy must return actions of shape ({n}, {ACTION_DIM}), got {act.shape} at step {t}")
            bad = live & ~np.isfinite(act).all(axis=1)
            if bad.any():
                raise ValueError(f"policy returned non-finite actions for {int(bad.sum())} live episodes at step {t}")
            if record:
                observations[live, t], actions[live, t], alive[live, t] = obs[live], act[live], True
            rows = np.flatnonzero(live)
            states[rows], reward, floor, blown = self.control_step(states[rows], act[rows], t)
            rewards[rows, t] = reward / N_CONTROL
            broken[rows] |= blown
            terminated[rows] |= floor
            live[rows] &= ~floor
            if record:
                trajectory[:, t + 1] = states
            if not live.any():
                if record:
                    trajectory[:, t + 2 :] = states[:, None]
                break
        warn_unstable(int(broken.sum()), "ball catching")
        returns = rewards.sum(axis=1)
        if not record:
            return returns
        caught = ~terminated & (self.ball_distance(states) <= HOLD_RADIUS)
        return Episodes(observations, actions, rewards, alive, terminated, ~terminated, returns,
                        {"states": trajectory, "caught": caught})

    def run(self, policy: Callable, n_episodes: int, rng: np.random.Generator, offsets=None) -> Episodes:
        """Step task: ``n_episodes`` episodes of ``policy`` released at ``offsets (N, 2)`` (default:
        drawn with ``release_offsets(rng, N)``)."""
        check_int("n_episodes", n_episodes, 1)
        if offsets is None:
            offsets = self.release_offsets(rng, n_episodes)
        offsets = as_batch("offsets", offsets, (2,), allow_single=False)
        if len(offsets) != n_episodes:
            raise ValueError(f"offsets must have shape ({n_episodes}, 2), got {offsets.shape}")
        return self.simulate(policy, offsets)

    def _greedy(self, thetas: np.ndarray) -> tuple[Callable, np.ndarray]:
        """The deterministic controller of each row as a policy, and the rows ``(N,)`` whose output
        overflowed to NaN (huge weights: ``inf - inf``), which it flags instead of acting on."""
        controller, overflowed = self.controller, np.zeros(len(thetas), dtype=bool)

        def policy(obs, t):
            with np.errstate(over="ignore", invalid="ignore"):
                out = controller(thetas, obs)
            overflowed[np.isnan(out).any(axis=1)] = True
            return np.nan_to_num(out, nan=0.0, posinf=1e6, neginf=-1e6)  # +-inf saturate like any big output

        return policy, overflowed

    def _greedy_returns(self, thetas: np.ndarray, offsets: np.ndarray) -> np.ndarray:
        """Returns ``(N,)`` of the deterministic controllers; -inf for a row whose output overflowed."""
        policy, overflowed = self._greedy(thetas)
        returns = self.simulate(policy, offsets, record=False)
        return np.where(overflowed, -np.inf, returns)

    def evaluate(self, thetas: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Episodic task: returns ``(N,)`` of one deterministic episode per row of ``thetas (N, dim)``,
        released at offsets drawn with ``release_offsets(rng, N)``. Finite, or -inf for a row whose
        controller output overflows to NaN (as the cart-pole's); never NaN."""
        thetas = as_batch("thetas", thetas, (self.dim,), allow_single=False)
        return self._greedy_returns(thetas, self.release_offsets(rng, len(thetas)))

    def evaluate_seeded(self, thetas: np.ndarray, seeds) -> np.ndarray:
        """Returns ``(N,)``; row ``i`` is released at ``release_offsets(default_rng(seeds[i]), 1)``."""
        thetas = as_batch("thetas", thetas, (self.dim,), allow_single=False)
        seeds = check_seeds(seeds, len(thetas))
        offsets = np.concatenate([self.release_offsets(np.random.default_rng(int(s)), 1) for s in seeds]) \
            if len(seeds) else np.zeros((0, 2))
        return self._greedy_returns(thetas, offsets)

    def catches(self, thetas) -> np.ndarray:
        """Fraction ``(N,)`` of the nine ``CATCH_TEST_RELEASES`` that the deterministic controller
        of each row of ``thetas (N, dim)`` catches and holds to the end."""
        thetas = as_batch("thetas", thetas, (self.dim,))
        k = len(CATCH_TEST_RELEASES)
        rows = np.repeat(thetas, k, axis=0)
        policy, overflowed = self._greedy(rows)
        episodes = self.simulate(policy, np.tile(CATCH_TEST_RELEASES, (len(thetas), 1)))
        return np.where(overflowed, False, episodes.info["caught"]).reshape(len(thetas), k).mean(axis=1)

    # ---- pictures ----------------------------------------------------------------------------
    def episode_states(self, theta, offset=(0.0, 0.0)) -> np.ndarray:
        """States ``(101, nstate)`` of one deterministic episode of ``theta (dim,)``."""
        theta = as_batch("theta", theta, (self.dim,))
        return self.simulate(self._greedy(theta)[0], np.asarray([offset], dtype=float)).info["states"][0]

    def frames(self, theta, *, width: int = 640, height: int = 480, fps: float = 30):
        """Video frames (uint8 ``(height, width, 3)``) of the central release, in real time."""
        states = self.episode_states(theta)
        return state_frames(self.sim.model_path, states, SUBSTEPS * self.sim.timestep, width=width, height=height,
                            fps=fps, camera="side")

    def trace(self, theta):
        """``(time (101,) s, distance (101,) m, ylabel, note)``: ball-to-palm distance over one
        episode from the central release (for trace figures)."""
        states = self.episode_states(theta)
        time = np.arange(len(states)) * SUBSTEPS * self.sim.timestep
        distance = self.ball_distance(states)
        held = bool(distance[-1] <= HOLD_RADIUS and not self.on_floor(states[-1:])[0])
        note = f"{'caught' if held else 'dropped'}: final distance {distance[-1]:.3f} m"
        return time, distance, "ball to palm distance (m)", note
