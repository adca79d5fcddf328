"""A recurrent controller: the Jordan network of [RS10]'s robot tasks (biped standing, grasping),
whose previous output is fed back as input.

    u_t = [o_t, y_{t-1}]  (y_{-1} = 0),   h_t = tanh(W1 u_t + b1),   y_t = act(W2 h_t + b2)

with ``act`` = tanh (outputs in [-1, 1], the robot tasks' action range) or the identity. The
parameters are one flat vector laid out as ``MLPController(n_inputs + n_outputs, n_hidden,
n_outputs)``'s. What is fed back is the controller's own output, not the explorer's noisy action,
so an episode's outputs are a deterministic function of its observations and the parameters:
step-based learners recompute them from ``Episodes`` (``sequence``) and get the exact score
through the recurrence by back-propagation through time (``sequence_scores``).

A recurrent controller declares ``recurrent = True`` and offers ``initial_state``, ``step``,
``sequence`` and ``sequence_scores`` instead of a per-step ``__call__``/``jacobian``.
"""

from __future__ import annotations

import numpy as np

from policysearch._validation import check_choice
from policysearch.policies.controllers import MLPController, matvec

OUTPUTS = ("tanh", "linear")


class JordanController:
    """Jordan network ``n_inputs - n_hidden - n_outputs`` with output feedback; see the module docstring."""

    recurrent = True

    def __init__(self, n_inputs: int, n_hidden: int, n_outputs: int, bias: bool = True, output: str = "tanh") -> None:
        check_choice("output", output, OUTPUTS)
        self._net = MLPController(n_inputs + n_outputs, n_hidden, n_outputs, bias)
        self.n_inputs, self.n_hidden, self.n_outputs = int(n_inputs), int(n_hidden), int(n_outputs)
        self.bias, self.output = bool(bias), output
        self.n_params = self._net.n_params

    def __repr__(self) -> str:
        return (f"JordanController(n_inputs={self.n_inputs}, n_hidden={self.n_hidden}, n_outputs={self.n_outputs}, "
                f"bias={self.bias}, output={self.output!r})")

    def init_params(self, rng: np.random.Generator, std: float = 1.0) -> np.ndarray:
        return self._net.init_params(rng, std)

    def initial_state(self, n: int) -> np.ndarray:
        """The fed-back output before the first step, ``(n, n_outputs)`` zeros."""
        return np.zeros((n, self.n_outputs))

    def _layers(self, params, obs, state):
        """``(y, h, a, u)`` of one step for ``obs (N, I)`` and ``state (N, O)``: the feed-forward net on ``u = [o, state]``."""
        p, u = self._net._check(params, np.hstack([np.asarray(obs, dtype=float), np.asarray(state, dtype=float)]))
        a, h, _ = self._net.forward(p, u, matvec)
        return (np.tanh(a) if self.output == "tanh" else a), h, a, u

    def step(self, params, obs, state) -> tuple[np.ndarray, np.ndarray]:
        """``(outputs (N, O), next state (N, O))`` for ``params (P,)`` or ``(N, P)``, ``obs (N, I)``."""
        y = self._layers(params, obs, state)[0]
        return y, y

    def greedy(self, params):
        """The deterministic controller of each row of ``params (N, P)`` as a task's policy
        ``policy(obs (N, I), t) -> (N, O)``, its fed-back output carried from step to step and reset
        at ``t = 0``; and the rows ``(N,)`` whose output overflowed to NaN (huge weights: ``inf -
        inf``), flagged there and acted on (and fed back) as 0, for the task to score -inf."""
        params = np.asarray(params, dtype=float)
        overflowed = np.zeros(len(params), dtype=bool)
        memory = [self.initial_state(len(params))]

        def policy(obs, t):
            if t == 0:
                memory[0] = self.initial_state(len(params))
            with np.errstate(over="ignore", invalid="ignore"):
                out, _ = self.step(params, obs, memory[0])
            nan = np.isnan(out)
            overflowed[nan.any(axis=1)] = True
            memory[0] = out = np.where(nan, 0.0, out)
            return out

        return policy, overflowed

    def sequence(self, params, observations) -> np.ndarray:
        """Outputs ``(N, T, O)`` over whole episodes of ``observations (N, T, I)``."""
        obs = np.asarray(observations, dtype=float)
        state, out = self.initial_state(obs.shape[0]), np.empty(obs.shape[:2] + (self.n_outputs,))
        for t in range(obs.shape[1]):
            out[:, t], state = self.step(params, obs[:, t], state)
        return out

    def sequence_scores(self, params, observations, output_scores) -> np.ndarray:
        """``sum_t (d y_t / d params)^T s_t`` per episode, ``(N, P)``, through the feedback (BPTT).

        ``output_scores`` ``(N, T, O)``: ``s_t = d log pi_t / d y_t`` (zero where no step was taken).
        """
        obs = np.asarray(observations, dtype=float)
        scores = np.asarray(output_scores, dtype=float)
        n, steps = obs.shape[:2]
        p = np.asarray(params, dtype=float)
        p = np.broadcast_to(p[None] if p.ndim == 1 else p, (n, self.n_params))
        w1, _, w2, _ = self._net.unpack(p)
        state, layers = self.initial_state(n), []
        for t in range(steps):  # forward, keeping what the backward pass needs
            y, h, a, u = self._layers(p, obs[:, t], state)
            layers.append((h, a, u))
            state = y
        off, n_in = self._net._offsets, self.n_inputs
        grad = np.zeros((n, self.n_params))
        feedback = np.zeros((n, self.n_hidden))  # d L / d z_{t+1}
        for t in range(steps - 1, -1, -1):
            h, a, u = layers[t]
            dy = scores[:, t] + np.einsum("nho,nh->no", w1[:, :, n_in:], feedback)  # y_t feeds u_{t+1}
            da = dy * (1.0 - np.tanh(a) ** 2) if self.output == "tanh" else dy
            dz = np.einsum("noh,no->nh", w2, da) * (1.0 - h**2)
            grad[:, off[0] : off[1]] += (dz[:, :, None] * u[:, None, :]).reshape(n, -1)
            grad[:, off[2] : off[3]] += (da[:, :, None] * h[:, None, :]).reshape(n, -1)
            if self.bias:
                grad[:, off[1] : off[2]] += dz
                grad[:, off[3] : off[4]] += da
            feedback = dz
        return grad
