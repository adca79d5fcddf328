"""Rhythmic Dynamic Movement Primitives ([IJ13] §2.2; [TH] eq. 2.5-2.7), integrated for a whole
batch of weight sets, periods and amplitudes at once.

Per degree of freedom, with ``tau`` the period's time constant (period ``2 pi tau`` seconds)::

    tau z' = alpha (beta (g - y) - z) + f,   tau y' = z
    tau phi' = 1                              (phase, mod 2 pi)
    tau r' = alpha_r (A - r)                  (amplitude)
    f = r * sum_i psi_i(phi) w_i / sum_i psi_i(phi),   psi_i(phi) = exp(h (cos(phi - c_i) - 1))

``g`` is the oscillation's centre (anchor) and the von Mises basis has ``K`` centres ``c_i``
evenly spaced in ``[0, 2 pi)``. [TH] eq. 2.6 prints ``exp(h cos(phi - c) + 1)``; we read it as a
misprint for the von Mises form of [IJ13] above (the printed form is the same basis times the
constant ``e^(h+1)``, which the normalisation cancels, so the two give the same ``f``).

Integrated like the discrete DMP (``primitives.dmp``): semi-implicit Euler, velocity first, then
position, with the exact phase ``phi_t = phi_0 + t dt / tau``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from policysearch._validation import as_batch, check_positive
from policysearch.primitives.dmp import DMPTrajectory, _broadcast_state


@dataclass(frozen=True)
class RhythmicDMP:
    """A rhythmic DMP with ``n_dof`` transformation systems sharing one phase oscillator."""

    n_dof: int = 1
    n_basis: int = 10
    n_steps: int = 500
    dt: float = 0.002  # s: the ball-bouncing simulation's step
    tau: float = 0.5 / (2 * np.pi)  # period 2 pi tau = 0.5 s
    alpha: float = 25.0  # [IJ13]: alpha_z = 25
    beta: float = 6.25  # alpha / 4: critically damped
    alpha_r: float = 25.0  # amplitude convergence rate (unused while r starts at A)
    width: float = 2.5  # von Mises concentration h, shared by all basis functions

    def __post_init__(self) -> None:
        for name in ("n_dof", "n_basis", "n_steps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"RhythmicDMP {name} must be a positive integer, got {value!r}")
        for name in ("dt", "tau", "alpha", "alpha_r", "width"):
            check_positive(f"RhythmicDMP {name}", getattr(self, name))
        if not np.isfinite(self.beta) or self.beta < 0:
            raise ValueError(f"RhythmicDMP beta must be a finite number >= 0, got {self.beta!r}")

    @property
    def period(self) -> float:
        """Seconds per oscillation, ``2 pi tau``."""
        return 2 * np.pi * self.tau

    def centers(self) -> np.ndarray:
        """Basis centres ``(K,)`` evenly spaced in ``[0, 2 pi)``."""
        return 2 * np.pi * np.arange(self.n_basis) / self.n_basis

    def phase(self, tau=None, phase0=0.0) -> np.ndarray:
        """Phase ``phi_t = phi_0 + t dt / tau`` for t = 0..T-1, ``(N, T)`` for ``tau`` ``(N,)``, else ``(1, T)``."""
        tau = np.atleast_1d(np.asarray(self.tau if tau is None else tau, dtype=float))
        return np.asarray(phase0, dtype=float).reshape(-1, 1) + np.arange(self.n_steps) * self.dt / tau[:, None]

    def basis(self, phase: np.ndarray) -> np.ndarray:
        """Normalised von Mises basis ``psi_i(phi) / sum_j psi_j(phi)``, shape ``(..., K)``."""
        psi = np.exp(self.width * (np.cos(np.asarray(phase)[..., None] - self.centers()) - 1.0))
        return psi / psi.sum(axis=-1, keepdims=True)

    def integrate(self, weights, goal, start=None, start_velocity=None, tau=None, amplitude=1.0,
                  phase0=0.0) -> DMPTrajectory:
        """Integrate the DMP for a batch.

        Args:
            weights: ``(N, dof, K)`` (or ``(dof, K)`` for a single set).
            goal: the oscillation centre ``(dof,)`` or ``(N, dof)``.
            start, start_velocity: ``(dof,)`` or ``(N, dof)``; default ``goal`` and 0.
            tau: time constant, scalar or ``(N,)`` (default ``self.tau``): period ``2 pi tau``.
            amplitude: ``A``, scalar or ``(N,)``; ``r`` starts at ``A`` and stays there.
            phase0: the phase at t = 0, scalar or ``(N,)`` (shifts where in the cycle it starts).

        Returns:
            Positions, velocities and accelerations, each ``(N, T, dof)``.
        """
        weights = as_batch("weights", weights, (self.n_dof, self.n_basis))
        n = weights.shape[0]
        g = _broadcast_state("goal", goal, n, self.n_dof)
        y0 = g.copy() if start is None else _broadcast_state("start", start, n, self.n_dof)
        v0 = np.zeros_like(y0) if start_velocity is None else _broadcast_state("start_velocity", start_velocity, n, self.n_dof)
        tau = _per_row("tau", self.tau if tau is None else tau, n, positive=True)
        amp = _per_row("amplitude", amplitude, n)
        phi = self.phase(tau, _per_row("phase0", phase0, n))  # (N, T)
        forcing = amp[:, None, None] * np.einsum("ntk,ndk->ntd", self.basis(phi), weights)  # (N, T, dof)

        shape = (n, self.n_steps, self.n_dof)
        pos, vel, acc = np.empty(shape), np.empty(shape), np.empty(shape)
        pos[:, 0], vel[:, 0] = y0, v0
        t2, dt = (tau**2)[:, None], self.dt
        for t in range(self.n_steps):
            y, v = pos[:, t], vel[:, t]
            acc[:, t] = (self.alpha * (self.beta * (g - y) - tau[:, None] * v) + forcing[:, t]) / t2
            if t + 1 < self.n_steps:
                vel[:, t + 1] = v + acc[:, t] * dt
                pos[:, t + 1] = y + vel[:, t + 1] * dt
        return DMPTrajectory(pos, vel, acc)


def _per_row(name: str, value, n: int, positive: bool = False) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,) or not np.all(np.isfinite(arr)) or (positive and np.any(arr <= 0)):
        kind = "positive " if positive else ""
        raise ValueError(f"{name} must be a {kind}number or {n} {kind}numbers (one per row), got {value!r}")
    return arr


def fit_rhythmic_weights(dmp: RhythmicDMP, position, velocity, acceleration, goal, tau=None, amplitude=1.0,
                         phase0=0.0, regularization: float = 1e-6) -> np.ndarray:
    """Imitation of a periodic demonstration by ridge regression ([TH] eq. 2.8-2.9, rhythmic form).

    The target ``f_t = tau^2 y''_t - alpha (beta (g - y_t) - tau y'_t)`` is regressed on the
    features ``r psi_i(phi_t) / sum_j psi_j(phi_t)``: ``w = (Phi^T Phi + lambda I)^{-1} Phi^T f`` per
    degree of freedom. Arrays ``(T, dof)`` sampled every ``dmp.dt``; returns weights ``(dof, K)``.
    """
    from policysearch.primitives.dmp import _check_demo

    shape = (dmp.n_steps, dmp.n_dof)
    position, velocity, acceleration = (_check_demo(name, value, shape) for name, value in
                                        (("position", position), ("velocity", velocity), ("acceleration", acceleration)))
    if not np.isfinite(regularization) or regularization < 0:
        raise ValueError(f"regularization must be a finite number >= 0, got {regularization!r}")
    g = _broadcast_state("goal", goal, 1, dmp.n_dof)[0]
    tau = float(_per_row("tau", dmp.tau if tau is None else tau, 1, positive=True)[0])
    target = tau**2 * acceleration - dmp.alpha * (dmp.beta * (g - position) - tau * velocity)
    phi = float(_per_row("amplitude", amplitude, 1)[0]) * dmp.basis(dmp.phase(tau, phase0)[0])  # (T, K)
    gram = phi.T @ phi + regularization * np.eye(dmp.n_basis)
    return np.linalg.solve(gram, phi.T @ target).T
