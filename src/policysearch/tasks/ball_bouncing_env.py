"""Ball bouncing hit by hit as a gymnasium environment, ``gymnasium.make("policysearch/BallBouncing-v0")``:
one ``step`` is one racket hit, simulated by ``BallBouncingHits.hit`` on a batch of one, so its
numbers are those of the step task's episodes."""

from __future__ import annotations

from typing import ClassVar

import gymnasium
import numpy as np

from policysearch.tasks.ball_bouncing_steps import BallBouncingHits
from policysearch.tasks.mujoco_core import OffscreenRendering

ENV_ID = "policysearch/BallBouncing-v0"


class BallBouncingEnv(OffscreenRendering, gymnasium.Env):
    """Observation: the ball at its apex, position - TARGET (m) and velocity (m/s), ``(6,)``.
    Action: the change of the hitting movement from the designed hit (``BallBouncingHits``):
    DMP weights in rad, then the duration in s, ``(action_dim,)``, clipped to the action space
    (weights within +-0.5 rad, duration within +-0.3 s). The ball falling ends the episode as
    ``terminated``; ``max_hits`` hits as ``truncated``. ``info``: ``"hits"`` so far and ``"state"``,
    the MuJoCo full-physics state. Keyword options are ``BallBouncingHits``'s.
    """

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(self, render_mode: str | None = None, **options) -> None:
        super().__init__()
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.task = BallBouncingHits(**options)
        high = np.full(self.task.action_dim, 0.5)
        high[-1] = 0.3
        self.action_space = gymnasium.spaces.Box(-high, high, dtype=np.float64)
        self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, shape=(6,), dtype=np.float64)
        self._state: np.ndarray | None = None
        self._hits, self._done, self._renderer = 0, False, None

    def _obs(self) -> np.ndarray:
        return self.task.observe(self._state[None])[0]

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._state, self._hits, self._done = self.task.release_state.copy(), 0, False
        return self._obs(), {"hits": 0, "state": self._state.copy()}

    def step(self, action):
        if self._state is None or self._done:
            raise RuntimeError("call reset() before step() (the episode has not started or has ended)")
        a = np.asarray(action, dtype=float)
        if a.shape != self.action_space.shape or not np.all(np.isfinite(a)):
            raise ValueError(f"action must be {self.action_space.shape[0]} finite numbers, got shape {a.shape}")
        a = np.clip(a, self.action_space.low, self.action_space.high)
        states, reward, up, _ = self.task.hit(self._state[None], a[None])
        self._state = self.task.perturb(states, [self.np_random])[0]
        self._hits += int(up[0])
        terminated = not bool(up[0])
        truncated = not terminated and self._hits >= self.task.max_hits
        self._done = terminated or truncated
        return self._obs(), float(reward[0]), terminated, truncated, {"hits": self._hits, "state": self._state.copy()}

    @property
    def rendered_model(self):
        return self.task.model_path
