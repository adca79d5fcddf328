"""L-BFGS-B as ``scipy.optimize.minimize(fun, x0, jac=True, method="L-BFGS-B", bounds=...)`` runs it,
without its wrappers.

``minimize`` builds a ``ScalarFunction``, memoises the jacobian and copies ``x`` at every
evaluation: about 70 % of the cost of a REPS dual solve (1 ms for 50 returns, most of episodic
REPS's time). ``lbfgsb`` drives the same routine (``scipy.optimize._lbfgsb.setulb``, scipy >= 1.15)
with the same arguments in the same order and the same stopping tests, so every iterate and the
result are the same bits as ``minimize``'s (``tests/test_lbfgsb.py``). With a scipy whose routine
takes other arguments it calls ``minimize`` itself.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence

import numpy as np
import scipy

try:  # private: its arguments are those of scipy 1.15 and later (the C port of L-BFGS-B)
    from scipy.optimize._lbfgsb import setulb as _setulb
except ImportError:  # pragma: no cover - a scipy without it
    _setulb = None
DIRECT = _setulb is not None and tuple(map(int, re.match(r"(\d+)\.(\d+)", scipy.__version__).groups())) >= (1, 15)


class _OtherInterface(Exception):
    """setulb refused the arguments of scipy 1.15-1.17's loop."""


_BOUND_KIND = {(False, False): 0, (True, False): 1, (True, True): 2, (False, True): 3}  # setulb's nbd codes


def lbfgsb(fun: Callable, x0, bounds: Sequence[tuple[float | None, float | None]], ftol: float, gtol: float,
           maxiter: int = 15000, maxcor: int = 10, maxfun: int = 15000, maxls: int = 20) -> np.ndarray:
    """Minimise ``fun(x) -> (f, gradient (n,))`` from ``x0 (n,)`` within ``bounds`` (one ``(low, high)``
    per coordinate, None for unbounded); the options are ``minimize``'s. Returns the final ``x (n,)``."""
    global DIRECT
    if DIRECT:
        try:
            return _drive(fun, x0, bounds, ftol, gtol, maxiter, maxcor, maxfun, maxls)
        except _OtherInterface:  # a later scipy changed the private routine: minimize from now on
            DIRECT = False
    from scipy.optimize import minimize

    options = {"ftol": ftol, "gtol": gtol, "maxiter": maxiter, "maxcor": maxcor, "maxfun": maxfun, "maxls": maxls}
    return minimize(fun, x0, jac=True, method="L-BFGS-B", bounds=bounds, options=options).x


def _drive(fun, x0, bounds, ftol, gtol, maxiter, maxcor, maxfun, maxls) -> np.ndarray:
    """scipy 1.15+'s ``_minimize_lbfgsb`` loop with a plain memo in place of its ``ScalarFunction``."""
    x0 = np.asarray(x0, dtype=float).ravel()
    n, m = x0.size, maxcor
    low = np.array([-np.inf if lo is None else lo for lo, _ in bounds], dtype=float)
    high = np.array([np.inf if hi is None else hi for _, hi in bounds], dtype=float)
    finite_low, finite_high = np.isfinite(low), np.isfinite(high)
    nbd = np.array([_BOUND_KIND[(bool(a), bool(b))] for a, b in zip(finite_low, finite_high)], dtype=np.int32)
    low_bnd, upper_bnd = np.where(finite_low, low, 0.0), np.where(finite_high, high, 0.0)
    x = np.array(np.clip(x0, low, high), dtype=np.float64)
    memo_x, memo, evaluations = None, None, [0]

    def fun_and_grad(at: np.ndarray):  # ScalarFunction's memo: the same x is not evaluated twice
        nonlocal memo_x, memo
        if memo_x is None or not (at == memo_x).all():  # array_equal's test (same shape), without its wrapper
            memo_x = at.copy()
            value, grad = fun(at.copy())
            memo = (value if np.isscalar(value) else np.asarray(value).item(), np.atleast_1d(grad))
            evaluations[0] += 1
        return memo

    f, g = np.array(0.0, dtype=np.float64), np.zeros(n, dtype=np.float64)
    wa = np.zeros(2 * m * n + 5 * n + 11 * m * m + 8 * m, np.float64)
    iwa = np.zeros(3 * n, dtype=np.int32)
    task, ln_task = np.zeros(2, dtype=np.int32), np.zeros(2, dtype=np.int32)
    lsave, isave, dsave = np.zeros(4, dtype=np.int32), np.zeros(44, dtype=np.int32), np.zeros(29, dtype=np.float64)
    factr, iterations = ftol / np.finfo(float).eps, 0
    fun_and_grad(x)  # minimize evaluates at x0 before the first call too
    while True:
        g = g.astype(np.float64)
        try:
            _setulb(m, x, low_bnd, upper_bnd, nbd, f, g, factr, gtol, wa, iwa, task, lsave, isave, dsave, maxls, ln_task)
        except TypeError as exc:  # the arguments, not fun (which runs outside this call)
            raise _OtherInterface(str(exc)) from None
        if task[0] == 3:  # f and g wanted at x
            f, g = fun_and_grad(x)
        elif task[0] == 1:  # a new iterate
            iterations += 1
            if iterations >= maxiter:
                task[0], task[1] = 5, 504
            elif evaluations[0] > maxfun:
                task[0], task[1] = 5, 502
        else:
            return x
