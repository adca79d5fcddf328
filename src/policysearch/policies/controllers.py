"""Feedback controllers with flat parameter vectors: linear and one-hidden-layer tanh networks.

Both map observations ``o (N, n_inputs)`` to actions ``a (N, n_outputs)`` and give the analytic
jacobian ``d a / d params (N, n_outputs, n_params)`` that step-based policy gradients chain the
action score through. ``params`` is either one vector ``(P,)`` shared by all rows or one vector
per row ``(N, P)`` (parameter-exploring methods evaluate a population in one batch).

Sums over inputs are accumulated term by term in a fixed order (no BLAS), so a row's output does
not depend on the batch it is computed in, bit for bit. The batched cart-pole simulator and its
gymnasium environment rely on this to produce identical trajectories.
"""

from __future__ import annotations

import numpy as np

from policysearch._validation import check_int


def _contract(weights: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``sum_i weights[..., o, i] x[n, i]`` -> ``(N, O)``; ``weights`` is ``(1|N, O, I)``."""
    acc = weights[:, :, 0] * x[:, 0, None]
    for i in range(1, x.shape[1]):
        acc = acc + weights[:, :, i] * x[:, i, None]
    return acc


def matvec(weights: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``_contract``'s result by one stacked matrix-vector product per row: ~20x faster for wide
    inputs (the Jordan networks' 42-52), each row's numbers independent of the batch as well
    (tests/test_recurrent.py), but summed in another order, so the linear and MLP controllers keep
    ``_contract`` and the numbers they gave."""
    return np.matmul(weights, x[:, :, None])[..., 0]


class _FlatController:
    """Shared checks for controllers whose parameters are one flat vector."""

    n_inputs: int
    n_outputs: int
    n_params: int

    def _check(self, params, obs) -> tuple[np.ndarray, np.ndarray]:
        """Return ``params (1|N, P)`` and ``obs (N, n_inputs)`` as float arrays."""
        p = np.asarray(params, dtype=float)
        o = np.asarray(obs, dtype=float)
        if o.ndim != 2 or o.shape[1] != self.n_inputs:
            raise ValueError(f"obs must have shape (N, {self.n_inputs}), got {o.shape}")
        if p.ndim == 1 and p.shape[0] == self.n_params:
            p = p[None]
        elif not (p.ndim == 2 and p.shape[1] == self.n_params and p.shape[0] == o.shape[0]):
            raise ValueError(
                f"params must have shape ({self.n_params},) or (N, {self.n_params}) with N = {o.shape[0]} "
                f"rows of obs, got {p.shape}"
            )
        return p, o

    def init_params(self, rng: np.random.Generator, std: float = 1.0) -> np.ndarray:
        """``(n_params,)`` drawn from N(0, std^2), PyBrain's weight initialisation."""
        return std * rng.standard_normal(self.n_params)


class LinearController(_FlatController):
    """``a = W o (+ b)``. Flat layout: ``W`` row-major ``(n_outputs, n_inputs)``, then ``b``.

    The cart-pole controller of [RS10] is ``LinearController(4, 1, bias=False)``
    (PyBrain ``buildNetwork(4, 1, bias=False)``): ``a = w^T o`` with 4 parameters.
    """

    def __init__(self, n_inputs: int = 4, n_outputs: int = 1, bias: bool = False) -> None:
        check_int("n_inputs", n_inputs, 1)
        check_int("n_outputs", n_outputs, 1)
        if not isinstance(bias, (bool, np.bool_)):
            raise ValueError(f"bias must be True or False, got {bias!r}")
        self.n_inputs, self.n_outputs, self.bias = int(n_inputs), int(n_outputs), bool(bias)
        self.n_params = self.n_outputs * self.n_inputs + (self.n_outputs if self.bias else 0)

    def __repr__(self) -> str:
        return f"LinearController(n_inputs={self.n_inputs}, n_outputs={self.n_outputs}, bias={self.bias})"

    def unpack(self, params: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """``params (M, P)`` -> ``W (M, O, I)``, ``b (M, O)`` or None."""
        n_w = self.n_outputs * self.n_inputs
        weights = params[:, :n_w].reshape(-1, self.n_outputs, self.n_inputs)
        return weights, (params[:, n_w:] if self.bias else None)

    def __call__(self, params, obs) -> np.ndarray:
        """Actions ``(N, n_outputs)`` for ``params (P,)`` or ``(N, P)`` and ``obs (N, n_inputs)``."""
        p, o = self._check(params, obs)
        weights, b = self.unpack(p)
        out = _contract(weights, o)
        return out + b if b is not None else out

    def jacobian(self, params, obs) -> np.ndarray:
        """``d a / d params`` ``(N, n_outputs, n_params)``; ``d a_k / d W_kj = o_j``, ``d a_k / d b_k = 1``."""
        _, o = self._check(params, obs)  # the jacobian of a linear map does not depend on params
        n, n_out, n_in = o.shape[0], self.n_outputs, self.n_inputs
        jac = np.zeros((n, n_out, self.n_params))
        for k in range(n_out):
            jac[:, k, k * n_in : (k + 1) * n_in] = o
            if self.bias:
                jac[:, k, n_out * n_in + k] = 1.0
        return jac


class MLPController(_FlatController):
    """``a = W2 tanh(W1 o + b1) + b2`` (linear output layer, as PyBrain's ``buildNetwork`` with a
    ``TanhLayer`` hidden layer).

    Flat layout: ``W1 (n_hidden, n_inputs)``, ``b1 (n_hidden,)``, ``W2 (n_outputs, n_hidden)``,
    ``b2 (n_outputs,)``, each row-major; the biases are left out when ``bias=False``.
    """

    def __init__(self, n_inputs: int = 4, n_hidden: int = 4, n_outputs: int = 1, bias: bool = True) -> None:
        check_int("n_inputs", n_inputs, 1)
        check_int("n_hidden", n_hidden, 1)
        check_int("n_outputs", n_outputs, 1)
        if not isinstance(bias, (bool, np.bool_)):
            raise ValueError(f"bias must be True or False, got {bias!r}")
        self.n_inputs, self.n_hidden, self.n_outputs = int(n_inputs), int(n_hidden), int(n_outputs)
        self.bias = bool(bias)
        sizes = [self.n_hidden * self.n_inputs, self.n_hidden if bias else 0,
                 self.n_outputs * self.n_hidden, self.n_outputs if bias else 0]
        self._offsets = np.cumsum([0] + sizes)
        self.n_params = int(self._offsets[-1])

    def __repr__(self) -> str:
        return (f"MLPController(n_inputs={self.n_inputs}, n_hidden={self.n_hidden}, "
                f"n_outputs={self.n_outputs}, bias={self.bias})")

    def unpack(self, params: np.ndarray):
        """``params (M, P)`` -> ``W1 (M, H, I)``, ``b1 (M, H) | None``, ``W2 (M, O, H)``, ``b2 (M, O) | None``."""
        o = self._offsets
        w1 = params[:, o[0] : o[1]].reshape(-1, self.n_hidden, self.n_inputs)
        w2 = params[:, o[2] : o[3]].reshape(-1, self.n_outputs, self.n_hidden)
        b1 = params[:, o[1] : o[2]] if self.bias else None
        b2 = params[:, o[3] : o[4]] if self.bias else None
        return w1, b1, w2, b2

    def forward(self, p: np.ndarray, o: np.ndarray, contract=_contract):
        """``(outputs (N, O), hidden (N, H), W2 (1|N, O, H))`` for checked ``p (1|N, P)`` and ``o (N, I)``;
        ``contract(weights (1|N, O, I), x (N, I)) -> (N, O)`` applies each layer."""
        w1, b1, w2, b2 = self.unpack(p)
        z = contract(w1, o)
        hidden = np.tanh(z + b1 if b1 is not None else z)
        out = contract(w2, hidden)
        return (out + b2 if b2 is not None else out), hidden, w2

    def __call__(self, params, obs) -> np.ndarray:
        """Actions ``(N, n_outputs)`` for ``params (P,)`` or ``(N, P)`` and ``obs (N, n_inputs)``."""
        p, o = self._check(params, obs)
        return self.forward(p, o)[0]

    def jacobian(self, params, obs) -> np.ndarray:
        """``d a / d params`` ``(N, n_outputs, n_params)`` by the chain rule through tanh.

        With ``h = tanh(z)``: ``d a_k/d W2_kj = h_j``, ``d a_k/d b2_k = 1``,
        ``d a_k/d W1_ji = W2_kj (1 - h_j^2) o_i``, ``d a_k/d b1_j = W2_kj (1 - h_j^2)``.
        """
        p, o = self._check(params, obs)
        _, hidden, w2 = self.forward(p, o)
        n, n_h, n_in, n_out = o.shape[0], self.n_hidden, self.n_inputs, self.n_outputs
        off = self._offsets
        back = np.broadcast_to(w2 * (1.0 - hidden**2)[:, None, :], (n, n_out, n_h))  # d a_k / d z_j
        jac = np.zeros((n, n_out, self.n_params))
        jac[:, :, off[0] : off[1]] = (back[:, :, :, None] * o[:, None, None, :]).reshape(n, n_out, n_h * n_in)
        if self.bias:
            jac[:, :, off[1] : off[2]] = back
        for k in range(n_out):
            jac[:, k, off[2] + k * n_h : off[2] + (k + 1) * n_h] = hidden
            if self.bias:
                jac[:, k, off[3] + k] = 1.0
        return jac
