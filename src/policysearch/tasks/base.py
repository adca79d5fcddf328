"""The task contracts: episodic tasks (``evaluate`` a batch of parameter vectors, with seeded
evaluation for the backends) and step tasks (``run`` a policy, return ``Episodes``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class EpisodicTask(Protocol):
    """A task that scores whole parameter vectors; returns are rewards (bigger is better).

    A task whose optimizer should learn from another return than the one reported (a discounted
    return, evaluated undiscounted as [TH] §4.2 does) returns ``(N, 2)``: column 0 is told to the
    optimizer, column 1 goes into the run's metrics (``learning_and_reported``).

    Optional, for the evaluation backends (see ``evaluate_seeded``): ``deterministic = True``
    when returns use no randomness, or a method ``evaluate_seeded(thetas, seeds)`` whose row
    ``i`` depends only on ``thetas[i]`` and ``seeds[i]``.
    """

    dim: int

    def evaluate(self, thetas: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """``thetas (N, dim)`` -> returns ``(N,)``; batched, no Python loop over N."""
        ...


def check_seeds(seeds, n: int) -> np.ndarray:
    """``seeds`` as an ``(n,)`` array of non-negative integers, or ValueError naming the shape."""
    arr = np.asarray(seeds)
    if arr.shape != (n,) or arr.dtype.kind not in "iu" or (arr.dtype.kind == "i" and np.any(arr < 0)):
        raise ValueError(f"seeds must be ({n},) non-negative integers (one per row of thetas), got {arr.dtype} {arr.shape}")
    return arr


def check_batch(thetas, seeds) -> tuple[np.ndarray, np.ndarray]:
    """``thetas (N, dim)`` as floats and ``seeds (N,)``, or ValueError naming the expected shape."""
    thetas = np.asarray(thetas, dtype=float)
    if thetas.ndim != 2:
        raise ValueError(f"thetas must have shape (N, dim), got {thetas.shape}")
    return thetas, check_seeds(seeds, thetas.shape[0])


def evaluate_seeded(task, thetas: np.ndarray, seeds) -> np.ndarray:
    """Returns ``(N,)`` where row ``i`` depends only on ``thetas[i]`` and ``seeds[i]``.

    That is what lets a backend split a batch into chunks anywhere and still return the same
    numbers. Uses the task's own ``evaluate_seeded`` if it has one, one ``evaluate`` call if the
    task is ``deterministic`` (its rows must then not depend on the batch, as ours don't), and
    otherwise one ``evaluate(thetas[i:i+1], default_rng(seeds[i]))`` per row (correct, but a
    loop over N: give your task an ``evaluate_seeded`` to keep it batched).
    """
    thetas, seeds = check_batch(thetas, seeds)
    if hasattr(task, "evaluate_seeded"):
        returns = task.evaluate_seeded(thetas, seeds)
    elif getattr(task, "deterministic", False):
        returns = task.evaluate(thetas, None)
    else:
        returns = np.concatenate(
            [_one_row(task.evaluate(thetas[i : i + 1], np.random.default_rng(int(s)))) for i, s in enumerate(seeds)]
        ) if len(seeds) else np.zeros(0)
    returns = np.asarray(returns, dtype=float)
    n = thetas.shape[0]
    if returns.shape not in ((n,), (n, 2)):
        raise ValueError(f"{task!r} returned shape {returns.shape} for {n} samples; expected ({n},) "
                         f"(or ({n}, 2): the return to learn from, the return to report)")
    return returns


def _one_row(returns) -> np.ndarray:
    """One sample's result as ``(1,)`` (a scalar or a 1-vector) or ``(1, 2)`` (learning, reported)."""
    returns = np.asarray(returns, dtype=float)
    return returns.reshape(1) if returns.size == 1 else returns.reshape(1, -1)


def learning_and_reported(returns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(learning (N,), reported (N,))`` of an ``evaluate`` result ``(N,)`` or ``(N, 2)``."""
    returns = np.asarray(returns, dtype=float)
    return (returns, returns) if returns.ndim == 1 else (returns[:, 0], returns[:, 1])


# ---- step-based learning: the task runs a policy, the learner reads the episodes -----------------
@runtime_checkable
class Policy(Protocol):
    """A stochastic policy over a batch of episodes: ``policy(observations (N, O), t) -> actions (N, A)``."""

    def __call__(self, observations: np.ndarray, t: int) -> np.ndarray: ...


@runtime_checkable
class StepTask(Protocol):
    """A task that runs whole episodes of any policy and reports every step.

    ``run(policy, n_episodes, rng)`` calls ``policy`` once per time step with all live episodes'
    observations and returns ``Episodes``. A step task also offers ``controller``, the
    deterministic controller its learners perturb by default.
    """

    observation_dim: int
    action_dim: int

    def run(self, policy: Policy, n_episodes: int, rng: np.random.Generator) -> "Episodes": ...


@dataclass(frozen=True)
class Episodes:
    """A batch of N episodes of at most T steps; entries of steps not taken are 0.

    ``terminated`` (failed: the task ended the episode, on any step including the last) and
    ``truncated`` (survived to the time limit) are exclusive; an episode is one or the other.
    ``info`` holds per-episode arrays whose first axis is N (e.g. ``"states"``). Two keys have a
    meaning: ``"final_observations" (N, O)``, the state after the last step of a survived episode
    (step-based REPS continues the last transition there), and ``"reported" (N,)``, what a run
    records of each episode instead of its return (e.g. successful hits).
    """

    observations: np.ndarray  # (N, T, O) observation before the action at step t
    actions: np.ndarray  # (N, T, A) the policy's actions
    rewards: np.ndarray  # (N, T) 0 where no step was taken
    alive: np.ndarray  # (N, T) bool, True where step t was taken
    terminated: np.ndarray  # (N,) bool: ended by failure
    truncated: np.ndarray  # (N,) bool: reached the time limit
    returns: np.ndarray  # (N,) undiscounted sums of the rewards (-inf for a diverged episode)
    info: dict = field(default_factory=dict)

    @property
    def lengths(self) -> np.ndarray:
        """Steps taken per episode ``(N,)``."""
        return np.asarray(self.alive).sum(axis=1)

    def __getstate__(self) -> dict:  # without check_episodes' cache: checkpoints stay their size
        return {key: value for key, value in self.__dict__.items() if key != _CHECKED}


_CHECKED = "_checked"  # where check_episodes keeps its result on the Episodes it checked


def check_episodes(episodes, n: int | None = None):
    """Validated ``(observations (N,T,O), actions (N,T,A), rewards (N,T), alive (N,T) bool)``.

    Entries of steps that were not taken are set to 0 so that they cannot poison the sums.
    Raises ``ValueError`` naming the field and the expected shape. Checked once per ``Episodes``
    (a learner's ``tell`` asks three times: a third of a cart-pole iteration's time): the result is
    kept on the object, its arrays read-only, so every caller sees the same checked arrays.
    """
    if not isinstance(episodes, Episodes):
        raise ValueError(f"a step task's run() must return policysearch.tasks.Episodes, got {type(episodes).__name__}")
    shape = np.shape(episodes.observations)
    if len(shape) != 3 or shape[0] == 0 or (n is not None and shape[0] != n):
        raise ValueError(f"observations must have shape ({n or 'N'}, T, O), got {shape}")
    checked = episodes.__dict__.get(_CHECKED)
    if checked is None:
        checked = _checked_arrays(episodes)
        object.__setattr__(episodes, _CHECKED, checked)  # frozen dataclass: a cache, not a field
    return checked


def _checked_arrays(episodes: Episodes) -> tuple:
    obs, actions = np.asarray(episodes.observations, float), np.asarray(episodes.actions, float)
    rewards, alive = np.asarray(episodes.rewards, float), np.asarray(episodes.alive)
    N, T = obs.shape[:2]
    for name, arr, ndim in (("actions", actions, 3), ("rewards", rewards, 2), ("alive", alive, 2)):
        if arr.ndim != ndim or arr.shape[:2] != (N, T):
            raise ValueError(f"{name} must have shape ({N}, {T}{', A' if ndim == 3 else ''}), got {arr.shape}")
    if alive.dtype != bool:
        raise ValueError(f"alive must be a bool array, got dtype {alive.dtype}")
    for name in ("terminated", "truncated", "returns"):
        if np.shape(getattr(episodes, name)) != (N,):
            raise ValueError(f"{name} must have shape ({N},), got {np.shape(getattr(episodes, name))}")
    if np.any(np.asarray(episodes.terminated) & np.asarray(episodes.truncated)):
        raise ValueError("an episode cannot be both terminated (failed) and truncated (survived)")
    obs, actions = np.where(alive[..., None], obs, 0.0), np.where(alive[..., None], actions, 0.0)
    if not (np.isfinite(obs).all() and np.isfinite(actions).all()):  # the steps not taken are 0 now
        raise ValueError("observations and actions of the steps taken must be finite")
    checked = (obs, actions, np.where(alive, rewards, 0.0), alive.copy())
    for array in checked:
        array.flags.writeable = False
    return checked
