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
