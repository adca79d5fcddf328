"""The command as a user meets it: fast start, flags over config files, one-line errors that name
the remedy, interruptions that name the real run directory, and a config.toml that holds every
value that ran."""

import ast
import csv
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
import tomli_w

import policysearch
from policysearch.cli import main
from policysearch.experiments import ExperimentConfig, Setting, load_config, load_preset, quick_version, run
from policysearch.experiments.registry import OPTIMIZERS, STEP_LEARNERS, rollouts_option


def one_line_error(capsys) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("policysearch: "), err
    assert "Traceback" not in err
    return err.strip()


def metrics(run_dir: Path) -> list[dict]:
    return list(csv.DictReader(open(run_dir / "metrics.csv")))


def imported(code: str, modules: tuple[str, ...]) -> list[str]:
    """Which of ``modules`` a fresh interpreter has imported after running ``code``."""
    probe = f"import sys\n{code}\nprint(sorted(m for m in {modules!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout
    return ast.literal_eval(out.strip().splitlines()[-1])


def test_parsing_imports_no_heavy_module():
    # gymnasium itself is imported (import policysearch registers the environments), not the simulators
    code = "import policysearch.cli as c; c.build_parser(); c.main(['list'])"
    assert imported(code, ("matplotlib", "scipy", "tqdm", "policysearch.search", "policysearch.tasks")) == []


def test_one_optimizer_imports_neither_scipy_optimize_nor_matplotlib():
    # policysearch.search's names import on first use: a run of the policy gradient (hw5) needs
    # neither REPS's scipy.optimize nor CMA-ES's scipy.linalg, and its process no plotting stack
    code = "from policysearch.search import PolicyGradient; import policysearch.experiments as e; e.run"
    assert imported(code, ("scipy.optimize", "scipy.linalg", "scipy.stats", "matplotlib")) == []


def test_version_flag_and_version_in_config(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0 and capsys.readouterr().out.strip() == f"policysearch {policysearch.__version__}"
    assert main(["run", "--learn-std", "--iterations", "2", "--repetitions", "1", "--output", str(tmp_path), "--no-progress"]) == 0
    (run_dir,) = tmp_path.iterdir()
    written = tomllib.loads((run_dir / "config.toml").read_text())
    assert written["provenance"]["policysearch_version"] == policysearch.__version__
    options = written["settings"][0]["optimizer_options"]
    assert options["learn_std"] is True and options["learning_rate"] == 0.1 and options["n_samples"] == 50  # defaults that ran
    repo = Path(policysearch.__file__).resolve().parents[2]
    if (repo / ".git").exists():  # a checkout: the commit that ran
        head = subprocess.run(["git", "-C", str(repo), "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
        assert written["provenance"]["git_commit"] == head
    assert load_config(run_dir / "config.toml").settings[0].optimizer_options == options  # and it runs again as is


@pytest.mark.parametrize("name", [*OPTIMIZERS, *STEP_LEARNERS])
def test_every_optimizer_runs_its_default_options_written_out_unchanged(name, tmp_path):
    task, spread = ("cart-pole", {"exploration_std": 1.0}) if name in STEP_LEARNERS else ("ball-throw", {"initial_std": 1.0})
    config = ExperimentConfig(name="d", settings=(Setting(key="s", task=task, optimizer=name, iterations=2,
                                                          repetitions=1, **spread),))
    first = run(config, tmp_path / "a", show_progress=False)
    again = run(load_config(first.run_dir / "config.toml"), tmp_path / "b", show_progress=False)
    assert (first.run_dir / "metrics.csv").read_bytes() == (again.run_dir / "metrics.csv").read_bytes()
    assert first.config.settings[0].optimizer_options  # the defaults are spelled out


@pytest.mark.parametrize("name", [*OPTIMIZERS, *STEP_LEARNERS])
def test_samples_means_rollouts_per_iteration_for_every_optimizer(name, tmp_path):
    task, spread = ("cart-pole", "--exploration-std") if name in STEP_LEARNERS else ("ball-throw", "--std")
    assert main(["run", "--optimizer", name, "--task", task, "--samples", "12", spread, "1", "--iterations", "2",
                 "--repetitions", "1", "--output", str(tmp_path), "--no-progress"]) == 0
    (run_dir,) = tmp_path.iterdir()
    assert [int(r["episodes"]) for r in metrics(run_dir)] == [12, 24]


def test_an_odd_rollout_count_for_antithetic_pairs_is_refused(capsys, tmp_path):
    assert rollouts_option("pgpe", 50) == {"n_pairs": 25}
    assert main(["run", "--optimizer", "pgpe", "--samples", "51", "--output", str(tmp_path)]) == 2
    assert "rollouts per iteration must be even, got 51" in one_line_error(capsys)
    assert not tmp_path.exists() or not any(tmp_path.iterdir())


def test_flags_override_a_config_file(tmp_path):
    config = ExperimentConfig(name="file", settings=(
        Setting(key="a", initial_std=5.0, iterations=20, repetitions=3, optimizer_options={"learning_rate": 0.4, "n_samples": 10}),
        Setting(key="b", initial_std=5.0, iterations=20, repetitions=3, optimizer_options={"baseline": "mean", "n_samples": 10}),
    ))
    path = tmp_path / "ok.toml"
    path.write_text(tomli_w.dumps(config.to_dict()))
    assert main(["run", "--config", str(path), "--iterations", "3", "--optimizer", "xnes", "--seed", "7",
                 "--output", str(tmp_path / "out"), "--no-progress"]) == 0
    (run_dir,) = (tmp_path / "out").iterdir()
    ran = load_config(run_dir / "config.toml")
    assert ran.name == "file" and [(s.optimizer, s.iterations, s.seed, s.repetitions) for s in ran.settings] == [("xnes", 3, 7, 3)] * 2
    assert "learning_rate" not in ran.settings[0].optimizer_options or ran.settings[0].optimizer_options["learning_rate"] != 0.4
    assert {int(r["iteration"]) for r in metrics(run_dir)} == {0, 1, 2}


def test_config_file_errors_name_the_file(tmp_path, capsys):
    bad = tmp_path / "broken.toml"
    bad.write_text('name = "x"\n[[settings]\nkey = 1\n')
    assert main(["run", "--config", str(bad), "--output", str(tmp_path / "out")]) == 2
    err = one_line_error(capsys)
    assert str(bad) in err and "line 2" in err
    assert main(["run", "--config", str(tmp_path / "missing.toml"), "--output", str(tmp_path / "out")]) == 2
    assert "missing.toml" in one_line_error(capsys)
    unknown = tmp_path / "unknown.toml"
    unknown.write_text('name = "x"\nsetings = []\n')
    assert main(["run", "--config", str(unknown), "--output", str(tmp_path / "out")]) == 2
    assert str(unknown) in one_line_error(capsys)


def test_divergence_names_the_cli_remedy_and_the_summary_is_written(tmp_path, capsys):
    args = ["run", "--baseline", "none", "--variance", "5", "--learning-rate", "0.1",  # repetition 9 diverges
            "--output", str(tmp_path), "--no-progress"]
    assert main(args) == 2
    err = one_line_error(capsys)
    assert "--on-divergence stop" in err and "nonfinite" not in err and "construct the optimizer" not in err
    (run_dir,) = tmp_path.iterdir()
    assert str(run_dir) in err
    summary = (run_dir / "summary.md").read_text()  # the iterations before the error, reported
    assert "| `run` |" in summary and len(metrics(run_dir)) >= 2
    assert main([*args, "--on-divergence", "stop"]) == 0  # the remedy works
    assert "diverged" in capsys.readouterr().out


def test_ctrl_c_during_start_up_is_one_line(monkeypatch, capsys, tmp_path):
    from policysearch.experiments import config as config_module

    def interrupted(name, *overrides):
        raise KeyboardInterrupt

    monkeypatch.setattr(config_module, "load_preset", interrupted)
    assert main(["reproduce", "hw5", "--output", str(tmp_path)]) == 130
    assert "interrupted before a run directory was written" in one_line_error(capsys)


def test_ctrl_c_while_figures_are_written_names_the_run_directory(monkeypatch, capsys, tmp_path):
    from policysearch.experiments import report

    def interrupted(run, **options):
        raise KeyboardInterrupt

    monkeypatch.setattr(report, "write_report", interrupted)
    assert main(["run", "--iterations", "2", "--repetitions", "1", "--output", str(tmp_path), "--no-progress"]) == 130
    (run_dir,) = tmp_path.iterdir()
    assert f"continue with 'policysearch resume {run_dir}'" in one_line_error(capsys)
    monkeypatch.undo()
    assert main(["resume", str(run_dir), "--no-progress"]) == 0
    assert (run_dir / "summary.md").exists()


def test_main_job_prints_its_headline_table(tmp_path, capsys):
    assert main(["run", "--baseline", "mean", "--learning-rate", "0.4", "--iterations", "5", "--repetitions", "2",
                 "--output", str(tmp_path), "--no-progress"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].split()[:2] == ["setting", "repetitions"]
    key, reps, iterations, median, diverged = out[1].split()
    (run_dir,) = tmp_path.iterdir()
    final = [float(r["mean_return"]) for r in metrics(run_dir) if r["iteration"] == "4"]
    assert (key, reps, iterations, diverged) == ("run", "2", "5", "0/2")
    assert float(median) == pytest.approx(np.median(final), rel=1e-3)


def test_preset_text_states_what_ran():
    full = load_preset("pole-balancing")
    assert "40 repetitions" in full.render(full.description)
    quick = quick_version(full)
    text = quick.render(quick.description)
    assert "3 repetitions" in text and "40" not in text and "{" not in text


def test_summary_renders_the_run_size(tmp_path):
    from policysearch.experiments.config import Figure

    config = ExperimentConfig(name="sized", description="{repetitions} repetitions of {iterations} iterations",
                              settings=(Setting(key="s", initial_std=5.0, iterations=3, repetitions=2,
                                                optimizer_options={"n_samples": 10}),),
                              figures=(Figure("f", "after {iterations} iterations", ("s",)),))
    result = run(config, tmp_path, show_progress=False)
    summary = result.summary_path.read_text()
    assert "2 repetitions of 3 iterations" in summary and "{repetitions}" not in summary


def test_report_docs_copies_the_overview_it_just_drew(tmp_path, capsys):
    assert main(["run", "--iterations", "2", "--repetitions", "1", "--name", "tiny", "--output", str(tmp_path / "runs"),
                 "--no-progress"]) == 0
    (run_dir,) = (tmp_path / "runs").iterdir()
    (run_dir / "figures" / "tiny.png").unlink()
    assert main(["report", str(run_dir), "--docs", str(tmp_path / "docs")]) == 0
    copied = tmp_path / "docs" / "tiny_overview.png"
    assert copied.read_bytes() == (run_dir / "figures" / "tiny.png").read_bytes()  # redrawn, then copied
    assert f"copied:  {copied}" in capsys.readouterr().out


def test_presets_list_show_and_copy(tmp_path, capsys):
    from policysearch.experiments.config import preset_names

    assert main(["presets"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == preset_names()
    hw5 = next(line for line in lines if line.startswith("hw5 "))
    assert "10 repetitions" in hw5 and "{" not in hw5  # the preset's sizes filled in
    assert main(["presets", "show", "hw5"]) == 0
    shown = capsys.readouterr().out
    assert tomllib.loads(shown)["name"] == "hw5"
    target = tmp_path / "mine" / "hw5.toml"
    assert main(["presets", "copy", "hw5", str(target)]) == 0
    capsys.readouterr()
    assert target.read_text() == shown and load_config(target) == load_preset("hw5")
    assert main(["presets", "copy", "hw5", str(target)]) == 2  # never overwritten silently
    assert "exists; give another FILE or --force" in one_line_error(capsys)
    assert main(["presets", "show", "hw55"]) == 2
    assert "unknown preset 'hw55'; did you mean 'hw5'?" in one_line_error(capsys)


def test_every_command_has_help_with_an_example(capsys):
    from policysearch.cli import build_parser

    parser = build_parser()
    commands = next(a for a in parser._actions if a.dest == "command").choices
    for name in commands:
        with pytest.raises(SystemExit):
            main([name, "--help"])
        text = capsys.readouterr().out
        assert "Example:" in text or "e.g." in text, name


@pytest.mark.parametrize("argv, suggestion", [
    (["reproduc", "hw5"], "did you mean 'reproduce'?"),
    (["reproduce", "hw6"], "did you mean 'hw5'?"),
    (["run", "--optimizer", "cmae", "--no-progress"], "did you mean 'cmaes'?"),
    (["run", "--optimizer", "cmaes", "--option", "popsize=5", "--no-progress"], "(did you mean 'population_size'?)"),
    (["run", "--task-option", "releas_step=40", "--no-progress"], "(did you mean 'release_step'?)"),
])
def test_a_typo_names_the_closest_valid_choice(argv, suggestion, tmp_path, capsys):
    argv = [*argv, "--output", str(tmp_path)] if argv[0] == "run" else argv
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own errors exit
        code = exc.code
    assert code == 2
    err = capsys.readouterr().err
    assert suggestion in err, err
