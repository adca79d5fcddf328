"""The homework's 2-DoF planar ball throw ([HW]; course env ``Pend2dBallThrowDMP``).

Each joint is a decoupled double integrator driven by a PD controller that tracks one DMP
per joint. Up to the release step the ball sits in the hand; afterwards it flies
ballistically (explicit Euler). The return penalises torques and the ball's distance to
the target at the final step.

Because the DMP is affine in its weights and the PD-controlled double integrator is
linear, every joint trajectory is an affine function of theta. ``evaluate`` uses this:
the joint response to each unit weight is simulated once at construction (with the same
time-stepping code as ``rollout``), and a batch is then a few small matrix products plus
the closed-form flight of the ball, with no Python loop over samples or time steps.

Keys such as [HW] refer to docs/references.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from policysearch._validation import as_batch, check_positive, finite_or_minus_inf
from policysearch.primitives.dmp import DMP


BALL_COLOUR, TARGET_COLOUR = "#ff7f0e", "#d62728"  # the video's (frames) colours: matplotlib C1 and C3


@dataclass(frozen=True)
class ThrowTrajectory:
    """One or more simulated throws. Arrays have a leading batch axis ``N`` and time ``T``.

    ``desired`` and ``actual`` are joint states ``(N, T, 4)`` ordered ``[q1, q1d, q2, q2d]``
    (rad, rad/s); ``torque`` is ``(N, T, 2)``; ``ball`` and ``ball_velocity`` are
    ``(N, T, 2)`` in m and m/s; ``hand`` is the end-effector position ``(N, T, 2)``.
    """

    desired: np.ndarray
    actual: np.ndarray
    torque: np.ndarray
    hand: np.ndarray
    ball: np.ndarray
    ball_velocity: np.ndarray
    returns: np.ndarray  # (N,)


class BallThrow:
    """Episodic task: ``evaluate(thetas (N, 10)) -> returns (N,)``; bigger is better.

    theta holds the DMP weights, joint-major: the ``n_basis`` weights of joint 1 then
    those of joint 2. All defaults are the published course environment's.
    """

    def __init__(
        self,
        goal: tuple[float, float] = (2.0, 1.0),  # [HW] target position (m)
        release_step: int = 50,  # [HW] t_rel: ball follows the hand while step index <= 50
        kp: float = 1400.0,  # [HW] PD proportional gain
        kd: float | None = None,  # [HW] 2 sqrt(kp): critically damped
        n_basis: int = 5,  # [HW]
        n_steps: int = 100,  # [HW] 1 s at dt = 0.01
        dt: float = 0.01,  # [HW] s
        link_lengths: tuple[float, float] = (1.0, 1.0),  # [HW] m
        masses: tuple[float, float] = (1.0, 1.0),  # [HW] "unit masses" of the joint integrators
        gravity: float = 10.0,  # [HW] m/s^2 on the ball
        initial_position: tuple[float, float] = (-np.pi, 0.0),  # [HW] arm pointing down
        torque_cost: float = 1e-4,  # [HW]
        distance_cost: float = 1e4,  # [HW]
        dmp_formulation: str = "homework",
    ) -> None:
        self.goal = _pair("goal", goal)
        self.kp = check_positive("kp", kp)
        self.kd = 2.0 * np.sqrt(self.kp) if kd is None else check_positive("kd", kd)
        self.dt = check_positive("dt", dt)
        self.link_lengths = _pair("link_lengths", link_lengths, positive=True)
        self.masses = _pair("masses", masses, positive=True)
        self.gravity = float(gravity)
        self.initial_position = _pair("initial_position", initial_position)
        self.torque_cost = float(torque_cost)
        self.distance_cost = float(distance_cost)
        if not isinstance(n_steps, (int, np.integer)) or n_steps < 3:
            raise ValueError(f"n_steps must be an integer >= 3, got {n_steps!r}")
        if not isinstance(release_step, (int, np.integer)) or not 0 <= release_step <= n_steps - 2:
            raise ValueError(f"release_step must be an integer in [0, {n_steps - 2}] (n_steps - 2), got {release_step!r}")
        self.release_step = int(release_step)
        self.n_steps = int(n_steps)
        self.dmp = DMP(n_dof=2, n_basis=n_basis, n_steps=n_steps, dt=self.dt, formulation=dmp_formulation)
        self.dim = 2 * self.dmp.n_basis
        self._build_affine_response()

    def __repr__(self) -> str:
        return f"BallThrow(goal={tuple(self.goal)}, release_step={self.release_step}, kp={self.kp}, dim={self.dim})"

    # ---- physics, time-stepped (the reference equations) -------------------------------
    def _simulate_joints(self, thetas: np.ndarray):
        """Desired joint state, actual joint state ``(N, T, 4)`` and torques ``(N, T, 2)``."""
        n, steps = thetas.shape[0], self.n_steps
        weights = thetas.reshape(n, 2, self.dmp.n_basis)
        des = self.dmp.integrate(weights, start=self.initial_position, goal=self.initial_position)
        q, qd, u = np.empty((n, steps, 2)), np.empty((n, steps, 2)), np.zeros((n, steps, 2))
        q[:, 0], qd[:, 0] = self.initial_position, 0.0
        for t in range(steps - 1):  # the last stored control stays zero, as in the course code
            u[:, t] = self.kp * (des.position[:, t] - q[:, t]) + self.kd * (des.velocity[:, t] - qd[:, t])
            qd[:, t + 1] = qd[:, t] + u[:, t] / self.masses * self.dt
            q[:, t + 1] = q[:, t] + qd[:, t + 1] * self.dt
        return _interleave(des.position, des.velocity), _interleave(q, qd), u

    def forward_kinematics(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Hand position and velocity ``(..., 2)`` for joint angles and rates ``(..., 2)``.

        A link at absolute angle a points along ``(sin a, cos a)``; velocity is ``J(q) qd``.
        """
        l1, l2 = self.link_lengths
        a1, a2 = q[..., 0], q[..., 0] + q[..., 1]
        w1, w2 = qd[..., 0], qd[..., 0] + qd[..., 1]
        pos = np.stack([l1 * np.sin(a1) + l2 * np.sin(a2), l1 * np.cos(a1) + l2 * np.cos(a2)], axis=-1)
        vel = np.stack(
            [l1 * np.cos(a1) * w1 + l2 * np.cos(a2) * w2, -l1 * np.sin(a1) * w1 - l2 * np.sin(a2) * w2], axis=-1
        )
        return pos, vel

    def _ball_in_flight(self, release_pos: np.ndarray, release_vel: np.ndarray, k: np.ndarray) -> np.ndarray:
        """Ball position k Euler steps after release, ``(N, len(k), 2)``, in closed form.

        Explicit Euler ``b <- b + v dt; v <- v - g dt`` summed: after k steps
        ``b = b_r + k dt v_r - g dt^2 k (k - 1) / 2`` on the vertical axis.
        """
        k = np.asarray(k, dtype=float)[None, :, None]
        drop = np.array([0.0, self.gravity * self.dt**2])
        return release_pos[:, None] + k * self.dt * release_vel[:, None] - 0.5 * k * (k - 1) * drop

    def _return(self, torque_sq: np.ndarray, ball_final: np.ndarray) -> np.ndarray:
        miss_sq = np.sum((ball_final - self.goal) ** 2, axis=-1)
        # huge thetas overflow the costs (the quadratic form gives inf - inf = NaN): that is -inf
        return finite_or_minus_inf(-self.torque_cost * torque_sq - self.distance_cost * miss_sq)

    # ---- public API --------------------------------------------------------------------
    def rollout(self, thetas: np.ndarray) -> ThrowTrajectory:
        """Full trajectories for ``thetas`` ``(N, dim)`` or a single ``(dim,)`` (batch of 1).

        ``returns`` are finite or -inf (where the costs overflow); never NaN."""
        thetas = as_batch("theta", thetas, (self.dim,))
        desired, actual, torque = self._simulate_joints(thetas)
        hand, hand_vel = self.forward_kinematics(actual[..., 0::2], actual[..., 1::2])
        # Step i computes state i + 1: while i <= release_step the ball is the hand.
        carried = self.release_step + 2
        k = np.arange(1, self.n_steps - carried + 1)
        ball = hand.copy()
        ball_vel = hand_vel.copy()
        ball[:, carried:] = self._ball_in_flight(hand[:, carried - 1], hand_vel[:, carried - 1], k)
        ball_vel[:, carried:] = hand_vel[:, carried - 1, None] - k[None, :, None] * np.array([0.0, self.gravity * self.dt])
        returns = self._return(np.sum(torque**2, axis=(1, 2)), ball[:, -1])
        return ThrowTrajectory(desired, actual, torque, hand, ball, ball_vel, returns)

    deterministic = True  # no simulation randomness: backends need no per-sample seeds

    def evaluate(self, thetas: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """Returns ``(N,)`` for ``thetas`` ``(N, dim)``; deterministic, so ``rng`` is unused.
        Row-independent: each return is bit-identical whatever batch it is evaluated in.
        Returns are finite or -inf (huge thetas overflow the costs); never NaN."""
        thetas = as_batch("thetas", thetas, (self.dim,), allow_single=False)
        with np.errstate(over="ignore", invalid="ignore"):
            # u = u0 + theta G is affine, so sum ||u||^2 is a quadratic form in theta. einsum, not
            # BLAS: gemm's blocking changes with N, and each row's return must not depend on its
            # batch (backends split batches into chunks and promise bit-identical returns).
            torque_sq = (
                np.sum(np.einsum("ni,ij->nj", thetas, self._torque_gram) * thetas, axis=1)
                + np.einsum("ni,i->n", thetas, self._torque_cross)
                + self._torque_const
            )
            state = self._release_offset + np.einsum("ni,ij->nj", thetas, self._release_gain)  # (N, 4) at release + 1
            pos, vel = self.forward_kinematics(state[:, 0::2], state[:, 1::2])
            flight_steps = self.n_steps - (self.release_step + 2)
            ball_final = self._ball_in_flight(pos, vel, [flight_steps])[:, 0]
            return self._return(torque_sq, ball_final)

    def draw_solution(self, ax, theta, title: str = "learned throw") -> None:
        """Draw the throw of ``theta (dim,)`` on matplotlib axes ``ax``: arm poses every 10 steps,
        hand and ball paths, release point and target (the run report's learned-solution panel)."""
        traj = self.rollout(theta)
        q = traj.actual[0][:, 0::2]
        elbow = np.stack([np.sin(q[:, 0]), np.cos(q[:, 0])], axis=-1) * self.link_lengths[0]
        for t in range(0, self.release_step + 2, 10):
            ax.plot([0, elbow[t, 0], traj.hand[0, t, 0]], [0, elbow[t, 1], traj.hand[0, t, 1]], color="0.6", lw=1,
                    label="arm every 10 steps" if t == 0 else None)
        ax.plot(traj.hand[0, :, 0], traj.hand[0, :, 1], color="C0", lw=1, label="hand")
        ax.plot(traj.ball[0, :, 0], traj.ball[0, :, 1], "--", color="C1", lw=1.5, label="ball")
        ax.plot(*traj.ball[0, self.release_step + 1], "o", color="C1", ms=4, label="release")
        ax.plot(*self.goal, "*", color="C3", ms=12, label="target")
        ax.set_aspect("equal")
        ax.set_title(f"{title}, return {traj.returns[0]:.3g}", fontsize=9)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.02, 0.5), frameon=False)  # beside, not on, the arm

    def frames(self, theta, *, width: int = 640, height: int = 480, fps: float = 30):
        """Video frames of the throw of ``theta (dim,)``: ``(height, width, 3)`` uint8 RGB arrays,
        one every ``1/fps`` s of simulated time from 0 to the last step, ``(n_steps - 1) dt`` s
        (each shows the nearest simulation step). Drawn at equal scale in metres: the arm (base,
        elbow, hand), the ball (in the hand up to release, then in flight) and the target."""
        from policysearch.tasks import drawing

        traj = self.rollout(theta)
        hand, ball, q1 = traj.hand[0], traj.ball[0], traj.actual[0, :, 0]
        elbow = self.link_lengths[0] * np.stack([np.sin(q1), np.cos(q1)], axis=-1)
        reach = float(self.link_lengths.sum())
        far = 4 * max(reach, float(np.abs(self.goal).max()))  # a wild throw leaves the view, not shrinks the arm
        fig, ax = drawing.canvas(width, height, np.vstack([[[-reach, -reach], [reach, reach]], self.goal[None],
                                                           np.clip(ball, -far, far)]))
        u = drawing.scale(height)
        ax.plot(*self.goal, "*", color=TARGET_COLOUR, ms=22 * u)
        (arm,) = ax.plot([], [], "-o", color="0.25", lw=5 * u, ms=8 * u, solid_capstyle="round")
        (ball_dot,) = ax.plot([], [], "o", color=BALL_COLOUR, ms=14 * u)
        clock = drawing.clock(ax, height)
        for t, i in drawing.frame_steps((self.n_steps - 1) * self.dt, self.dt, fps):
            arm.set_data([0.0, elbow[i, 0], hand[i, 0]], [0.0, elbow[i, 1], hand[i, 1]])
            ball_dot.set_data([ball[i, 0]], [ball[i, 1]])
            clock.set_text(f"t = {t:.2f} s" + ("" if i <= self.release_step + 1 else ", released"))
            yield drawing.rgb(fig)

    def _build_affine_response(self) -> None:
        basis = np.vstack([np.zeros(self.dim), np.eye(self.dim)])
        _, actual, torque = self._simulate_joints(basis)
        release = actual[:, self.release_step + 1]  # (1 + dim, 4)
        self._release_offset = release[0]
        self._release_gain = release[1:] - release[0]  # (dim, 4)
        offset = torque[0].ravel()  # (T * 2,); zero here, since the DMP starts at its goal
        gain = torque[1:].reshape(self.dim, -1) - offset  # (dim, T * 2)
        self._torque_gram = gain @ gain.T
        self._torque_cross = 2.0 * gain @ offset
        self._torque_const = offset @ offset


def _interleave(pos: np.ndarray, vel: np.ndarray) -> np.ndarray:
    """``(N, T, 2)`` positions and velocities -> ``(N, T, 4)`` ordered ``[q1, q1d, q2, q2d]``."""
    out = np.empty(pos.shape[:-1] + (4,))
    out[..., 0::2], out[..., 1::2] = pos, vel
    return out


def _pair(name: str, value, positive: bool = False) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (2,) or not np.all(np.isfinite(arr)) or (positive and np.any(arr <= 0)):
        kind = "positive finite numbers" if positive else "finite numbers"
        raise ValueError(f"{name} must be two {kind}, got {value!r}")
    return arr
