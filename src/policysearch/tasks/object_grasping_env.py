"""Object grasping as a gymnasium environment, ``gymnasium.make("policysearch/ObjectGrasping-v0")``:
one ``step`` is ``ObjectGrasping.control_step`` (the reflex included) on a batch of one, the step
the task's batched episodes take, so its numbers are those of the step task's episodes."""

from __future__ import annotations

from typing import ClassVar

import gymnasium
import numpy as np

from policysearch.tasks.object_grasping import ACTION_DIM, N_CONTROL, OBSERVATION_DIM, ObjectGrasping
from policysearch.tasks.mujoco_core import OffscreenRendering

ENV_ID = "policysearch/ObjectGrasping-v0"


class ObjectGraspingEnv(OffscreenRendering, gymnasium.Env):
    """Observation ``(35,)`` and action ``(7,)`` (arm servo targets in [-1, 1]; actions outside are
    clipped as the task clips them) as ``ObjectGrasping``. Reward per step: the task's per-step
    reward times ``N_CONTROL``, so an episode's rewards sum to ``N_CONTROL`` times the task's return.
    100 steps (2 s) end it as ``truncated``; an unstable simulation ends it as ``terminated`` with
    reward 0. The start is fixed (``reset``'s seed only seeds ``np_random``). ``info``: ``"state"``
    (the MuJoCo full-physics state), ``"latched"`` (the reflex has closed the gripper),
    ``"success"`` (at the end: the object is held lifted) and ``"unstable"``. Keyword options are
    ``ObjectGrasping``'s.
    """

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(self, render_mode: str | None = None, **options) -> None:
        super().__init__()
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.task = ObjectGrasping(**options)
        self.action_space = gymnasium.spaces.Box(-1.0, 1.0, shape=(ACTION_DIM,), dtype=np.float64)
        self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, shape=(OBSERVATION_DIM,), dtype=np.float64)
        self._state: np.ndarray | None = None
        self._sensors: np.ndarray | None = None
        self._t, self._done, self._renderer = 0, False, None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        states, sensors = self.task.initial_states(1)
        self._state, self._sensors, self._t, self._done = states[0], sensors[0], 0, False
        return self.task.observe(sensors)[0], {"state": self._state.copy(), "latched": False}

    def step(self, action):
        if self._state is None or self._done:
            raise RuntimeError("call reset() before step() (the episode has not started or has ended)")
        a = np.asarray(action, dtype=float)
        if a.shape != (ACTION_DIM,) or not np.all(np.isfinite(a)):
            raise ValueError(f"action must be {ACTION_DIM} finite numbers, got {a!r}")
        states, sensors, reward, blown = self.task.control_step(self._state[None], a[None], self._t)
        self._state, self._sensors, self._t = states[0], sensors[0], self._t + 1
        terminated = bool(blown[0])
        truncated = not terminated and self._t >= N_CONTROL
        self._done = terminated or truncated
        success = truncated and bool(self.task.held(states, sensors)[0])
        info = {"state": self._state.copy(), "latched": bool(self.task.latched(states)[0]), "success": success,
                "unstable": terminated}
        return self.task.observe(sensors)[0], float(reward[0]) * N_CONTROL, terminated, truncated, info
