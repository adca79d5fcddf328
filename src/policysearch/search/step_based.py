"""Step-based likelihood-ratio policy gradients: REINFORCE and eNAC over a controller whose actions
an explorer perturbs (``policysearch.policies``).

Both follow their own ask/tell shape: ``policy = learner.ask(rng)`` gives a ``StochasticPolicy``
for ``learner.n_episodes`` episodes, a step task runs it (``task.run(policy, n, rng)`` ->
``Episodes``), and ``learner.tell(episodes)`` updates the controller (and, if learned, the
exploration) parameters from the episodes and the policy's scores alone: a learner knows no task.

Learners: ``StepREINFORCE`` ([Wil92]; [RS10] eq. 7-9, with the baselines of [PS08]) and
``StepENAC`` ([PS08] episodic natural actor-critic: regress returns on
``psi_i = [sum_t gamma^t grad log pi, 1]``).

Caveat: SDE and held noise share one draw across several steps. Their per-step scores ([RS10]
eq. 7-9, 24-27), summed as if the steps were independent, are not the score of the episode's
likelihood: on a T-step bandit with i.i.d. isotropic contexts the per-step SDE REINFORCE estimate
is ``(1 + (T - 1) / O)`` times the true gradient (tests/test_step_based.py), so they need smaller
REINFORCE learning rates than i.i.d. Gaussian noise. Both explorers also offer ``score="exact"``,
the gradient of the log-likelihood of the episode's actions (with SDE unbiased on that bandit:
tests/test_exact_scores.py). It is SDE's default (``score="per-step"`` gives [RS10] eq. 27);
held noise keeps the every-step score by default, as PyBrain computes it.
"""

from __future__ import annotations

import numbers
from dataclasses import asdict, dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from policysearch._validation import as_float_array, check_choice, check_int, check_positive
from policysearch.policies.explorers import EXPLORERS
from policysearch.policies.stochastic import StochasticPolicy, episode_scores
from policysearch.search.base import check_finite_state, check_nonfinite_policy, handle_nonfinite, resolve_config
from policysearch.search.baselines import (
    BASELINES,
    NORMALIZATIONS,
    baseline,
    likelihood_ratio_gradient,
    normalize_gradient,
    normalize_returns,
)
from policysearch.tasks.base import check_episodes

@runtime_checkable
class StepLearner(Protocol):
    """Ask a policy, tell its episodes: the step-based counterpart of ``search.base.Optimizer``."""

    n_episodes: int

    def ask(self, rng: np.random.Generator) -> StochasticPolicy:
        """The explorative policy for the next ``n_episodes`` episodes."""
        ...

    def tell(self, episodes) -> None:
        """Update from the ``Episodes`` that policy produced."""
        ...

    def state_dict(self) -> dict:
        """Everything needed to resume bit-for-bit."""
        ...




def learner_state(learner) -> dict:
    """What every step-based learner's ``state_dict`` holds: config, controller parameters,
    iteration and explorer."""
    return {
        "config": asdict(learner.config),
        "params": learner._params.copy(),
        "iteration": learner.iteration,
        "explorer": learner.explorer.state_dict(),
    }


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
    check_nonfinite_policy(cfg.nonfinite, cfg.penalty)


@dataclass(frozen=True)
class StepREINFORCEConfig:
    """Hyperparameters of ``StepREINFORCE``; defaults are PyBrain's cart-pole script (``cart_reinf.py``)."""

    learning_rate: float = 0.1  # PyBrain GradientDescent.alpha, used unchanged by cart_reinf.py
    n_episodes: int = 50  # cart_reinf.py / cart_enac.py: batch = 50 episodes per update
    baseline: str = "optimal"  # PyBrain Reinforce: per-component variance-optimal ([PS08] §4); "mean" is steadier with SDE
    learn_exploration: bool = False  # [RS10] §2.2: a learned sigma collapses; PyBrain learns it
    exploration_learning_rate: float | None = None  # None: same as learning_rate
    exploration_std_min: float = 1e-6  # clamp sigma >= sigma_min after each update (additive steps can cross 0)
    max_exploration_change: float | None = None  # cap on |delta log sigma| per iteration; None = no cap
    gamma: float = 1.0  # cart-pole returns are undiscounted sums (PyBrain balancetask.py)
    normalize: str = "none"  # off so that learning_rate means what it says ([HW] uses raw returns)
    nonfinite: str = "raise"  # or "penalty": NaN/inf returns replaced (see search.base)
    penalty: float | None = None  # for nonfinite="penalty"; None = worst finite return of the batch

    def __post_init__(self) -> None:
        _check_config(self)
        check_choice("baseline", self.baseline, BASELINES)


@dataclass(frozen=True)
class StepENACConfig:
    """Hyperparameters of ``StepENAC``; defaults are PyBrain's ``cart_enac.py``."""

    learning_rate: float = 0.1  # PyBrain GradientDescent.alpha (checked in its code)
    n_episodes: int = 50  # cart_enac.py: batch = 50 (checked in its code)
    learn_exploration: bool = False  # as StepREINFORCEConfig
    exploration_learning_rate: float | None = None
    exploration_std_min: float = 1e-6
    max_exploration_change: float | None = None
    gamma: float = 1.0  # [PS08] eNAC: psi uses gamma^t; the cart-pole return is undiscounted
    normalize: str = "none"
    nonfinite: str = "raise"
    penalty: float | None = None

    def __post_init__(self) -> None:
        _check_config(self)


class _StepLearner:
    """Shared rollout, scores, update and state of the step-based learners (see the subclasses)."""

    _config_cls: type = StepREINFORCEConfig

    def __init__(self, controller, initial_params, explorer, config=None, **overrides) -> None:
        self.config = resolve_config(self._config_cls, config, overrides)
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

    def ask(self, rng: np.random.Generator) -> StochasticPolicy:
        """The explorative policy for the next ``n_episodes`` episodes; it draws from ``rng``."""
        return StochasticPolicy(self.controller, self._params, self.explorer, self.n_episodes, rng)

    def _returns_and_scores(self, episodes, discount_scores: bool) -> tuple[np.ndarray, np.ndarray]:
        _, _, rewards, alive = check_episodes(episodes)
        discount = self.config.gamma ** np.arange(rewards.shape[1])
        returns = handle_nonfinite(rewards @ discount, self.config.nonfinite, self.config.penalty)
        weights = np.broadcast_to(discount, alive.shape) if discount_scores else None
        scores = episode_scores(self.controller, self._params, self.explorer, episodes, weights,
                                include_exploration=self.config.learn_exploration)
        return normalize_returns(self.config.normalize, returns), scores

    def gradient(self, episodes) -> np.ndarray:
        """The ascent direction ``(n_scores,)``: controller part, then log-std part if learned."""
        raise NotImplementedError

    def update(self, episodes) -> None:
        """One gradient step on the controller (and exploration) parameters from ``episodes``."""
        cfg, n_theta = self.config, self._params.size
        with np.errstate(over="ignore", invalid="ignore"):
            grad = normalize_gradient(cfg.normalize, self.gradient(episodes))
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

    def tell(self, episodes) -> None:
        """Update from the ``Episodes`` of the policy ``ask`` gave (``n_episodes`` of them)."""
        check_episodes(episodes, self.n_episodes)
        self.update(episodes)

    def state_dict(self) -> dict:
        return learner_state(self)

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
    """Episodic REINFORCE ([Wil92]) with action-space exploration ([RS10] eq. 7-9; baselines [PS08]).

    ``g = (1/N) sum_n psi_n (R_n - b)`` with ``psi_n = sum_t grad log pi(a_t^n | s_t^n)`` and
    ``R_n = sum_t gamma^t r_t^n``; ``theta <- theta + alpha g``. Unlike PyBrain's ``Reinforce`` the
    sign is the ascent direction (PyBrain's sign is the descent one) and the score includes ``1/sigma^2`` ([RS10] eq. 8).

    Args:
        controller: ``controller(params (P,), obs (M, O)) -> (M, A)``, ``.jacobian -> (M, A, P)``, ``.n_params``.
        initial_params: ``(P,)``.
        explorer: ``GaussianActionNoise``, ``HeldActionNoise`` or ``StateDependentExploration``.
        config: ``StepREINFORCEConfig``; keyword overrides are accepted too.
    """

    _config_cls = StepREINFORCEConfig

    def gradient(self, episodes) -> np.ndarray:
        returns, scores = self._returns_and_scores(episodes, discount_scores=False)
        self.baseline = baseline(self.config.baseline, scores, returns)
        return likelihood_ratio_gradient(scores, returns, self.baseline)


class StepENAC(_StepLearner):
    """Episodic natural actor-critic ([PS08], episodic natural actor-critic).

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
        coef = np.linalg.lstsq(psi, returns, rcond=None)[0]  # [w; J] = pinv(Psi) R ([PS08])
        self.baseline = float(coef[-1])
        return coef[:-1]
