"""The runner's stacked repetitions (``jobs.advance`` with ``PolicyGradient.stacked``) give every
job what advancing it alone gives, bit for bit: samples, updates, best samples, stop rules,
divergences, penalties, metric rows, and the state an interrupted iteration leaves."""

import dataclasses
import json

import numpy as np
import pytest

from policysearch.experiments import Setting
from policysearch.experiments.jobs import advance, new_job, task_for
from policysearch.search import PGPE, PIBB, PolicyGradient, PoWER
from policysearch.search.policy_gradient import PolicyGradientStack


def pg(key, task="ball-throw", **options):
    return Setting(key=key, task=task, optimizer="policy-gradient", optimizer_options=options, initial_mean=0.5,
                   initial_std=5.0 if task == "ball-throw" else 0.5, iterations=40, repetitions=4)


SETTINGS = (
    pg("plain"),
    pg("mean", baseline="mean", learning_rate=0.2),
    pg("var", baseline="mean", learn_std=True, std_min=0.5, max_std_change=0.1),
    pg("log-natural", baseline="mean", learn_std=True, std_parameterization="log", natural=True, learning_rate=0.05),
    pg("optimal", baseline="optimal"),
    pg("normalized", baseline="mean", normalize="gradient-norm"),  # not stacked: norms reduce differently in a batch
    pg("diverges", learning_rate=1e5, learn_std=True),  # some repetitions overflow within the 40 iterations
    # stopping rules read each optimizer's state every generation: tolx ends the repetitions at different iterations
    Setting(key="rules", task="sphere", task_options={"dim": 3}, optimizer="policy-gradient",
            optimizer_options={"baseline": "mean", "learn_std": True, "std_parameterization": "log", "n_samples": 8,
                               "learning_rate": 0.3, "stop_rules": True, "tolx": 0.8},
            initial_mean=1.0, initial_std=0.3, iterations=40, repetitions=4),
    # a stop rule on the sphere: repetitions end at different iterations, with samples asked and not told
    Setting(key="reach", task="sphere", task_options={"dim": 3}, optimizer="policy-gradient",
            optimizer_options={"baseline": "mean", "n_samples": 8, "learning_rate": 0.05}, initial_mean=1.0,
            initial_std=0.3, iterations=40, repetitions=4, stop_below=0.2),
)


def pgpe(key, task="sphere", **options):
    extra = {k: options.pop(k) for k in ("stop_below", "paired_seeds", "task_options") if k in options}
    return Setting(key=key, task=task, task_options=extra.pop("task_options", {"dim": 4}), optimizer="pgpe",
                   optimizer_options=options, initial_mean=1.0, initial_std=0.5, iterations=300, repetitions=4, **extra)


PGPE_SETTINGS = (
    pgpe("one-pair"),
    pgpe("three-pairs", n_pairs=3, learning_rate=0.1),
    pgpe("decay-floor", n_pairs=2, weight_decay=0.01, std_min=0.05),
    pgpe("rules", stop_rules=True, tolx=0.01),  # the rules end the repetitions at different iterations
    pgpe("reach", stop_below=1e-4),
    pgpe("normalized", update="normalized"),  # not stacked: one tell each
    pgpe("diverges", learning_rate=1e200, sigma_learning_rate=1e200),
    # seeded returns (the cart-pole), one seed per antithetic pair
    Setting(key="cart-pole", task="cart-pole", optimizer="pgpe", initial_mean=0.0, initial_std=2.0, iterations=40,
            repetitions=3, paired_seeds=True),
)


def on_sphere(optimizer, iterations):
    """A maker of settings of ``optimizer`` on the sphere d = 5, ``key, **options`` (``stop_below`` among them)."""
    def setting(key, stop_below=None, **options):
        return Setting(key=key, task="sphere", task_options={"dim": 5}, optimizer=optimizer, optimizer_options=options,
                       initial_mean=1.0, initial_std=0.5, iterations=iterations, repetitions=4, stop_below=stop_below)
    return setting


xnes, pibb = on_sphere("xnes", 300), on_sphere("pibb", 200)


XNES_SETTINGS = (
    xnes("default"),
    xnes("population", population_size=12, eta_sigma=0.3),
    xnes("rules", stop_rules=True, tolfun=1e-6),  # the rules end the repetitions at different iterations
    xnes("reach", stop_below=1e-3),
    xnes("ipop", restarts="ipop"),  # not stacked: a restart changes the population
    xnes("diverges", eta_mu=1e300),
)


PIBB_SETTINGS = (
    pibb("default"),
    pibb("diagonal-floor", diagonal=True, std_min=1e-3, rho=0.8, eliteness=5.0),
    pibb("rules", stop_rules=True, tolfun=1e-8),  # the rules end the repetitions at different iterations
    pibb("reach", stop_below=1e-4),
    pibb("cem", weighting="cem"),  # not stacked
)


def _state(job):
    opt = job.optimizer
    state = json.dumps(opt.state_dict(), sort_keys=True, default=lambda a: np.asarray(a).tobytes().hex())
    gradient = getattr(opt, "last_gradient", None)
    gradient = None if gradient is None else gradient.tobytes()
    best = None if job.best_theta is None else job.best_theta.tobytes()
    return (job.iteration, job.episodes, job.diverged_at, job.reached_at, job.done, job.best_return, best, state,
            gradient, opt.evaluations)


def _jobs(settings):
    return [new_job(settings, i, r) for i, s in enumerate(settings) for r in range(s.repetitions)]


def _advanced_both_ways(settings, rounds=(3,)) -> tuple[list, list]:
    """Every job advanced to its end together (rounds of ``rounds`` iterations, then the rest: the
    stacks are made and released each round) and each alone; asserts the same rows and states."""
    together, alone = _jobs(settings), _jobs(settings)
    rows = [row for n in (*rounds, 10**4) for row in advance(together, settings, n, on_divergence="stop")]
    rows_alone = [row for job in alone for row in advance([job], settings, 10**4, on_divergence="stop")]
    assert sorted(map(repr, rows)) == sorted(map(repr, rows_alone))
    for a, b in zip(together, alone):
        assert _state(a) == _state(b)
        assert np.array_equal(getattr(a.optimizer, "last_weights", None), getattr(b.optimizer, "last_weights", None))
    return together, [j for j in together if j.reached_at >= 0]


def _of(jobs, index):
    return [j for j in jobs if j.setting_index == index]


def test_stacked_pgpe_repetitions_end_where_each_alone_ends_bit_for_bit():
    together, reached = _advanced_both_ways(PGPE_SETTINGS)  # the first update only sets the baselines
    assert all(j.optimizer.stop() for j in _of(together, 3)) and len({j.iteration for j in _of(together, 3)}) > 1
    assert reached == _of(together, 4) and len({j.reached_at for j in reached}) > 1
    assert all(j.diverged_at >= 0 for j in _of(together, 6))
    assert PGPE.stacked([j.optimizer for j in together[:4]]) is not None
    assert PGPE.stacked([j.optimizer for j in together[20:24]]) is None  # update="normalized"


@pytest.mark.parametrize("optimizer", ["xnes", "snes"])
def test_stacked_nes_repetitions_end_where_each_alone_ends_bit_for_bit(optimizer):
    together, reached = _advanced_both_ways(tuple(dataclasses.replace(s, optimizer=optimizer) for s in XNES_SETTINGS))
    assert all(j.optimizer.stop() for j in _of(together, 2)) and len({j.iteration for j in _of(together, 2)}) > 1
    assert reached == _of(together, 3) and len({j.reached_at for j in reached}) > 1
    assert all(j.diverged_at >= 0 for j in _of(together, 5))
    cls = type(together[0].optimizer)
    assert cls.stacked([j.optimizer for j in together[:4]]) is not None
    assert cls.stacked([j.optimizer for j in together[16:20]]) is None  # restarts


def test_stacked_pibb_repetitions_end_where_each_alone_ends_bit_for_bit():
    together, reached = _advanced_both_ways(PIBB_SETTINGS)
    assert all(j.optimizer.stop() for j in _of(together, 2)) and len({j.iteration for j in _of(together, 2)}) > 1
    assert reached == _of(together, 3) and len({j.reached_at for j in reached}) > 1
    assert PIBB.stacked([j.optimizer for j in together[:4]]) is not None
    assert PIBB.stacked([j.optimizer for j in together[16:20]]) is None  # CEM weights


POWER_SETTINGS = (
    Setting(key="power", task="ball-throw", optimizer="power", initial_mean=0.5, initial_std=5.0, iterations=60,
            repetitions=4),
    Setting(key="power-batch", task="sphere", task_options={"dim": 3}, optimizer="power",
            optimizer_options={"n_samples": 3, "n_best": 5, "beta": 3.0}, initial_mean=1.0, initial_std=0.5,
            iterations=80, repetitions=4, stop_below=0.05),
    # the stopping rules read each repetition's state every generation (here their evaluation limit ends them)
    Setting(key="power-rules", task="sphere", task_options={"dim": 3}, optimizer="power",
            optimizer_options={"beta": 3.0, "stop_rules": True, "max_evaluations": 150}, initial_mean=1.0,
            initial_std=0.1, iterations=400, repetitions=4),
)


def test_stacked_power_repetitions_end_where_each_alone_ends_bit_for_bit():
    together, reached = _advanced_both_ways(POWER_SETTINGS, rounds=(4,) * 6)  # the memories fill, then stacks
    assert reached == _of(together, 1) and len({j.reached_at for j in reached}) > 1
    assert all(j.optimizer.stop() == {"maxfevals": 150} and j.iteration == 150 for j in _of(together, 2))
    fresh = _jobs(POWER_SETTINGS[:1])
    assert PoWER.stacked([j.optimizer for j in fresh]) is None  # memories still empty
    assert PoWER.stacked([j.optimizer for j in together[:4]]) is not None


def test_stacked_repetitions_end_where_each_alone_ends_bit_for_bit():
    together, alone = _jobs(SETTINGS), _jobs(SETTINGS)
    rows = advance(together, SETTINGS, 7, on_divergence="stop")  # two calls: the stacks are released and remade
    rows += advance(together, SETTINGS, 100, on_divergence="stop")
    rows_alone = [row for job in alone for row in advance([job], SETTINGS, 100, on_divergence="stop")]
    assert sorted(rows) == sorted(rows_alone)
    for a, b in zip(together, alone):
        assert _state(a) == _state(b)
    diverged = [j for j in together if j.diverged_at >= 0]
    reached = [j for j in together if j.reached_at >= 0]
    assert 6 in {j.setting_index for j in diverged}  # the comparison covered divergences ...
    assert len({j.reached_at for j in reached}) > 1  # ... and stop rules met at different iterations
    assert all(j.optimizer._asked is not None for j in reached)  # asked, not told, as after their own ask
    ruled = [j for j in together if j.setting_index == 7]
    assert all(j.optimizer.stop() for j in ruled) and len({j.iteration for j in ruled}) > 1  # stopped at different iterations
    assert PolicyGradient.stacked([j.optimizer for j in together[:4]]) is not None


class SometimesNaN:
    """The sphere, with NaN returns for samples whose first coordinate is above 1.2."""

    deterministic, dim = True, 2

    def evaluate(self, thetas, rng=None):
        returns = -np.sum(thetas**2, axis=1)
        return np.where(thetas[:, 0] > 1.2, np.nan, returns)


def test_a_repetition_with_nonfinite_returns_leaves_the_stack_and_takes_its_penalty():
    setting = (Setting(key="penalty", task="sphere", task_options={"dim": 2}, optimizer="policy-gradient",
                       optimizer_options={"baseline": "mean", "n_samples": 6, "nonfinite": "penalty"},
                       initial_mean=1.0, initial_std=0.3, iterations=30, repetitions=5),)
    tasks = {0: SometimesNaN()}
    together, alone = _jobs(setting), _jobs(setting)
    rows = advance(together, setting, 30, tasks=tasks)
    rows_alone = [row for job in alone for row in advance([job], setting, 30, tasks=tasks)]
    assert sorted(map(repr, rows)) == sorted(map(repr, rows_alone))  # NaN means: compare their text
    assert any(np.isnan(row[4]) for row in rows)  # some iterations had NaN returns, all were told their penalty
    for a, b in zip(together, alone):
        assert _state(a) == _state(b) and a.iteration == 30


class Failing:
    """Ball throw whose third evaluation raises."""

    def __init__(self):
        self.task, self.calls = task_for(SETTINGS[0]), 0

    def __getattr__(self, name):
        return getattr(self.task, name)

    def evaluate(self, thetas, rng=None):
        self.calls += 1
        if self.calls == 3:
            raise RuntimeError("simulator crashed")
        return self.task.evaluate(thetas, rng)


def test_an_iteration_that_raises_leaves_each_optimizer_as_its_own_ask_would():
    settings = SETTINGS[:2]
    together, alone = _jobs(settings), _jobs(settings)
    with pytest.raises(RuntimeError, match="crashed"):
        advance(together, settings, 10, tasks={0: (task := Failing()), 1: task})
    for job in alone:  # the same two updates, then the third ask
        advance([job], settings, 2)
        job.optimizer.ask(job.rng)
    for a, b in zip(together, alone):
        assert _state(a) == _state(b) and a.optimizer._asked is not None


def test_the_stack_is_refused_where_its_numbers_would_differ():
    def opts(**options):
        return [PolicyGradient(np.zeros(3), 1.0, **options) for _ in range(3)]

    assert isinstance(PolicyGradient.stacked(opts()), PolicyGradientStack)
    assert PolicyGradient.stacked(opts()[:1]) is None  # one repetition: nothing to batch
    assert isinstance(PolicyGradient.stacked(opts(baseline="optimal")), PolicyGradientStack)
    assert PolicyGradient.stacked(opts(normalize="gradient-norm")) is None
    mixed = opts() + [PolicyGradient(np.zeros(3), 1.0, learning_rate=0.5)]
    assert PolicyGradient.stacked(mixed) is None
    pending = opts()
    pending[1].ask(np.random.default_rng(0))
    assert PolicyGradient.stacked(pending) is None


def test_a_covariance_that_needs_jitter_leaves_the_pibb_stack_for_its_own_tell():
    from policysearch.search.weighted_stacks import _factors_without_jitter

    good = np.array([[2.0, 0.5], [0.5, 1.0]])
    singular = np.array([[1.0, 1.0], [1.0, 1.0]]) - 1e-15 * np.eye(2)  # rounding left it indefinite
    ok = np.ones(3, dtype=bool)
    factors = _factors_without_jitter(np.stack([good, singular, 3.0 * good]), ok)
    assert ok.tolist() == [True, False, True]
    assert np.array_equal(factors[0], np.linalg.cholesky(good)) and np.array_equal(factors[2], np.linalg.cholesky(3 * good))


class LearnAndReport:
    """The sphere, learned from a discounted return and reported as the plain one (``(N, 2)`` returns)."""

    deterministic, dim = True, 3

    def evaluate(self, thetas, rng=None):
        cost = np.sum(thetas**2, axis=1)
        return np.stack([-0.9 * cost, -cost + 0.1 * thetas[:, 0]], axis=1)


@pytest.mark.parametrize("optimizer", ["policy-gradient", "pgpe", "xnes", "pibb"])
def test_a_stack_learns_from_column_0_and_reports_column_1_as_each_alone(optimizer):
    setting = (Setting(key="two-columns", task="sphere", task_options={"dim": 3}, optimizer=optimizer,
                       optimizer_options={"n_samples": 8} if optimizer in ("policy-gradient", "pibb") else {},
                       initial_mean=1.0, initial_std=0.3, iterations=25, repetitions=3),)
    tasks = {0: LearnAndReport()}
    together, alone = _jobs(setting), _jobs(setting)
    rows = advance(together, setting, 25, tasks=tasks)
    rows_alone = [row for job in alone for row in advance([job], setting, 25, tasks=tasks)]
    assert sorted(rows) == sorted(rows_alone) and len(rows) == 75
    for a, b in zip(together, alone):
        assert _state(a) == _state(b) and a.best_return == b.best_return
