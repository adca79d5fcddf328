"""Ball catching as a gymnasium environment, ``gymnasium.make("policysearch/BallCatching-v0")``:
one ``step`` is ``BallCatching.control_step`` on a batch of one, the step the task's batched
episodes take, so its numbers are those of the step task's episodes."""

from __future__ import annotations

from typing import ClassVar

import gymnasium
import numpy as np

from policysearch.tasks.ball_catching import ACTION_DIM, HOLD_RADIUS, N_CONTROL, OBSERVATION_DIM, BallCatching
from policysearch.tasks.mujoco_core import OffscreenRendering

ENV_ID = "policysearch/BallCatching-v0"


class BallCatchingEnv(OffscreenRendering, gymnasium.Env):
    """Observation ``(15,)`` and action ``(4,)`` as ``BallCatching`` (arm torques in [-1, 1], the
    grip fraction in [0, 1]; actions outside are clipped as the task clips them). Reward per step:
    ``-min(||ball - palm||, 3)`` m, or ``-3`` times the steps left when the ball touches the floor,
    which ends the episode (``terminated``); the episode's rewards sum to ``N_CONTROL`` times the
    task's return. 100 steps (2 s) end it as ``truncated``. ``reset(seed=s)`` draws the release
    offset with ``release_offsets(self.np_random, 1)``; ``options={"offset": (x, y)}`` sets it.
    ``info``: ``"caught"`` (at the end) and ``"state"``, the MuJoCo full-physics state.
    Keyword options are ``BallCatching``'s.
    """

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(self, render_mode: str | None = None, **options) -> None:
        super().__init__()
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.task = BallCatching(**options)
        low, high = np.array([-1.0, -1.0, -1.0, 0.0]), np.ones(ACTION_DIM)
        self.action_space = gymnasium.spaces.Box(low, high, dtype=np.float64)
        self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, shape=(OBSERVATION_DIM,), dtype=np.float64)
        self._state: np.ndarray | None = None
        self._t, self._done, self._renderer = 0, False, None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if options and options.get("offset") is not None:
            offset = np.asarray(options["offset"], dtype=float)
            if offset.shape != (2,) or not np.all(np.isfinite(offset)):
                raise ValueError(f"options['offset'] must be 2 finite numbers (x, y in m), got {options['offset']!r}")
        else:
            offset = self.task.release_offsets(self.np_random, 1)[0]
        self._state, self._t, self._done = self.task.initial_states(offset[None])[0], 0, False
        return self.task.observe(self._state[None])[0], {"state": self._state.copy()}

    def step(self, action):
        if self._state is None or self._done:
            raise RuntimeError("call reset() before step() (the episode has not started or has ended)")
        a = np.asarray(action, dtype=float)
        if a.shape != (ACTION_DIM,) or not np.all(np.isfinite(a)):
            raise ValueError(f"action must be {ACTION_DIM} finite numbers, got {a!r}")
        states, reward, ended, blown = self.task.control_step(self._state[None], a[None], self._t)
        self._state, self._t = states[0], self._t + 1
        floor = bool(ended[0])
        truncated = not floor and self._t >= N_CONTROL
        self._done = floor or truncated
        caught = truncated and float(self.task.ball_distance(states)[0]) <= HOLD_RADIUS
        info = {"state": self._state.copy(), "caught": caught, "unstable": bool(blown[0])}
        return self.task.observe(states)[0], float(reward[0]), floor, truncated, info
