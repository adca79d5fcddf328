"""The ball-catching reproduction's machinery: learning a catch with REINFORCE + SDE, the
final-policy test in summary.md (recomputed from the final means), the Wilson interval, the
preset and its [quick] table."""

import csv

import numpy as np
import pytest

from policysearch.experiments import ExperimentConfig, Setting, load_preset, run
from policysearch.experiments.config import Figure, FinalTest, quick_version
from policysearch.experiments.registry import make_optimizer
from policysearch.experiments.stats import wilson_interval
from policysearch.tasks.ball_catching import BallCatching


def test_reinforce_with_sde_learns_to_catch():
    # PyBrain's SDE std and learning rate with the exact episode score: from w = 0 (an open hand,
    # about -1.2) to a held catch (about -0.09) in 16 updates of 50 episodes
    task = BallCatching()
    learner = make_optimizer("reinforce", {"exploration": "sde"}, task.dim, 0.0, None, task, exploration_std=0.135)
    rng = np.random.default_rng(0)
    history = []
    for _ in range(16):
        policy = learner.ask(rng)
        episodes = task.run(policy, policy.n_episodes, rng)
        learner.tell(episodes)
        history.append(episodes.returns.mean())
    assert history[0] < -1.0 and max(history[-3:]) > -0.5, history
    assert task.catches(learner.mean)[0] >= 5 / 9


def test_wilson_interval_known_answers():
    z2 = 1.959963984540054**2
    assert wilson_interval(0, 10) == pytest.approx((0.0, z2 / (10 + z2)), abs=1e-12)  # upper end z^2 / (n + z^2)
    assert wilson_interval(5, 10) == pytest.approx((0.236593, 0.763407), abs=1e-6)
    assert wilson_interval(10, 10) == pytest.approx((10 / (10 + z2), 1.0), abs=1e-12)  # mirror image of 0 of 10
    assert np.isnan(wilson_interval(0, 0)[0])


def test_the_summary_counts_final_policies_that_catch(tmp_path):
    settings = tuple(Setting(key=key, task="ball-catching", optimizer="reinforce", exploration_std=std,
                             optimizer_options={"exploration": explorer, "n_episodes": 4}, iterations=2, repetitions=3)
                     for key, explorer, std in (("sde", "sde", 0.135), ("gauss", "gaussian", 1.0)))
    config = ExperimentConfig(name="catch", settings=settings, final_test=FinalTest(
        method="catches", label="catches", threshold=1 / 9, stated={"sde": "learns in every run"}))
    result = run(config, tmp_path / "out", show_progress=False)
    with open(result.run_dir / "final_test.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["setting"], int(r["repetition"])) for r in rows] == [(k, r) for k in ("sde", "gauss") for r in range(3)]
    task = BallCatching()
    summary = result.summary_path.read_text()
    assert "## Final policies: catches" in summary and "learns in every run" in summary
    for key in ("sde", "gauss"):
        expected = task.catches(np.stack(result.results[key].final_means))
        scores = np.array([float(r["score"]) for r in rows if r["setting"] == key])
        np.testing.assert_array_equal(scores, expected)
        assert f"| `{key}` | {int(np.sum(expected >= 1 / 9))}/3 |" in summary
    # negative returns: a log cost axis unless the figure asks for the returns as they are (the paper's plots)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from policysearch.experiments.figures import draw_curves

    for yscale, axis, label in (("auto", "log", "cost = -average return (log scale)"), ("linear", "linear", "average return")):
        fig, ax = plt.subplots()
        draw_curves(ax, result, Figure("f", "f", ("sde", "gauss"), yscale=yscale))
        assert (ax.get_yscale(), ax.get_ylabel()) == (axis, label)
        plt.close(fig)
    with pytest.raises(ValueError, match="yscale must be one of"):
        Figure("f", "f", ("sde",), yscale="symlog")


def test_final_test_config_is_checked():
    setting = Setting(key="a", task="ball-catching", optimizer="reinforce")
    with pytest.raises(ValueError, match="names unknown settings"):
        ExperimentConfig(name="x", settings=(setting,), final_test=FinalTest("catches", stated={"b": "text"}))
    with pytest.raises(ValueError, match="task method's name"):
        FinalTest("catches()")
    with pytest.raises(ValueError, match="unknown keys"):
        ExperimentConfig.from_dict({"name": "x", "settings": [{"key": "a"}], "final_test": {"method": "catches",
                                                                                          "limit": 2}})


def test_the_preset_and_its_quick_version():
    config = load_preset("ball-catching")
    assert {s.key for s in config.settings} == {"reinforce", "reinforce-sde", "enac", "enac-sde", "pgpe", "xnes"}
    assert all(s.repetitions == 100 and s.episodes == 2000 for s in config.settings)
    assert config.final_test.method == "catches" and set(config.final_test.stated) == {s.key for s in config.settings}
    quick = quick_version(config)
    assert all(s.repetitions == 3 and s.iterations == 8 for s in quick.settings)
    assert quick.final_test == config.final_test
    enac = config.setting("enac-sde")
    assert enac.optimizer_options == {"exploration": "sde", "n_episodes": 100}  # eNAC needs > 61 episodes
