"""Whole cart-pole episodes in compiled code (numba): the fast path of ``CartPoleBalance.evaluate``
(``episodes``) and of ``run`` for the step-based learners' policies (``step_episodes``, which also
draws the action noise from the policy's generator, as ``tasks/cartpole_steps.py`` describes).

``tasks/cartpole.py``'s numpy batch loops over the 200 time steps in Python, so a batch of 1 or 2
episodes costs about as much as a batch of 1,000 (per-step numpy overhead). Here each episode is
one compiled loop over its own steps: the same physics ([BSA83] equations, the PyBrain 2010
variant of [RS10] §4.1.1 with ``compat``), one RK4 step with the force held per control step, the
same rewards and termination, for the two controllers whose forward pass is written out below
(``LinearController`` and ``MLPController`` with 4 inputs and 1 output). Each row is simulated on
its own, so its return does not depend on the batch it is in.

Every arithmetic expression is written in the order and grouping of the numpy code it mirrors
(``cartpole_derivatives``, ``rk4_step``, ``observe``, ``step_reward``, ``_force`` and the
controllers' ``_contract``), and numba compiles without fastmath (no reassociation, no fused
multiply-add), so IEEE double arithmetic gives the same bits wherever the elementary functions
agree. The kernel calls libm's ``sin``, ``cos`` and ``tanh``. numpy's ``sin``/``cos`` are libm's
on x86-64 without AVX-512 (there, linear-controller episodes are bit-identical to the numpy
path); its ``tanh`` is its own SIMD code, a few ulp from libm's, so MLP episodes agree with the
numpy path only to rounding. With numpy's three functions replaced by libm's, both controllers'
episodes are bit-identical (tests/test_cartpole_kernel.py).

The scalars combined before they meet an array in the numpy code (``mc + mp``, ``mp * l``,
``4/3 l (mc + mp)``, ``h / 2``, ``h / 6``) are computed in Python (``physics``) and passed in, so
they round exactly as there. The compiled code is cached on disk beside this file (or in
numba's user cache directory when the package is read-only), so later processes, spawned
backend workers included, load it (~0.3 s after numba's own import) instead of compiling (~3 s).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

LINEAR, MLP = 0, 1  # controller kinds
_OPTIONS = {"fastmath": False, "error_model": "numpy"}  # IEEE arithmetic as numpy's: no reordering, x/0 -> inf


def _jit(fn):
    """``njit`` with the disk cache, or without it where numba finds no writable cache directory
    at all (read-only package and no writable home): numba raises at decoration then, and each
    process compiles for itself instead (~3 s)."""
    try:
        return njit(cache=True, **_OPTIONS)(fn)
    except RuntimeError:
        return njit(**_OPTIONS)(fn)


def physics(cfg, obs_scale: np.ndarray) -> tuple:
    """The kernels' arguments from ``obs_scale (4,)`` on, for a ``CartPoleConfig``: the scalar
    subexpressions of cartpole_derivatives / rk4_step / _force, grouped as numpy evaluates them."""
    g, l, mp, mc, h = cfg.gravity, cfg.pole_half_length, cfg.pole_mass, cfg.cart_mass, cfg.dt
    four_thirds = 1.0 if cfg.pybrain2010_compat else 4.0 / 3.0
    return (obs_scale, float(g), float(mc + mp), float(mp * l), float(four_thirds * l * (mc + mp)),
            bool(cfg.pybrain2010_compat), float(h), float(0.5 * h), float(h / 6.0), float(cfg.force_scale),
            float(cfg.force_limit), int(cfg.n_steps), float(cfg.angle_limit), float(cfg.position_limit),
            float(cfg.centre_angle), float(cfg.centre_position))


@_jit
def _derivatives(theta, theta_dot, s_dot, force, g, total_mass, mp_l, inertia_term, compat):
    """``(theta_acc, s_acc)`` of ``cartpole_derivatives`` for one state (the other two
    components of ``dx/dt`` are ``theta_dot`` and ``s_dot``)."""
    sin, cos = math.sin(theta), math.cos(theta)
    if compat:  # the 2010 code's theta^2 and s_dot^2 (cartpole.py's module docstring)
        pole_sq, cart_sq = theta * theta, s_dot * s_dot
    else:
        pole_sq = theta_dot * theta_dot
        cart_sq = pole_sq
    theta_acc = (g * sin * total_mass - (force + mp_l * pole_sq * sin) * cos) / (
        inertia_term - mp_l * cos * cos
    )
    s_acc = (force - mp_l * (theta_acc * cos - cart_sq * sin)) / total_mass
    return theta_acc, s_acc


@_jit
def _action(kind, p, n_hidden, bias, o0, o1, o2, o3):
    """Controller output ``a`` for observation ``o`` and flat parameters ``p (P,)``, summed as
    ``_contract`` sums (``acc = w_0 o_0``, then ``acc = acc + w_i o_i`` in order)."""
    if kind == LINEAR:  # W (1, 4), then b (1,)
        acc = p[0] * o0
        acc = acc + p[1] * o1
        acc = acc + p[2] * o2
        acc = acc + p[3] * o3
        return acc + p[4] if bias else acc
    # MLP: W1 (H, 4), b1 (H,), W2 (1, H), b2 (1,), each row-major; the biases only with bias
    w2_at = 5 * n_hidden if bias else 4 * n_hidden
    out = 0.0
    for j in range(n_hidden):
        z = p[4 * j] * o0
        z = z + p[4 * j + 1] * o1
        z = z + p[4 * j + 2] * o2
        z = z + p[4 * j + 3] * o3
        if bias:
            z = z + p[4 * n_hidden + j]
        h = math.tanh(z)
        out = p[w2_at] * h if j == 0 else out + p[w2_at + j] * h
    return out + p[w2_at + n_hidden] if bias else out


@_jit
def _force(a, force_scale, force_limit):
    """``clip(force_scale a, -force_limit, force_limit)`` N; the product may overflow to +-inf,
    which the clip saturates (as np.clip)."""
    force = force_scale * a
    if force < -force_limit:
        return -force_limit
    if force > force_limit:
        return force_limit
    return force


@_jit
def _rk4(x0, x1, x2, x3, force, g, total_mass, mp_l, inertia_term, compat, h, half_h, sixth_h):
    """``rk4_step`` for one state ``(theta, theta_dot, s, s_dot)`` with the force held: the next state."""
    a1, b1 = _derivatives(x0, x1, x3, force, g, total_mass, mp_l, inertia_term, compat)
    k1 = (x1, a1, x3, b1)
    y0, y1, y3 = x0 + half_h * k1[0], x1 + half_h * k1[1], x3 + half_h * k1[3]
    a2, b2 = _derivatives(y0, y1, y3, force, g, total_mass, mp_l, inertia_term, compat)
    k2 = (y1, a2, y3, b2)
    y0, y1, y3 = x0 + half_h * k2[0], x1 + half_h * k2[1], x3 + half_h * k2[3]
    a3, b3 = _derivatives(y0, y1, y3, force, g, total_mass, mp_l, inertia_term, compat)
    k3 = (y1, a3, y3, b3)
    y0, y1, y3 = x0 + h * k3[0], x1 + h * k3[1], x3 + h * k3[3]
    a4, b4 = _derivatives(y0, y1, y3, force, g, total_mass, mp_l, inertia_term, compat)
    k4 = (y1, a4, y3, b4)
    n0 = x0 + sixth_h * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
    n1 = x1 + sixth_h * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
    n2 = x2 + sixth_h * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
    n3 = x3 + sixth_h * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3])
    return n0, n1, n2, n3


@_jit
def episodes(kind, params, n_hidden, bias, initial, obs_scale, g, total_mass, mp_l, inertia_term, compat,
             h, half_h, sixth_h, force_scale, force_limit, n_steps, angle_limit, position_limit,
             centre_angle, centre_position):
    """One episode per row: ``(returns (N,), steps (N,) int64, final states (N, 4))``.

    ``params (N, P)`` flat controller parameters (``kind`` LINEAR with ``bias``, or MLP with
    ``n_hidden`` units), ``initial (N, 4)`` states ``(theta, theta_dot, s, s_dot)`` (rad, rad/s,
    m, m/s), ``obs_scale (4,)`` the observation divisors. Physics constants (SI units):
    ``g``, ``total_mass = mc + mp``, ``mp_l = mp l``, ``inertia_term = c l (mc + mp)`` (c = 4/3,
    or 1 with ``compat``), step ``h`` s with ``half_h = 0.5 h`` and ``sixth_h = h / 6``. Force
    ``clip(force_scale a, -force_limit, force_limit)`` N.

    ``steps`` counts the steps taken: the failing step, ``n_steps``, or, for a row whose action is
    not finite, the steps before it; such a row returns -inf and keeps its last finite state.
    """
    n = params.shape[0]
    returns = np.empty(n)
    steps = np.empty(n, dtype=np.int64)
    final = np.empty((n, 4))
    for row in range(n):
        p = params[row]
        x0, x1, x2, x3 = initial[row, 0], initial[row, 1], initial[row, 2], initial[row, 3]
        total, taken = 0.0, 0  # numpy's sum starts from +0.0 too: a lone -0.0 reward sums to +0.0
        for t in range(n_steps):
            a = _action(kind, p, n_hidden, bias, x0 / obs_scale[0], x1 / obs_scale[1], x2 / obs_scale[2],
                        x3 / obs_scale[3])
            if not math.isfinite(a):  # diverged: ends before the step, state stays finite
                total = -math.inf
                break
            force = _force(a, force_scale, force_limit)
            x0, x1, x2, x3 = _rk4(x0, x1, x2, x3, force, g, total_mass, mp_l, inertia_term, compat, h, half_h,
                                  sixth_h)
            taken = t + 1
            # step_reward: the centre test first, then failure, -2 per step not taken
            abs_theta, abs_s = abs(x0), abs(x2)
            failed = abs_theta > angle_limit or abs_s > position_limit
            if abs_theta < centre_angle and abs_s < centre_position:
                pass
            elif failed:
                total += -2.0 * (n_steps - taken)
            else:
                total += -1.0
            if failed:
                break
        returns[row], steps[row] = total, taken
        final[row, 0], final[row, 1], final[row, 2], final[row, 3] = x0, x1, x2, x3
    return returns, steps, final


GAUSSIAN, HELD = 0, 1  # explorer kinds: GaussianActionNoise, HeldActionNoise (one action)


@_jit
def step_episodes(kind, params, n_hidden, bias, noise, p, std, rng, initial, obs_scale, g, total_mass, mp_l,
                  inertia_term, compat, h, half_h, sixth_h, force_scale, force_limit, n_steps, angle_limit,
                  position_limit, centre_angle, centre_position):
    """The recorded episodes of one ``StochasticPolicy`` group, as ``cartpole._grouped_rollout`` runs it.

    ``params (P,)`` the controller's (as ``episodes``), ``noise`` GAUSSIAN or HELD (redrawn with
    probability ``p``), ``std`` the noise std, ``rng`` the policy's generator, ``initial (N, 4)``;
    the other arguments as ``episodes``. Time-major like the numpy path: at each step with a live
    row the noise of all N rows is drawn (HELD at ``t > 0`` and ``p < 1``: N uniforms, then N
    normals), so ``rng`` and the held noise end where the explorer's ``perturb`` leaves them.

    Returns ``(observations (N, T, 4), actions (N, T, 1), rewards (N, T), alive (N, T) bool,
    terminated (N,) bool, states (N, T + 1, 4), held (N, 1), resampled (T, N) bool, calls, bad_step,
    bad_count)``: ``calls`` steps drew noise (``resampled[:calls]``); ``bad_step >= 0`` when
    ``bad_count`` live rows had a non-finite action there (the caller raises; the rest is partial).
    """
    n = initial.shape[0]
    obs_rec, act_rec = np.zeros((n, n_steps, 4)), np.zeros((n, n_steps, 1))
    rewards, alive = np.zeros((n, n_steps)), np.zeros((n, n_steps), dtype=np.bool_)
    terminated, states = np.zeros(n, dtype=np.bool_), np.empty((n, n_steps + 1, 4))
    held, resampled = np.zeros((n, 1)), np.zeros((n_steps, n), dtype=np.bool_)
    fresh, act = np.ones(n, dtype=np.bool_), np.zeros(n)
    x = np.empty((n, 4))
    for i in range(n):  # element loops, not slice assignments: those took ~5 s of the first compile
        for c in range(4):
            x[i, c] = states[i, 0, c] = initial[i, c]
    live, n_live, calls, bad_step, bad_count = np.ones(n, dtype=np.bool_), n, 0, -1, 0
    for t in range(n_steps):
        if n_live == 0:
            for i in range(n):
                for k in range(t + 1, n_steps + 1):
                    for c in range(4):
                        states[i, k, c] = x[i, c]
            break
        if noise == HELD and t > 0 and p != 1.0:  # HeldActionNoise.perturb: rng.random(n) < p first
            for i in range(n):
                fresh[i] = rng.random() < p
        for i in range(n):  # then rng.standard_normal((n, 1)); held rows keep their draw
            z = rng.standard_normal()
            if noise == GAUSSIAN or fresh[i]:
                held[i, 0] = z
            resampled[calls, i] = fresh[i]
        calls += 1
        bad = 0
        for i in range(n):
            if live[i]:
                o0, o1 = x[i, 0] / obs_scale[0], x[i, 1] / obs_scale[1]
                o2, o3 = x[i, 2] / obs_scale[2], x[i, 3] / obs_scale[3]
                a = _action(kind, params, n_hidden, bias, o0, o1, o2, o3) + std * held[i, 0]
                if not math.isfinite(a):
                    bad += 1
                act[i] = a
                obs_rec[i, t, 0], obs_rec[i, t, 1], obs_rec[i, t, 2], obs_rec[i, t, 3] = o0, o1, o2, o3
        if bad:
            bad_step, bad_count = t, bad
            break
        for i in range(n):
            if live[i]:
                act_rec[i, t, 0], alive[i, t] = act[i], True
                x0, x1, x2, x3 = _rk4(x[i, 0], x[i, 1], x[i, 2], x[i, 3], _force(act[i], force_scale, force_limit),
                                      g, total_mass, mp_l, inertia_term, compat, h, half_h, sixth_h)
                x[i, 0], x[i, 1], x[i, 2], x[i, 3] = x0, x1, x2, x3
                # step_reward: the centre test first, then failure, -2 per step not taken (-0.0 on the last)
                abs_theta, abs_s = abs(x0), abs(x2)
                failed = abs_theta > angle_limit or abs_s > position_limit
                if abs_theta < centre_angle and abs_s < centre_position:
                    rewards[i, t] = 0.0
                elif failed:
                    rewards[i, t] = -2.0 * (n_steps - (t + 1))
                else:
                    rewards[i, t] = -1.0
                if failed:
                    terminated[i], live[i] = True, False
                    n_live -= 1
            for c in range(4):
                states[i, t + 1, c] = x[i, c]
    return obs_rec, act_rec, rewards, alive, terminated, states, held, resampled, calls, bad_step, bad_count
