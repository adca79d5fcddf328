"""Cart-pole balancing with a continuous force ([RS10]'s "extended pole balancing", spec benchmarks.md §1).

State ``x = (theta, theta_dot, s, s_dot)`` (pole angle, 0 = upright; its rate; cart position; cart
velocity). The controller sees ``o = (theta/3, theta_dot/pi, s/pi, s_dot/pi)`` and outputs ``a``;
the cart is pushed with ``F = clip(50 a, -50, 50)`` N, held for one RK4 step of 0.02 s (50 Hz).
Episodes last at most 200 steps and end early when ``|theta| > 0.7`` rad or ``|s| > 2.4`` m.

Two forms that agree step for step (bit for bit, given the same initial state and actions):

* ``simulate`` / ``CartPoleBalance``: numpy over a batch of N episodes, loop over time only.
* ``CartPoleBalanceEnv``: a gymnasium environment, registered as ``policysearch/CartPoleBalance-v0``.

``CartPoleConfig.pybrain2010_compat`` (default False: the correct Barto-Sutton-Anderson physics)
reproduces the PyBrain code that produced [RS10]'s 2010 curves, in which

1. the theta_ddot numerator has ``m_p l theta^2 sin(theta)`` instead of ``m_p l theta_dot^2 sin(theta)``;
2. ``4 / 3 * l`` was Python 2 integer division, i.e. ``1 * l``;
3. the s_ddot equation has ``s_dot^2 sin(theta)`` instead of ``theta_dot^2 sin(theta)``.

Items 1-2 are the spec's §1.1 caveats; item 3 is in the same PyBrain ``_derivs`` (read in
``pybrain/rl/environments/cartpole/cartpole.py``) and is fixed by the same later commit, so the
flag reproduces it too. Use the flag only for side-by-side checks against the 2010 results.

``GymEpisodicTask`` turns any gymnasium environment and a flat-parameter controller into an
``EpisodicTask`` (one environment episode per parameter vector).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import ClassVar

import gymnasium
import numpy as np

from policysearch._validation import as_batch, check_int, check_positive, finite_or_minus_inf
from policysearch.primitives.controllers import LinearController
from policysearch.tasks.base import check_seeds

ENV_ID = "policysearch/CartPoleBalance-v0"
STATE_DIM = 4
_OBS_SCALE = np.array([3.0, np.pi, np.pi, np.pi])  # PyBrain sensor limits, applied in sensor order (§1.1)


@dataclass(frozen=True)
class CartPoleConfig:
    """Constants of spec §1.1-1.2 (verified against PyBrain's ``CartPoleEnvironment``/``BalanceTask``)."""

    gravity: float = 9.81  # §1.1 g, m/s^2
    pole_half_length: float = 0.5  # §1.1 l, m
    pole_mass: float = 0.1  # §1.1 m_p, kg
    cart_mass: float = 1.0  # §1.1 m_c, kg
    dt: float = 0.02  # §1.1 control period and RK4 step, s (50 Hz)
    force_scale: float = 50.0  # §1.1 F = 50 a (actor limits (-50, 50) map a in [-1, 1])
    force_limit: float = 50.0  # §1.1 F clipped to [-50, 50] N
    n_steps: int = 200  # §1.2 BalanceTask(env, 200) in all example scripts
    angle_limit: float = 0.7  # §1.2 failure when |theta| > 0.7 rad
    position_limit: float = 2.4  # §1.2 failure when |s| > 2.4 m
    centre_angle: float = 0.05  # §1.2 reward 0 when |theta| < 0.05 ...
    centre_position: float = 0.05  # §1.2 ... and |s| < 0.05
    init_angle: float = 0.2  # §1.2 theta_0 ~ U(-0.2, 0.2) rad
    init_position: float = 0.5  # §1.2 s_0 ~ U(-0.5, 0.5) m
    pybrain2010_compat: bool = False  # §1.1 caveats: see the module docstring

    def __post_init__(self) -> None:
        for name in ("pole_half_length", "pole_mass", "cart_mass", "dt", "force_scale", "force_limit",
                     "angle_limit", "position_limit"):
            check_positive(name, getattr(self, name))
        for name in ("gravity", "centre_angle", "centre_position", "init_angle", "init_position"):
            value = getattr(self, name)
            if not isinstance(value, (int, float, np.integer, np.floating)) or not np.isfinite(value) or value < 0:
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        check_int("n_steps", self.n_steps, 1)
        if not isinstance(self.pybrain2010_compat, (bool, np.bool_)):
            raise ValueError(f"pybrain2010_compat must be True or False, got {self.pybrain2010_compat!r}")


# ---- dynamics ------------------------------------------------------------------------------
def cartpole_derivatives(state: np.ndarray, force: np.ndarray, cfg: CartPoleConfig = CartPoleConfig()) -> np.ndarray:
    """``dx/dt`` ``(N, 4)`` for states ``(N, 4)`` and forces ``(N,)`` (N), spec §1.1."""
    theta, theta_dot, s_dot = state[:, 0], state[:, 1], state[:, 3]
    g, l, mp, mc = cfg.gravity, cfg.pole_half_length, cfg.pole_mass, cfg.cart_mass
    sin, cos = np.sin(theta), np.cos(theta)
    if cfg.pybrain2010_compat:  # the 2010 code's theta^2, 4/3 == 1 and s_dot^2 (module docstring)
        pole_sq, cart_sq, four_thirds = theta * theta, s_dot * s_dot, 1.0
    else:
        pole_sq = cart_sq = theta_dot * theta_dot
        four_thirds = 4.0 / 3.0
    theta_acc = (g * sin * (mc + mp) - (force + mp * l * pole_sq * sin) * cos) / (
        four_thirds * l * (mc + mp) - mp * l * cos * cos
    )
    s_acc = (force - mp * l * (theta_acc * cos - cart_sq * sin)) / (mc + mp)
    out = np.empty_like(state)
    out[:, 0], out[:, 1], out[:, 2], out[:, 3] = theta_dot, theta_acc, s_dot, s_acc
    return out


def rk4_step(state: np.ndarray, force: np.ndarray, cfg: CartPoleConfig = CartPoleConfig()) -> np.ndarray:
    """One classical RK4 step of length ``cfg.dt`` with the force held (zero-order hold), ``(N, 4)``."""
    h = cfg.dt
    k1 = cartpole_derivatives(state, force, cfg)
    k2 = cartpole_derivatives(state + 0.5 * h * k1, force, cfg)
    k3 = cartpole_derivatives(state + 0.5 * h * k2, force, cfg)
    k4 = cartpole_derivatives(state + h * k3, force, cfg)
    return state + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def observe(state: np.ndarray) -> np.ndarray:
    """Controller input ``(N, 4)``: ``(theta/3, theta_dot/pi, s/pi, s_dot/pi)``, not clipped (§1.1)."""
    return state / _OBS_SCALE


def initial_states(rng: np.random.Generator, n: int, cfg: CartPoleConfig = CartPoleConfig()) -> np.ndarray:
    """``(n, 4)``: ``theta ~ U(-0.2, 0.2)``, ``s ~ U(-0.5, 0.5)``, velocities 0 (§1.2).

    Draw order: one ``rng.uniform(size=(n, 2))`` call whose columns are ``[theta, s]``.
    """
    check_int("n", n, 1)
    half = np.array([cfg.init_angle, cfg.init_position])
    draw = rng.uniform(-half, half, size=(n, 2))
    out = np.zeros((n, STATE_DIM))
    out[:, 0], out[:, 2] = draw[:, 0], draw[:, 1]
    return out


def step_reward(state: np.ndarray, steps_taken: int, cfg: CartPoleConfig = CartPoleConfig()):
    """Reward after a step that reached ``state (N, 4)``; ``steps_taken`` counts it (1 after the first).

    Returns ``(rewards (N,), failed (N,) bool)``: 0 in the centre box, ``-2 (n_steps - steps_taken)``
    on failure, else -1 (§1.2, in PyBrain's order: the centre test comes first).
    """
    abs_theta, abs_s = np.abs(state[:, 0]), np.abs(state[:, 2])
    failed = (abs_theta > cfg.angle_limit) | (abs_s > cfg.position_limit)
    centred = (abs_theta < cfg.centre_angle) & (abs_s < cfg.centre_position)
    rewards = np.where(centred, 0.0, np.where(failed, -2.0 * (cfg.n_steps - steps_taken), -1.0))
    return rewards, failed


def _force(actions: np.ndarray, cfg: CartPoleConfig) -> np.ndarray:
    with np.errstate(over="ignore"):  # huge finite actions saturate
        return np.clip(cfg.force_scale * actions, -cfg.force_limit, cfg.force_limit)


def upright_linearisation(cfg: CartPoleConfig = CartPoleConfig()) -> tuple[np.ndarray, np.ndarray]:
    """``A (4, 4)``, ``B (4,)`` of ``x' = A x + B F`` about the upright rest state ``x = 0, F = 0``.

    ``theta'' = (g (m_c+m_p) theta - F) / D`` with ``D = l (c (m_c+m_p) - m_p)``, ``c = 4/3`` (1 in
    compat mode; the theta^2 and s_dot^2 terms are second order), and
    ``s'' = (F - m_p l theta'') / (m_c+m_p)``.
    """
    g, l, mp, mc = cfg.gravity, cfg.pole_half_length, cfg.pole_mass, cfg.cart_mass
    den = l * ((1.0 if cfg.pybrain2010_compat else 4.0 / 3.0) * (mc + mp) - mp)
    a_mat = np.zeros((4, 4))
    a_mat[0, 1] = a_mat[2, 3] = 1.0
    a_mat[1, 0] = g * (mc + mp) / den
    a_mat[3, 0] = -mp * l * a_mat[1, 0] / (mc + mp)
    b_vec = np.array([0.0, -1.0 / den, 0.0, (1.0 + mp * l / den) / (mc + mp)])
    return a_mat, b_vec


def lqr_weights(cfg: CartPoleConfig = CartPoleConfig(), state_cost=(10.0, 1.0, 10.0, 1.0),
                force_cost: float = 0.05) -> np.ndarray:
    """A stabilising linear controller ``w (4,)`` for ``a = w^T o`` (observation scaling), by LQR.

    Continuous-time LQR on ``upright_linearisation(cfg)`` with cost
    ``x^T diag(state_cost) x + force_cost F^2``; ``F = -K x`` becomes ``a = F / force_scale``
    with ``x = diag(3, pi, pi, pi) o``, i.e. ``w = -K diag(3, pi, pi, pi) / force_scale``.
    With the defaults every initial state of §1.2 is balanced for 200 steps without saturating
    the force (peak about 23 N).
    """
    from scipy.linalg import solve_continuous_are

    a_mat, b_vec = upright_linearisation(cfg)
    b_mat = b_vec[:, None]
    q, r = np.diag(np.asarray(state_cost, dtype=float)), np.array([[check_positive("force_cost", force_cost)]])
    p = solve_continuous_are(a_mat, b_mat, q, r)
    gain = (b_mat.T @ p)[0] / r[0, 0]  # K = R^-1 B^T P
    return -gain * _OBS_SCALE / cfg.force_scale


# ---- batched episodes -------------------------------------------------------------------------
@dataclass(frozen=True)
class Episodes:
    """A batch of N episodes of at most T = n_steps steps. Entries after an episode ended are 0."""

    observations: np.ndarray  # (N, T, 4) observation before the action at step t
    actions: np.ndarray  # (N, T, 1) controller outputs a_t (before force scaling/clipping)
    rewards: np.ndarray  # (N, T) 0 after an episode ended
    alive: np.ndarray  # (N, T) bool, True where step t was taken
    returns: np.ndarray  # (N,) undiscounted sums
    states: np.ndarray | None = None  # (N, T + 1, 4) x_0 .. x_T, held at the last state after the end

    @property
    def lengths(self) -> np.ndarray:
        """Steps taken per episode ``(N,)``."""
        return self.alive.sum(axis=1)


def _rollout(policy, n_episodes, rng, cfg, initial, record, diverge_to_minus_inf=False):
    """The batched episodes. Non-finite actions of live episodes raise ``ValueError``, or, with
    ``diverge_to_minus_inf`` (controllers whose huge parameters overflow), end those episodes
    with return -inf."""
    check_int("n_episodes", n_episodes, 1)
    if initial is None:
        x = initial_states(rng, n_episodes, cfg)
    else:
        x = as_batch("initial", initial, (STATE_DIM,), allow_single=False).copy()
        if x.shape[0] != n_episodes:
            raise ValueError(f"initial must have shape ({n_episodes}, 4) (n_episodes rows), got {x.shape}")
    n, horizon = n_episodes, cfg.n_steps
    live = np.ones(n, dtype=bool)
    diverged = np.zeros(n, dtype=bool)
    rewards = np.zeros((n, horizon))
    if record:
        obs_rec, act_rec = np.zeros((n, horizon, 4)), np.zeros((n, horizon, 1))
        alive, states = np.zeros((n, horizon), dtype=bool), np.empty((n, horizon + 1, 4))
        states[:, 0] = x
    for t in range(horizon):
        if not live.any():
            if record:
                states[:, t + 1 :] = x[:, None]
            break
        obs = observe(x)
        act = np.asarray(policy(obs, t), dtype=float)
        if act.shape != (n, 1):
            raise ValueError(f"policy must return actions of shape ({n}, 1), got {act.shape} at step {t}")
        act = np.where(live[:, None], act, 0.0)  # rows of ended episodes are ignored
        bad = ~np.isfinite(act[:, 0])
        if bad.any():
            if not diverge_to_minus_inf:
                raise ValueError(f"policy returned non-finite actions for {int(bad.sum())} live episodes at step {t}")
            diverged |= bad  # these episodes end here, before the step: their state stays finite
            live &= ~bad
            act = np.where(bad[:, None], 0.0, act)
        x_next = rk4_step(x, _force(act[:, 0], cfg), cfg)
        r, failed = step_reward(x_next, t + 1, cfg)
        rewards[:, t] = np.where(live, r, 0.0)
        if record:
            obs_rec[:, t] = np.where(live[:, None], obs, 0.0)
            act_rec[:, t] = act
            alive[:, t] = live
        x = np.where(live[:, None], x_next, x)  # ended episodes stay where they failed
        if record:
            states[:, t + 1] = x
        live &= ~failed
    returns = rewards.sum(axis=1)
    if diverged.any():
        returns[diverged] = -np.inf
    if not record:
        return returns
    return Episodes(obs_rec, act_rec, rewards, alive, returns, states)


def simulate(policy: Callable, n_episodes: int, rng: np.random.Generator, cfg: CartPoleConfig = CartPoleConfig(),
             initial: np.ndarray | None = None) -> Episodes:
    """Run ``n_episodes`` episodes in one batch; only the time loop is in Python.

    ``policy(observations (N, 4), t) -> actions (N, 1)`` is called once per step with all N rows
    (rows of ended episodes are ignored) until every episode has ended. ``initial (N, 4)`` or drawn
    with ``initial_states(rng, N, cfg)``. Non-finite actions of live episodes -> ValueError.
    """
    return _rollout(policy, n_episodes, rng, cfg, initial, record=True)


class CartPoleBalance:
    """EpisodicTask for parameter-exploring optimizers: ``evaluate(thetas (N, dim)) -> returns (N,)``.

    One episode per row from initial states drawn from ``rng``; the controller (default
    ``LinearController(4, 1, bias=False)``, ``a = w^T o``, spec §1.2) takes its parameters
    from the row. ``config`` fields can be overridden by keyword.
    """

    def __init__(self, config: CartPoleConfig | None = None, controller=None, **overrides) -> None:
        config = CartPoleConfig() if config is None else config
        self.config = replace(config, **overrides) if overrides else config
        self.controller = LinearController(4, 1, bias=False) if controller is None else controller
        if getattr(self.controller, "n_inputs", 4) != 4 or getattr(self.controller, "n_outputs", 1) != 1:
            raise ValueError(f"controller must map 4 inputs to 1 output, got {self.controller!r}")
        self.dim = int(self.controller.n_params)

    def __repr__(self) -> str:
        return f"CartPoleBalance(config={self.config!r}, controller={self.controller!r})"

    def _policy(self, thetas: np.ndarray) -> Callable:
        controller = self.controller

        def policy(obs, t):
            with np.errstate(over="ignore", invalid="ignore"):  # huge gains: -inf return, not a warning
                return controller(thetas, obs)

        return policy

    def evaluate(self, thetas: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Returns ``(N,)`` of one episode per row of ``thetas (N, dim)``.

        Returns are finite or -inf (a row whose controller output overflows); never NaN."""
        thetas = as_batch("thetas", thetas, (self.dim,), allow_single=False)
        return _rollout(self._policy(thetas), thetas.shape[0], rng, self.config, None, record=False,
                        diverge_to_minus_inf=True)

    def evaluate_seeded(self, thetas: np.ndarray, seeds) -> np.ndarray:
        """Returns ``(N,)``; episode ``i`` starts from ``initial_states(default_rng(seeds[i]), 1)``,
        the state ``CartPoleBalanceEnv.reset(seed=seeds[i])`` starts from, so its return depends on
        its row alone (the backends' chunks give bit-identical numbers). Finite or -inf, as ``evaluate``."""
        thetas = as_batch("thetas", thetas, (self.dim,), allow_single=False)
        seeds = check_seeds(seeds, thetas.shape[0])
        initial = np.concatenate([initial_states(np.random.default_rng(int(s)), 1, self.config) for s in seeds])
        return _rollout(self._policy(thetas), thetas.shape[0], None, self.config, initial, record=False,
                        diverge_to_minus_inf=True)

    def run(self, policy: Callable, n_episodes: int, rng: np.random.Generator, initial=None) -> Episodes:
        """``simulate`` with this task's config (for step-based learners)."""
        return simulate(policy, n_episodes, rng, self.config, initial)


# ---- gymnasium environment -----------------------------------------------------------------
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


if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="policysearch.tasks.cartpole:CartPoleBalanceEnv")


# ---- generic adapter ----------------------------------------------------------------------------
class GymEpisodicTask:
    """EpisodicTask from a gymnasium environment and a flat-parameter controller.

    ``evaluate(thetas (N, dim), rng)`` runs one episode per row, the controller taking its
    parameters from the row: ``a = controller(theta, observation_fn(obs)[None])[0]``, reshaped to
    the action space (and clipped to its bounds when ``clip_actions``). Episode seeds are drawn in
    one call, ``rng.integers(0, 2**31, size=N)``, and passed to ``env.reset(seed=...)``. An episode
    ends at ``terminated``/``truncated`` or after ``n_steps`` steps (None: the env must end it).
    Environments step one episode at a time, so unlike ``CartPoleBalance`` this loops over N.
    """

    def __init__(self, env_id_or_factory, controller, n_steps: int | None = None,
                 observation_fn: Callable | None = None, *, clip_actions: bool = True, env_kwargs: dict | None = None):
        if isinstance(env_id_or_factory, str):
            self.env = gymnasium.make(env_id_or_factory, **(env_kwargs or {}))
        elif callable(env_id_or_factory):
            self.env = env_id_or_factory(**(env_kwargs or {}))
        else:
            raise ValueError(f"env_id_or_factory must be an environment id or a callable, got {env_id_or_factory!r}")
        check_int("n_steps", n_steps, 1, allow_none=True)
        space = self.env.action_space
        if not isinstance(space, gymnasium.spaces.Box):
            raise ValueError(f"the environment's action space must be a Box, got {space!r}")
        if int(np.prod(space.shape)) != controller.n_outputs:
            raise ValueError(f"controller has {controller.n_outputs} outputs but the action space has shape {space.shape}")
        self.controller, self.n_steps, self.clip_actions = controller, n_steps, bool(clip_actions)
        self.observation_fn = observation_fn
        self.dim = int(controller.n_params)

    def __repr__(self) -> str:
        return f"GymEpisodicTask(env={self.env!r}, controller={self.controller!r}, n_steps={self.n_steps})"

    def _action(self, theta: np.ndarray, obs) -> np.ndarray:
        x = np.asarray(obs if self.observation_fn is None else self.observation_fn(obs), dtype=float).reshape(1, -1)
        space = self.env.action_space
        with np.errstate(over="ignore", invalid="ignore"):  # huge parameters: checked in episode_return
            a = self.controller(theta, x)[0].reshape(space.shape)
            if self.clip_actions:
                a = np.clip(a, space.low, space.high)
            return a.astype(space.dtype)

    def episode_return(self, theta: np.ndarray, seed: int | None) -> float:
        """Undiscounted return of one episode with parameters ``theta (dim,)``; -inf if the
        controller's output overflows (a divergence, as in ``CartPoleBalance``)."""
        obs, _ = self.env.reset(seed=seed)
        total, t = 0.0, 0
        while self.n_steps is None or t < self.n_steps:
            action = self._action(theta, obs)
            if not np.all(np.isfinite(action)):
                return -np.inf
            obs, reward, terminated, truncated, _ = self.env.step(action)
            total += float(reward)
            t += 1
            if terminated or truncated:
                break
        return total

    def evaluate(self, thetas: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Returns ``(N,)``, one seeded episode per row of ``thetas (N, dim)``."""
        thetas = as_batch("thetas", thetas, (self.dim,), allow_single=False)
        return self.evaluate_seeded(thetas, rng.integers(0, 2**31, size=thetas.shape[0]))

    def evaluate_seeded(self, thetas: np.ndarray, seeds) -> np.ndarray:
        """Returns ``(N,)``; episode ``i`` runs from ``env.reset(seed=seeds[i])``. Finite or -inf
        (an overflowing controller, or an environment whose rewards are not finite); never NaN."""
        thetas = as_batch("thetas", thetas, (self.dim,), allow_single=False)
        seeds = check_seeds(seeds, thetas.shape[0])
        return finite_or_minus_inf([self.episode_return(theta, int(seed)) for theta, seed in zip(thetas, seeds)])

    def close(self) -> None:
        self.env.close()
