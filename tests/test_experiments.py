import csv
import json
import tomllib

import numpy as np
import pytest
from scipy import stats

from policysearch.cli import main
from policysearch.errors import NonFiniteError, PolicySearchError
from policysearch.experiments import ExperimentConfig, Setting, load_config, load_preset, preset_names, run
from policysearch.experiments.config import quick_version
from policysearch.experiments.stats import mean_ci, welch_difference


def small(**overrides):
    setting = dict(
        key="s", initial_std=5.0, iterations=4, repetitions=3, optimizer_options={"learning_rate": 0.4, "baseline": "mean", "n_samples": 10}
    )
    setting.update(overrides)
    return ExperimentConfig(name="t", settings=(Setting(**setting),), on_divergence="stop")


def test_mean_ci_matches_student_t():
    values = np.random.default_rng(0).normal(3.0, 2.0, size=(10, 4))
    mean, half, count = mean_ci(values)
    for j in range(4):
        lo, hi = stats.t.interval(0.95, 9, loc=values[:, j].mean(), scale=stats.sem(values[:, j]))
        assert mean[j] == pytest.approx((lo + hi) / 2)
        assert half[j] == pytest.approx((hi - lo) / 2)
    assert np.all(count == 10)
    values[3:, 0] = np.nan  # ended repetitions are left out, not counted as zero
    assert mean_ci(values)[2][0] == 3 and mean_ci(values)[0][0] == pytest.approx(values[:3, 0].mean())


def test_mean_ci_quantiles_are_scipy_stats_bit_for_bit():
    # stats.py takes t quantiles from scipy.special (a faster import): the bands must not move
    values = np.random.default_rng(2).normal(0.0, 1.0, size=(25, 3))
    for n in (2, 3, 7, 25):
        _, half, _ = mean_ci(values[:n])
        var = ((values[:n] - values[:n].mean(axis=0)) ** 2).sum(axis=0) / (n - 1)
        assert np.array_equal(half, stats.t.ppf(0.975, n - 1) * np.sqrt(var / n))


def test_welch_difference_matches_scipy():
    rng = np.random.default_rng(1)
    a, b = rng.normal(1, 1, 12), rng.normal(0, 3, 9)
    diff, half = welch_difference(a, b)
    res = stats.ttest_ind(a, b, equal_var=False)
    lo, hi = res.confidence_interval(0.95)
    assert diff == pytest.approx((lo + hi) / 2) and half == pytest.approx((hi - lo) / 2)


def test_run_directory_contents_and_reproducibility(tmp_path):
    first = run(small(), tmp_path, show_progress=False)
    second = run(small(), tmp_path, show_progress=False)
    assert first.run_dir != second.run_dir
    rows = list(csv.DictReader(open(first.run_dir / "metrics.csv")))
    assert len(rows) == 3 * 4 and rows[-1]["episodes"] == "40"
    np.testing.assert_array_equal(first.results["s"].mean_return, second.results["s"].mean_return)
    assert (first.run_dir / "figures" / "t.png").stat().st_size > 0
    assert not (first.run_dir / "figures" / "t.pdf").exists()  # PDF only on request (formats)
    state = json.loads((first.run_dir / "checkpoints" / "state.json").read_text())
    assert state["finished"] and [(j["repetition"], j["iteration"], j["done"]) for j in state["jobs"]] == [
        (r, 4, True) for r in range(3)
    ]
    assert "| `s` |" in first.summary_path.read_text()
    # config.toml is exactly what ran: loading it gives the same experiment
    assert load_config(first.run_dir / "config.toml") == first.config
    # a different seed gives different numbers
    other = run(small(seed=1), tmp_path, show_progress=False)
    assert not np.array_equal(other.results["s"].mean_return, first.results["s"].mean_return)


def test_divergence_stop_counts_and_error_keeps_rows(tmp_path):
    wild = dict(optimizer_options={"learning_rate": 1e200, "baseline": "none", "n_samples": 10}, iterations=5)
    result = run(small(**wild), tmp_path, show_progress=False)
    res = result.results["s"]
    assert res.n_diverged == 3 and np.all(res.diverged_at < 5) and res.mean_return.shape[1] < 5
    assert "3/3" in result.summary_path.read_text()

    strict = ExperimentConfig(name="strict", settings=small(**wild).settings, on_divergence="error")
    with pytest.raises(NonFiniteError, match="repetition 0"):
        run(strict, tmp_path / "strict", show_progress=False)
    run_dir = next((tmp_path / "strict").iterdir())
    rows = list(csv.DictReader(open(run_dir / "metrics.csv")))
    assert len(rows) >= 1  # the finished iterations were written before the error


def test_unwritable_output_fails_before_computing(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    with pytest.raises(PolicySearchError, match="cannot write"):
        run(small(), blocker / "runs", show_progress=False)


def test_config_validation_messages(tmp_path):
    with pytest.raises(ValueError, match="one of initial_std or initial_variance, not both"):
        Setting(key="x", initial_std=1.0, initial_variance=1.0)
    with pytest.raises(ValueError, match="unknown options"):
        run(small(optimizer_options={"learning_rat": 0.1}), tmp_path / "out", show_progress=False)
    with pytest.raises(ValueError, match="list of 10 numbers"):
        run(small(initial_mean=[0.0, 1.0]), tmp_path / "out", show_progress=False)
    assert not (tmp_path / "out").exists()  # bad settings fail before anything is written
    with pytest.raises(ValueError, match=r"unknown preset 'hw6'; did you mean 'hw5'\? available: ball-bouncing, ball-catching, hw5"):
        load_preset("hw6")


def test_hw5_preset_covers_every_part_and_both_sigma_readings():
    config = load_preset("hw5")
    assert "hw5" in preset_names()
    assert {f.name[0] for f in config.figures} == set("cdefg")
    keys = {s.key for s in config.settings}
    for part in ("c", "d", "e-0.4", "f", "g"):
        assert f"{part}-std5" in keys and f"{part}-var5" in keys
    assert config.setting("c-var5").std() == pytest.approx(np.sqrt(5.0))


@pytest.mark.slow
def test_reproduce_hw5_shows_the_homework_effects(tmp_path, capsys):
    # the whole reproduction (~6e5 rollouts); asserts the effects the homework expects
    assert main(["reproduce", "hw5", "--output", str(tmp_path), "--no-progress"]) == 0
    out = capsys.readouterr().out
    lines = out.strip().splitlines()
    assert out.count("figure:") == 6 and lines[-2].endswith("overview.png")
    run_dir = next(tmp_path.iterdir())
    # and last the animation of the best learned throw (the preset's video), a real MP4
    assert lines[-1].startswith("video:   ") and lines[-1].endswith("-final.mp4")
    assert lines[-1].split()[-1].startswith(str(run_dir / "videos" / "f-log-std5-100"))
    assert (run_dir / "videos").is_dir() and next((run_dir / "videos").iterdir()).read_bytes()[4:8] == b"ftyp"
    curves = {}
    for row in csv.DictReader(open(run_dir / "metrics.csv")):
        curves.setdefault(row["setting"], {}).setdefault(row["repetition"], []).append(float(row["mean_return"]))
    med = {k: np.median([c[-1] for c in v.values()]) for k, v in curves.items()}

    def first_reaching(key, target=-1000.0):
        return np.median([next((i for i, r in enumerate(c) if r >= target), np.inf) for c in curves[key].values()])

    assert med["d-std5"] > 1e6 * med["c-std5"]  # no baseline blows up
    assert med["e-0.2-std5"] > med["d-std5"] / 10  # a larger step is far better within 100 iterations
    assert first_reaching("e-0.4-std5") < 0.7 * first_reaching("e-0.2-std5")
    assert med["e-0.4-var5"] > -20 and med["e-0.4-std5"] > -40
    assert med["f-log-std5"] > 0.5 * med["e-0.4-std5-60"]  # learned sigma: at least 2x lower cost
    assert len(curves["f-uncapped-std5"]["0"]) < 60  # without the trust region sigma blows up
    assert first_reaching("g-std5") < 0.5 * first_reaching("f-log-std5-100")  # natural gradient is faster
    assert "## Comparisons" in (run_dir / "summary.md").read_text()


def test_cli_run_and_errors(tmp_path, capsys):
    code = main(["run", "--baseline", "mean", "--learning-rate", "0.4", "--iterations", "3", "--repetitions", "2",
                 "--samples", "10", "--variance", "5", "--option", "std_min=0.5", "--output", str(tmp_path), "--no-progress"])
    assert code == 0
    assert "summary:" in capsys.readouterr().out
    cfg = tomllib.loads(next(tmp_path.iterdir()).joinpath("config.toml").read_text())
    given = {"baseline": "mean", "learning_rate": 0.4, "n_samples": 10, "std_min": 0.5}
    written = cfg["settings"][0]["optimizer_options"]
    assert {k: written[k] for k in given} == given and written["learn_std"] is False  # and the defaults that ran

    assert main(["run", "--learning-rate", "-1", "--output", str(tmp_path), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "learning_rate must be a finite number > 0" in err[0]
    assert main(["run", "--task-option", "release_step=500", "--output", str(tmp_path)]) == 2
    assert "release_step" in capsys.readouterr().err
    assert main(["list"]) == 0 and "hw5" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["reproduce", "nonexistent"])


def test_episode_budget_ends_repetitions_and_rollout_axis(tmp_path):
    config = ExperimentConfig(
        name="budget",
        settings=(Setting(key="b", initial_std=5.0, iterations=10_000, episodes=95, repetitions=2,
                          optimizer_options={"n_samples": 10, "baseline": "mean", "learning_rate": 0.4}),),
        figures=(),
        target_return=-1e5,
    )
    result = run(config, tmp_path, show_progress=False)
    res = result.results["b"]
    assert res.mean_return.shape == (2, 10)  # 10 iterations of 10 rollouts cover the 95-rollout budget
    np.testing.assert_array_equal(res.episodes[0], np.arange(10, 101, 10))
    assert "rollouts to reach -1e+05" in result.summary_path.read_text()


def test_function_table_counts_evaluations_to_target(tmp_path):
    from policysearch.experiments.function_table import FunctionTable, evaluations_to_target

    # the policy gradient with a fixed std cannot get below the noise floor: never reaches 1e-10
    rng = np.random.default_rng(0)
    assert evaluations_to_target("policy-gradient", {"n_samples": 10}, "sphere", 2, 1e-10, 500, rng) == np.inf
    # a loose target is reached, and counted in whole iterations of 10 rollouts
    evals = evaluations_to_target("policy-gradient", {"n_samples": 10, "learning_rate": 0.05, "baseline": "mean"},
                                  "sphere", 2, 3.0, 5000, rng)
    assert np.isfinite(evals) and evals % 10 == 0
    table = FunctionTable(algorithms={"pg": {"optimizer": "policy-gradient", "options": {"n_samples": 10}}},
                          functions=("sphere",), dims=(2,), target=1e3, budget_per_dim=50, seeds=3)
    result = run(ExperimentConfig(name="ft", settings=(), function_table=table), tmp_path, show_progress=False)
    text = (result.run_dir / "function_table.md").read_text()
    assert "| sphere | 2 | 10 [10-10] (3/3) |" in text  # f(1, 1) = 2 < 1e3 at the first batch
    assert "## Test functions" in result.summary_path.read_text()
    assert load_config(result.run_dir / "config.toml") == result.config


def test_optimizers_preset_covers_every_optimizer_default_and_tuned():
    from policysearch.experiments.registry import OPTIMIZERS
    from policysearch.experiments.runner import check_settings

    config = load_preset("optimizers")
    check_settings(config)  # every task / optimizer / option in it is valid
    keys = {s.key for s in config.settings}
    for name in OPTIMIZERS:
        assert {f"{name}-default", f"{name}-tuned"} <= keys
    assert all(s.episodes == 5000 and s.repetitions == 10 for s in config.settings)
    assert {f.x for f in config.figures} == {"episodes"}
    table = config.function_table
    assert set(table.functions) == {"sphere", "ellipsoid", "rosenbrock", "rastrigin"} and table.dims == (2, 10, 30)
    quick = quick_version(config)
    assert quick.function_table.dims == (2, 10) and all(s.repetitions == 3 for s in quick.settings)


def test_episodes_to_success_uses_a_running_mean_over_rollouts():
    from policysearch.experiments.report import episodes_to_success
    from policysearch.experiments.runner import SettingResult

    # batches of 10 rollouts; iteration means -300, -250, -150, -100, -50
    means = np.array([[-300.0, -250.0, -150.0, -100.0, -50.0], [-300.0] * 5])
    episodes = np.tile(np.arange(10.0, 51.0, 10.0), (2, 1))
    res = SettingResult(Setting(key="x", initial_std=1.0), episodes, means, means, means, np.array([-1, -1]))
    # window 20: running means -275, -200 (at 30 rollouts), -125, -75
    np.testing.assert_array_equal(episodes_to_success(res, -200.0, 20), [30.0, np.inf])
    np.testing.assert_array_equal(episodes_to_success(res, -100.0, 20), [50.0, np.inf])
    # window 10 = one batch: the first iteration mean >= -150
    np.testing.assert_array_equal(episodes_to_success(res, -150.0, 10), [30.0, np.inf])


@pytest.mark.slow
def test_step_based_learners_run_through_the_runner_on_the_cart_pole(tmp_path):
    settings = (
        Setting(key="enac", task="cart-pole", optimizer="enac", exploration_std=1.0, iterations=12, repetitions=2),
        Setting(key="pgpe", task="cart-pole", optimizer="pgpe", initial_std=2.0, iterations=300, repetitions=2),
    )
    result = run(ExperimentConfig(name="pole", settings=settings, success={"balanced": -200.0}), tmp_path,
                 show_progress=False)
    enac = result.results["enac"]
    np.testing.assert_array_equal(enac.episodes[0], np.arange(50, 601, 50))  # 50 episodes per update
    # both learn to balance within these few hundred episodes (PyBrain defaults; measured)
    assert np.all(enac.mean_return[:, -3:].mean(axis=1) > -200)
    assert np.all(result.results["pgpe"].mean_return[:, -50:].mean(axis=1) > -200)
    assert "## Success" in result.summary_path.read_text()


def test_step_based_learner_needs_a_step_based_task(tmp_path):
    bad = ExperimentConfig(name="bad", settings=(Setting(key="x", optimizer="enac", exploration_std=1.0),))
    with pytest.raises(ValueError, match="action space and needs a step task"):
        run(bad, tmp_path, show_progress=False)
    mixed = ExperimentConfig(name="bad", settings=(Setting(key="x", task="cart-pole", optimizer="enac", initial_std=1.0),))
    with pytest.raises(ValueError, match="give exploration_std .*not initial_std"):  # the two stds are different settings
        run(mixed, tmp_path, show_progress=False)
    episodic = ExperimentConfig(name="bad", settings=(Setting(key="x", task="cart-pole", optimizer="pgpe"),))
    with pytest.raises(ValueError, match="searches parameter space: give initial_std or initial_variance"):
        run(episodic, tmp_path, show_progress=False)
    worse = ExperimentConfig(name="bad", settings=(Setting(key="x", task="cart-pole", optimizer="reinforce",
                                                           exploration_std=1.0, optimizer_options={"exploration": "ou"}),))
    with pytest.raises(ValueError, match="unknown exploration 'ou'; available: gaussian, held, sde"):
        run(worse, tmp_path, show_progress=False)


def test_pole_balancing_preset_is_the_papers_protocol():
    from policysearch.experiments.runner import check_settings

    config = load_preset("pole-balancing")
    check_settings(config)
    assert all(s.repetitions == 40 and s.episodes == 4000 and s.task == "cart-pole" for s in config.settings)
    assert [f.band for f in config.figures] == ["std-minmax", "std-minmax"]
    ps = sorted(s.optimizer_options["exploration_options"]["p"] for s in config.settings if s.optimizer == "reinforce")
    assert ps == [0.125, 0.25, 0.5, 1.0]
    assert config.success == {"balanced": -200.0, "centred": -50.0}


def test_report_is_rebuilt_identically_from_the_run_directory(tmp_path, capsys):
    from policysearch.experiments.runner import load_run

    result = run(small(), tmp_path, show_progress=False)
    before = result.summary_path.read_text()
    loaded = load_run(result.run_dir)
    np.testing.assert_array_equal(loaded.results["s"].mean_return, result.results["s"].mean_return)
    np.testing.assert_array_equal(loaded.results["s"].final_means[0], result.results["s"].final_means[0])
    result.summary_path.unlink()
    assert main(["report", str(result.run_dir)]) == 0
    assert result.summary_path.read_text() == before
    assert main(["report", str(tmp_path / "missing")]) == 2
    assert "not a readable run directory" in capsys.readouterr().err


def test_one_progress_bar_whose_total_learns_the_rollout_budget(tmp_path, capsys):
    config = ExperimentConfig(name="bar", settings=(
        Setting(key="fixed", initial_std=5.0, iterations=6, repetitions=2, optimizer_options={"n_samples": 10}),
        Setting(key="budget", task="cart-pole", optimizer="xnes", initial_std=0.5, iterations=100_000, repetitions=2,
                episodes=40),
    ))
    result = run(config, tmp_path, show_progress=True)
    err = capsys.readouterr().err
    rows = sum(1 for _ in open(result.run_dir / "metrics.csv")) - 1
    lines = [line for line in err.replace("\r", "\n").splitlines() if line.strip()]
    last = [line for line in lines if line.startswith("bar:")][-1]
    assert last.startswith("bar: 100%") and f" {rows}/{rows} iterations " in last  # budgeted: 5 iterations of 8, not 100,000
    assert {line.split(":")[0] for line in lines} == {"bar", "bar report"}  # one bar for the runs, one for the figures
    assert [line for line in lines if line.startswith("bar report")][-1].startswith("bar report: 2/2 files")
