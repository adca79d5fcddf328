"""The compiled step-based episodes (``tasks/cartpole_steps.py``, ``cartpole_kernel.step_episodes``)
against the numpy batch they replace in ``CartPoleBalance.run`` / ``run_many`` (the reference).

As in tests/test_cartpole_kernel.py, the main comparisons run the reference with numpy's ``sin``,
``cos`` and ``tanh`` replaced by libm's (the kernel's), so they check the kernel's arithmetic and
its draws bit for bit on any machine; the comparisons with numpy as it is follow, bit for bit for
linear controllers where numpy's ``sin``/``cos`` are libm's, and for an MLP to rounding.
"""

import numpy as np
import pytest
from cartpole_helpers import plain_numpy_is_libm

import policysearch.tasks.cartpole_steps as cartpole_steps
from policysearch.policies import GaussianActionNoise, LinearController, StochasticPolicy
from policysearch.policies.controllers import MLPController
from policysearch.policies.explorers import HELD_SCORES, HeldActionNoise, StateDependentExploration
from policysearch.search.step_based import StepENAC, StepREINFORCE
from policysearch.tasks.cartpole import NUMPY_ENV, CartPoleBalance, CartPoleConfig, lqr_weights

CFG = CartPoleConfig()
COMPAT = CartPoleConfig(pybrain2010_compat=True)
FIELDS = ("observations", "actions", "rewards", "alive", "terminated", "truncated", "returns")
EXPLORERS = {"gaussian": lambda std: GaussianActionNoise(1, std)}
EXPLORERS.update({f"held-{p}-{kind}": (lambda std, p=p, kind=kind: HeldActionNoise(1, std, p=p, score=kind))
                  for p in (1.0, 0.5, 0.25, 0.125) for kind in HELD_SCORES})


def _tasks(cfg=CFG):
    compiled, numpy_path = CartPoleBalance(cfg), CartPoleBalance(cfg)
    numpy_path.compiled = False
    return compiled, numpy_path


def _policy(ctrl, params, explorer, n, seed):
    return StochasticPolicy(ctrl, params, explorer, n, np.random.default_rng(seed))


def _assert_same(a, b, pa, pb):
    """Episodes ``a``/``b`` of policies ``pa``/``pb`` equal bit for bit, with the generators' and explorers' states."""
    for name in FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape and x.dtype == y.dtype, name
        np.testing.assert_array_equal(x, y, err_msg=name)
        np.testing.assert_array_equal(np.signbit(x), np.signbit(y), err_msg=name)
    np.testing.assert_array_equal(a.info["states"], b.info["states"])
    assert pa.rng.bit_generator.state == pb.rng.bit_generator.state
    if isinstance(pa.explorer, HeldActionNoise):
        assert pa.explorer._held.shape == pb.explorer._held.shape
        np.testing.assert_array_equal(pa.explorer._held, pb.explorer._held)
        assert len(pa.explorer._resampled) == len(pb.explorer._resampled)
        for x, y in zip(pa.explorer._resampled, pb.explorer._resampled):
            assert x.dtype == y.dtype == bool
            np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(pa.scores(a), pb.scores(b))  # the score kinds read the explorer's state


def _weights(ctrl, cfg, rng):
    """Weights whose episodes survive all steps (LQR, little noise), fail at different steps, or fail fast."""
    lqr = lqr_weights(cfg)
    rows = [lqr, lqr * 0.4, rng.normal(0.0, 1.0, 4)]
    return [np.append(w, rng.normal(0.0, 0.02)) if ctrl.bias else w for w in rows]


# ---- the kernel's arithmetic and draws are the numpy path's, bit for bit ----------------------------------
@pytest.mark.parametrize("n", [1, 2, 50])
@pytest.mark.parametrize("bias", [False, True], ids=["linear", "linear-bias"])
@pytest.mark.parametrize("explorer_name", list(EXPLORERS))
def test_run_equals_the_numpy_path_bit_for_bit(libm_numpy, explorer_name, bias, n):
    cfg = COMPAT if bias else CFG
    ctrl = LinearController(4, 1, bias=bias)
    compiled, numpy_path = _tasks(cfg)
    rng = np.random.default_rng([n, bias, len(explorer_name)])
    lengths = []
    for k, params in enumerate(_weights(ctrl, cfg, rng)):
        std = 0.05 if k == 0 else 0.5
        pa = _policy(ctrl, params, EXPLORERS[explorer_name](std), n, k)
        pb = _policy(ctrl, params, EXPLORERS[explorer_name](std), n, k)
        ra, rb = np.random.default_rng(100 + k), np.random.default_rng(100 + k)
        a, b = compiled.run(pa, n, ra), numpy_path.run(pb, n, rb)
        _assert_same(a, b, pa, pb)
        assert ra.bit_generator.state == rb.bit_generator.state
        lengths.append(a.lengths)
    lengths = np.concatenate(lengths)
    assert np.any(lengths == cfg.n_steps) and len(np.unique(lengths[lengths < cfg.n_steps])) >= min(n, 2)


def test_run_from_given_initial_states_and_a_failure_on_the_last_step(libm_numpy):
    cfg = CartPoleConfig(n_steps=30, angle_limit=0.3)
    compiled, numpy_path = _tasks(cfg)
    initial = np.column_stack([np.linspace(-0.2, 0.2, 400), np.zeros(400), np.linspace(0.5, -0.5, 400), np.zeros(400)])
    ctrl = LinearController()
    pa = _policy(ctrl, lqr_weights(cfg) * 0.3, HeldActionNoise(1, 0.3, p=0.5), 400, 9)
    pb = _policy(ctrl, lqr_weights(cfg) * 0.3, HeldActionNoise(1, 0.3, p=0.5), 400, 9)
    a, b = compiled.run(pa, 400, None, initial=initial), numpy_path.run(pb, 400, None, initial=initial)
    _assert_same(a, b, pa, pb)
    last = a.lengths == cfg.n_steps
    assert np.any(last & a.terminated) and np.any(last & a.truncated)  # the -0.0 reward of the last step, too


def test_run_many_equals_the_numpy_path_and_each_run_alone(libm_numpy):
    compiled, numpy_path = _tasks()
    w = lqr_weights()
    specs = [(LinearController(), w * 0.2, lambda: GaussianActionNoise(1, 1.0), 3),
             (LinearController(4, 1, bias=True), np.append(w, 0.01), lambda: HeldActionNoise(1, 0.7, p=0.25), 50),
             (LinearController(), w * 0.4, lambda: HeldActionNoise(1, 0.4, p=0.125, score="exact"), 7)]

    def requests(seed):
        return [(_policy(c, p, make(), n, seed + k), n, np.random.default_rng(seed + 10 + k))
                for k, (c, p, make, n) in enumerate(specs)]

    got, ref, alone = requests(1), requests(1), requests(1)
    out_got = compiled.run_many(got)
    out_ref = numpy_path.run_many(ref)
    out_alone = [compiled.run(policy, n, rng) for policy, n, rng in alone]
    for a, b, c, (pa, _, ra), (pb, _, rb), (pc, _, rc) in zip(out_got, out_ref, out_alone, got, ref, alone):
        _assert_same(a, b, pa, pb)
        _assert_same(a, c, pa, pc)
        assert ra.bit_generator.state == rb.bit_generator.state == rc.bit_generator.state
    assert len({int(e.lengths.max()) for e in out_got}) > 1  # the groups end at different steps


def test_groups_sharing_a_generator_take_the_numpy_path(monkeypatch):
    # the kernel runs groups one after the other: with one generator for two policies, the numpy
    # path's lock-step interleaving of their draws is kept by running it
    compiled, numpy_path = _tasks()
    calls = _count_kernel_calls(monkeypatch)

    def requests():
        shared = np.random.default_rng(4)
        ctrl = LinearController()
        return [(StochasticPolicy(ctrl, lqr_weights() * s, HeldActionNoise(1, 0.5), 5, shared), 5,
                 np.random.default_rng(s)) for s in (1, 2)]

    got, ref = requests(), requests()
    for a, b, (pa, _, _), (pb, _, _) in zip(compiled.run_many(got), numpy_path.run_many(ref), got, ref):
        _assert_same(a, b, pa, pb)
    assert not calls


# ---- errors ---------------------------------------------------------------------------------------------------
def _error(task, requests):
    with pytest.raises(ValueError) as info:
        task.run_many(requests)
    return str(info.value)


def test_non_finite_actions_raise_the_numpy_paths_error(libm_numpy):
    compiled, numpy_path = _tasks()
    ctrl = LinearController()

    def requests(seed, sizes):
        # a std near the largest double: mean + std z overflows where |z| > ~2.6, at a random step
        return [(_policy(ctrl, lqr_weights(), GaussianActionNoise(1, 7e307), n, seed + k), n, np.random.default_rng(k))
                for k, n in enumerate(sizes)]

    steps = set()
    for seed in range(12):
        for sizes in ((1,), (2, 3, 1)):
            try:
                with np.errstate(over="ignore"):  # std * z overflows: numpy warns, then raises
                    numpy_path.run_many(requests(seed, sizes))
            except ValueError as exc:
                message = str(exc)
                assert _error(compiled, requests(seed, sizes)) == message
                steps.add(int(message.rsplit(" ", 1)[1]))
            else:
                compiled.run_many(requests(seed, sizes))
    assert len(steps) > 1 and max(steps) > 0
    nan = _policy(ctrl, np.full(4, np.nan), HeldActionNoise(1, 1.0), 6, 0)
    assert _error(compiled, [(nan, 6, np.random.default_rng(0))]) == \
        "policy returned non-finite actions for 6 live episodes at step 0"


# ---- numpy as it is -------------------------------------------------------------------------------------------
@plain_numpy_is_libm
@pytest.mark.parametrize("cfg", [CFG, COMPAT], ids=["correct", "compat"])
def test_linear_run_equals_plain_numpy_bit_for_bit(cfg):
    compiled, numpy_path = _tasks(cfg)
    ctrl = LinearController()
    for explorer_name in ("gaussian", "held-0.25-every-step", "held-0.5-exact"):
        pa = _policy(ctrl, lqr_weights(cfg) * 0.7, EXPLORERS[explorer_name](1.0), 50, 3)
        pb = _policy(ctrl, lqr_weights(cfg) * 0.7, EXPLORERS[explorer_name](1.0), 50, 3)
        _assert_same(compiled.run(pa, 50, np.random.default_rng(8)), numpy_path.run(pb, 50, np.random.default_rng(8)),
                     pa, pb)


@plain_numpy_is_libm
@pytest.mark.parametrize("learner_cls", [StepREINFORCE, StepENAC])
@pytest.mark.parametrize("explorer_name", ["gaussian", "held-0.25-every-step", "held-0.5-resampling"])
def test_a_learners_updates_are_the_numpy_paths(learner_cls, explorer_name):
    compiled, numpy_path = _tasks(COMPAT)
    learners = [learner_cls(LinearController(), lqr_weights(COMPAT) * 0.3, EXPLORERS[explorer_name](1.0),
                            n_episodes=20) for _ in range(2)]
    rngs = [np.random.default_rng(5), np.random.default_rng(5)]
    for _ in range(3):
        for task, learner, rng in zip((compiled, numpy_path), learners, rngs):
            learner.tell(task.run(learner.ask(rng), learner.n_episodes, rng))
        np.testing.assert_array_equal(learners[0].mean, learners[1].mean)
    assert not np.array_equal(learners[0].mean, lqr_weights(COMPAT) * 0.3)
    assert rngs[0].bit_generator.state == rngs[1].bit_generator.state


# ---- MLP controllers: compiled too, equal to rounding (numpy's tanh) -----------------------------------------
def _mlp_pair(seed, explorer_name, n):
    ctrl = MLPController(4, 4, 1, bias=True)
    params = np.random.default_rng(seed).normal(0.0, 1.0, ctrl.n_params)  # PyBrain's initial weight scale
    return [_policy(ctrl, params, EXPLORERS[explorer_name](0.3), n, seed) for _ in range(2)]


@pytest.mark.parametrize("explorer_name", ["gaussian", "held-0.25-exact"])
def test_mlp_run_equals_the_numpy_path_with_libm_tanh(libm_numpy, explorer_name):
    compiled, numpy_path = _tasks()
    for seed in range(3):
        pa, pb = _mlp_pair(seed, explorer_name, 20)
        a, b = compiled.run(pa, 20, np.random.default_rng(seed)), numpy_path.run(pb, 20, np.random.default_rng(seed))
        _assert_same(a, b, pa, pb)


def test_mlp_run_agrees_with_plain_numpy_to_rounding():
    compiled, numpy_path = _tasks()
    for seed in range(5):
        pa, pb = _mlp_pair(seed, "held-0.25-every-step", 50)
        a, b = compiled.run(pa, 50, np.random.default_rng(seed)), numpy_path.run(pb, 50, np.random.default_rng(seed))
        for name in ("alive", "terminated", "returns", "rewards"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
        for name in ("observations", "actions"):
            np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-5, atol=1e-9, err_msg=name)
        np.testing.assert_allclose(a.info["states"], b.info["states"], rtol=1e-5, atol=1e-9)
        assert pa.rng.bit_generator.state == pb.rng.bit_generator.state  # same steps, same draws
        np.testing.assert_array_equal(pa.explorer._held, pb.explorer._held)


# ---- which path runs ----------------------------------------------------------------------------------------
def _count_kernel_calls(monkeypatch) -> list:
    from policysearch.tasks import cartpole_kernel  # numba: imported when a test needs it

    calls, original = [], cartpole_kernel.step_episodes
    monkeypatch.setattr(cartpole_kernel, "step_episodes", lambda *a: calls.append(1) or original(*a))
    return calls


class _SubPolicy(StochasticPolicy):
    pass


class _SubHeld(HeldActionNoise):
    pass


def test_which_path_runs(monkeypatch):
    kernel_calls = _count_kernel_calls(monkeypatch)
    numpy_calls, original = [], cartpole_steps._grouped_rollout
    monkeypatch.setattr(cartpole_steps, "_grouped_rollout", lambda *a, **k: numpy_calls.append(1) or original(*a, **k))
    task, w, mlp = CartPoleBalance(), lqr_weights(), MLPController(4, 3, 1)
    cases = [
        (StochasticPolicy(LinearController(), w, HeldActionNoise(1, 0.5), 4, np.random.default_rng(0)), True),
        (StochasticPolicy(mlp, np.zeros(mlp.n_params), GaussianActionNoise(1, 0.5), 4, np.random.default_rng(0)), True),
        (_SubPolicy(LinearController(), w, HeldActionNoise(1, 0.5), 4, np.random.default_rng(0)), False),
        (StochasticPolicy(LinearController(), w, _SubHeld(1, 0.5), 4, np.random.default_rng(0)), False),
        (StochasticPolicy(LinearController(), w, StateDependentExploration(4, 1), 4, np.random.default_rng(0)), False),
        (lambda obs, t: np.zeros((obs.shape[0], 1)), False),
    ]
    for policy, compiled in cases:
        kernel_calls.clear()
        numpy_calls.clear()
        task.run(policy, 4, np.random.default_rng(1))
        assert (len(kernel_calls), len(numpy_calls)) == ((1, 0) if compiled else (0, 1))
    policy = cases[0][0]
    for switch in ("attribute", "environment"):
        kernel_calls.clear()
        numpy_calls.clear()
        numpy_task = CartPoleBalance()
        if switch == "attribute":
            numpy_task.compiled = False
        else:
            monkeypatch.setenv(NUMPY_ENV, "1")
        numpy_task.run(policy, 4, np.random.default_rng(1))
        numpy_task.run_many([(policy, 4, np.random.default_rng(1))])
        assert (len(kernel_calls), len(numpy_calls)) == (0, 2)
    monkeypatch.setenv(NUMPY_ENV, "0")
    kernel_calls.clear()
    task.run_many([(policy, 4, np.random.default_rng(1))])
    assert kernel_calls == [1]
