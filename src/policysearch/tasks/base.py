"""The episodic-task protocol every optimizer works against, and seeded evaluation."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class EpisodicTask(Protocol):
    """A task that scores whole parameter vectors; returns are rewards (bigger is better).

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
            [np.asarray(task.evaluate(thetas[i : i + 1], np.random.default_rng(int(s))), dtype=float).reshape(1)
             for i, s in enumerate(seeds)]
        ) if len(seeds) else np.zeros(0)
    returns = np.asarray(returns, dtype=float)
    if returns.shape != (thetas.shape[0],):
        raise ValueError(f"{task!r} returned shape {returns.shape} for {thetas.shape[0]} samples; expected ({thetas.shape[0]},)")
    return returns
