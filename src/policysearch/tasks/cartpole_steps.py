"""``CartPoleBalance.run`` / ``run_many`` in compiled code for the step-based learners' policies.

The numpy batch (``cartpole._grouped_rollout``) calls the policy once per step: ~200 numpy calls
per episode, which cost more than the physics. A ``StochasticPolicy`` whose forward pass and noise
``cartpole_kernel.step_episodes`` has written out instead runs there whole episode by whole
episode, drawing its noise from its own generator in the numpy path's order, so the ``Episodes``,
the generator's state and the explorer's state are the numpy path's (bit for bit for linear
controllers; for an MLP to numpy's ``tanh`` rounding, as ``evaluate``). Any other policy, and
every policy when ``task.compiled`` is False or ``POLICYSEARCH_CARTPOLE_NUMPY=1``, keeps the
numpy path.
"""

from __future__ import annotations

import os
from itertools import accumulate

import numpy as np

from policysearch._validation import check_int
from policysearch.policies.explorers import GaussianActionNoise, HeldActionNoise
from policysearch.policies.stochastic import StochasticPolicy
from policysearch.tasks.base import Episodes
from policysearch.tasks.cartpole import _OBS_SCALE, NUMPY_ENV, _grouped_rollout, _kernel_controller, initial_states

_GAUSSIAN, _HELD = 0, 1  # cartpole_kernel.GAUSSIAN, HELD (not imported here: numba loads on first use)


def kernel_plan(policy) -> tuple | None:
    """``step_episodes``' leading arguments ``(kind, params (P,), n_hidden, bias, noise, p, std, rng)``
    for ``policy``, or None where the kernel has not written it out. Exact types only: a subclass
    may override the forward pass, the noise or the call."""
    if type(policy) is not StochasticPolicy or type(policy.rng) is not np.random.Generator:
        return None
    controller, explorer = policy.controller, policy.explorer
    spec = _kernel_controller(controller)
    if spec is None or getattr(controller, "recurrent", False):
        return None
    if type(explorer) is GaussianActionNoise:
        noise, p = _GAUSSIAN, 1.0
    elif type(explorer) is HeldActionNoise:
        noise, p = _HELD, float(explorer.p)
    else:
        return None
    params, std = np.asarray(policy.params), np.asarray(explorer.std)
    if explorer.n_actions != 1 or "perturb" in vars(explorer) or std.shape != (1,) or \
            params.shape != (controller.n_params,) or params.dtype != np.float64:
        return None  # the numpy path raises (or calls the instance's own perturb)
    kind, n_hidden, bias = spec
    return (int(kind), np.ascontiguousarray(params), int(n_hidden), bool(bias), int(noise), p, float(std[0]),
            policy.rng)


def compiled_enabled(task) -> bool:
    """Whether ``task`` may run step-based episodes compiled (``CartPoleBalance.uses_kernel``'s switches)."""
    return bool(getattr(task, "compiled", True)) and os.environ.get(NUMPY_ENV, "0") in ("", "0")


def _independent(policies) -> bool:
    """No two groups share a policy, explorer or generator: the kernel runs the groups one after
    the other, which equals the numpy path's lock step only when their draws do not interleave."""
    ids = [id(obj) for policy in policies for obj in (policy, policy.explorer, policy.rng, policy.rng.bit_generator)]
    return len(set(ids)) == len(ids)


def run_groups(task, groups, x: np.ndarray) -> list[Episodes]:
    """``_grouped_rollout(groups, x, task.config, record=True)``: ``groups`` ``[(policy, n)]`` whose
    episodes start from consecutive rows of ``x (sum n, 4)``; each group's ``Episodes``."""
    plans = [kernel_plan(policy) for policy, _ in groups] if compiled_enabled(task) else [None]
    if any(plan is None for plan in plans) or not _independent([policy for policy, _ in groups]):
        return _grouped_rollout(groups, x, task.config, record=True)
    from policysearch.tasks import cartpole_kernel  # numba is imported on first use only

    physics = cartpole_kernel.physics(task.config, _OBS_SCALE)
    edges = list(accumulate([count for _, count in groups], initial=0))
    outs = [cartpole_kernel.step_episodes(*plan, np.ascontiguousarray(x[start:stop], dtype=np.float64), *physics)
            for plan, start, stop in zip(plans, edges[:-1], edges[1:])]
    bad_steps = [out[9] for out in outs if out[9] >= 0]
    if bad_steps:  # the numpy path stops at the first such step of any group, counting all groups' rows
        t = min(bad_steps)
        count = sum(int(out[10]) for out in outs if out[9] == t)
        raise ValueError(f"policy returned non-finite actions for {count} live episodes at step {t}")
    episodes = []
    for (policy, _), out in zip(groups, outs):
        obs, actions, rewards, alive, terminated, states, held, resampled, calls = out[:9]
        if type(policy.explorer) is HeldActionNoise:  # what its perturb leaves, for score(); (N, 1), [(N,)]
            policy.explorer._held, policy.explorer._resampled = held, list(resampled[:calls])
        episodes.append(Episodes(obs, actions, rewards, alive, terminated, ~terminated, rewards.sum(axis=1),
                                 {"states": states}))
    return episodes


def run_many(task, requests) -> list[Episodes]:
    """``CartPoleBalance.run_many``: ``requests`` ``[(policy, n, rng)]``, each ``rng`` drawing its
    ``n`` initial states in request order; each request's ``Episodes``."""
    requests = list(requests)
    for _, count, _ in requests:
        check_int("n_episodes", count, 1)
    x = np.concatenate([initial_states(rng, count, task.config) for _, count, rng in requests])
    return run_groups(task, [(policy, count) for policy, count, _ in requests], x)
