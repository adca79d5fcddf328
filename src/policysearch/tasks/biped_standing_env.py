"""Biped robust standing as a gymnasium environment, ``gymnasium.make("policysearch/BipedStanding-v0")``:
one ``step`` is ``BipedStanding.control_step`` on a batch of one, the step the task's batched
episodes take, so its numbers are those of the step task's episodes."""

from __future__ import annotations

from typing import ClassVar

import gymnasium
import numpy as np

from policysearch.tasks.biped_standing import (ACTION_DIM, N_CONTROL, N_PUSHES, OBSERVATION_DIM, SUCCESS_FRACTION,
                                               BipedStanding)
from policysearch.tasks.mujoco_core import OffscreenRendering

ENV_ID = "policysearch/BipedStanding-v0"


class BipedStandingEnv(OffscreenRendering, gymnasium.Env):
    """Observation ``(41,)`` and action ``(11,)`` in [-1, 1] (clipped as the task clips them) as
    ``BipedStanding``. Reward per step: the head centre's height in m, capped at its upright height;
    the episode's rewards sum to ``N_CONTROL`` times the task's return. A fall (head below 1.2 m)
    ends it as ``terminated``, 500 steps (5 s) as ``truncated``. ``reset(seed=s)`` draws the push
    sequence with ``push_sequences(self.np_random, 1)``; ``options={"pushes": (4, 2) array}``
    (direction rad, force N) sets it. ``info``: ``"state"``, the MuJoCo full-physics state,
    ``"head"`` (m), ``"unstable"`` and at the end ``"success"``. Keyword options are ``BipedStanding``'s.
    """

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": 100}

    def __init__(self, render_mode: str | None = None, **options) -> None:
        super().__init__()
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.task = BipedStanding(**options)
        self.action_space = gymnasium.spaces.Box(-1.0, 1.0, shape=(ACTION_DIM,), dtype=np.float64)
        self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, shape=(OBSERVATION_DIM,), dtype=np.float64)
        self._state: np.ndarray | None = None
        self._sensors: np.ndarray | None = None
        self._pushes = np.zeros((1, N_PUSHES, 2))
        self._t, self._done, self._renderer = 0, False, None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if options and options.get("pushes") is not None:
            pushes = np.asarray(options["pushes"], dtype=float)
            if pushes.shape != (N_PUSHES, 2) or not np.all(np.isfinite(pushes)):
                raise ValueError(f"options['pushes'] must be a finite ({N_PUSHES}, 2) array (direction rad, force N), "
                                 f"got {options['pushes']!r}")
            self._pushes = pushes[None]
        else:
            self._pushes = self.task.push_sequences(self.np_random, 1)
        states, sensors = self.task.initial_states(1)
        self._state, self._sensors, self._t, self._done = states[0], sensors[0], 0, False
        head = float(self.task.head_height(states)[0])
        return self.task.observe(sensors)[0], {"state": self._state.copy(), "head": head}

    def step(self, action):
        if self._state is None or self._done:
            raise RuntimeError("call reset() before step() (the episode has not started or has ended)")
        a = np.asarray(action, dtype=float)
        if a.shape != (ACTION_DIM,) or not np.all(np.isfinite(a)):
            raise ValueError(f"action must be {ACTION_DIM} finite numbers, got {a!r}")
        forces = self.task.push_forces(self._pushes, self._t)
        states, sensors, reward, ended, blown = self.task.control_step(self._state[None], a[None], self._t, forces)
        self._state, self._sensors, self._t = states[0], sensors[0], self._t + 1
        fell = bool(ended[0])
        truncated = not fell and self._t >= N_CONTROL
        self._done = fell or truncated
        head = float(self.task.head_height(states)[0])
        info = {"state": self._state.copy(), "head": head, "unstable": bool(blown[0])}
        if self._done:
            info["success"] = truncated and head > SUCCESS_FRACTION * self.task.upright
        return self.task.observe(sensors)[0], float(reward[0]), fell, truncated, info
