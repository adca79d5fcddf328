"""The ask/tell optimizer protocol and the bookkeeping every optimizer shares."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from policysearch._validation import check_choice
from policysearch.errors import NonFiniteError

NONFINITE_POLICIES = ("raise", "penalty")


@runtime_checkable
class Optimizer(Protocol):
    """Ask/tell search (as pycma and evosax): returns are maximised."""

    mean: np.ndarray

    def ask(self, rng: np.random.Generator) -> np.ndarray:
        """Parameter vectors to evaluate next, ``(N, dim)``."""
        ...

    def tell(self, thetas: np.ndarray, returns: np.ndarray) -> None:
        """Update from the returns ``(N,)`` of the vectors ``ask`` gave."""
        ...

    def state_dict(self) -> dict:
        """Everything needed to resume bit-for-bit."""
        ...


def check_tell(asked: np.ndarray | None, thetas, returns) -> tuple[np.ndarray, np.ndarray]:
    """Validate a ``tell``: ``thetas`` must be exactly what ``ask`` returned, returns ``(N,)``."""
    if asked is None:
        raise ValueError("tell() called before ask(): ask for samples, evaluate them, then tell their returns")
    thetas = np.asarray(thetas, dtype=float)
    returns = np.asarray(returns, dtype=float)
    if thetas.shape != asked.shape:
        raise ValueError(f"thetas must be the {asked.shape} array that ask() returned, got shape {thetas.shape}")
    if not np.array_equal(thetas, asked):
        raise ValueError("thetas differ from the samples that ask() returned; tell the returns of the asked samples")
    if returns.shape != (asked.shape[0],):
        raise ValueError(f"returns must have shape ({asked.shape[0]},), one per asked sample, got {returns.shape}")
    return thetas, returns


def handle_nonfinite(returns: np.ndarray, policy: str, penalty: float | None) -> np.ndarray:
    """Apply the optimizer's non-finite-returns policy.

    ``"raise"``: ``NonFiniteError``. ``"penalty"``: replace NaN/inf by ``penalty`` or, if
    that is None, by the worst finite return of the batch.
    """
    check_choice("nonfinite", policy, NONFINITE_POLICIES)
    bad = ~np.isfinite(returns)
    if not bad.any():
        return returns
    if policy == "raise":
        raise NonFiniteError(
            f"{int(bad.sum())} of {returns.size} returns are NaN or infinite",
            "construct the optimizer with nonfinite='penalty' to replace them by a penalty",
        )
    if penalty is None:
        if bad.all():
            raise NonFiniteError("every return of the batch is NaN or infinite: no finite return to use as penalty",
                                 "give an explicit penalty (a finite number below any return the task gives)")
        penalty = float(np.min(returns[~bad]))
    return np.where(bad, penalty, returns)


def check_finite_state(name: str, **arrays: np.ndarray) -> None:
    """Raise ``NonFiniteError`` naming the optimizer and the arrays that left the finite range."""
    bad = [key for key, value in arrays.items() if not np.all(np.isfinite(value))]
    if bad:
        raise NonFiniteError(f"{name} diverged: {', '.join(bad)} became NaN or infinite", "try a smaller learning rate")
