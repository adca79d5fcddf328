"""The ask/tell optimizer protocol and the bookkeeping every optimizer shares.

Each optimizer module keeps its algorithm readable on its own page; the scaffolding around it
lives here as small functions: ``resolve_config`` (a config plus keyword overrides),
``check_nonfinite_policy`` (the config fields of the non-finite-returns policy),
``checked_tell`` (``check_tell`` and then ``handle_nonfinite``), ``check_std_min`` (an initial
std above its floor), and ``saved_state`` / ``restore_progress`` for ``state_dict`` /
``from_state_dict``. The start mean and std are validated by
``policysearch._validation.check_mean_std``.
"""

from __future__ import annotations

import numbers
from dataclasses import asdict, replace
from typing import Protocol, TypeVar, runtime_checkable

import numpy as np

from policysearch._validation import all_finite, check_choice
from policysearch.errors import NonFiniteError

NONFINITE_POLICIES = ("raise", "penalty")

ConfigT = TypeVar("ConfigT")


@runtime_checkable
class Optimizer(Protocol):
    """Ask/tell search (as pycma and evosax): returns are maximised.

    ``mean`` and ``std`` return *copies* of the search distribution's state (as ``cov`` does,
    where an optimizer has one): changing an array they returned never changes the optimizer, and
    an array read before ``tell`` keeps its value afterwards. Every optimizer in
    ``policysearch.search`` follows this rule. To change the state, rebuild the optimizer from an
    edited ``state_dict()``.
    """

    @property
    def mean(self) -> np.ndarray:
        """Current mean of the search distribution ``(d,)`` (a copy)."""
        ...

    @property
    def std(self) -> np.ndarray:
        """Current marginal standard deviations ``(d,)`` (a copy)."""
        ...

    def ask(self, rng: np.random.Generator) -> np.ndarray:
        """Parameter vectors to evaluate next, ``(N, dim)``."""
        ...

    def tell(self, thetas: np.ndarray, returns: np.ndarray) -> None:
        """Update from the returns ``(N,)`` of the vectors ``ask`` gave."""
        ...

    def state_dict(self) -> dict:
        """Everything needed to resume bit-for-bit."""
        ...


def resolve_config(config_cls: type[ConfigT], config: ConfigT | None, overrides: dict) -> ConfigT:
    """The config an optimizer runs with: ``config`` (default ``config_cls()``) with ``overrides``.

    ``overrides`` are the constructor's keyword arguments and replace fields of the config (the
    config's own checks run again); an unknown name raises ``TypeError``. A ``config`` of another
    class raises ``TypeError`` naming the expected one.
    """
    base = config_cls() if config is None else config
    if not isinstance(base, config_cls):
        raise TypeError(f"config must be a {config_cls.__name__}, got {type(base).__name__}")
    return replace(base, **overrides) if overrides else base


def check_nonfinite_policy(nonfinite: str, penalty) -> None:
    """Validate the config fields of the non-finite-returns policy (see ``handle_nonfinite``)."""
    check_choice("nonfinite", nonfinite, NONFINITE_POLICIES)
    if penalty is not None and (
        isinstance(penalty, bool) or not isinstance(penalty, numbers.Real) or not np.isfinite(penalty)
    ):
        raise ValueError(
            f"penalty must be None (the worst finite return of the batch) or a finite number, got {penalty!r}"
        )


def check_tell(asked: np.ndarray | None, thetas, returns) -> tuple[np.ndarray, np.ndarray]:
    """Validate a ``tell``: ``thetas`` must be exactly what ``ask`` returned, returns ``(N,)``."""
    if asked is None:
        raise ValueError("tell() called before ask(): ask for samples, evaluate them, then tell their returns")
    thetas = np.asarray(thetas, dtype=float)
    returns = np.asarray(returns, dtype=float)
    if thetas.shape != asked.shape:
        raise ValueError(f"thetas must be the {asked.shape} array that ask() returned, got shape {thetas.shape}")
    # np.array_equal's test without its wrapper; equal bytes (the usual case: the asked array itself) decide it faster
    if thetas.tobytes() != asked.tobytes() and not (thetas == asked).all():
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
    if all_finite(returns):
        return returns
    bad = ~np.isfinite(returns)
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


def checked_tell(asked: np.ndarray | None, thetas, returns, config) -> tuple[np.ndarray, np.ndarray]:
    """The start of every ``tell``: ``check_tell``, then ``config``'s non-finite-returns policy.

    ``config`` has the fields ``nonfinite`` and ``penalty``. Returns ``(thetas (N, d), returns (N,))``.
    """
    thetas, returns = check_tell(asked, thetas, returns)
    return thetas, handle_nonfinite(returns, config.nonfinite, config.penalty)


def check_finite_state(name: str, **arrays: np.ndarray) -> None:
    """Raise ``NonFiniteError`` naming the optimizer and the arrays that left the finite range."""
    bad = [key for key, value in arrays.items() if not all_finite(value)]
    if bad:
        raise NonFiniteError(f"{name} diverged: {', '.join(bad)} became NaN or infinite", "try a smaller learning rate")


def check_std_min(std: np.ndarray, std_min) -> None:
    """Raise ``ValueError`` unless every initial std is ``>= std_min`` (a number or ``(d,)``)."""
    if np.any(std < std_min):
        raise ValueError(f"initial std must be >= std_min = {float(np.max(std_min))}")


def copy_or_none(array: np.ndarray | None) -> np.ndarray | None:
    """``array.copy()``, or None: optional state (e.g. samples asked but not told) in ``state_dict``."""
    return None if array is None else array.copy()


def array_or_none(value) -> np.ndarray | None:
    """A new float array of ``value`` (plain data allowed), or None: the inverse of ``copy_or_none``."""
    return None if value is None else np.array(value, dtype=float)


def saved_state(opt, **values) -> dict:
    """The body of ``opt.state_dict()``: ``{"config": asdict(opt.config), "iteration": opt.iteration, **values}``.

    Arrays among ``values`` are copied; numbers and None are kept. Pass the samples asked but not
    yet told (and what ``tell`` needs of them) as ``asked=self._asked`` etc.; ``restore_progress``
    reads them back.
    """
    values = {key: value.copy() if isinstance(value, np.ndarray) else value for key, value in values.items()}
    return {"config": asdict(opt.config), "iteration": opt.iteration, **values}


def restore_progress(opt, state: dict, *pending: str) -> None:
    """In ``from_state_dict``: set ``opt.iteration`` and, for each name in ``pending`` (e.g.
    ``"asked"``), the attribute ``opt._<name>`` to a float array of ``state[name]``, or None."""
    opt.iteration = int(state["iteration"])
    for name in pending:
        setattr(opt, f"_{name}", array_or_none(state.get(name)))
