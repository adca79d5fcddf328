"""Step-based likelihood-ratio policy gradients with action-space exploration (spec algorithms.md §10).

A deterministic controller ``f(s; theta)`` is perturbed *in action space* by an explorer:

* ``GaussianActionNoise``: ``a_t = f(s_t) + eps_t``, ``eps_t ~ N(0, sigma^2)`` i.i.d. (§10.1);
* ``HeldActionNoise``: the same, but ``eps`` is redrawn with probability ``p`` per step and
  held otherwise ([RS10] Fig. 6, §10.3);
* ``StateDependentExploration``: ``a = f(s) + Theta_hat s`` with ``Theta_hat_ji ~ N(0, sigma_hat_ji^2)``
  drawn once per episode (SDE, [RS10] eq. 24-27, §10.2).

Each explorer returns the per-step score with respect to the mean action, ``d log pi / d f``
``(N, T, A)``, which the learner chains through ``controller.jacobian`` (``(M, A, P)``) into
``grad_theta log pi``, and the episode-summed score with respect to its own parameters, which are
always the *logs* of its standard deviations (so additive updates keep them positive, §2.3).

Learners: ``StepREINFORCE`` (§10.1 with the baselines of §2.1 over episode-summed scores) and
``StepENAC`` (§2.4: regress returns on ``psi_i = [sum_t gamma^t grad log pi, 1]``). A task is any
object with ``run(policy, n_episodes, rng) -> Episodes`` where ``policy(obs (N, O), t) -> (N, A)``
and Episodes has ``observations (N, T, O)``, ``actions (N, T, A)``, ``rewards (N, T)``,
``alive (N, T)`` and ``returns (N,)``.

Caveat: SDE and held noise share one draw across several steps, yet their per-step scores are
summed as if the steps were independent (as the spec and [RS10] prescribe). That sum is not the
score of the episode's likelihood: on a T-step bandit with i.i.d. isotropic contexts the SDE
REINFORCE estimate is ``(1 + (T - 1) / O)`` times the true gradient (tests/test_step_based.py), so
these explorers need smaller REINFORCE learning rates than i.i.d. Gaussian noise.
"""

from __future__ import annotations

import numbers
from dataclasses import asdict, dataclass, replace

import numpy as np

from policysearch._validation import as_float_array, check_choice, check_int, check_positive, check_std
from policysearch.search.base import NONFINITE_POLICIES, check_finite_state, handle_nonfinite

BASELINES = ("none", "mean", "optimal")
NORMALIZATIONS = ("none", "gradient-norm", "standardize-returns")
VARIANCE_FLOOR = 1e-12  # §10.2: guard sigma_j^2(s) >= 1e-12 (a zero state means zero exploration)
PYBRAIN_NORMAL_STD = 1.0  # PyBrain NormalExplorer(sigma=0.): expln(0) = 1
PYBRAIN_SDE_STD = float(np.exp(-2.0))  # PyBrain StateDependentExplorer(sigma=-2.): expln(-2) = e^-2 ~ 0.135


def _positive_std(std, shape: tuple[int, ...]) -> np.ndarray:
    if len(shape) == 2:
        try:
            per_action = np.shape(std) == shape[:1]
        except ValueError:  # ragged nested lists: check_std names the problem
            per_action = False
        if per_action:  # one std per action, shared by all inputs (PyBrain's SDE shape)
            return np.array(np.broadcast_to(check_std(std, shape[:1])[:, None], shape))
    return check_std(std, shape, broadcast=True)


def _check_rows(name: str, value, width: int, n: int | None = None) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != width or (n is not None and arr.shape[0] != n):
        rows = "N" if n is None else str(n)
        raise ValueError(f"{name} must have shape ({rows}, {width}), got {arr.shape}")
    return arr


def _weights(alive, weights) -> np.ndarray:
    alive = np.asarray(alive, dtype=bool)
    return alive.astype(float) if weights is None else np.where(alive, np.asarray(weights, dtype=float), 0.0)


class GaussianActionNoise:
    """``a_t = f(s_t) + sigma * z_t``, ``z_t ~ N(0, I)`` i.i.d. per step (§10.1).

    Args:
        n_actions: action dimension ``A``.
        std: initial ``sigma``, scalar or ``(A,)``; ``params`` is ``log sigma (A,)``.
    """

    def __init__(self, n_actions: int = 1, std=PYBRAIN_NORMAL_STD) -> None:
        check_int("n_actions", n_actions, 1)
        self.n_actions = int(n_actions)
        self.set_params(np.log(_positive_std(std, (self.n_actions,))))

    @property
    def n_params(self) -> int:
        return self._log_std.size

    @property
    def params(self) -> np.ndarray:
        return self._log_std.ravel().copy()

    def set_params(self, params) -> None:
        params = np.asarray(params, dtype=float)
        shape = getattr(self, "_log_std", params).shape
        if params.size != int(np.prod(shape)) or not np.all(np.isfinite(params)):
            raise ValueError(f"exploration params must be {int(np.prod(shape))} finite log-stds, got {params!r}")
        self._log_std = params.reshape(shape).copy()

    @property
    def std(self) -> np.ndarray:
        return np.exp(self._log_std)

    def begin(self, rng: np.random.Generator, n_episodes: int) -> None:
        """Start ``n_episodes`` episodes (i.i.d. noise needs no per-episode draws)."""

    def perturb(self, rng: np.random.Generator, mean_actions, obs, t: int) -> np.ndarray:
        """Explorative actions ``(N, A)`` around the controller outputs ``mean_actions (N, A)``."""
        mean_actions = _check_rows("mean_actions", mean_actions, self.n_actions)
        return mean_actions + self.std * rng.standard_normal(mean_actions.shape)

    def score(self, obs, actions, mean_actions, alive, weights=None) -> tuple[np.ndarray, np.ndarray]:
        """Scores of the actions ``(N, T, A)``; ``weights (N, T)`` (default: ``alive``) scale each step.

        Returns ``d log pi_t / d f_t`` per step ``(N, T, A)`` and ``sum_t w_t d log pi_t / d log sigma``
        ``(N, A)``: eq. 7-9 of [RS10], ``((a - f)^2 - sigma^2) / sigma^3`` times ``sigma`` for log sigma.
        """
        w = self._step_mask(_weights(alive, weights))
        diff, var = np.asarray(actions) - np.asarray(mean_actions), self.std**2
        score_mean = w[..., None] * diff / var
        score_log_std = np.einsum("nt,nta->na", w, diff**2 / var - 1.0)
        return score_mean, score_log_std

    def _step_mask(self, w: np.ndarray) -> np.ndarray:
        return w

    def _kwargs(self) -> dict:
        return {"n_actions": self.n_actions}

    def state_dict(self) -> dict:
        return {"type": type(self).__name__, "kwargs": self._kwargs(), "params": self.params}

    @classmethod
    def from_state_dict(cls, state: dict):
        explorer = cls(**state["kwargs"])
        explorer.set_params(np.asarray(state["params"], dtype=float))
        return explorer


class HeldActionNoise(GaussianActionNoise):
    """Gaussian action noise redrawn with probability ``p`` per step, else held ([RS10] Fig. 6, §10.3).

    With ``score_only_at_resampling=False`` (the spec's default, what PyBrain's REINFORCE with a
    noise-holding explorer computes) every step contributes the §10.1 score of its held noise;
    with ``True`` only the steps that drew fresh noise do. ``p = 1`` is ``GaussianActionNoise``
    draw for draw.
    """

    def __init__(
        self, n_actions: int = 1, std=PYBRAIN_NORMAL_STD, p: float = 0.25, score_only_at_resampling: bool = False
    ) -> None:
        # default p = 0.25: [RS10] Fig. 6, as fast as 0.125 and the faster of the tried {1, .5, .25, .125}
        if isinstance(p, bool) or not isinstance(p, numbers.Real) or not 0.0 < float(p) <= 1.0:
            raise ValueError(f"p (perturbation probability) must be a number in (0, 1], got {p!r}")
        if not isinstance(score_only_at_resampling, (bool, np.bool_)):
            raise ValueError(f"score_only_at_resampling must be True or False, got {score_only_at_resampling!r}")
        super().__init__(n_actions, std)
        self.p, self.score_only_at_resampling = float(p), bool(score_only_at_resampling)
        self._held, self._resampled = None, []

    def begin(self, rng: np.random.Generator, n_episodes: int) -> None:
        self._held, self._resampled = None, []

    def perturb(self, rng: np.random.Generator, mean_actions, obs, t: int) -> np.ndarray:
        mean_actions = _check_rows("mean_actions", mean_actions, self.n_actions)
        n = mean_actions.shape[0]
        if t == 0 or self._held is None or self._held.shape != mean_actions.shape:
            self._held, self._resampled, fresh_rows = None, [], np.ones(n, dtype=bool)
        else:  # no uniform draw at p = 1, so the stream equals GaussianActionNoise's
            fresh_rows = np.ones(n, dtype=bool) if self.p == 1.0 else rng.random(n) < self.p
        fresh = rng.standard_normal(mean_actions.shape)
        self._held = fresh if self._held is None else np.where(fresh_rows[:, None], fresh, self._held)
        self._resampled.append(fresh_rows)
        return mean_actions + self.std * self._held

    def _step_mask(self, w: np.ndarray) -> np.ndarray:
        if not self.score_only_at_resampling:
            return w
        n, steps = w.shape
        if not self._resampled or self._resampled[0].shape[0] != n or len(self._resampled) > steps:
            raise ValueError("score_only_at_resampling needs score() right after a rollout of the same episodes")
        mask = np.zeros((n, steps), dtype=bool)
        mask[:, : len(self._resampled)] = np.stack(self._resampled, axis=1)
        return w * mask

    def _kwargs(self) -> dict:
        return {"n_actions": self.n_actions, "p": self.p, "score_only_at_resampling": self.score_only_at_resampling}


class StateDependentExploration(GaussianActionNoise):
    """SDE: ``a = f(s) + Theta_hat s`` with ``Theta_hat_ji ~ N(0, sigma_hat_ji^2)`` per episode (§10.2).

    Args:
        n_inputs: state (observation) dimension ``O``; add a constant input for a bias term.
        n_actions: action dimension ``A``.
        std: initial ``sigma_hat``: scalar, ``(A,)`` (one per action) or ``(A, O)``; ``params`` is
            ``log sigma_hat`` flattened row-major, ``(A * O,)``.
    """

    def __init__(self, n_inputs: int = 4, n_actions: int = 1, std=PYBRAIN_SDE_STD) -> None:
        check_int("n_inputs", n_inputs, 1)
        check_int("n_actions", n_actions, 1)
        self.n_inputs, self.n_actions = int(n_inputs), int(n_actions)
        self.set_params(np.log(_positive_std(std, (self.n_actions, self.n_inputs))))
        self._theta_hat = None

    def begin(self, rng: np.random.Generator, n_episodes: int) -> None:
        """Draw one exploration matrix per episode, ``(N, A, O)`` ([RS10] eq. 24)."""
        self._theta_hat = self.std * rng.standard_normal((n_episodes, self.n_actions, self.n_inputs))

    def perturb(self, rng: np.random.Generator, mean_actions, obs, t: int) -> np.ndarray:
        if self._theta_hat is None:
            raise ValueError("StateDependentExploration.perturb() before begin(): draw the episodes' matrices first")
        n = self._theta_hat.shape[0]
        mean_actions = _check_rows("mean_actions", mean_actions, self.n_actions, n)
        obs = _check_rows("obs", obs, self.n_inputs, n)
        return mean_actions + np.einsum("nao,no->na", self._theta_hat, obs)

    def score(self, obs, actions, mean_actions, alive, weights=None) -> tuple[np.ndarray, np.ndarray]:
        """As ``GaussianActionNoise.score`` with ``sigma_j^2(s) = sum_i (s_i sigma_hat_ji)^2`` ([RS10] eq. 25).

        The exploration part is ``sum_t w_t ((a_j - f_j)^2 - sigma_j^2) / sigma_j^4 s_i^2 sigma_hat_ji``
        ([RS10] eq. 27) times ``sigma_hat_ji`` (log parameterisation), flattened to ``(N, A * O)``.
        """
        w = _weights(alive, weights)
        s2 = np.asarray(obs, dtype=float) ** 2
        diff = np.asarray(actions) - np.asarray(mean_actions)
        sigma_hat = self.std
        var = np.maximum(s2 @ (sigma_hat**2).T, VARIANCE_FLOOR)  # (N, T, A)
        score_mean = w[..., None] * diff / var
        coef = w[..., None] * (diff**2 - var) / var**2
        score_sigma_hat = np.einsum("nta,nto->nao", coef, s2) * sigma_hat  # eq. 27
        return score_mean, (score_sigma_hat * sigma_hat).reshape(len(w), -1)

    def _kwargs(self) -> dict:
        return {"n_inputs": self.n_inputs, "n_actions": self.n_actions}


EXPLORERS = {cls.__name__: cls for cls in (GaussianActionNoise, HeldActionNoise, StateDependentExploration)}


def check_episodes(episodes, n: int | None = None):
    """Validated ``(observations (N,T,O), actions (N,T,A), rewards (N,T), alive (N,T) bool)``.

    Entries of steps that were not taken are set to 0 so that they cannot poison the sums.
    """
    try:
        obs, actions = np.asarray(episodes.observations, float), np.asarray(episodes.actions, float)
        rewards, alive = np.asarray(episodes.rewards, float), np.asarray(episodes.alive)
    except AttributeError as err:
        raise ValueError(f"task.run must return Episodes with observations, actions, rewards, alive: {err}") from None
    if obs.ndim != 3 or obs.shape[0] == 0 or (n is not None and obs.shape[0] != n):
        raise ValueError(f"observations must have shape ({n or 'N'}, T, O), got {obs.shape}")
    N, T = obs.shape[:2]
    for name, arr, ndim in (("actions", actions, 3), ("rewards", rewards, 2), ("alive", alive, 2)):
        if arr.ndim != ndim or arr.shape[:2] != (N, T):
            raise ValueError(f"{name} must have shape ({N}, {T}{', A' if ndim == 3 else ''}), got {arr.shape}")
    if alive.dtype != bool:
        raise ValueError(f"alive must be a bool array, got dtype {alive.dtype}")
    if not (np.all(np.isfinite(obs[alive])) and np.all(np.isfinite(actions[alive]))):
        raise ValueError("observations and actions of the steps taken must be finite")
    obs, actions = np.where(alive[..., None], obs, 0.0), np.where(alive[..., None], actions, 0.0)
    return obs, actions, np.where(alive, rewards, 0.0), alive


def episode_scores(controller, params, explorer, episodes, weights=None, include_exploration=True) -> np.ndarray:
    """Episode-summed scores ``sum_t w_t grad log pi(a_t | s_t)``, ``(N, P [+ n_expl])``.

    ``grad_theta log pi_t = J_f(s_t)^T d log pi_t / d f_t`` (§10.1), ``J_f`` from ``controller.jacobian``.
    """
    obs, actions, _, alive = check_episodes(episodes)
    params = np.asarray(params, dtype=float)
    n, steps, n_act = actions.shape
    taken = obs[alive]  # (M, O): the controller is evaluated only where a step was taken
    mean_actions = np.zeros_like(actions)
    mean_actions[alive] = controller(params, taken)
    score_mean, score_expl = explorer.score(obs, actions, mean_actions, alive, weights)
    jac = np.asarray(controller.jacobian(params, taken), dtype=float)
    if jac.shape != (len(taken), n_act, params.size):
        raise ValueError(f"controller.jacobian must return shape {(len(taken), n_act, params.size)}, got {jac.shape}")
    per_step = np.zeros((n, steps, params.size))
    per_step[alive] = np.einsum("map,ma->mp", jac, score_mean[alive])
    theta_scores = per_step.sum(axis=1)
    return np.hstack([theta_scores, score_expl]) if include_exploration else theta_scores


def _check_config(cfg) -> None:
    check_positive("learning_rate", cfg.learning_rate)
    check_int("n_episodes", cfg.n_episodes, 2)
    if not isinstance(cfg.learn_exploration, (bool, np.bool_)):
        raise ValueError(f"learn_exploration must be True or False, got {cfg.learn_exploration!r}")
    for name in ("exploration_learning_rate", "max_exploration_change"):
        if getattr(cfg, name) is not None:
            check_positive(name, getattr(cfg, name))
    check_positive("exploration_std_min", cfg.exploration_std_min)
    if isinstance(cfg.gamma, bool) or not (isinstance(cfg.gamma, numbers.Real) and 0.0 < cfg.gamma <= 1.0):
        raise ValueError(f"gamma must be a number in (0, 1], got {cfg.gamma!r}")
    check_choice("normalize", cfg.normalize, NORMALIZATIONS)
    check_choice("nonfinite", cfg.nonfinite, NONFINITE_POLICIES)


@dataclass(frozen=True)
class StepREINFORCEConfig:
    """Hyperparameters of ``StepREINFORCE``; defaults are PyBrain's cart-pole script (``cart_reinf.py``)."""

    learning_rate: float = 0.1  # PyBrain GradientDescent.alpha, used unchanged by cart_reinf.py
    n_episodes: int = 50  # cart_reinf.py / cart_enac.py: batch = 50 episodes per update
    baseline: str = "optimal"  # PyBrain Reinforce: per-component variance-optimal (§2.1); "mean" is steadier with SDE
    learn_exploration: bool = False  # [RS10] §2.2: a learned sigma collapses; PyBrain learns it
    exploration_learning_rate: float | None = None  # None: same as learning_rate
    exploration_std_min: float = 1e-6  # §2.3: clamp sigma >= sigma_min after each update
    max_exploration_change: float | None = None  # cap on |delta log sigma| per iteration; None = no cap
    gamma: float = 1.0  # cart-pole returns are undiscounted sums (benchmarks.md §1.2)
    normalize: str = "none"  # off so that learning_rate means what it says (§2.2)
    nonfinite: str = "raise"  # or "penalty": NaN/inf returns replaced (see search.base)
    penalty: float | None = None  # for nonfinite="penalty"; None = worst finite return of the batch

    def __post_init__(self) -> None:
        _check_config(self)
        check_choice("baseline", self.baseline, BASELINES)


@dataclass(frozen=True)
class StepENACConfig:
    """Hyperparameters of ``StepENAC``; defaults are PyBrain's ``cart_enac.py`` (spec §2.4)."""

    learning_rate: float = 0.1  # PyBrain GradientDescent.alpha (spec §2.4, verified)
    n_episodes: int = 50  # cart_enac.py: batch = 50 (spec §2.4, verified)
    learn_exploration: bool = False  # as StepREINFORCEConfig
    exploration_learning_rate: float | None = None
    exploration_std_min: float = 1e-6
    max_exploration_change: float | None = None
    gamma: float = 1.0  # §2.4: psi uses gamma^t; the cart-pole return is undiscounted
    normalize: str = "none"
    nonfinite: str = "raise"
    penalty: float | None = None

    def __post_init__(self) -> None:
        _check_config(self)


class _StepLearner:
    """Shared rollout, scores, update and state of the step-based learners (see the subclasses)."""

    _config_cls: type = StepREINFORCEConfig

    def __init__(self, controller, initial_params, explorer, config=None, **overrides) -> None:
        base = config or self._config_cls()
        if not isinstance(base, self._config_cls):
            raise TypeError(f"config must be a {self._config_cls.__name__}, got {type(base).__name__}")
        self.config = replace(base, **overrides) if overrides else base
        expected = f"{controller.n_params} finite numbers (controller.n_params)"
        params = as_float_array("initial_params", initial_params, expected)
        if params.shape != (controller.n_params,) or not np.all(np.isfinite(params)):
            shown = f"shape {params.shape}" if params.shape != (controller.n_params,) else "non-finite values"
            raise ValueError(f"initial_params must be {expected}, got {shown}")
        if np.any(explorer.std < self.config.exploration_std_min):
            raise ValueError(
                f"initial exploration std must be >= exploration_std_min = {self.config.exploration_std_min}"
            )
        self.controller, self.explorer, self._params = controller, explorer, params
        self.n_episodes = self.config.n_episodes
        self.iteration = 0
        self.last_gradient: np.ndarray | None = None
        self.baseline: np.ndarray | float | None = None

    @property
    def mean(self) -> np.ndarray:
        """Current controller parameters ``(P,)``."""
        return self._params.copy()

    @property
    def std(self) -> np.ndarray:
        """Current exploration standard deviations, flattened."""
        return self.explorer.std.ravel().copy()

    @property
    def n_scores(self) -> int:
        return self._params.size + (self.explorer.n_params if self.config.learn_exploration else 0)

    def rollout(self, task, rng: np.random.Generator):
        """Run ``n_episodes`` explorative episodes: ``task.run(policy, N, rng)`` -> Episodes."""
        self.explorer.begin(rng, self.n_episodes)
        params, controller, explorer = self._params.copy(), self.controller, self.explorer

        def policy(obs, t):
            return explorer.perturb(rng, controller(params, obs), obs, t)

        return task.run(policy, self.n_episodes, rng)

    def _returns_and_scores(self, episodes, discount_scores: bool) -> tuple[np.ndarray, np.ndarray]:
        _, _, rewards, alive = check_episodes(episodes)
        discount = self.config.gamma ** np.arange(rewards.shape[1])
        returns = handle_nonfinite(rewards @ discount, self.config.nonfinite, self.config.penalty)
        weights = np.broadcast_to(discount, alive.shape) if discount_scores else None
        scores = episode_scores(
            self.controller,
            self._params,
            self.explorer,
            episodes,
            weights,
            include_exploration=self.config.learn_exploration,
        )
        if self.config.normalize == "standardize-returns":
            spread = returns.std()
            returns = (returns - returns.mean()) / (spread if spread > 0 else 1.0)
        return returns, scores

    def gradient(self, episodes) -> np.ndarray:
        """The ascent direction ``(n_scores,)``: controller part, then log-std part if learned."""
        raise NotImplementedError

    def update(self, episodes) -> None:
        """One gradient step on the controller (and exploration) parameters from ``episodes``."""
        cfg, n_theta = self.config, self._params.size
        with np.errstate(over="ignore", invalid="ignore"):
            grad = self.gradient(episodes)
            if cfg.normalize == "gradient-norm":
                norm = np.linalg.norm(grad)
                grad = grad / norm if norm > 0 else grad
            params = self._params + cfg.learning_rate * grad[:n_theta]
            log_std = self.explorer.params
            if cfg.learn_exploration:
                step = (cfg.exploration_learning_rate or cfg.learning_rate) * grad[n_theta:]
                if cfg.max_exploration_change is not None:  # trust region: raw returns can be huge
                    step = np.clip(step, -cfg.max_exploration_change, cfg.max_exploration_change)
                log_std = np.maximum(log_std + step, np.log(cfg.exploration_std_min))
        check_finite_state(type(self).__name__, params=params, exploration_log_std=log_std, gradient=grad)
        self._params = params
        self.explorer.set_params(log_std)
        self.last_gradient = grad
        self.iteration += 1

    def iterate(self, task, rng: np.random.Generator) -> np.ndarray:
        """Roll out a batch, update, and return the batch's undiscounted returns ``(N,)``."""
        episodes = self.rollout(task, rng)
        check_episodes(episodes, self.n_episodes)
        self.update(episodes)
        return np.asarray(episodes.returns, dtype=float)

    def state_dict(self) -> dict:
        return {
            "config": asdict(self.config),
            "params": self._params.copy(),
            "iteration": self.iteration,
            "explorer": self.explorer.state_dict(),
        }

    @classmethod
    def from_state_dict(cls, state: dict, controller):
        """Rebuild from ``state_dict()`` (plain data allowed); the controller is passed in again."""
        spec = state["explorer"]
        if spec["type"] not in EXPLORERS:
            raise ValueError(f"unknown explorer type {spec['type']!r}; known: {', '.join(EXPLORERS)}")
        explorer = EXPLORERS[spec["type"]].from_state_dict(spec)
        learner = cls(
            controller, np.asarray(state["params"], dtype=float), explorer, cls._config_cls(**state["config"])
        )
        learner.iteration = int(state["iteration"])
        return learner


class StepREINFORCE(_StepLearner):
    """Episodic REINFORCE (Williams 1992) with action-space exploration (§10.1, baselines §2.1).

    ``g = (1/N) sum_n psi_n (R_n - b)`` with ``psi_n = sum_t grad log pi(a_t^n | s_t^n)`` and
    ``R_n = sum_t gamma^t r_t^n``; ``theta <- theta + alpha g``. Unlike PyBrain's ``Reinforce`` the
    sign is the ascent direction (§2.1 caveat) and the score includes ``1/sigma^2`` (§10.1).

    Args:
        controller: ``controller(params (P,), obs (M, O)) -> (M, A)``, ``.jacobian -> (M, A, P)``, ``.n_params``.
        initial_params: ``(P,)``.
        explorer: ``GaussianActionNoise``, ``HeldActionNoise`` or ``StateDependentExploration``.
        config: ``StepREINFORCEConfig``; keyword overrides are accepted too.
    """

    _config_cls = StepREINFORCEConfig

    def gradient(self, episodes) -> np.ndarray:
        returns, scores = self._returns_and_scores(episodes, discount_scores=False)
        if self.config.baseline == "none":
            baseline = 0.0
        elif self.config.baseline == "mean":
            baseline = float(np.mean(returns))
        else:  # b_k = sum_i psi_ik^2 R_i / sum_i psi_ik^2 (Peters & Schaal 2008, §2.1); mean where psi_k = 0
            weight = scores**2
            total = weight.sum(axis=0)
            baseline = np.divide(weight.T @ returns, total, out=np.full(total.shape, np.mean(returns)), where=total > 0)
        self.baseline = baseline
        return np.mean(scores * (returns[:, None] - baseline), axis=0)


class StepENAC(_StepLearner):
    """Episodic natural actor-critic (Peters & Schaal 2008; spec §2.4).

    Solves ``R ~ Psi [w; J]`` by least squares with rows ``psi_n = [sum_t gamma^t grad log pi_t, 1]``
    and targets ``R_n = sum_t gamma^t r_t``; ``w`` is the natural gradient, ``J`` (``self.baseline``)
    the average return; ``theta <- theta + alpha w``. Needs ``N > dim(psi) = n_scores + 1``.
    Arguments as ``StepREINFORCE`` with a ``StepENACConfig``.
    """

    _config_cls = StepENACConfig

    def __init__(self, controller, initial_params, explorer, config=None, **overrides) -> None:
        super().__init__(controller, initial_params, explorer, config, **overrides)
        if self.n_episodes <= self.n_scores + 1:
            raise ValueError(self._too_few(self.n_episodes))

    def _too_few(self, n: int) -> str:
        return (
            f"StepENAC needs n_episodes > dim(psi) = {self.n_scores + 1} ({self._params.size} controller "
            f"params{' + exploration params' if self.config.learn_exploration else ''} + 1), got {n}"
        )

    def gradient(self, episodes) -> np.ndarray:
        returns, scores = self._returns_and_scores(episodes, discount_scores=True)
        if len(returns) <= scores.shape[1] + 1:
            raise ValueError(self._too_few(len(returns)))
        psi = np.hstack([scores, np.ones((len(returns), 1))])
        coef = np.linalg.lstsq(psi, returns, rcond=None)[0]  # [w; J] = pinv(Psi) R (§2.4)
        self.baseline = float(coef[-1])
        return coef[:-1]
