"""Ball bouncing sequenced hit by hit ([TH] §3.2, §4.3): one discrete DMP per racket hit.

One step of the episode starts at an apex of the ball (at the first step: its release at rest),
where the simulation pauses: the observation is the ball's position relative to ``TARGET`` (m)
and its velocity (m/s); the action is one hitting movement, a discrete DMP per joint from the
arm's current position and velocity to ``Q0``; the simulation then runs until the ball's next
apex, or for ``window`` s if there is none (the ball fell: the episode ends). An episode ends after
``max_hits`` hits. The physics (model, servo tracking, apex detection) is ``ball_bouncing``'s.

The action (``action_dim = len(joints) * n_basis + 1``) is the change from a designed hit that
already keeps the ball up: the DMP weights in rad (equilibrium shift, weight = ``alpha beta w``)
and the movement's duration in s. ``controller`` (a linear map of the observation, with bias) is
what step-based learners perturb; its zero parameters play the designed hit after every apex.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from policysearch._validation import as_batch, check_choice, check_int, check_positive
from policysearch.policies.controllers import LinearController
from policysearch.primitives.dmp import DMP, DMPTrajectory, fit_weights
from policysearch.tasks.ball_bouncing import (JOINTS, Q0, RACKET_CENTRE, TARGET, BallBouncingPhysics, apex_mask,
                                              driven_joints, height_trace)
from policysearch.tasks.base import Episodes, check_seeds
from policysearch.tasks.mujoco_core import unstable, warn_unstable

GRAVITY = 9.81  # m/s^2; [TH] eq. 4.5 prints 0.81


@dataclass(frozen=True)
class HitRewardWeights:
    """``r = -joints j - landing p - apex e + hit u`` per hit ([TH] eq. 4.3-4.8); the thesis gives
    no values: these make the best hit worth ``hit`` (max return ``25 hit``) and a ball 5 cm off
    cost 0.5."""

    joints: float = 1.0  # per rad of ||q_joints - Q0|| at the apex
    landing: float = 10.0  # per m of the predicted landing point's distance to the racket centre
    apex: float = 10.0  # per m of the apex's distance to TARGET
    hit: float = 10.0  # [TH]: 10 per hit while the ball is up (30 in its 2-D experiment)


class BallBouncingHits:
    """Step task (``run(policy, N, rng) -> Episodes``) and, with the deterministic controller's
    parameters as ``theta``, an episodic task (``evaluate``) for parameter-exploring optimizers.

    Per-hit reward, with the misprints of [TH] eq. 4.3-4.8 resolved (docs/tasks.md): at the apex
    ``q`` (velocity ``q'``) that ends the hit, with the ball's height ``z_hit`` at the impact and the
    joints ``q_j``: ``j = ||q_j - Q0||``, ``t = sqrt(2 (q_z - z_hit) / g)`` with g = 9.81 (printed
    0.81), ``p = ||(q_x, q_y) + t (q'_x, q'_y) - (0, -0.545)||`` (printed without ``t``: the landing
    point predicted at the hitting height), ``e = ||q - TARGET||``, and
    ``r = -k_1 j - k_2 p - k_3 e + u k_4`` where ``u = 1`` while the ball is up (``HitRewardWeights``).
    A hit after which the ball fell ends the episode with ``u = 0``; an unstable simulation ends it
    with ``failure_reward``.

    ``report = "hits"`` makes a run record each episode's number of successful hits instead of its
    return (``Episodes.info["reported"]``; the episodic ``evaluate`` returns ``(N, 2)``), the measure
    [TH] compares its two approaches by; learning still uses the rewards.
    """

    observation_dim = 6

    def __init__(self, ball: str = "z", joints: tuple[str, ...] = JOINTS, n_basis: int = 5, max_hits: int = 25,
                 hit_duration: float = 0.4, window: float = 1.0, min_apex_height: float = 0.05,
                 weights: HitRewardWeights | dict | None = None, velocity_noise: float = 0.0,
                 failure_reward: float = -10.0, designed_amplitude: float = 0.02, report: str = "return",
                 threads: int = 1) -> None:
        self.physics = BallBouncingPhysics(ball, threads)
        self.report = check_choice("report", report, ("return", "hits"))
        self.joints, self.joint_index = driven_joints(joints)
        check_int("max_hits", max_hits, 1)
        self.max_hits = int(max_hits)
        dt = self.physics.timestep
        self.hit_duration = check_positive("hit_duration", hit_duration)
        self.window_steps = int(round(check_positive("window", window) / dt))
        self.probe_steps = int(round(0.5 / dt))  # first simulation stage of a hit (see _until_apex)
        # the phase decays to exp(-8/3) over the movement, as [HW]'s 1 s DMP does
        self.dmp = DMP(n_dof=len(self.joints), n_basis=n_basis, n_steps=int(round(hit_duration / dt)), dt=dt,
                       alpha_x=8.0 / 3.0 / hit_duration)
        self.min_apex_height = check_positive("min_apex_height", min_apex_height)
        self.weights = (weights if isinstance(weights, HitRewardWeights)
                        else HitRewardWeights(**(weights or {})))
        if not np.isfinite(velocity_noise) or velocity_noise < 0:
            raise ValueError(f"velocity_noise must be a number >= 0 (m/s), got {velocity_noise!r}")
        self.velocity_noise, self.failure_reward = float(velocity_noise), float(failure_reward)
        self.action_dim = len(self.joints) * n_basis + 1
        self.nominal = self._designed_hit(designed_amplitude)
        self.controller = LinearController(self.observation_dim, self.action_dim, bias=True)
        self.dim = self.controller.n_params
        self.release_state = self.physics.initial_state()  # (nstate,): every episode starts here

    def __repr__(self) -> str:
        return f"BallBouncingHits(ball={self.physics.ball!r}, joints={len(self.joints)}, n_basis={self.dmp.n_basis})"

    @property
    def model_path(self):
        return self.physics.model_path

    @property
    def steps_per_episode(self) -> int:
        """Physics steps of one episode at most (every hit simulates its whole window)."""
        return self.max_hits * self.window_steps

    @property
    def deterministic(self) -> bool:
        return self.velocity_noise == 0.0

    def _designed_hit(self, amplitude: float) -> np.ndarray:
        """The hand-designed hit as an absolute action: elbow and wrist pitch follow
        ``-amplitude sin(2 pi t / hit_duration)`` (down, then up through the ball about half-way,
        back at ``Q0``), imitated by ridge regression."""
        omega = 2 * np.pi / self.hit_duration
        t = np.arange(self.dmp.n_steps) * self.dmp.dt
        shape = (self.dmp.n_steps, len(self.joints))
        position, velocity, acceleration = np.zeros(shape), np.zeros(shape), np.zeros(shape)
        for j, name in enumerate(self.joints):
            if name in ("elbow", "wrist_pitch"):
                position[:, j] = -amplitude * np.sin(omega * t)
                velocity[:, j] = -amplitude * omega * np.cos(omega * t)
                acceleration[:, j] = amplitude * omega**2 * np.sin(omega * t)
        w = fit_weights(self.dmp, position, velocity, acceleration, goal=np.zeros(len(self.joints)), regularization=1e-8)
        return np.concatenate([w.ravel() / (self.dmp.alpha * self.dmp.beta), [self.hit_duration]])

    # ---- one hit for a batch --------------------------------------------------------------------
    def observe(self, states: np.ndarray) -> np.ndarray:
        """Observations ``(n, 6)``: ball position - TARGET (m), ball velocity (m/s)."""
        return np.concatenate([self.physics.ball_position(states) - TARGET, self.physics.ball_velocity(states)], axis=-1)

    def movement(self, states: np.ndarray, actions: np.ndarray, n_steps: int | None = None) -> DMPTrajectory:
        """Desired joint trajectories ``(n, n_steps, 7)`` (default: the whole window) of ``actions
        (n, action_dim)`` from ``states (n, nstate)``."""
        n_steps = self.window_steps if n_steps is None else n_steps
        absolute = self.nominal + actions
        n, dof, k = absolute.shape[0], len(self.joints), self.dmp.n_basis
        q, qd = self.physics.joints(states)
        weights = absolute[:, : dof * k].reshape(n, dof, k) * (self.dmp.alpha * self.dmp.beta)
        duration = np.maximum(absolute[:, -1], 0.1 * self.hit_duration)
        own = self.dmp.integrate(weights, q[:, self.joint_index] - Q0[self.joint_index], np.zeros(dof),
                                 qd[:, self.joint_index], tau=self.hit_duration / duration, n_steps=n_steps)
        position = np.broadcast_to(Q0, (n, n_steps, 7)).copy()
        velocity = np.zeros((n, n_steps, 7))
        position[..., self.joint_index] += own.position
        velocity[..., self.joint_index] = own.velocity
        return DMPTrajectory(position, velocity, np.zeros_like(velocity))

    def hit(self, states: np.ndarray, actions: np.ndarray, segments: list | None = None):
        """Simulate one hit of each row: ``states (n, nstate)`` at an apex, ``actions (n, action_dim)``.

        Returns ``(next_states (n, nstate), rewards (n,), up (n,) bool, failed (n,) bool)``: the
        state at the next apex (or at the window's end), the hit's reward, whether the ball is still
        up, and whether the simulation became unstable. A list given as ``segments`` receives each
        row's states up to that point ``(steps_i, nstate)`` (for drawing).
        """
        segment = self._until_apex(states, actions)
        failed = unstable(segment)
        segment[failed] = states[failed, None]  # their reward is replaced below; keep the maths finite
        ball = self.physics.ball_position(segment)
        ball_velocity = self.physics.ball_velocity(segment)
        apexes = self._apexes(ball, ball_velocity)
        up = apexes.any(axis=1)
        end = np.where(up, apexes.argmax(axis=1), self.window_steps - 1)
        rows = np.arange(states.shape[0])
        next_states = segment[rows, end]
        before_end = np.arange(self.window_steps)[None, :] <= end[:, None]
        impact_height = np.where(before_end, ball[..., 2], np.inf).min(axis=1)  # lowest point before the apex
        q, dq = ball[rows, end], ball_velocity[rows, end]
        fall = np.sqrt(2 * np.maximum(q[:, 2] - impact_height, 0.0) / GRAVITY)
        landing = np.linalg.norm(q[:, :2] + fall[:, None] * dq[:, :2] - TARGET[:2], axis=1)
        joints = np.linalg.norm(self.physics.joints(next_states)[0] - Q0, axis=1)
        w = self.weights
        rewards = -w.joints * joints - w.landing * landing - w.apex * np.linalg.norm(q - TARGET, axis=1) + w.hit * up
        rewards[failed] = self.failure_reward
        if segments is not None:
            segments.extend(segment[i, : end[i] + 1] for i in rows)
        return next_states, rewards, up & ~failed, failed

    def _apexes(self, ball: np.ndarray, ball_velocity: np.ndarray) -> np.ndarray:
        # starting at an apex (v_z <= 0), the first + to - turn of v_z follows a racket contact
        return apex_mask(ball[..., 2] - RACKET_CENTRE[2], ball_velocity[..., 2], self.min_apex_height)

    def _until_apex(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """States ``(n, window, nstate)`` of the movements ``actions (n, action_dim)``, simulated in
        two stages: the first ``probe_steps`` for every row, the rest only for rows with no apex yet
        (a good hit peaks after about 0.4 s of the 1 s window); after its apex a row repeats its
        last state. The movement is integrated as far as each stage needs (its steps do not
        depend on how far it is integrated)."""
        probe = min(self.probe_steps, self.window_steps)
        controls = self.physics.controls(self.movement(states, actions, probe))
        first = self.physics.sim.rollout(states, controls)
        segment = np.repeat(first[:, -1:], self.window_steps, axis=1)
        segment[:, :probe] = first
        apexes = self._apexes(self.physics.ball_position(first), self.physics.ball_velocity(first))
        rest = np.flatnonzero(~apexes.any(axis=1) & ~unstable(first))
        if rest.size and probe < self.window_steps:
            controls = self.physics.controls(self.movement(states[rest], actions[rest]))
            segment[rest, probe:] = self.physics.sim.rollout(first[rest, -1], controls[:, probe:])
        return segment

    def perturb(self, states: np.ndarray, rngs) -> np.ndarray:
        """Gaussian 'wisps of wind' ([TH] §4.4) on the ball's velocity at the apex, one generator per row."""
        if self.velocity_noise == 0.0:
            return states
        states = states.copy()
        for i, rng in enumerate(rngs):
            states[i, self.physics.ball_qvel] += self.velocity_noise * rng.standard_normal(self.physics.ball_qvel.size)
        return states

    # ---- the step-task contract -------------------------------------------------------------------
    def run(self, policy, n_episodes: int, rng: np.random.Generator, seeds=None) -> Episodes:
        """``n_episodes`` episodes of ``policy(observations (n, 6), hit) -> actions (n, action_dim)``,
        all hits of the batch in lock-step. Episode ``i`` draws its noise from ``seeds[i]`` (default:
        drawn from ``rng`` in one call), so a row's numbers do not depend on the batch."""
        check_int("n_episodes", n_episodes, 1)
        seeds = rng.integers(0, 2**31, size=n_episodes) if seeds is None else check_seeds(seeds, n_episodes)
        rngs = [np.random.default_rng(int(s)) for s in seeds]
        n, horizon = n_episodes, self.max_hits
        states = np.tile(self.release_state, (n, 1))
        observations = np.zeros((n, horizon, self.observation_dim))
        actions = np.zeros((n, horizon, self.action_dim))
        rewards, alive = np.zeros((n, horizon)), np.zeros((n, horizon), dtype=bool)
        live, terminated, failures = np.ones(n, dtype=bool), np.zeros(n, dtype=bool), 0
        for t in range(horizon):
            if not live.any():
                break
            obs = self.observe(states)
            act = np.asarray(policy(obs, t), dtype=float)
            if act.shape != (n, self.action_dim):
                raise ValueError(f"policy must return actions of shape ({n}, {self.action_dim}), got {act.shape} at hit {t}")
            if not np.all(np.isfinite(act[live])):
                raise ValueError(f"policy returned non-finite actions for live episodes at hit {t}")
            idx = np.flatnonzero(live)
            observations[idx, t], actions[idx, t], alive[idx, t] = obs[idx], act[idx], True
            next_states, r, up, failed = self.hit(states[idx], act[idx])
            rewards[idx, t] = r
            failures += int(failed.sum())
            states[idx] = self.perturb(next_states, [rngs[i] for i in idx])
            live[idx[~up]] = False
            terminated[idx[~up]] = True
        warn_unstable(failures, "ball-bouncing-hits")
        hits = alive.sum(axis=1) - terminated
        info = {"hits": hits, "final_observations": self.observe(states)}
        if self.report == "hits":
            info["reported"] = hits.astype(float)
        return Episodes(observations, actions, rewards, alive, terminated, ~terminated, rewards.sum(axis=1), info=info)

    def evaluate_seeded(self, thetas, seeds) -> np.ndarray:
        """Returns ``(N,)`` of one episode per row of controller parameters ``thetas (N, dim)``."""
        thetas = as_batch("thetas", thetas, (self.dim,), allow_single=False)
        controller = self.controller
        episodes = self.run(lambda obs, t: controller(thetas, obs), thetas.shape[0], None, seeds)
        if self.report == "return":
            return episodes.returns
        return np.stack([episodes.returns, episodes.info["reported"]], axis=1)

    def evaluate(self, thetas, rng: np.random.Generator | None = None) -> np.ndarray:
        thetas = as_batch("thetas", thetas, (self.dim,), allow_single=False)
        seeds = (rng if rng is not None else np.random.default_rng(0)).integers(0, 2**31, size=thetas.shape[0])
        return self.evaluate_seeded(thetas, seeds)

    def episode_states(self, theta, seed: int = 0) -> np.ndarray:
        """States ``(steps, nstate)`` of one episode of the deterministic controller with parameters
        ``theta (dim,)``, every physics step; ``seed`` draws the wind, if any."""
        theta = as_batch("theta", theta, (self.dim,))
        rng, states, segments = np.random.default_rng(seed), self.release_state[None], []
        for _ in range(self.max_hits):
            actions = self.controller(theta, self.observe(states))
            states, _, up, _ = self.hit(states, actions, segments)
            states = self.perturb(states, [rng])
            if not up[0]:
                break
        return np.concatenate(segments)

    def trace(self, theta, seed: int = 0) -> tuple[np.ndarray, np.ndarray, str, str]:
        """``(time (T,) s, ball height over the racket centre (T,) m, axis label, note)`` of one
        episode; the note gives the apexes reached after hits and their height, mean ± std."""
        states = self.episode_states(theta, seed)
        position = self.physics.ball_position(states)
        apexes = self._apexes(position[None], self.physics.ball_velocity(states)[None])[0]
        return height_trace(self.physics, states, position[apexes])

    def frames(self, theta, *, width: int = 640, height: int = 480, fps: int = 30, seed: int = 0, camera: str = "side"):
        """RGB frames ``(height, width, 3)`` uint8 of one episode of the deterministic controller with
        parameters ``theta (dim,)``, one per ``1/fps`` s; ``seed`` draws the wind, if any."""
        from policysearch.tasks.mujoco_core import state_frames

        yield from state_frames(self.model_path, self.episode_states(theta, seed), self.physics.timestep, width=width,
                                height=height, fps=fps, camera=camera)
