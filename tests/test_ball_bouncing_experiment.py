"""The ball-bouncing reproduction's machinery: reported measures beside the learning return, the
two-stage hit simulation, ball-height traces, the preset and its [quick] table, step-based REPS
on the hits task."""

import numpy as np
import pytest

from policysearch.experiments import ExperimentConfig, Setting, load_preset, run
from policysearch.experiments.config import quick_version
from policysearch.experiments.jobs import task_for
from policysearch.experiments.registry import make_optimizer, make_task, optimizer_for
from policysearch.tasks.ball_bouncing import RACKET_CENTRE, TARGET, BallBouncing
from policysearch.tasks.ball_bouncing_steps import BallBouncingHits
from policysearch.tasks.base import evaluate_seeded, learning_and_reported
from policysearch.tasks.functions import Sphere


@pytest.fixture(scope="module")
def thetas():
    rng = np.random.default_rng(3)
    return 0.01 * rng.standard_normal((4, BallBouncing().dim))


def test_a_discounted_task_reports_the_undiscounted_return_beside_the_one_it_learns_from(thetas):
    learned = BallBouncing(discount=0.9, report="undiscounted").evaluate(thetas)
    assert learned.shape == (4, 2)
    assert np.array_equal(learned[:, 0], BallBouncing(discount=0.9).evaluate(thetas))
    assert np.array_equal(learned[:, 1], BallBouncing().evaluate(thetas))
    assert np.all(learned[:, 0] > learned[:, 1])  # discounting shrinks the penalties


def test_reported_hits_count_the_apexes(thetas):
    task = BallBouncing(ball="yz", report="hits")
    both = task.evaluate(thetas)
    apexes = task.apexes(task.simulate(thetas))
    assert np.array_equal(both[:, 1], [len(a) for a in apexes])
    assert np.array_equal(both[:, 0], BallBouncing(ball="yz").evaluate(thetas))


class ReportingSphere(Sphere):
    """The sphere, reporting ten times the return: a run must record column 1 and learn from column 0."""

    def evaluate(self, thetas, rng=None):
        returns = super().evaluate(thetas, rng)
        return np.stack([returns, 10 * returns], axis=1)


def test_the_run_learns_from_column_0_and_records_column_1(tmp_path, monkeypatch):
    from policysearch.experiments.registry import TASKS

    monkeypatch.setitem(TASKS, "reporting-sphere", ReportingSphere)
    settings = lambda task: ExperimentConfig(name=task, settings=(Setting(  # noqa: E731
        key="cma", task=task, task_options={"dim": 3}, optimizer="cmaes", initial_mean=1.0, initial_std=0.5,
        iterations=6, repetitions=2),))
    plain = run(settings("sphere"), tmp_path / "plain", show_progress=False)
    reporting = run(settings("reporting-sphere"), tmp_path / "reporting", show_progress=False)
    a, b = plain.results["cma"], reporting.results["cma"]
    assert np.allclose(b.mean_return, 10 * a.mean_return, rtol=1e-12)  # same search, ten times the record
    assert np.array_equal(np.asarray(a.final_means), np.asarray(b.final_means))


def test_a_task_returning_a_wrong_shape_is_named():
    class Bad(Sphere):
        def evaluate(self, thetas, rng=None):
            return np.zeros((len(thetas), 3))

    with pytest.raises(ValueError, match=r"expected \(2,\) \(or \(2, 2\): the return to learn from"):
        evaluate_seeded(Bad(dim=2), np.zeros((2, 2)), np.arange(2))
    assert [x.tolist() for x in learning_and_reported(np.array([1.0, 2.0]))] == [[1.0, 2.0], [1.0, 2.0]]


class NoisyRows:
    """A task with neither ``evaluate_seeded`` nor ``deterministic``: evaluated one row at a time."""

    dim = 1

    def __init__(self, reported: bool) -> None:
        self.reported = reported

    def evaluate(self, thetas, rng):
        value = float(thetas[0, 0] + rng.random())  # a scalar, as a hand-written task may return
        return np.array([[value, 2 * value]]) if self.reported else value


def test_a_task_evaluated_row_by_row_may_return_a_scalar_or_a_reported_pair():
    thetas, seeds = np.arange(3.0)[:, None], np.arange(3)
    plain = evaluate_seeded(NoisyRows(False), thetas, seeds)
    pair = evaluate_seeded(NoisyRows(True), thetas, seeds)
    expected = [t + np.random.default_rng(s).random() for t, s in zip(range(3), seeds)]
    assert plain.shape == (3,) and np.allclose(plain, expected)
    assert pair.shape == (3, 2) and np.allclose(pair, np.stack([expected, 2 * np.array(expected)], axis=1))


def test_the_two_stage_hit_matches_one_whole_window_rollout():
    task = BallBouncingHits(ball="yz")
    rng = np.random.default_rng(0)
    states = np.tile(task.release_state, (6, 1))
    states[-2:] = task.physics.initial_state(ball_position=TARGET + [0.0, 0.0, 0.5])  # apex after the first stage
    actions = 0.02 * rng.standard_normal((6, task.action_dim))
    staged = task._until_apex(states, actions)
    whole = task.physics.sim.rollout(states, task.physics.controls(task.movement(states, actions)))
    short = task.movement(states, actions, 100)  # integrating less gives the same first steps
    assert np.array_equal(short.position, task.movement(states, actions).position[:, :100])
    found = task._apexes(task.physics.ball_position(whole), task.physics.ball_velocity(whole))
    end = found.argmax(axis=1)
    assert found.any(axis=1).all() and end.max() > task.probe_steps  # both stages are exercised
    for i, e in enumerate(end):  # to the apex: the same trajectory up to the solver's warm start
        assert np.allclose(staged[i, : e + 1], whole[i, : e + 1], atol=1e-6)


def test_the_height_trace_of_the_designed_movements_names_its_apexes():
    for task in (BallBouncing(), BallBouncingHits()):
        time, height, label, note = task.trace(np.zeros(task.dim))
        assert time.shape == height.shape and np.isclose(time[1] - time[0], task.physics.timestep)
        assert note.startswith("25 apexes at") and "m" in label
        assert height.max() < 0.35 and height.min() > 0.0  # bounces, never below the racket centre
    dropped = BallBouncing()
    theta = np.zeros(dropped.dim)
    theta[-2] = 5.0  # a 5 s longer period: the racket barely moves, the ball dies
    time, height, _, _ = dropped.trace(theta)
    assert height.min() > RACKET_CENTRE[2] - 1  # a fallen ball is not drawn falling for ever


def test_the_preset_builds_every_setting_and_its_quick_table_keeps_a_consistent_subset():
    config = load_preset("ball-bouncing")
    assert {s.repetitions for s in config.settings} == {5}  # [TH]: 5 trials per setting
    epsilons = sorted(s.optimizer_options["epsilon"] for s in config.settings if s.key.startswith("eb-eps")
                      and "batch" not in s.key)
    assert epsilons == pytest.approx([0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0])
    for s in config.settings:
        if "batch" in s.key:  # a fixed total of 500 rollouts
            batch = s.optimizer_options.get("n_samples", s.optimizer_options.get("n_episodes"))
            assert batch * s.iterations == 500
        optimizer = optimizer_for(s, task_for(s))
        assert optimizer.n_episodes if hasattr(optimizer, "n_episodes") else optimizer.config.n_samples
    quick = quick_version(config)
    keys = {s.key for s in quick.settings}
    assert keys == set(config.quick["settings"]) and {s.iterations for s in quick.settings} == {4}
    assert all(set(f.settings) <= keys for f in quick.figures)
    assert all({c.better, c.worse} <= keys for c in quick.comparisons) and quick.comparisons
    with pytest.raises(ValueError, match="quick: unknown keys"):
        ExperimentConfig(name="x", settings=config.settings[:1], quick={"repetition": 2})


def test_step_reps_improves_a_2d_ball_on_the_hits_task():
    task = make_task("ball-bouncing-hits", {"ball": "yz", "max_hits": 12, "threads": 2})
    learner = make_optimizer("step-reps", {"epsilon": 0.5, "n_episodes": 30}, task.dim, 0.0, None, task,
                             exploration_std=0.01)
    rng = np.random.default_rng(1)
    hits = []
    for _ in range(4):
        episodes = task.run(learner.ask(rng), learner.n_episodes, rng)
        hits.append(episodes.info["hits"].mean())
        learner.tell(episodes)
        assert abs(learner.last_kl - 0.5) < 0.025  # the bound holds
    assert hits[-1] > hits[0]
