"""Ball bouncing on a racket held by a simulated 7-DoF arm ([TH] ch. 4), in MuJoCo.

The arm (``models/ball_bouncing_arm.xml``) starts at the thesis's joints
``Q0 = (0, 0, 0, pi/2, 0, 0, -pi/2)`` ([TH] eq. 4.3) with the racket face level, its centre at
``(0, -0.545, -0.9)``; the ball (r = 0.02 m, 2.7 g) is released at rest 0.2 m above it, at
``TARGET = (0, -0.545, -0.7)``, the point every apex should reach. The ball may be restricted to z
(the thesis's 1-D case), to y and z (2-D, x fixed) or be free (3-D).

Joint trajectories are tracked by MuJoCo ``position`` actuators (force ``kp (u - q) - kv q'``).
Playing ``u = q_des + (kv / kp) q'_des`` turns them into a PD controller on position *and*
velocity, ``kp (q_des - q) + kv (q'_des - q')``, so a desired trajectory becomes a precomputed
control sequence and a whole episode runs in C (``mujoco.rollout``).

This module holds the shared physics (``BallBouncingPhysics``) and the episode-based task
(``BallBouncing``: one rhythmic DMP per episode); ``ball_bouncing_steps`` holds the step-based
form (one discrete DMP per hit).
"""

from __future__ import annotations

import numpy as np

from policysearch._validation import as_batch, check_choice, check_positive
from policysearch.primitives.dmp import DMPTrajectory
from policysearch.primitives.rhythmic import RhythmicDMP, fit_rhythmic_weights
from policysearch.tasks.mujoco_core import Simulation, unstable, warn_unstable

JOINTS = ("shoulder_yaw", "shoulder_pitch", "upper_arm_roll", "elbow", "wrist_roll", "wrist_pitch", "flange_spin")
Q0 = np.array([0.0, 0.0, 0.0, np.pi / 2, 0.0, 0.0, -np.pi / 2])  # [TH] eq. 4.3
TARGET = np.array([0.0, -0.545, -0.7])  # [TH] §4.1: ball start and desired apex (m)
RACKET_CENTRE = TARGET - np.array([0.0, 0.0, 0.2])
EVALUATION_CHUNK = 64  # rows simulated at once by BallBouncing.evaluate (bounds memory)
BALL_MODES = {"z": "ball_bouncing_z.xml", "yz": "ball_bouncing_yz.xml", "free": "ball_bouncing.xml"}


class BallBouncingPhysics:
    """The MuJoCo model of arm, racket and ball, and what both task forms read off its states.

    States are ``Simulation`` full-physics vectors ``(..., nstate)``.
    """

    def __init__(self, ball: str = "z", threads: int = 1) -> None:
        check_choice("ball", ball, tuple(BALL_MODES))
        self.ball = ball
        self.sim = Simulation(BALL_MODES[ball], threads=threads)
        model = self.sim.model
        actuated = [int(model.actuator_trnid[i, 0]) for i in range(model.nu)]
        self.kp = model.actuator_gainprm[:, 0].copy()
        self.kv = -model.actuator_biasprm[:, 2].copy()  # position actuator bias: -kp q - kv q'
        self.joint_qpos = np.array([1 + model.jnt_qposadr[j] for j in actuated])
        self.joint_qvel = np.array([1 + model.nq + model.jnt_dofadr[j] for j in actuated])
        # ball position = body origin + slide offsets (a free joint's qpos is the position itself)
        axes = {"z": ("ball_z",), "yz": ("ball_y", "ball_z")}.get(ball)
        if axes is None:
            self.ball_qpos = np.arange(3) + self.sim.qpos_index("ball")
            self.ball_qvel = np.arange(3) + self.sim.qvel_index("ball")
            self.ball_axes, self.ball_origin = np.arange(3), np.zeros(3)
        else:
            self.ball_qpos = np.array([self.sim.qpos_index(a) for a in axes])
            self.ball_qvel = np.array([self.sim.qvel_index(a) for a in axes])
            self.ball_axes, self.ball_origin = np.array([1, 2])[-len(axes):], TARGET.copy()

    @property
    def model_path(self):
        """The MJCF file the task loads."""
        return self.sim.model_path

    @property
    def timestep(self) -> float:
        return self.sim.timestep

    def initial_state(self, ball_position=TARGET, ball_velocity=(0.0, 0.0, 0.0)) -> np.ndarray:
        """Arm at rest at ``Q0`` (servos holding it), ball at ``ball_position`` (m) with
        ``ball_velocity`` (m/s); components the ball cannot move along must match ``TARGET``/0."""
        model = self.sim.model
        qpos, qvel = model.qpos0.copy(), np.zeros(model.nv)
        qpos[self.joint_qpos - 1] = Q0
        position, velocity = np.asarray(ball_position, float), np.asarray(ball_velocity, float)
        fixed = np.setdiff1d(np.arange(3), self.ball_axes)
        if np.any(np.abs(position[fixed] - TARGET[fixed]) > 1e-12) or np.any(velocity[fixed] != 0):
            raise ValueError(f"ball={self.ball!r} moves only along {['xyz'[a] for a in self.ball_axes]}; "
                             f"the other coordinates must stay at {TARGET[fixed]} with velocity 0")
        qpos[self.ball_qpos - 1] = position[self.ball_axes] - self.ball_origin[self.ball_axes]
        qvel[self.ball_qvel - 1 - model.nq] = velocity[self.ball_axes]
        return self.sim.state(qpos, qvel, ctrl=Q0)

    def controls(self, trajectory: DMPTrajectory) -> np.ndarray:
        """Servo inputs ``(N, T, 7)`` that track a desired joint trajectory ``(N, T, 7)`` in
        position and velocity (see the module docstring)."""
        return trajectory.position + (self.kv / self.kp) * trajectory.velocity

    def ball_position(self, states: np.ndarray) -> np.ndarray:
        """World position of the ball ``(..., 3)`` in m."""
        out = np.broadcast_to(TARGET, states.shape[:-1] + (3,)).copy()
        out[..., self.ball_axes] = self.ball_origin[self.ball_axes] + states[..., self.ball_qpos]
        return out

    def ball_velocity(self, states: np.ndarray) -> np.ndarray:
        """World velocity of the ball ``(..., 3)`` in m/s."""
        out = np.zeros(states.shape[:-1] + (3,))
        out[..., self.ball_axes] = states[..., self.ball_qvel]
        return out

    def joints(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Joint positions and velocities ``(..., 7)`` (rad, rad/s)."""
        return states[..., self.joint_qpos], states[..., self.joint_qvel]


def driven_joints(joints) -> tuple[tuple[str, ...], np.ndarray]:
    """The joints a movement drives, validated, and their indices in ``JOINTS``."""
    unknown = [j for j in joints if j not in JOINTS]
    if unknown or not joints or len(set(joints)) != len(joints):
        raise ValueError(f"joints must be distinct names from {JOINTS}, got {joints!r}")
    return tuple(joints), np.array([JOINTS.index(j) for j in joints])


def height_trace(physics: BallBouncingPhysics, states: np.ndarray, apexes: np.ndarray):
    """``trace()`` of an episode's states ``(T, nstate)`` with its counted apex positions ``(n, 3)``."""
    height = physics.ball_position(states)[:, 2] - RACKET_CENTRE[2]
    fallen = np.flatnonzero(height < -0.2)  # a dropped ball falls on for ever (no floor): stop drawing it
    if fallen.size:
        height = height[: fallen[0] + 1]
    apex_heights = apexes[:, 2] - RACKET_CENTRE[2]
    note = (f"{len(apexes)} apexes at {apex_heights.mean():.3f} ± {apex_heights.std():.3f} m" if len(apexes)
            else "no apex")
    return np.arange(1, len(height) + 1) * physics.timestep, height, "ball height above the racket (m)", note


def apex_mask(heights: np.ndarray, vertical_velocity: np.ndarray, min_height: float) -> np.ndarray:
    """``(N, T)`` True at the step where the ball's ``v_z`` turns from + to - (an apex), counted
    only above ``min_height`` over the racket centre (a dying ball makes many micro-bounces)."""
    mask = np.zeros(heights.shape, dtype=bool)
    mask[:, 1:] = (vertical_velocity[:, :-1] > 0) & (vertical_velocity[:, 1:] <= 0) & (heights[:, 1:] > min_height)
    return mask


class BallBouncing:
    """Episode-based ball bouncing ([TH] §4.2): one rhythmic DMP drives the joints for a whole
    episode of ``n_steps`` physics steps (5000 = 10 s at 500 Hz).

    ``theta`` (``dim`` = ``len(joints) * n_basis + 2``) is the change from a designed movement
    that already bounces the ball (``nominal``), in units that make one exploration std fit all:
    per driven joint the ``n_basis`` rhythmic-DMP weights in rad (the forcing term's equilibrium
    shift: DMP weight = ``alpha beta w``), then the period in s, then the start offset in s (the
    arm holds ``Q0`` that long before the first period; rounded to whole steps, as [TH]'s integer
    offset). So ``theta = 0`` is the designed movement and ``nominal + theta`` the absolute one.

    Return ([TH] eq. 4.1-4.2, read as a penalty: as printed the distance is *added* and the
    scaling multiplies only ``q_i``): over the first ``max_apexes`` apexes ``p_i`` of the ball,
    ``R = sum_i (apex_reward - discount^i ||distance_weights * (p_i - TARGET)||_1)``. With
    ``apex_reward = 0.2`` and 25 apexes (a 0.4 s period fits 25 in 10 s) the best return is 5,
    as in [TH]; the thesis gives no ``k_i``: ``distance_weights = 2 /m`` makes an apex 10 cm off
    worth nothing. An episode whose simulation becomes unstable returns ``failure_return``.

    ``report`` chooses what a run records besides the return it learns from (``evaluate`` then
    returns ``(N, 2)``): ``"undiscounted"``, the return with ``discount = 1`` ([TH] §4.2 evaluates
    its discount sweep so), or ``"hits"``, the number of apexes counted (the thesis's measure
    when it compares its two approaches); ``"return"`` (default) records the return itself.
    """

    deterministic = True  # MuJoCo is deterministic and rows never interact

    def __init__(self, ball: str = "z", joints: tuple[str, ...] = JOINTS, n_basis: int = 5, n_steps: int = 5000,
                 apex_reward: float = 0.2, max_apexes: int = 25, distance_weights: tuple[float, float, float] = (2.0, 2.0, 2.0),
                 discount: float = 1.0, min_apex_height: float = 0.05, failure_return: float = 0.0,
                 designed_amplitude: float = 0.02, designed_period: float = 0.4, designed_phase: float = 3.93,
                 report: str = "return", threads: int = 1) -> None:
        self.physics = BallBouncingPhysics(ball, threads)
        self.report = check_choice("report", report, ("return", "undiscounted", "hits"))
        self.joints, self.joint_index = driven_joints(joints)
        if isinstance(n_steps, bool) or not isinstance(n_steps, int) or n_steps < 2:
            raise ValueError(f"n_steps must be an integer >= 2 (physics steps per episode), got {n_steps!r}")
        self.n_steps = n_steps
        self.dmp = RhythmicDMP(n_dof=len(self.joints), n_basis=n_basis, n_steps=n_steps, dt=self.physics.timestep)
        self.apex_reward, self.failure_return = float(apex_reward), float(failure_return)
        if isinstance(max_apexes, bool) or not isinstance(max_apexes, int) or max_apexes < 1:
            raise ValueError(f"max_apexes must be a positive integer, got {max_apexes!r}")
        self.max_apexes = max_apexes
        self.distance_weights = np.asarray(distance_weights, dtype=float)
        if self.distance_weights.shape != (3,) or np.any(self.distance_weights < 0):
            raise ValueError(f"distance_weights must be 3 numbers >= 0 (per m, for x, y, z), got {distance_weights!r}")
        if not 0 < discount <= 1:
            raise ValueError(f"discount must be in (0, 1], got {discount!r}")
        self.discount = float(discount)
        self.min_apex_height = check_positive("min_apex_height", min_apex_height)
        self.nominal = self._designed_parameters(designed_amplitude, check_positive("designed_period", designed_period),
                                                 designed_phase)
        self.dim = self.nominal.size
        self._initial_state = self.physics.initial_state()

    def __repr__(self) -> str:
        return f"BallBouncing(ball={self.physics.ball!r}, joints={len(self.joints)}, n_basis={self.dmp.n_basis})"

    @property
    def model_path(self):
        return self.physics.model_path

    @property
    def steps_per_episode(self) -> int:
        """Physics steps of one sample."""
        return self.n_steps

    def _designed_parameters(self, amplitude: float, period: float, phase: float) -> np.ndarray:
        """The hand-designed movement as absolute parameters: the elbow swings
        ``amplitude sin(2 pi t / period + phase)`` about ``Q0`` and the wrist pitch follows it, so
        the face stays level while the racket moves up and down (imitated by ridge regression)."""
        omega = 2 * np.pi / period
        t = np.arange(self.n_steps) * self.physics.timestep
        shape = (self.n_steps, len(self.joints))
        position, velocity, acceleration = np.zeros(shape), np.zeros(shape), np.zeros(shape)
        for j, name in enumerate(self.joints):
            if name in ("elbow", "wrist_pitch"):
                position[:, j] = amplitude * np.sin(omega * t)
                velocity[:, j] = amplitude * omega * np.cos(omega * t)
                acceleration[:, j] = -amplitude * omega**2 * np.sin(omega * t)
        weights = fit_rhythmic_weights(self.dmp, position, velocity, acceleration, np.zeros(len(self.joints)),
                                       tau=period / (2 * np.pi), regularization=1e-8)
        offset = ((-phase) % (2 * np.pi)) / omega  # sin(omega (t - offset)) = sin(omega t + phase)
        return np.concatenate([weights.ravel() / (self.dmp.alpha * self.dmp.beta), [period, offset]])

    def desired(self, thetas) -> DMPTrajectory:
        """Desired joint trajectories ``(N, n_steps, 7)`` of ``thetas (N, dim)`` (undriven joints hold ``Q0``)."""
        absolute = self.nominal + as_batch("thetas", thetas, (self.dim,))
        n, dof, k = absolute.shape[0], len(self.joints), self.dmp.n_basis
        weights = absolute[:, : dof * k].reshape(n, dof, k) * (self.dmp.alpha * self.dmp.beta)
        period = np.maximum(absolute[:, -2], 4 * self.physics.timestep)  # a period of a few steps at least
        offset = np.clip(np.rint(absolute[:, -1] / self.physics.timestep), 0, self.n_steps - 1).astype(int)
        rhythm = self.dmp.integrate(weights, np.zeros(dof), tau=period / (2 * np.pi))
        # the arm waits `offset` steps at Q0, then starts the oscillation
        source = np.arange(self.n_steps)[None, :] - offset[:, None]  # (N, T)
        waiting = source < 0
        gather = np.maximum(source, 0)[..., None]
        position = np.broadcast_to(Q0, (n, self.n_steps, 7)).copy()
        velocity = np.zeros((n, self.n_steps, 7))
        position[..., self.joint_index] += np.where(waiting[..., None], 0.0, np.take_along_axis(rhythm.position, gather, 1))
        velocity[..., self.joint_index] = np.where(waiting[..., None], 0.0, np.take_along_axis(rhythm.velocity, gather, 1))
        return DMPTrajectory(position, velocity, np.zeros_like(velocity))

    def simulate(self, thetas) -> np.ndarray:
        """States after every step ``(N, n_steps, nstate)`` of ``thetas (N, dim)``."""
        controls = self.physics.controls(self.desired(thetas))
        return self.physics.sim.rollout(np.tile(self._initial_state, (controls.shape[0], 1)), controls)

    def counted_apexes(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(position (N, T, 3), counted (N, T) bool, index (N, T))``: the ball's position, the
        steps of its first ``max_apexes`` apexes, and at each step how many apexes came so far."""
        position = self.physics.ball_position(states)
        mask = apex_mask(position[..., 2] - RACKET_CENTRE[2], self.physics.ball_velocity(states)[..., 2],
                         self.min_apex_height)
        index = np.cumsum(mask, axis=1)
        return position, mask & (index <= self.max_apexes), index

    def apexes(self, states: np.ndarray) -> list[np.ndarray]:
        """Per episode, the ball positions ``(n_i, 3)`` at its first ``max_apexes`` apexes."""
        position, counted, _ = self.counted_apexes(states)
        return [position[i, counted[i]] for i in range(states.shape[0])]

    def returns_of(self, states: np.ndarray) -> np.ndarray:
        """The return ``(N,)`` of simulated episodes (see the class docstring); ``(N, 2)``
        (return, reported measure) unless ``report == "return"``."""
        failed = unstable(states)
        warn_unstable(int(failed.sum()), "ball-bouncing")
        position, counted, index = self.counted_apexes(states)
        distance = np.abs(position - TARGET) @ self.distance_weights

        def discounted(discount: float) -> np.ndarray:
            with np.errstate(invalid="ignore"):  # rows of failed episodes may hold NaN; replaced below
                per_apex = self.apex_reward - discount ** index * distance
            returns = np.where(counted, per_apex, 0.0).sum(axis=1)
            returns[failed] = self.failure_return
            return returns

        returns = discounted(self.discount)
        if self.report == "return":
            return returns
        reported = discounted(1.0) if self.report == "undiscounted" else np.where(failed, 0, counted.sum(axis=1))
        return np.stack([returns, reported.astype(float)], axis=1)

    def evaluate(self, thetas, rng=None) -> np.ndarray:
        """``thetas (N, dim)`` (finite) -> returns ``(N,)``; the ball bounces in C, batched over N.

        Rows are simulated ``EVALUATION_CHUNK`` at a time: a row's states take ~1.6 MB, and a run
        evaluates many repetitions' samples in one batch."""
        thetas = as_batch("thetas", thetas, (self.dim,), allow_single=False)
        parts = [self.returns_of(self.simulate(thetas[lo:lo + EVALUATION_CHUNK]))
                 for lo in range(0, thetas.shape[0], EVALUATION_CHUNK)]
        return np.concatenate(parts) if parts else np.zeros((0,) if self.report == "return" else (0, 2))

    def trace(self, theta) -> tuple[np.ndarray, np.ndarray, str, str]:
        """``(time (T,) s, ball height over the racket centre (T,) m, axis label, note)`` of one
        episode; the note gives the apexes counted and their height, mean ± std."""
        states = self.simulate(as_batch("theta", theta, (self.dim,)))
        return height_trace(self.physics, states[0], self.apexes(states)[0])

    def frames(self, theta, *, width: int = 640, height: int = 480, fps: int = 30, camera: str = "side"):
        """RGB frames ``(height, width, 3)`` uint8 of one episode, one per ``1/fps`` s."""
        from policysearch.tasks.mujoco_core import state_frames

        states = self.simulate(as_batch("theta", theta, (self.dim,)))[0]
        yield from state_frames(self.model_path, states, self.physics.timestep, width=width, height=height, fps=fps,
                                camera=camera)
