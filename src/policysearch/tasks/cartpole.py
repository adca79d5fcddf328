"""Cart-pole balancing with a continuous force ([RS10] §4.1.1, "extended pole balancing";
[RPS07]), as PyBrain implements it (``cartpole.py``, ``balancetask.py``).

State ``x = (theta, theta_dot, s, s_dot)`` (pole angle, 0 = upright; its rate; cart position; cart
velocity). The controller sees ``o = (theta/3, theta_dot/pi, s/pi, s_dot/pi)`` and outputs ``a``;
the cart is pushed with ``F = clip(50 a, -50, 50)`` N, held for one RK4 step of 0.02 s (50 Hz).
Episodes last at most 200 steps and end early when ``|theta| > 0.7`` rad or ``|s| > 2.4`` m.

Two forms that agree step for step (bit for bit, given the same initial state and actions):

* ``simulate`` / ``CartPoleBalance``: numpy over a batch of N episodes, loop over time only.
* ``CartPoleBalanceEnv`` (``tasks/cartpole_env.py``): a gymnasium environment, registered as
  ``policysearch/CartPoleBalance-v0``.

``CartPoleConfig.pybrain2010_compat`` (default False: the correct Barto-Sutton-Anderson physics)
reproduces the PyBrain code that produced [RS10]'s 2010 curves, in which

1. the theta_ddot numerator has ``m_p l theta^2 sin(theta)`` instead of ``m_p l theta_dot^2 sin(theta)``;
2. ``4 / 3 * l`` was Python 2 integer division, i.e. ``1 * l``;
3. the s_ddot equation has ``s_dot^2 sin(theta)`` instead of ``theta_dot^2 sin(theta)``.

Items 1-2 are known errors of that code ([BSA83] has the correct equations); item 3 is in the same PyBrain ``_derivs`` (read in
``pybrain/rl/environments/cartpole/cartpole.py``) and is fixed by the same later commit, so the
flag reproduces it too. Use the flag only for side-by-side checks against the 2010 results.

``CartPoleBalance`` is both an episodic task (``evaluate``: one episode per parameter vector) and
a step task (``run``: episodes of any policy, as ``Episodes``). Its ``evaluate`` and
``evaluate_seeded`` with a ``LinearController`` or ``MLPController`` run each episode in compiled
code (``tasks/cartpole_kernel.py``, numba), for every batch size, so small batches cost their
physics rather than 200 numpy calls per step; so does ``run`` for the common stochastic policies
(``tasks/cartpole_steps.py``). ``_rollout`` below stays the reference and runs everything else.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from policysearch._validation import as_batch, check_int, check_positive
from policysearch.policies.controllers import LinearController, MLPController
from policysearch.tasks.base import Episodes, check_seeds

STATE_DIM = 4
_OBS_SCALE = np.array([3.0, np.pi, np.pi, np.pi])  # PyBrain sensor limits, applied in sensor order (PyBrain ``cartpole.py``)
NUMPY_ENV = "POLICYSEARCH_CARTPOLE_NUMPY"  # set to 1: CartPoleBalance.evaluate*/run* take the numpy path (checks)


@dataclass(frozen=True)
class CartPoleConfig:
    """Constants of [RS10] §4.1.1 as PyBrain's ``CartPoleEnvironment``/``BalanceTask`` set them (checked in its code)."""

    gravity: float = 9.81  # PyBrain cartpole.py: g, m/s^2
    pole_half_length: float = 0.5  # PyBrain cartpole.py: l, m
    pole_mass: float = 0.1  # PyBrain cartpole.py: m_p, kg
    cart_mass: float = 1.0  # PyBrain cartpole.py: m_c, kg
    dt: float = 0.02  # PyBrain cartpole.py: control period and RK4 step, s (50 Hz)
    force_scale: float = 50.0  # PyBrain cartpole.py: F = 50 a (actor limits (-50, 50) map a in [-1, 1])
    force_limit: float = 50.0  # PyBrain cartpole.py: F clipped to [-50, 50] N
    n_steps: int = 200  # PyBrain balancetask.py: BalanceTask(env, 200) in all example scripts
    angle_limit: float = 0.7  # PyBrain balancetask.py: failure when |theta| > 0.7 rad
    position_limit: float = 2.4  # PyBrain balancetask.py: failure when |s| > 2.4 m
    centre_angle: float = 0.05  # PyBrain balancetask.py: reward 0 when |theta| < 0.05 ...
    centre_position: float = 0.05  # PyBrain balancetask.py: ... and |s| < 0.05
    init_angle: float = 0.2  # PyBrain balancetask.py: theta_0 ~ U(-0.2, 0.2) rad
    init_position: float = 0.5  # PyBrain balancetask.py: s_0 ~ U(-0.5, 0.5) m
    pybrain2010_compat: bool = False  # PyBrain's 2010 errors: see the module docstring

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
    """``dx/dt`` ``(N, 4)`` for states ``(N, 4)`` and forces ``(N,)`` (N), [BSA83]."""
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
    """Controller input ``(N, 4)``: ``(theta/3, theta_dot/pi, s/pi, s_dot/pi)``, not clipped (PyBrain ``cartpole.py``)."""
    return state / _OBS_SCALE


def initial_states(rng: np.random.Generator, n: int, cfg: CartPoleConfig = CartPoleConfig()) -> np.ndarray:
    """``(n, 4)``: ``theta ~ U(-0.2, 0.2)``, ``s ~ U(-0.5, 0.5)``, velocities 0 (PyBrain ``balancetask.py``).

    Draw order: one ``rng.uniform(size=(n, 2))`` call whose columns are ``[theta, s]``.
    """
    check_int("n", n, 1)
    half = np.array([cfg.init_angle, cfg.init_position])
    draw = rng.uniform(-half, half, size=(n, 2))
    out = np.zeros((n, STATE_DIM))
    out[:, 0], out[:, 2] = draw[:, 0], draw[:, 1]
    return out


def _seeded_initial_states(seeds, cfg: CartPoleConfig) -> np.ndarray:
    """``(N, 4)`` whose row ``i`` is ``initial_states(default_rng(seeds[i]), 1, cfg)[0]``, bit for bit.

    Two scalar ``uniform`` calls per seed draw the same two doubles in the same order and map them
    as the array call does (``low + (high - low) u``), in a third of its time: with the compiled
    episodes, the array call's overhead (~55 us a row) cost more than the episode's physics (~30 us).
    """
    out = np.zeros((len(seeds), STATE_DIM))
    angle, position = cfg.init_angle, cfg.init_position
    for i, seed in enumerate(seeds):
        rng = np.random.default_rng(int(seed))
        out[i, 0] = rng.uniform(-angle, angle)
        out[i, 2] = rng.uniform(-position, position)
    return out


def step_reward(state: np.ndarray, steps_taken: int, cfg: CartPoleConfig = CartPoleConfig()):
    """Reward after a step that reached ``state (N, 4)``; ``steps_taken`` counts it (1 after the first).

    Returns ``(rewards (N,), failed (N,) bool)``: 0 in the centre box, ``-2 (n_steps - steps_taken)``
    on failure, else -1 (PyBrain ``balancetask.py``, in its order: the centre test comes first).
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
    With the defaults every initial state ``initial_states`` draws is balanced for 200 steps without saturating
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
def _rollout(policy, n_episodes, rng, cfg, initial, record, diverge_to_minus_inf=False):
    """The batched episodes. Non-finite actions of live episodes raise ``ValueError``, or, with
    ``diverge_to_minus_inf`` (controllers whose huge parameters overflow), end those episodes
    with return -inf."""
    return _grouped_rollout([(policy, n_episodes)], _start(n_episodes, rng, cfg, initial), cfg, record,
                            diverge_to_minus_inf)[0]


def _start(n_episodes, rng, cfg, initial) -> np.ndarray:
    """``(n_episodes, 4)`` initial states: a copy of ``initial``, or drawn by ``initial_states``."""
    check_int("n_episodes", n_episodes, 1)
    if initial is None:
        return initial_states(rng, n_episodes, cfg)
    x = as_batch("initial", initial, (STATE_DIM,), allow_single=False).copy()
    if x.shape[0] != n_episodes:
        raise ValueError(f"initial must have shape ({n_episodes}, 4) (n_episodes rows), got {x.shape}")
    return x


def _grouped_rollout(groups, x, cfg, record, diverge_to_minus_inf=False) -> list:
    """Episodes of several policies in one numpy batch: ``groups`` is ``[(policy, n)]``, whose
    episodes are consecutive rows of the initial states ``x (sum n, 4)``. A group's policy is
    called, with its own rows, exactly at the steps where one of its episodes lives, as it would
    be alone (a policy that draws noise per call draws the same numbers), and every row's
    arithmetic is its own, so each group's result is the one it gets alone (``_rollout``).
    Returns each group's returns ``(n,)`` or, with ``record``, its ``Episodes``."""
    n, horizon = x.shape[0], cfg.n_steps
    edges = np.cumsum([0] + [count for _, count in groups])
    live = np.ones(n, dtype=bool)
    diverged, terminated = np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)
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
        act = np.zeros((n, 1))
        for (policy, count), start, stop in zip(groups, edges[:-1], edges[1:]):
            if not live[start:stop].any():
                continue  # alone, this group's loop would have ended: its policy is not called again
            mine = np.asarray(policy(obs[start:stop], t), dtype=float)
            if mine.shape != (count, 1):
                raise ValueError(f"policy must return actions of shape ({count}, 1), got {mine.shape} at step {t}")
            act[start:stop] = mine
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
        terminated |= live & failed  # a failure on the last step is a failure too
        live &= ~failed
    returns = rewards.sum(axis=1)
    if diverged.any():
        returns[diverged] = -np.inf
    out = []
    for start, stop in zip(edges[:-1], edges[1:]):
        part = slice(start, stop)
        if not record:
            out.append(returns[part])
            continue
        # an ended episode's state stays put, so its rows hold what they hold alone
        out.append(Episodes(obs_rec[part], act_rec[part], rewards[part], alive[part], terminated[part],
                            ~terminated[part], returns[part], {"states": states[part]}))
    return out


def _kernel_controller(controller) -> tuple[int, int, bool] | None:
    """``(kind, n_hidden, bias)`` for ``cartpole_kernel.episodes`` if the compiled kernel has this
    controller's forward pass written out (exactly these classes: a subclass may override it), else None."""
    if getattr(controller, "n_inputs", None) != STATE_DIM or getattr(controller, "n_outputs", None) != 1:
        return None
    if type(controller) is LinearController:  # kinds: cartpole_kernel.LINEAR, MLP (not imported here: numba)
        return 0, 0, controller.bias
    if type(controller) is MLPController:
        return 1, controller.n_hidden, controller.bias
    return None


def _compiled_episodes(controller, thetas: np.ndarray, initial: np.ndarray, cfg: CartPoleConfig):
    """``(returns (N,), steps taken (N,) int, final states (N, 4))`` of one episode per row of
    ``thetas (N, P)`` from ``initial (N, 4)``, in compiled code; the returns are ``_rollout``'s
    (``record=False, diverge_to_minus_inf=True``). ``controller`` must pass ``_kernel_controller``."""
    from policysearch.tasks import cartpole_kernel  # numba is imported on first use only

    kind, n_hidden, bias = _kernel_controller(controller)
    return cartpole_kernel.episodes(kind, np.ascontiguousarray(thetas, dtype=np.float64), int(n_hidden), bool(bias),
                                    np.ascontiguousarray(initial, dtype=np.float64),
                                    *cartpole_kernel.physics(cfg, _OBS_SCALE))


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
    ``LinearController(4, 1, bias=False)``, ``a = w^T o``) takes its parameters
    from the row. ``config`` fields can be overridden by keyword.

    ``evaluate`` and ``evaluate_seeded`` run a ``LinearController``'s or ``MLPController``'s episodes
    in the compiled kernel (``tasks/cartpole_kernel.py``) at every batch size, and any other
    controller's through the numpy batch (``_rollout``, one controller call per step). Both give
    the same trajectories bit for bit where numpy's ``sin``, ``cos`` and ``tanh`` are libm's (the
    kernel calls libm's). numpy's ``sin``/``cos`` are libm's on x86-64 without AVX-512; its
    ``tanh`` is its own SIMD code, a few ulp from libm's, so an MLP's episodes agree only to
    rounding, which a high-gain controller can amplify over an episode until a termination step
    moves (measured: about 1 return in 100 differs at weights of std 3-10, none at std <= 1).
    ``compiled = False`` on an instance, or the environment variable
    ``POLICYSEARCH_CARTPOLE_NUMPY=1``, forces the numpy path.
    """

    compiled: bool = True  # use the compiled kernel where it covers the controller (see above)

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
        initial = initial_states(rng, thetas.shape[0], self.config)  # the draw _rollout makes
        return self._returns(thetas, initial)

    def evaluate_seeded(self, thetas: np.ndarray, seeds) -> np.ndarray:
        """Returns ``(N,)``; episode ``i`` starts from ``initial_states(default_rng(seeds[i]), 1)``,
        the state ``CartPoleBalanceEnv.reset(seed=seeds[i])`` starts from, so its return depends on
        its row alone (the backends' chunks give bit-identical numbers). Finite or -inf, as ``evaluate``."""
        thetas = as_batch("thetas", thetas, (self.dim,), allow_single=False)
        seeds = check_seeds(seeds, thetas.shape[0])
        return self._returns(thetas, _seeded_initial_states(seeds, self.config))

    def uses_kernel(self) -> bool:
        """Whether ``evaluate``/``evaluate_seeded`` run in the compiled kernel (see the class docstring)."""
        return (self.compiled and os.environ.get(NUMPY_ENV, "0") in ("", "0")
                and _kernel_controller(self.controller) is not None)

    def _returns(self, thetas: np.ndarray, initial: np.ndarray) -> np.ndarray:
        """``(N,)`` returns of the episodes of ``thetas (N, dim)`` from ``initial (N, 4)``."""
        if self.uses_kernel():
            return _compiled_episodes(self.controller, thetas, initial, self.config)[0]
        return _rollout(self._policy(thetas), thetas.shape[0], None, self.config, initial, record=False,
                        diverge_to_minus_inf=True)

    def frames(self, theta, *, width: int = 640, height: int = 480, fps: float = 30, seed: int = 0):
        """``(height, width, 3)`` uint8 frames (``cartpole_frames.draw_episode``) of one episode of
        ``theta (dim,)`` from ``initial_states(default_rng(seed), 1)``: the start of
        ``evaluate_seeded(theta, [seed])`` and of the gym env's ``reset(seed=seed)``."""
        from policysearch.tasks.cartpole_frames import draw_episode

        theta = as_batch("theta", theta, (self.dim,))
        check_int("seed", seed, 0)
        initial = initial_states(np.random.default_rng(seed), 1, self.config)
        episode = _rollout(self._policy(theta), 1, None, self.config, initial, record=True, diverge_to_minus_inf=True)
        yield from draw_episode(episode.info["states"][0], int(episode.alive[0].sum()), self.config, width, height, fps)

    observation_dim = STATE_DIM  # the step-task contract (tasks.base.StepTask)
    action_dim = 1

    def run(self, policy: Callable, n_episodes: int, rng: np.random.Generator, initial=None) -> Episodes:
        """``simulate`` with this task's config: ``Episodes`` of any policy (for step-based learners),
        compiled for the common ``StochasticPolicy`` kinds (``tasks/cartpole_steps.py``), bit for bit."""
        from policysearch.tasks.cartpole_steps import run_groups

        return run_groups(self, [(policy, n_episodes)], _start(n_episodes, rng, self.config, initial))[0]

    def run_many(self, requests) -> list[Episodes]:
        """``[run(policy, n, rng) for policy, n, rng in requests]`` in one batch, bit for bit
        (each ``rng`` draws its initial states in request order, each policy is called as alone):
        the runner's step-based repetitions advance together this way."""
        from policysearch.tasks.cartpole_steps import run_many

        return run_many(self, requests)
