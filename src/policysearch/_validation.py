"""Checks at public boundaries: shapes and values, with messages naming what was expected."""

from __future__ import annotations

import math

import numpy as np


def all_finite(arr: np.ndarray) -> bool:
    """Whether every entry of the real array ``arr`` (any shape) is finite, as ``np.all(np.isfinite(arr))``.

    A finite ``sum(arr**2)`` (one ``vdot``, 1-2 us) proves it: an inf or NaN entry makes the sum inf or NaN.
    Only where the sum is not finite (a non-finite entry, or finite ones whose squares overflow)
    does the exact test run (``.all()`` costs 2-5 us, and this runs several times per optimizer update)."""
    return math.isfinite(np.vdot(arr, arr)) or bool(np.isfinite(arr).all())


def as_batch(name: str, value, trailing: tuple[int, ...], allow_single: bool = True) -> np.ndarray:
    """Return ``value`` as a float array of shape ``(N, *trailing)``.

    A single item of shape ``trailing`` becomes a batch of one when ``allow_single``.
    Raises ``ValueError`` naming the expected and the received shape, or non-finite entries.
    """
    arr = np.asarray(value, dtype=float)
    trailing = tuple(trailing)
    if allow_single and arr.shape == trailing:
        arr = arr[None]
    if arr.ndim != len(trailing) + 1 or arr.shape[1:] != trailing:
        expected = "(N, " + ", ".join(str(s) for s in trailing) + ")"  # built only for the message (per-call cost)
        raise ValueError(f"{name} must have shape {expected}, got {arr.shape}")
    if arr.shape[0] == 0:
        raise ValueError(f"{name} must hold at least one row, got shape {arr.shape}")
    if not all_finite(arr):
        bad = int(np.count_nonzero(~np.isfinite(arr).reshape(arr.shape[0], -1).all(axis=1)))
        raise ValueError(f"{name} contains non-finite values in {bad} of {arr.shape[0]} rows")
    return arr


def check_positive(name: str, value) -> float:
    """Return ``value`` as float; raise ``ValueError`` unless it is finite and > 0."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number > 0, got {value!r}") from None
    if not np.isfinite(number) or number <= 0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return number


def check_choice(name: str, value, allowed: tuple[str, ...]) -> str:
    """Raise ``ValueError`` listing the allowed values unless ``value`` is one of them."""
    if value not in allowed:
        raise ValueError(f"{name} must be one of {', '.join(map(repr, allowed))}; got {value!r}")
    return value


def check_int(name: str, value, minimum: int, allow_none: bool = False) -> None:
    """Raise ``ValueError`` unless ``value`` is an integer >= ``minimum`` (bools rejected)."""
    if allow_none and value is None:
        return
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        prefix = "None or " if allow_none else ""
        raise ValueError(f"{name} must be {prefix}an integer >= {minimum}, got {value!r}")


def finite_or_minus_inf(returns) -> np.ndarray:
    """``returns`` (a new array) with every NaN or infinity replaced by -inf; finite entries are kept bit for bit.

    Tasks apply it to their returns: a cost that overflows (inf - inf = NaN, cos(inf) = NaN) is a
    divergence, which the optimizers handle as a non-finite return, not a NaN that compares False.
    """
    arr = np.asarray(returns, dtype=float)
    if all_finite(arr):  # the usual case: the same values without np.where's select
        return arr.copy() if arr is returns else arr
    return np.where(np.isfinite(arr), arr, -np.inf)


def _summary(value) -> str:
    """One-line repr of a user value for error messages, at most about 60 characters."""
    text = " ".join(repr(value).split())
    return text if len(text) <= 60 else text[:57] + "..."


def as_float_array(name: str, value, expected: str, ndmin: int = 0) -> np.ndarray:
    """``np.array(value, dtype=float, ndmin=ndmin)`` (a copy); a value that is not numeric raises
    ``ValueError("{name} must be {expected}, got {value!r}")`` instead of numpy's message."""
    try:
        return np.array(value, dtype=float, ndmin=ndmin)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be {expected}, got {_summary(value)}") from None


def _first_bad(arr: np.ndarray, bad: np.ndarray, value) -> str:
    """``value``'s repr for a scalar, else the first offending entry and how many there are."""
    if arr.ndim == 0 or np.ndim(value) == 0:
        return _summary(value)
    idx = tuple(int(i) for i in np.argwhere(bad)[0])
    where = idx[0] if len(idx) == 1 else idx
    more = f" ({int(bad.sum())} such entries)" if bad.sum() > 1 else ""
    return f"{float(arr[idx])!r} at index {where}{more}"


MEAN_FORM = "a finite array of shape (d,)"


def check_mean(mean, name: str = "mean") -> np.ndarray:
    """``mean`` as a new float vector ``(d,)``, ``d >= 1`` (a scalar becomes ``(1,)``).

    Raises ``ValueError`` naming ``name`` and the expected form for non-numeric values, other
    shapes and NaN/inf entries.
    """
    if type(mean) is np.ndarray and mean.dtype == np.float64 and mean.ndim == 1 and mean.size:
        arr = mean.copy()  # the optimizers' own vectors (every update): nothing to convert
    else:
        arr = as_float_array(name, mean, MEAN_FORM, ndmin=1)
        if arr.ndim != 1 or arr.size == 0:
            at_least = " with d >= 1" if arr.ndim == 1 else ""
            raise ValueError(f"{name} must be {MEAN_FORM}{at_least}, got shape {arr.shape}")
    if not all_finite(arr):
        raise ValueError(f"{name} must be {MEAN_FORM}, got {_first_bad(arr, ~np.isfinite(arr), mean)}")
    return arr


def _std_form(shape: tuple[int, ...], broadcast: bool) -> str:
    """``check_std``'s expected form, for its messages."""
    form = "broadcastable to shape" if broadcast else "of shape"
    return f"a positive number or an array {form} {shape} of positive numbers"


def check_std(std, shape: tuple[int, ...], name: str = "std", broadcast: bool = False) -> np.ndarray:
    """``std`` as a new float array of ``shape`` with finite entries > 0.

    A number is broadcast to ``shape``; an array must have exactly ``shape`` (or, with
    ``broadcast``, any shape that broadcasts to it). Raises ``ValueError`` naming ``name`` and
    the expected form otherwise.
    """
    shape = tuple(shape)
    if type(std) is np.ndarray and std.dtype == np.float64 and std.ndim and std.shape == shape:
        arr = std.copy(order="K")  # as np.array would; the optimizers' own arrays (every update): no conversion, no broadcast
    else:
        shape = tuple(int(s) for s in shape)  # plain ints, also for the messages
        arr = as_float_array(name, std, _std_form(shape, broadcast))
        if arr.ndim == 0 or (broadcast and arr.shape != shape):
            try:
                arr = np.array(np.broadcast_to(arr, shape))
            except ValueError:
                raise ValueError(f"{name} must be {_std_form(shape, broadcast)}, got shape {arr.shape}") from None
        elif arr.shape != shape:
            raise ValueError(f"{name} must be {_std_form(shape, broadcast)}, got shape {arr.shape}")
    ok = np.isfinite(arr) & (arr > 0)
    if not ok.all():
        form = _std_form(tuple(int(s) for s in shape), broadcast)
        raise ValueError(f"{name} must be {form}, got {_first_bad(arr, ~ok, std)}")
    return arr


def check_mean_std(mean, std) -> tuple[np.ndarray, np.ndarray]:
    """Validated copies ``mean (d,)`` and ``std (d,)`` of a search distribution's start.

    ``std`` is a positive number (broadcast to ``(d,)``) or ``d`` positive numbers. Every
    optimizer's constructor goes through here, so bad arguments get one message naming the
    parameter and the expected form.
    """
    mean = check_mean(mean)
    return mean, check_std(std, mean.shape)
