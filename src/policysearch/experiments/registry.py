"""Names the CLI and presets use for tasks and optimizers."""

from __future__ import annotations

import inspect
from dataclasses import fields

import numpy as np

from policysearch.search.cmaes import CMAES, CMAESConfig
from policysearch.search.finite_differences import FiniteDifferences, FiniteDifferencesConfig
from policysearch.search.nes import SNES, XNES, SNESConfig, XNESConfig
from policysearch.search.pgpe import PGPE, PGPEConfig
from policysearch.search.policy_gradient import PolicyGradient, PolicyGradientConfig
from policysearch.search.reps import REPS, REPSConfig
from policysearch.search.step_based import (
    GaussianActionNoise,
    HeldActionNoise,
    StateDependentExploration,
    StepENAC,
    StepENACConfig,
    StepREINFORCE,
    StepREINFORCEConfig,
)
from policysearch.search.weighted import PIBB, RWR, PIBBConfig, PoWER, PoWERConfig, RWRConfig
from policysearch.tasks.ball_throw import BallThrow
from policysearch.tasks.cartpole import CartPoleBalance
from policysearch.tasks.functions import FUNCTIONS

TASKS = {"ball-throw": BallThrow, "cart-pole": CartPoleBalance, **FUNCTIONS}
OPTIMIZERS = {
    "policy-gradient": (PolicyGradient, PolicyGradientConfig),
    "pgpe": (PGPE, PGPEConfig),
    "xnes": (XNES, XNESConfig),
    "snes": (SNES, SNESConfig),
    "finite-differences": (FiniteDifferences, FiniteDifferencesConfig),
    "cmaes": (CMAES, CMAESConfig),
    "reps": (REPS, REPSConfig),
    "rwr": (RWR, RWRConfig),
    "power": (PoWER, PoWERConfig),
    "pibb": (PIBB, PIBBConfig),
}


# Step-based learners explore in action space inside the episode; they run on tasks that
# expose ``controller`` and ``run(policy, n_episodes, rng)`` (the cart-pole), via ``iterate``.
STEP_LEARNERS = {"reinforce": (StepREINFORCE, StepREINFORCEConfig), "enac": (StepENAC, StepENACConfig)}
EXPLORERS = {"gaussian": GaussianActionNoise, "held": HeldActionNoise, "sde": StateDependentExploration}


def make_task(name: str, options: dict):
    if name not in TASKS:
        raise ValueError(f"unknown task {name!r}; available: {', '.join(TASKS)}")
    cls = TASKS[name]
    params = inspect.signature(cls).parameters
    takes_any = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())
    allowed = [p for p, spec in params.items() if spec.kind is not inspect.Parameter.VAR_KEYWORD]
    unknown = set(options) - set(allowed)
    if unknown and not takes_any:
        raise ValueError(f"task {name!r}: unknown options {sorted(unknown)}; allowed: {allowed}")
    try:
        return cls(**options)
    except TypeError as exc:  # e.g. an unknown configuration field passed through **overrides
        raise ValueError(f"task {name!r}: {exc}") from None


def make_optimizer(name: str, options: dict, dim: int, initial_mean, initial_std, task=None):
    """An optimizer by name. ``initial_std`` is the parameter-space std, or for a step-based
    learner the action-space exploration std (options ``exploration`` and ``exploration_options``
    choose the explorer)."""
    if name in STEP_LEARNERS:
        return _make_step_learner(name, dict(options), dim, initial_mean, initial_std, task)
    if name not in OPTIMIZERS:
        raise ValueError(f"unknown optimizer {name!r}; available: {', '.join([*OPTIMIZERS, *STEP_LEARNERS])}")
    cls, config_cls = OPTIMIZERS[name]
    allowed = [f.name for f in fields(config_cls)]
    unknown = set(options) - set(allowed)
    if unknown:
        raise ValueError(f"optimizer {name!r}: unknown options {sorted(unknown)}; allowed: {allowed}")
    return cls(_vector("initial_mean", initial_mean, dim), _vector("initial_std", initial_std, dim), config_cls(**options))


def restore_optimizer(name: str, state: dict, task=None):
    """An optimizer rebuilt from its ``state_dict()`` (plain JSON data allowed), for resuming."""
    if name in STEP_LEARNERS:
        return STEP_LEARNERS[name][0].from_state_dict(state, task.controller)
    if name not in OPTIMIZERS:
        raise ValueError(f"unknown optimizer {name!r}; available: {', '.join([*OPTIMIZERS, *STEP_LEARNERS])}")
    return OPTIMIZERS[name][0].from_state_dict(state)


def _vector(name: str, value, dim: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape not in ((), (dim,)):
        raise ValueError(f"{name} must be a number or a list of {dim} numbers (the task's dim), got shape {arr.shape}")
    return np.broadcast_to(arr, (dim,)).copy()


def _make_step_learner(name: str, options: dict, dim: int, initial_mean, initial_std, task):
    controller = getattr(task, "controller", None)
    if controller is None or not hasattr(task, "run"):
        raise ValueError(f"optimizer {name!r} explores in action space and needs a step-based task (cart-pole), got {task!r}")
    explorer_name = options.pop("exploration", "gaussian")
    if explorer_name not in EXPLORERS:
        raise ValueError(f"unknown exploration {explorer_name!r}; available: {', '.join(EXPLORERS)}")
    explorer_options = dict(options.pop("exploration_options", {}))
    if explorer_name == "sde":
        explorer_options.setdefault("n_inputs", controller.n_inputs)
    explorer = EXPLORERS[explorer_name](n_actions=controller.n_outputs, std=initial_std, **explorer_options)
    cls, config_cls = STEP_LEARNERS[name]
    allowed = [f.name for f in fields(config_cls)] + ["exploration", "exploration_options"]
    unknown = set(options) - set(allowed)
    if unknown:
        raise ValueError(f"optimizer {name!r}: unknown options {sorted(unknown)}; allowed: {allowed}")
    return cls(controller, _vector("initial_mean", initial_mean, dim), explorer, config_cls(**options))
