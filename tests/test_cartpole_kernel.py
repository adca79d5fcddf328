"""The compiled cart-pole episodes (``tasks/cartpole_kernel.py``) against the numpy batch they
replace in ``CartPoleBalance.evaluate*`` (``tasks.cartpole._rollout``, the reference).

The kernel calls libm's ``sin``, ``cos`` and ``tanh``; numpy may use its own SIMD versions (its
``tanh`` always does here, and ``sin``/``cos`` do on AVX-512 machines). The main comparisons
therefore run the reference with numpy's three functions replaced by libm's (``math.*``,
element by element), so they check the kernel's arithmetic, bit for bit, on any machine; the
comparisons with numpy as it is follow, for a linear controller where numpy's ``sin``/``cos`` are
libm's (this machine), and for an MLP to rounding.
"""

import math
from dataclasses import replace

import gymnasium
import numpy as np
import pytest
from cartpole_helpers import plain_numpy_is_libm

import policysearch.tasks.cartpole as cartpole_module
from policysearch.policies.controllers import LinearController, MLPController
from policysearch.tasks.cartpole import (
    NUMPY_ENV,
    CartPoleBalance,
    CartPoleConfig,
    _compiled_episodes,
    _rollout,
    _seeded_initial_states,
    initial_states,
    lqr_weights,
)
from policysearch.tasks.cartpole_env import ENV_ID
from policysearch.tasks.gym_adapter import GymEpisodicTask

CFG = CartPoleConfig()
COMPAT = CartPoleConfig(pybrain2010_compat=True)
# every field away from its default: shorter episodes, so that some fail on their last step, and a
# centre box wider than the track, so that the order of the reward's tests matters (centred first)
OTHER = CartPoleConfig(gravity=9.0, pole_half_length=0.6, pole_mass=0.2, cart_mass=1.3, dt=0.025, force_scale=30.0,
                       force_limit=20.0, n_steps=25, angle_limit=0.5, position_limit=1.5, centre_angle=0.08,
                       centre_position=2.0, init_angle=0.3, init_position=1.2, pybrain2010_compat=True)
CONFIGS = {"correct": CFG, "compat": COMPAT, "other": OTHER}
CONTROLLERS = {
    "linear": LinearController(4, 1, bias=False),
    "linear-bias": LinearController(4, 1, bias=True),
    "mlp-bias": MLPController(4, 4, 1, bias=True),
    "mlp": MLPController(4, 3, 1, bias=False),
}
HUGE = 1.7e308  # weights this large overflow the controller output within an episode (-> return -inf)


def _reference(ctrl, thetas, initial, cfg):
    """``(returns, steps taken, final states)`` of the numpy path, as ``CartPoleBalance`` runs it."""
    task = CartPoleBalance(cfg, controller=ctrl)
    ep = _rollout(task._policy(thetas), thetas.shape[0], None, cfg, initial, record=True, diverge_to_minus_inf=True)
    return ep.returns, ep.alive.sum(axis=1), ep.info["states"][:, -1]


def _thetas(rng, ctrl, n, cfg):
    """``(n, P)``: random weights of scale 1e-2..1e3, a third near the LQR gains (linear: episodes
    that last, and some that fail late), and one row in twelve of size ~HUGE (diverging)."""
    thetas = rng.normal(0.0, 1.0, (n, ctrl.n_params)) * 10.0 ** rng.uniform(-2.0, 3.0, (n, 1))
    if isinstance(ctrl, LinearController):
        near = slice(0, n // 3)
        thetas[near, :4] = lqr_weights(cfg) * (1.0 + rng.normal(0.0, 0.3, (n // 3, 4)))
        if ctrl.bias:
            thetas[near, 4] = rng.normal(0.0, 0.01, n // 3)
    thetas[-(n // 12):] = np.sign(rng.normal(size=(n // 12, ctrl.n_params))) * rng.uniform(0.5, 1.0) * HUGE
    return thetas


def _check_equal(got, ref):
    for name, a, b in zip(("returns", "steps", "final states"), got, ref):
        np.testing.assert_array_equal(a, b, err_msg=name)


# ---- the kernel's arithmetic is the numpy code's, bit for bit -------------------------------------------------
@pytest.mark.parametrize("ctrl_name", list(CONTROLLERS))
@pytest.mark.parametrize("cfg_name", list(CONFIGS))
def test_kernel_equals_the_numpy_path_bit_for_bit(libm_numpy, cfg_name, ctrl_name):
    cfg, ctrl = CONFIGS[cfg_name], CONTROLLERS[ctrl_name]
    rng = np.random.default_rng([3, len(cfg_name), len(ctrl_name)])
    n = 480
    thetas, initial = _thetas(rng, ctrl, n, cfg), initial_states(rng, n, cfg)
    got = _compiled_episodes(ctrl, thetas, initial, cfg)
    _check_equal(got, _reference(ctrl, thetas, initial, cfg))
    returns, steps, final = got
    # the sample holds diverged rows, failures before the last step, and episodes that lasted
    assert np.any(np.isinf(returns)) and not np.any(np.isnan(returns))
    assert np.any(np.isfinite(returns) & (steps < cfg.n_steps)) and np.any(steps == cfg.n_steps)
    if isinstance(ctrl, LinearController):
        assert np.any(np.isinf(returns) & (steps > 0))  # a divergence mid-episode, once the velocities grew


def test_failures_on_the_last_step_and_survivals_both_occur(libm_numpy):
    cfg, ctrl = OTHER, CONTROLLERS["linear"]
    rng = np.random.default_rng(8)
    thetas, initial = _thetas(rng, ctrl, 2000, cfg), initial_states(rng, 2000, cfg)
    returns, steps, final = _compiled_episodes(ctrl, thetas, initial, cfg)
    _check_equal((returns, steps, final), _reference(ctrl, thetas, initial, cfg))
    failed = (np.abs(final[:, 0]) > cfg.angle_limit) | (np.abs(final[:, 2]) > cfg.position_limit)
    last = steps == cfg.n_steps
    assert np.any(last & failed) and np.any(last & ~failed)  # the last step's failure counts (reward -0, not -1)
    centred = (np.abs(final[:, 0]) < cfg.centre_angle) & (np.abs(final[:, 2]) < cfg.centre_position)
    assert np.any(failed & centred & ~last)  # failed in the centre box: reward 0, not the penalty


def test_one_step_episodes_keep_the_sign_of_a_zero_return(libm_numpy):
    # a failure on the only step is rewarded -2 (1 - 1) = -0.0; numpy's sum of that row is +0.0
    cfg = replace(CFG, n_steps=1, angle_limit=0.1)
    ctrl = CONTROLLERS["linear"]
    rng = np.random.default_rng(1)
    thetas, initial = rng.normal(0.0, 1.0, (200, 4)), initial_states(rng, 200, cfg)
    got = _compiled_episodes(ctrl, thetas, initial, cfg)
    ref = _reference(ctrl, thetas, initial, cfg)
    _check_equal(got, ref)
    np.testing.assert_array_equal(np.signbit(got[0]), np.signbit(ref[0]))
    assert np.any(got[1] == 1) and np.any(got[0] == 0) and np.any(got[0] == -1)


@pytest.mark.parametrize("ctrl_name", ["linear-bias", "mlp-bias"])
@pytest.mark.parametrize("n", [1, 2, 1000])
def test_evaluate_equals_the_numpy_path_at_every_batch_size(libm_numpy, ctrl_name, n):
    task = CartPoleBalance(COMPAT, controller=CONTROLLERS[ctrl_name])
    numpy_task = CartPoleBalance(COMPAT, controller=CONTROLLERS[ctrl_name])
    numpy_task.compiled = False
    assert task.uses_kernel() and not numpy_task.uses_kernel()
    thetas = np.random.default_rng(n).normal(0.0, 2.0, (n, task.dim))
    got = task.evaluate(thetas, np.random.default_rng(5))
    np.testing.assert_array_equal(got, numpy_task.evaluate(thetas, np.random.default_rng(5)))
    seeds = np.arange(n) + 40
    np.testing.assert_array_equal(task.evaluate_seeded(thetas, seeds), numpy_task.evaluate_seeded(thetas, seeds))


def test_diverging_and_saturating_controllers_by_hand(libm_numpy):
    # an MLP whose hidden units saturate at 1 and whose output weights sum past the largest double:
    # a = inf at the first step, so the episode ends before it, at its initial state, with -inf
    mlp = MLPController(4, 2, 1, bias=True)
    theta = np.concatenate([np.zeros(8), [10.0, 10.0], [HUGE, HUGE], [0.0]])[None]
    initial = np.array([[0.1, 0.0, 0.3, 0.0]])
    returns, steps, final = _compiled_episodes(mlp, theta, initial, CFG)
    assert returns[0] == -np.inf and steps[0] == 0
    np.testing.assert_array_equal(final, initial)
    # a = w s / pi with w = 1e300 or HUGE: 50 a is huge or overflows; both saturate at +50 N,
    # the episode of a constant action 1 (the cart accelerates right, s stays > 0)
    push = _rollout(lambda obs, t: np.ones((1, 1)), 1, None, CFG, initial, record=True)
    for w in (1e300, HUGE):
        returns, steps, final = _compiled_episodes(LinearController(), np.array([[0.0, 0.0, w, 0.0]]), initial, CFG)
        assert steps[0] == push.alive.sum() < 200 and returns[0] == push.returns[0]
        np.testing.assert_array_equal(final[0], push.info["states"][0, -1])


# ---- numpy as it is -------------------------------------------------------------------------------------------
@plain_numpy_is_libm
@pytest.mark.parametrize("cfg", [CFG, COMPAT], ids=["correct", "compat"])
def test_linear_kernel_equals_plain_numpy_bit_for_bit(cfg):
    rng = np.random.default_rng(21)
    for ctrl in (CONTROLLERS["linear"], CONTROLLERS["linear-bias"]):
        n = 5000
        thetas, initial = _thetas(rng, ctrl, n, cfg), initial_states(rng, n, cfg)
        _check_equal(_compiled_episodes(ctrl, thetas, initial, cfg), _reference(ctrl, thetas, initial, cfg))


@pytest.mark.parametrize("cfg", [CFG, COMPAT], ids=["correct", "compat"])
def test_mlp_kernel_agrees_with_plain_numpy_to_rounding(cfg):
    # numpy's own tanh is a few ulp from libm's: at PyBrain's initial weight scale (std 1) the
    # episodes still end on the same steps with the same returns; the states agree to ~1e-6
    ctrl = MLPController(4, 4, 1, bias=True)
    rng = np.random.default_rng(4)
    z = rng.uniform(-5.0, 5.0, 10_000)
    tanh_ulps = np.abs(np.tanh(z) - [math.tanh(v) for v in z]) / np.spacing(np.abs(np.tanh(z)))
    assert tanh_ulps.max() <= 4
    thetas = rng.normal(0.0, 1.0, (1000, ctrl.n_params))
    initial = initial_states(rng, 1000, cfg)
    returns, steps, final = _compiled_episodes(ctrl, thetas, initial, cfg)
    ref_returns, ref_steps, ref_final = _reference(ctrl, thetas, initial, cfg)
    np.testing.assert_array_equal(returns, ref_returns)
    np.testing.assert_array_equal(steps, ref_steps)
    np.testing.assert_allclose(final, ref_final, rtol=1e-5, atol=1e-9)


@plain_numpy_is_libm
@pytest.mark.parametrize("cfg", [CFG, COMPAT], ids=["correct", "compat"])
def test_evaluate_seeded_equals_the_gym_env_with_the_same_seeds(cfg):
    ctrl = LinearController(4, 1, bias=True)
    rng = np.random.default_rng(6)
    thetas = np.column_stack([lqr_weights(cfg) * (1.0 + rng.normal(0.0, 0.5, (24, 4))), rng.normal(0.0, 0.05, 24)])
    seeds = rng.integers(0, 2**31, 24)
    task = CartPoleBalance(cfg, controller=ctrl)
    assert task.uses_kernel()
    got = task.evaluate_seeded(thetas, seeds)
    env_task = GymEpisodicTask(ENV_ID, ctrl, env_kwargs={"config": cfg})
    np.testing.assert_array_equal(got, env_task.evaluate_seeded(thetas, seeds))
    assert np.any(got > -200) and np.any(got < -200)  # some episodes last, some fail


# ---- rows, seeds and the switch ---------------------------------------------------------------------------------
@pytest.mark.parametrize("ctrl_name", ["linear", "mlp-bias"])
def test_a_row_does_not_depend_on_its_batch(ctrl_name):
    task = CartPoleBalance(controller=CONTROLLERS[ctrl_name])
    rng = np.random.default_rng(2)
    thetas = _thetas(rng, task.controller, 500, CFG)
    seeds = rng.integers(0, 2**31, 500)
    batch = task.evaluate_seeded(thetas, seeds)
    singles = np.concatenate([task.evaluate_seeded(thetas[i : i + 1], seeds[i : i + 1]) for i in range(500)])
    np.testing.assert_array_equal(batch, singles)
    order = rng.permutation(500)
    np.testing.assert_array_equal(task.evaluate_seeded(thetas[order], seeds[order]), batch[order])
    assert len(np.unique(batch)) > 20  # the rows are different episodes


def test_seeded_initial_states_are_the_env_reset_states():
    seeds = np.concatenate([[0, 1, 2**63 - 1], np.random.default_rng(0).integers(0, 2**63, 3000)])
    for cfg in (CFG, OTHER, replace(CFG, init_angle=0.0, init_position=2)):
        got = _seeded_initial_states(seeds, cfg)
        ref = np.concatenate([initial_states(np.random.default_rng(int(s)), 1, cfg) for s in seeds])
        np.testing.assert_array_equal(got, ref)
        assert np.array_equal(np.signbit(got), np.signbit(ref))
    env = gymnasium.make(ENV_ID)
    np.testing.assert_array_equal(env.reset(seed=77)[1]["state"], _seeded_initial_states([77], CFG)[0])


class _Sub(LinearController):
    pass


def test_which_path_runs(monkeypatch):
    calls = []
    original = cartpole_module._rollout
    monkeypatch.setattr(cartpole_module, "_rollout", lambda *a, **k: calls.append(1) or original(*a, **k))
    thetas = np.tile(lqr_weights(), (3, 1))
    for ctrl in (LinearController(), MLPController(4, 2, 1), _Sub()):
        task = CartPoleBalance(controller=ctrl)
        th = thetas if ctrl.n_params == 4 else np.zeros((3, ctrl.n_params))
        calls.clear()
        task.evaluate(th, np.random.default_rng(0))
        task.evaluate_seeded(th, [1, 2, 3])
        assert task.uses_kernel() == (type(ctrl) is not _Sub) and len(calls) == (2 if isinstance(ctrl, _Sub) else 0)
    task = CartPoleBalance()
    monkeypatch.setenv(NUMPY_ENV, "1")
    calls.clear()
    task.evaluate(thetas, np.random.default_rng(0))
    assert not task.uses_kernel() and len(calls) == 1
    monkeypatch.setenv(NUMPY_ENV, "0")
    assert task.uses_kernel()
