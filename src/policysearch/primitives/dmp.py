"""Discrete Dynamic Movement Primitives, integrated for a whole batch of weight sets at once.

Two formulations (keys as in docs/references.md):

``"homework"``
    The course / thesis form with tau as a *speed factor* (tau > 1 is faster) and no
    amplitude scaling of the forcing term ([HW]'s course code ``Pend2dBallThrowDMP``;
    [TH] eq. 2.1-2.4)::

        qdd = tau^2 * (alpha * (beta * (g - q) - qd / tau) + f(x)),   x' = -alpha_x * tau * x
        f(x) = x * sum_i psi_i(x) w_i / sum_i psi_i(x)

``"ijspeert"``
    [IJ13] (Ijspeert et al., Neural Computation 2013), tau *duration-like*::

        tau z' = alpha * (beta * (g - y) - z) + f(x),  tau y' = z,  tau x' = -alpha_x x
        f(x) = x * (g - y0) * sum_i psi_i(x) w_i / sum_i psi_i(x)

Both are integrated with semi-implicit Euler (velocity first, then position), the
integrator of the reference ball-throw environment.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from policysearch._validation import as_batch, check_choice, check_positive

Formulation = Literal["homework", "ijspeert"]
FORMULATIONS = ("homework", "ijspeert")


@dataclass(frozen=True)
class DMPTrajectory:
    """Integrated DMP rollout; every array has shape ``(N, T, dof)``."""

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray


@dataclass(frozen=True)
class DMP:
    """A discrete DMP with ``n_dof`` transformation systems sharing one phase.

    Defaults are the homework's ([HW], course code ``Pend2dBallThrowDMP``).
    """

    n_dof: int = 2
    n_basis: int = 5  # [HW]: 5 basis functions per joint
    n_steps: int = 100  # [HW]: 100 steps of 0.01 s
    dt: float = 0.01  # s
    tau: float = 1.0
    alpha: float = 25.0  # [HW], [IJ13]: alpha_z = 25
    beta: float = 6.25  # alpha / 4: critically damped
    alpha_x: float = 8.0 / 3.0  # [HW] alpha_z of the canonical system
    width_scale: float = 0.65  # [HW]: h_i = 0.5 / (0.65 (c_{i+1} - c_i)^2)
    formulation: Formulation = "homework"

    def __post_init__(self) -> None:
        for name in ("n_dof", "n_basis", "n_steps"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"DMP {name} must be a positive integer, got {value!r}")
        if self.n_basis < 2:
            raise ValueError(f"DMP n_basis must be >= 2 (widths use neighbouring centres), got {self.n_basis}")
        for name in ("dt", "tau", "alpha", "alpha_x", "width_scale"):
            check_positive(f"DMP {name}", getattr(self, name))
        if not np.isfinite(self.beta) or self.beta < 0:
            raise ValueError(f"DMP beta must be a finite number >= 0, got {self.beta!r}")
        check_choice("DMP formulation", self.formulation, FORMULATIONS)

    # ---- canonical system and basis -------------------------------------------------
    @property
    def phase_rate(self) -> float:
        """Decay rate of the phase x per second (1/s)."""
        if self.formulation == "homework":
            return self.alpha_x * self.tau
        return self.alpha_x / self.tau

    @property
    def duration(self) -> float:
        """Length of the integrated horizon in seconds (``n_steps * dt``)."""
        return self.n_steps * self.dt

    def centers(self) -> np.ndarray:
        """Basis centres ``(K,)``: the phase at K instants evenly spaced over the horizon."""
        fraction = np.arange(self.n_basis) / (self.n_basis - 1)
        return np.exp(-self.phase_rate * self.duration * fraction)

    def widths(self) -> np.ndarray:
        """Basis widths ``(K,)``; the last repeats the one before it ([HW])."""
        c = self.centers()
        h = 0.5 / (self.width_scale * np.diff(c) ** 2)
        return np.append(h, h[-1])

    def phase(self, tau=None, n_steps: int | None = None) -> np.ndarray:
        """Phase ``x_t`` for t = 0..n_steps-1 (default ``self.n_steps``), by the Euler step
        ``x <- x - rate x dt``: ``(T,)``, or ``(N, T)`` for a per-row ``tau (N,)``."""
        steps = np.arange(self.n_steps if n_steps is None else n_steps)
        if tau is None:
            return (1.0 - self.phase_rate * self.dt) ** steps
        rate = self.alpha_x * tau if self.formulation == "homework" else self.alpha_x / tau
        return (1.0 - rate[:, None] * self.dt) ** steps

    def features(self, tau=None, n_steps: int | None = None) -> np.ndarray:
        """Normalised, phase-gated basis ``x psi_i(x) / sum_j psi_j(x)``, shape ``(T, K)``, or
        ``(N, T, K)`` for a per-row ``tau (N,)`` (the centres stay where ``self.tau`` puts them,
        so another tau replays the same path faster or slower). ``n_steps`` beyond the horizon
        continues the decaying phase (the movement settles at its goal).

        The forcing term is ``features @ w`` (times ``g - y0`` for ``"ijspeert"``).
        """
        x = self.phase(tau, n_steps)[..., None]
        psi = np.exp(-self.widths() * (x - self.centers()) ** 2)
        return x * psi / psi.sum(axis=-1, keepdims=True)

    # ---- integration ---------------------------------------------------------------
    def integrate(
        self,
        weights: np.ndarray,
        start: np.ndarray,
        goal: np.ndarray,
        start_velocity: np.ndarray | None = None,
        tau=None,
        n_steps: int | None = None,
    ) -> DMPTrajectory:
        """Integrate the DMP for a batch of weight sets, from any start position and velocity.

        Args:
            weights: ``(N, dof, K)`` (or ``(dof, K)`` for a single set).
            start: start position ``(dof,)`` or ``(N, dof)``.
            goal: goal / attractor position ``(dof,)`` or ``(N, dof)``.
            start_velocity: ``(dof,)`` or ``(N, dof)``; zero by default.
            tau: a per-row time constant ``(N,)`` (positive) instead of ``self.tau``: the
                ``"homework"`` form's speed factor (2 = twice as fast), the ``"ijspeert"`` form's
                duration factor.
            n_steps: steps to integrate (default ``self.n_steps``); more continue past the horizon.

        Returns:
            Positions, velocities and accelerations, each ``(N, T, dof)``; index 0 is the
            start state and ``acceleration[:, t]`` moves the state from t to t + 1.
        """
        weights = as_batch("weights", weights, (self.n_dof, self.n_basis))
        n = weights.shape[0]
        y0 = _broadcast_state("start", start, n, self.n_dof)
        g = _broadcast_state("goal", goal, n, self.n_dof)
        v0 = np.zeros_like(y0) if start_velocity is None else _broadcast_state("start_velocity", start_velocity, n, self.n_dof)

        steps = self.n_steps if n_steps is None else int(n_steps)
        if steps < 1:
            raise ValueError(f"n_steps must be a positive integer, got {n_steps!r}")
        if tau is None:
            features = self.features() if steps == self.n_steps else self.features(n_steps=steps)
            forcing = np.einsum("tk,ndk->ntd", features, weights)  # (N, T, dof)
            tau = self.tau
        else:
            tau = np.asarray(tau, dtype=float)
            if tau.shape != (n,) or not np.all(np.isfinite(tau)) or np.any(tau <= 0):
                raise ValueError(f"tau must be {n} positive numbers (one per row of weights), got shape {tau.shape}")
            forcing = np.einsum("ntk,ndk->ntd", self.features(tau, steps), weights)
            tau = tau[:, None]
        if self.formulation == "ijspeert":
            forcing = forcing * (g - y0)[:, None, :]

        shape = (n, steps, self.n_dof)
        pos, vel, acc = np.empty(shape), np.empty(shape), np.empty(shape)
        pos[:, 0], vel[:, 0] = y0, v0
        alpha, beta, dt = self.alpha, self.beta, self.dt
        for t in range(steps):
            y, v = pos[:, t], vel[:, t]
            if self.formulation == "homework":
                acc[:, t] = tau**2 * (alpha * (beta * (g - y) - v / tau) + forcing[:, t])
            else:
                acc[:, t] = (alpha * (beta * (g - y) - tau * v) + forcing[:, t]) / tau**2
            if t + 1 < steps:
                vel[:, t + 1] = v + acc[:, t] * dt
                pos[:, t + 1] = y + vel[:, t + 1] * dt
        return DMPTrajectory(pos, vel, acc)


def _broadcast_state(name: str, value, n: int, dof: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape == (dof,):
        arr = np.broadcast_to(arr, (n, dof))
    if arr.shape != (n, dof):
        raise ValueError(f"{name} must have shape ({dof},) or ({n}, {dof}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains non-finite values")
    return arr


def fit_weights(
    dmp: DMP,
    position: np.ndarray,
    velocity: np.ndarray | None = None,
    acceleration: np.ndarray | None = None,
    goal: np.ndarray | None = None,
    regularization: float = 1e-6,
) -> np.ndarray:
    """Imitation learning: DMP weights reproducing a demonstration ([TH] eq. 2.8-2.9).

    Inverts the transformation system for the forcing term ``f_t`` and solves the ridge
    regression ``w = (Phi^T Phi + lambda I)^{-1} Phi^T f`` per degree of freedom.

    Args:
        dmp: the primitive whose timing (``n_steps``, ``dt``, ``tau``) the demonstration uses.
        position: demonstrated positions ``(T, dof)`` sampled every ``dmp.dt``.
        velocity, acceleration: ``(T, dof)``; by default central finite differences of
            ``position``. Pass the exact ones to recover weights a DMP generated.
        goal: attractor ``(dof,)``; by default the demonstration's last position.
        regularization: ridge parameter lambda >= 0.

    Returns:
        weights ``(dof, K)``.
    """
    shape = (dmp.n_steps, dmp.n_dof)
    position = _check_demo("position", position, shape)
    velocity = np.gradient(position, dmp.dt, axis=0) if velocity is None else _check_demo("velocity", velocity, shape)
    acceleration = (
        np.gradient(velocity, dmp.dt, axis=0) if acceleration is None else _check_demo("acceleration", acceleration, shape)
    )
    if not np.isfinite(regularization) or regularization < 0:
        raise ValueError(f"regularization must be a finite number >= 0, got {regularization!r}")
    y0 = position[0]
    g = position[-1] if goal is None else _broadcast_state("goal", goal, 1, dmp.n_dof)[0]
    tau, alpha, beta = dmp.tau, dmp.alpha, dmp.beta
    if dmp.formulation == "homework":
        target = acceleration / tau**2 - alpha * (beta * (g - position) - velocity / tau)
    else:
        target = tau**2 * acceleration - alpha * (beta * (g - position) - tau * velocity)
        amplitude = g - y0
        if np.any(np.abs(amplitude) < 1e-12):
            raise ValueError("the ijspeert formulation scales f by (g - y0); a demonstrated DoF has g == y0")
        target = target / amplitude
    phi = dmp.features()
    gram = phi.T @ phi + regularization * np.eye(dmp.n_basis)
    return np.linalg.solve(gram, phi.T @ target).T


def _check_demo(name: str, value, shape: tuple[int, int]) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 1 and shape[1] == 1:
        arr = arr[:, None]
    if arr.shape != shape:
        raise ValueError(f"demonstration {name} must have shape {shape} (n_steps, n_dof), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"demonstration {name} contains non-finite values")
    return arr
