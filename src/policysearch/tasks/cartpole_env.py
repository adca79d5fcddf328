"""The cart-pole as a gymnasium environment, ``gymnasium.make("policysearch/CartPoleBalance-v0")``,
step for step (bit for bit) the batched ``tasks.cartpole.simulate``."""

from __future__ import annotations

from dataclasses import replace
from typing import ClassVar

import gymnasium
import numpy as np

from policysearch._validation import as_batch
from policysearch.tasks.cartpole import CartPoleConfig, _force, initial_states, observe, rk4_step, step_reward

ENV_ID = "policysearch/CartPoleBalance-v0"


class CartPoleBalanceEnv(gymnasium.Env):
    """The same task, one episode at a time. ``gymnasium.make("policysearch/CartPoleBalance-v0")``.

    The action is the controller output ``a`` (shape (1,)); the force is ``clip(50 a, -50, 50)``
    exactly as in ``simulate``, and each step is ``rk4_step`` on a batch of one, so trajectories
    are bit-identical to ``simulate`` given the same initial state and actions. ``reset(seed=s)``
    draws the initial state with ``initial_states(self.np_random, 1, cfg)[0]`` (hence the same as
    ``simulate(..., rng=np.random.default_rng(s))`` for one episode); ``options={"initial_state":
    x}`` sets it instead. Failure -> ``terminated``; reaching n_steps -> ``truncated``.
    ``info["state"]`` holds the unscaled state.
    """

    metadata: ClassVar[dict] = {"render_modes": [], "render_fps": 50}

    def __init__(self, config: CartPoleConfig | None = None, render_mode=None, **overrides) -> None:
        super().__init__()
        if render_mode is not None:
            raise ValueError(f"render_mode must be None (no rendering), got {render_mode!r}")
        config = CartPoleConfig() if config is None else config
        self.config = replace(config, **overrides) if overrides else config
        self.render_mode = None
        self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, shape=(4,), dtype=np.float64)
        self.action_space = gymnasium.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float64)
        self._state: np.ndarray | None = None
        self._t = 0
        self._done = False

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if options and options.get("initial_state") is not None:
            state = as_batch("options['initial_state']", options["initial_state"], (4,))
            if state.shape[0] != 1:
                raise ValueError(f"options['initial_state'] must have shape (4,), got {state.shape[1:]}")
        else:
            state = initial_states(self.np_random, 1, self.config)
        self._state, self._t, self._done = state, 0, False
        return observe(state)[0], {"state": state[0].copy()}

    def step(self, action):
        if self._state is None or self._done:
            raise RuntimeError("call reset() before step() (the episode has not started or has ended)")
        a = np.asarray(action, dtype=float)
        if a.shape != (1,):
            raise ValueError(f"action must have shape (1,), got {a.shape}")
        if not np.isfinite(a[0]):
            raise ValueError(f"action must be finite, got {a[0]!r}")
        force = _force(a, self.config)
        self._state = rk4_step(self._state, force, self.config)
        self._t += 1
        reward, failed = step_reward(self._state, self._t, self.config)
        terminated = bool(failed[0])
        truncated = not terminated and self._t >= self.config.n_steps
        self._done = terminated or truncated
        info = {"state": self._state[0].copy(), "force": float(force[0]), "t": self._t}
        return observe(self._state)[0], float(reward[0]), terminated, truncated, info
