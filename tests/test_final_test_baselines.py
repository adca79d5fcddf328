"""The final-policy test's baseline rows: a task's hand-made policies (``baselines()``) scored by
the same test as the learners' final means, in final_test.csv and summary.md."""

import csv

import numpy as np
import pytest

from policysearch.experiments import ExperimentConfig, Setting, run
from policysearch.experiments.config import FinalTest
from policysearch.experiments.registry import TASKS
from policysearch.tasks.functions import Sphere


class SphereWithBaselines(Sphere):
    """The sphere with a final test (the fraction of coordinates within 0.5 of the optimum) and two baselines."""

    def near(self, thetas):
        return np.mean(np.abs(np.asarray(thetas)) < 0.5, axis=1)

    def baselines(self):
        return {"the optimum": np.zeros(self.dim), "half way": np.r_[np.zeros(self.dim // 2), np.ones(self.dim - self.dim // 2)]}


@pytest.fixture
def sphere_task():
    TASKS["sphere-with-baselines"] = SphereWithBaselines
    yield
    del TASKS["sphere-with-baselines"]


def test_baselines_are_scored_beside_the_learners(tmp_path, sphere_task):
    setting = Setting(key="cma", task="sphere-with-baselines", task_options={"dim": 4}, optimizer="cmaes",
                      initial_mean=2.0, initial_std=0.5, iterations=3, repetitions=2)
    test = FinalTest(method="near", label="near", threshold=1.0, baselines=True)
    result = run(ExperimentConfig(name="b", settings=(setting,), final_test=test), tmp_path / "out", show_progress=False)
    with open(result.run_dir / "final_test.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["setting"], r["score"]) for r in rows[2:]] == [("baseline:sphere-with-baselines:the optimum", "1.0"),
                                                             ("baseline:sphere-with-baselines:half way", "0.5")]
    summary = result.summary_path.read_text()
    assert "| baseline on `sphere-with-baselines`: the optimum | succeeds | n/a | 1 |" in summary
    assert "| baseline on `sphere-with-baselines`: half way | fails | n/a | 0.5 |" in summary
    # without the flag there are no baseline rows
    plain = run(ExperimentConfig(name="p", settings=(setting,), final_test=FinalTest(method="near")), tmp_path / "plain",
                show_progress=False)
    assert "baseline" not in plain.summary_path.read_text()
    with pytest.raises(ValueError, match="baselines must be true or false"):
        FinalTest(method="near", baselines="yes")


def test_each_task_reaches_for_its_own_target(tmp_path):
    # two tasks in one experiment: the sphere's target is easy, the ellipsoid's unreachable in 4 iterations
    settings = (Setting(key="s", task="sphere", task_options={"dim": 3}, optimizer="cmaes", initial_mean=1.0,
                        initial_std=0.5, iterations=4, repetitions=2),
                Setting(key="e", task="ellipsoid", task_options={"dim": 3}, optimizer="cmaes", initial_mean=1.0,
                        initial_std=0.5, iterations=4, repetitions=2))
    config = ExperimentConfig(name="t", settings=settings, target_return={"sphere": -100.0, "ellipsoid": -1e-12})
    assert (config.target_for("s"), config.target_for("e")) == (-100.0, -1e-12)
    result = run(config, tmp_path / "out", show_progress=False)
    summary = result.summary_path.read_text()
    assert "target (its task's) | iterations to reach it" in summary
    rows = {line.split("|")[1].strip(): line for line in summary.splitlines() if line.startswith("| `")}
    assert rows["`s`"].endswith("| -100 | 1 [1-1] | 7 [7-7] |")  # CMA-ES's 7 samples per iteration in dim 3
    assert rows["`e`"].endswith("| -1e-12 | never in 4 | never in 28 |")
    with pytest.raises(ValueError, match="names the task 'rastrigin', which no setting runs"):
        ExperimentConfig(name="t", settings=settings, target_return={"rastrigin": 0.0})
    with pytest.raises(ValueError, match="target_return for 'sphere' must be a finite number"):
        ExperimentConfig(name="t", settings=settings, target_return={"sphere": "high"})
    with pytest.raises(ValueError, match="target_return must be a finite number or a table"):
        ExperimentConfig(name="t", settings=settings, target_return="high")


def test_success_thresholds_by_task_and_the_success_comparison(tmp_path):
    from policysearch.experiments.config import Comparison
    from policysearch.experiments.report import episodes_to_success

    settings = (Setting(key="s", task="sphere", task_options={"dim": 3}, optimizer="cmaes", initial_mean=1.0,
                        initial_std=0.5, iterations=12, repetitions=3),
                Setting(key="e", task="ellipsoid", task_options={"dim": 3}, optimizer="cmaes", initial_mean=1.0,
                        initial_std=0.5, iterations=6, repetitions=3))
    config = ExperimentConfig(name="t", settings=settings, success={"solved": {"sphere": -2.0, "ellipsoid": -1e-12}},
                              success_window=14, comparisons=(Comparison("s", "e", "sphere first", metric="success"),))
    assert config.success_threshold("solved", "e") == -1e-12
    result = run(config, tmp_path / "out", show_progress=False)
    summary = result.summary_path.read_text()
    assert "| setting | solved (return >= its task's: sphere -2, ellipsoid -1e-12) |" in summary
    sphere = episodes_to_success(result.results["s"], -2.0, 14)
    assert np.all(np.isfinite(sphere)) and np.all(sphere >= 14)  # a full window first
    assert np.all(np.isinf(episodes_to_success(result.results["e"], -1e-12, 14)))
    row = next(line for line in summary.splitlines() if line.startswith("| sphere first"))
    assert "rollouts to a running mean of 14 at -2 / -1e-12" in row and "reached the target in 3 / 0 of 3" in row
    with pytest.raises(ValueError, match="uses metric 'success', which needs a success threshold"):
        ExperimentConfig(name="t", settings=settings, comparisons=(Comparison("s", "e", "c", metric="success"),))
    with pytest.raises(ValueError, match="success 'solved' names the task 'rastrigin'"):
        ExperimentConfig(name="t", settings=settings, success={"solved": {"rastrigin": 0.0}})
