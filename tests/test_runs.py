"""policysearch runs / show: run directories found on disk, their status as they left it, and the
headline numbers, checked against runs made here."""

import json
import os

import numpy as np
import pytest

from policysearch.cli import main
from policysearch.experiments import ExperimentConfig, Setting, run
from policysearch.experiments import runner as runner_module
from policysearch.experiments.results import final_returns, load_run
from policysearch.experiments.rundir import locked_run_dir
from policysearch.experiments.runs import find_runs, run_status


def tiny(name: str, learning_rate: float = 0.4) -> ExperimentConfig:
    options = {"learning_rate": learning_rate, "baseline": "mean", "n_samples": 10}
    return ExperimentConfig(name=name, settings=(
        Setting(key="fast", initial_std=5.0, iterations=4, repetitions=3, optimizer_options=options),
        Setting(key="slow", initial_std=5.0, iterations=4, repetitions=2, optimizer_options={**options, "learning_rate": 0.1}),
    ))


def stopped_run(tmp_path, monkeypatch, error: BaseException):
    """A run whose second round raises ``error``; returns its directory."""
    advance, calls = runner_module.advance, []

    def failing(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise error
        return advance(*args, **kwargs)

    monkeypatch.setattr(runner_module, "advance", failing)
    before = set(tmp_path.iterdir())
    with pytest.raises(BaseException):  # segment_seconds ~0: one iteration in the first round
        run(tiny(type(error).__name__.lower()), tmp_path, show_progress=False, segment_seconds=1e-9)
    monkeypatch.undo()
    (run_dir,) = set(tmp_path.iterdir()) - before
    return run_dir


def test_status_of_finished_interrupted_failed_and_running_runs(tmp_path, monkeypatch):
    finished = run(tiny("done"), tmp_path, show_progress=False).run_dir
    interrupted = stopped_run(tmp_path, monkeypatch, KeyboardInterrupt())
    failed = stopped_run(tmp_path, monkeypatch, RuntimeError("the simulator broke"))
    assert run_status(finished) == ("finished", "")
    assert run_status(interrupted) == ("interrupted", "")
    assert run_status(failed) == ("failed", "RuntimeError: the simulator broke")
    with locked_run_dir(finished):  # another writer holds it
        assert run_status(finished)[0] == "running"
    assert find_runs(tmp_path) == [finished, interrupted, failed]  # oldest first (same second: by name)

    runner_module.resume(interrupted, show_progress=False)  # a resume clears how it stopped
    assert run_status(interrupted) == ("finished", "")


def test_runs_lists_every_run_with_its_best_setting(tmp_path, monkeypatch, capsys):
    finished = run(tiny("done"), tmp_path, show_progress=False)
    stopped_run(tmp_path, monkeypatch, KeyboardInterrupt())
    assert main(["runs", str(tmp_path), "--json"]) == 0
    rows = {r["name"]: r for r in json.loads(capsys.readouterr().out)}
    assert {name: r["status"] for name, r in rows.items()} == {"done": "finished", "keyboardinterrupt": "interrupted"}
    medians = {key: np.median(final_returns(res)) for key, res in finished.results.items()}
    best = max(medians, key=medians.get)
    assert rows["done"]["best_setting"] == best and rows["done"]["best_final"] == pytest.approx(medians[best])
    assert rows["done"]["settings"] == 2 and rows["done"]["repetitions"] == 5
    assert rows["done"]["what"] == "policy-gradient on ball-throw"

    assert main(["runs", str(tmp_path)]) == 0
    table = capsys.readouterr().out.splitlines()
    assert table[0].split()[:3] == ["run", "what", "status"]
    (line,) = [t for t in table if t.startswith(finished.run_dir.name)]
    assert "finished" in line and f"{medians[best]:.4g} ({best})" in line


def test_show_prints_settings_status_and_headline(tmp_path, capsys):
    result = run(tiny("done"), tmp_path, show_progress=False)
    assert main(["show", str(result.run_dir)]) == 0
    out = capsys.readouterr().out
    assert "status:   finished" in out and "2 settings, 5 repetitions" in out
    assert "fast: policy-gradient on ball-throw, std 5, 4 iterations x 3; learning_rate=0.4" in out
    assert "slow: policy-gradient on ball-throw, std 5, 4 iterations x 2; learning_rate=0.1" in out
    finals = final_returns(load_run(result.run_dir).results["fast"])
    (row,) = [line for line in out.splitlines() if line.startswith("fast ")]
    assert row.split()[3] == f"{np.median(finals):.4g}"


def test_runs_in_a_folder_that_is_not_there_says_what_to_give(tmp_path, capsys):
    assert main(["runs", str(tmp_path / "missing")]) == 2
    assert "is not a directory; give the folder runs were written to" in capsys.readouterr().err


# ---- learned policies: policies.npz, RunResult.policy, policysearch evaluate --------------------
def test_policies_file_holds_final_means_and_best_samples(tmp_path):
    from policysearch.experiments.jobs import task_for
    from policysearch.experiments.results import POLICY_FILE
    from policysearch.tasks.base import evaluate_seeded

    result = run(tiny("done"), tmp_path, show_progress=False)
    saved = np.load(result.run_dir / POLICY_FILE)
    for key, res in result.results.items():
        np.testing.assert_array_equal(saved[f"{key}::final_mean"], np.stack(res.final_means))
        # the best sample's return is the best max_return of any iteration ...
        np.testing.assert_array_equal(saved[f"{key}::best_return"], np.nanmax(res.max_return, axis=1))
        # ... and replaying it (the ball throw is deterministic) gives that return again
        replayed = evaluate_seeded(task_for(res.setting), saved[f"{key}::best_sample"], np.zeros(res.setting.repetitions, np.uint64))
        np.testing.assert_array_equal(replayed, saved[f"{key}::best_return"])


def test_policy_defaults_to_the_best_setting_and_repetition(tmp_path):
    result = load_run(run(tiny("done"), tmp_path, show_progress=False).run_dir)
    medians = {key: np.median(final_returns(res)) for key, res in result.results.items()}
    best = max(medians, key=medians.get)
    rep = int(np.argmax(final_returns(result.results[best])))
    np.testing.assert_array_equal(result.policy(), result.results[best].final_means[rep])
    np.testing.assert_array_equal(result.policy("slow", 1, "best-sample"), result.results["slow"].best_samples[1])
    with pytest.raises(ValueError, match="setting 'fats' is not in this run; its settings: fast, slow"):
        result.policy("fats")
    with pytest.raises(ValueError, match="which must be 'final'"):
        result.policy("fast", which="worst")


def test_evaluate_replays_on_seeds_training_never_used(tmp_path, capsys):
    from policysearch.experiments.jobs import task_for
    from policysearch.experiments.seeding import evaluation_seeds, sample_seeds
    from policysearch.tasks.base import evaluate_seeded

    assert main(["run", "--task", "cart-pole", "--optimizer", "pgpe", "--std", "2", "--iterations", "5",
                 "--repetitions", "2", "--output", str(tmp_path), "--no-progress"]) == 0
    capsys.readouterr()
    (run_dir,) = tmp_path.iterdir()
    assert main(["evaluate", str(run_dir), "--episodes", "6", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    result = load_run(run_dir)
    setting = result.results["run"].setting
    assert [r["repetition"] for r in rows] == [0, 1]
    for r in rows:
        seeds = evaluation_seeds(setting.seed, r["repetition"], 6)
        assert not set(seeds.tolist()) & {int(s) for i in range(5) for s in sample_seeds(setting.seed, r["repetition"], i, 2)}
        theta = result.results["run"].final_means[r["repetition"]]
        expected = evaluate_seeded(task_for(setting), np.tile(theta, (6, 1)), seeds)
        np.testing.assert_array_equal(r["returns"], expected)
    assert len({tuple(r["returns"]) for r in rows}) == 2 and len(set(rows[0]["returns"])) > 1  # the seeds differ
    assert main(["evaluate", str(run_dir), "--episodes", "6"]) == 0
    out = capsys.readouterr().out
    assert f"run: mean over 2 repetitions {np.mean([np.mean(r['returns']) for r in rows]):.4g}" in out


def test_a_resumed_run_keeps_the_best_samples_of_an_uninterrupted_one(tmp_path, monkeypatch):
    from policysearch.experiments.results import POLICY_FILE

    whole = run(tiny("keyboardinterrupt"), tmp_path / "whole", show_progress=False).run_dir
    (tmp_path / "cut").mkdir()
    cut = stopped_run(tmp_path / "cut", monkeypatch, KeyboardInterrupt())
    runner_module.resume(cut, show_progress=False)
    a, b = np.load(whole / POLICY_FILE), np.load(cut / POLICY_FILE)
    assert sorted(a) == sorted(b)
    for name in a:
        np.testing.assert_array_equal(a[name], b[name])


# ---- policysearch compare ----------------------------------------------------------------------
def test_compare_draws_every_run_and_tests_final_returns_against_the_first(tmp_path, capsys):
    from scipy import stats

    from policysearch.experiments.compare import compare_figure, merged_run
    from policysearch.experiments.results import final_or_worst

    a = run(tiny("a"), tmp_path, show_progress=False)
    b = run(tiny("b", learning_rate=0.1), tmp_path, show_progress=False)
    out_png = tmp_path / "cmp.png"
    assert main(["compare", str(a.run_dir), str(b.run_dir), "--setting", "fast", "--x", "episodes", "-o", str(out_png)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split()[:2] == ["setting", "n"] and lines[-1] == f"figure:  {out_png}"
    first, second = (final_or_worst(r.results["fast"]) for r in (a, b))
    p = stats.mannwhitneyu(second, first, alternative="two-sided").pvalue
    assert lines[1].startswith(f"{a.run_dir.name}.fast") and lines[1].split()[2] == f"{np.median(first):.4g}"
    assert lines[2].startswith(f"{b.run_dir.name}.fast") and lines[2].split()[-1] == f"{p:.2g}"
    assert out_png.read_bytes().startswith(b"\x89PNG")

    merged = merged_run([a.run_dir, b.run_dir])  # every setting of both
    assert list(merged.results) == [f"{r.run_dir.name}.{k}" for r in (a, b) for k in ("fast", "slow")]
    import matplotlib.pyplot as plt

    drawn = []
    original = plt.Figure.savefig
    try:
        plt.Figure.savefig = lambda fig, *args, **kw: drawn.append(fig)
        compare_figure(merged, tmp_path / "all.png")
    finally:
        plt.Figure.savefig = original
    (ax,) = drawn[0].axes
    assert [t.get_text() for t in ax.get_legend().get_texts()] == [f"{r.run_dir.name}: {k}" for r in (a, b) for k in ("fast", "slow")]


def test_compare_names_a_setting_a_run_lacks(tmp_path, capsys):
    a = run(tiny("a"), tmp_path, show_progress=False)
    assert main(["compare", str(a.run_dir), "--setting", "medium"]) == 2
    assert "has no setting 'medium'; its settings: fast, slow" in capsys.readouterr().err


# ---- the config's video and the files' permissions ------------------------------------------------
def test_a_config_video_is_rendered_with_the_report(tmp_path):
    import os
    import stat
    from dataclasses import replace

    import imageio

    from policysearch.experiments.config import quick_version
    from policysearch.experiments.registry import make_task

    old = os.umask(0o022)
    try:
        config = replace(tiny("film"), video={"setting": "fast"})
        result = run(config, tmp_path, show_progress=False)
    finally:
        os.umask(old)
    (video,) = result.videos
    finals = final_returns(result.results["fast"])
    rep = int(np.argmax(finals))
    assert video == result.run_dir / "videos" / (f"fast-r{rep}-final.mp4" if rep else "fast-final.mp4")
    theta = result.results["fast"].final_means[rep]
    expected = list(make_task("ball-throw", {}).frames(theta, width=640, height=480, fps=30))
    assert len([frame for frame in imageio.get_reader(video, format="FFMPEG")]) == len(expected)
    for path in (video, result.summary_path, result.run_dir / "figures" / "film.png", result.run_dir / "config.toml"):
        assert stat.S_IMODE(path.stat().st_mode) == 0o644, path  # ordinary files, as the umask says
    assert quick_version(config).video == {"setting": "fast"}
    assert quick_version(replace(config, quick={"settings": ["slow"]})).video == {}
    with pytest.raises(ValueError, match="video must be"):
        replace(config, video={"setting": "medium"})


def test_a_forked_child_does_not_keep_the_run_lock(tmp_path):
    # the report's workers fork inside the lock; after a SIGKILL of the run they must not keep
    # the directory busy (an immediate resume takes the lock)
    read, write = os.pipe()
    started_read, started_write = os.pipe()
    with locked_run_dir(tmp_path):
        pid = os.fork()
        if pid == 0:  # the child outlives the parent's hold of the lock
            os.write(started_write, b"s")  # after the fork hooks ran
            os.read(read, 1)
            os._exit(0)
        os.read(started_read, 1)
    try:
        with locked_run_dir(tmp_path):
            taken = True
    finally:
        os.write(write, b"x")
        os.waitpid(pid, 0)
    assert taken


def test_a_script_without_a_main_guard_runs_once(tmp_path):
    # a local run's report workers are forked: spawned or fork-server workers re-import the main
    # module, which re-runs a script that calls run() at its top level
    script = tmp_path / "experiment.py"
    script.write_text(
        "from pathlib import Path\n"
        "from policysearch.experiments import ExperimentConfig, Setting, run\n"
        f"with open({str(tmp_path / 'ran.txt')!r}, 'a') as f:\n"
        "    f.write('ran\\n')\n"
        "setting = Setting(key='pg', task='ball-throw', initial_std=5.0, iterations=3, repetitions=2,\n"
        "                  optimizer_options={'n_samples': 10})\n"
        f"run(ExperimentConfig(name='t', settings=(setting,)), {str(tmp_path / 'runs')!r}, show_progress=False)\n"
    )
    import subprocess
    import sys

    subprocess.run([sys.executable, str(script)], check=True, capture_output=True, timeout=300)
    assert (tmp_path / "ran.txt").read_text() == "ran\n"
    (run_dir,) = (tmp_path / "runs").glob("t-*")
    assert (run_dir / "summary.md").exists() and (run_dir / "figures").is_dir()
