"""The function table's cells are ordinary jobs with a stop rule: they stop where
``evaluations_to_target`` stops, keep out of metrics.csv, and survive a kill and a resume
(also from a run directory whose checkpoint holds the older per-cell ``"cells"``)."""

import json
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import tomli_w

from policysearch.experiments import ExperimentConfig, Setting, load_run, resume, run
from policysearch.experiments.function_table import (
    FunctionTable,
    evaluations_to_target,
    job_evaluations,
    table_cells,
    table_settings,
)
from policysearch.experiments.jobs import advance, new_job, progress
from policysearch.experiments.journal import Journal
from policysearch.experiments.seeding import search_rng

TABLE = FunctionTable(
    algorithms={"CMA-ES": {"optimizer": "cmaes"}, "xNES": {"optimizer": "xnes"},
                "pg": {"optimizer": "policy-gradient", "options": {"n_samples": 10}}},  # fixed std: never below 1e-10
    functions=("sphere", "rosenbrock"), dims=(2, 3), target=1e-10, budget_per_dim=400, seeds=3)


def run_table_jobs(table):
    settings = table_settings(table)
    jobs = [new_job(settings, i, r) for i, s in enumerate(settings) for r in range(s.repetitions)]
    advance(jobs, settings, 10**6)
    return settings, jobs


def test_a_table_job_stops_where_evaluations_to_target_stops():
    settings, jobs = run_table_jobs(TABLE)
    cells = table_cells(TABLE)
    reached = exhausted = 0
    for job in jobs:
        label, function, dim = cells[job.setting_index]
        spec, budget = TABLE.algorithms[label], TABLE.budget_per_dim * dim
        expected = evaluations_to_target(spec["optimizer"], spec.get("options", {}), function, dim, TABLE.target,
                                         budget, search_rng(TABLE.seed, job.repetition))
        assert job.done and job_evaluations(job) == expected, (cells[job.setting_index], job.repetition)
        if np.isfinite(expected):  # stopped at the iteration whose best sample met the target, its evaluations counted
            reached += 1
            assert job.reached_at == job.iteration - 1 and job.episodes == expected and job.episodes <= budget + 20
        else:  # the budget ran out: every iteration told, the last one crossing the budget
            exhausted += 1
            assert job.reached_at == -1 and job.diverged_at == -1 and job.episodes >= budget
            assert job.episodes - job.episodes / job.iteration < budget
    assert reached >= 10 and exhausted >= 10  # both kinds of ending are covered
    assert progress(jobs, settings) == (sum(j.iteration for j in jobs),) * 2  # the bar counts their iterations


def test_the_stop_rule_is_checked_before_the_update():
    table = FunctionTable(algorithms={"CMA-ES": {"optimizer": "cmaes"}}, functions=("sphere",), dims=(2,), seeds=1)
    (setting,), (job,) = run_table_jobs(table)
    assert job.reached_at >= 0
    # the same search, stopped one iteration earlier: the job's optimizer was told every iteration but the last
    replay = new_job((setting,), 0, 0)
    advance([replay], (setting,), job.iteration - 1)
    assert not replay.done

    def as_json(state):  # all but the samples asked last: the job asked once more, and told them to nobody
        return json.dumps({k: v for k, v in state.items() if k != "asked"}, default=lambda o: np.asarray(o).tolist())

    assert job.optimizer.state_dict()["asked"] is not None
    assert as_json(replay.optimizer.state_dict()) == as_json(job.optimizer.state_dict())


def test_a_diverging_table_job_counts_as_never_reaching_the_target_even_with_on_divergence_error(tmp_path):
    table = FunctionTable(algorithms={"wild": {"optimizer": "policy-gradient",
                                               "options": {"learning_rate": 1e200, "baseline": "none"}}},
                          functions=("sphere",), dims=(2,), seeds=2, budget_per_dim=1000)
    result = run(ExperimentConfig(name="wild", settings=(), function_table=table, on_divergence="error"), tmp_path,
                 show_progress=False)
    assert "| sphere | 2 | - (0/2) |" in result.function_table
    jobs = json.loads((result.run_dir / "checkpoints" / "state.json").read_text())["jobs"]
    assert all(j["diverged_at"] >= 0 and j["reached_at"] == -1 for j in jobs)


def test_table_jobs_share_the_loop_but_not_metrics_csv_nor_their_stop_rule(tmp_path):
    # an ordinary setting on the table's own task (sphere, d = 2), evaluated in the same batches
    # (stop_rules off: CMA-ES's own tolfun would end it at iteration 85, f ~ 1e-12)
    curve = Setting(key="sphere-cmaes", task="sphere", task_options={"dim": 2}, optimizer="cmaes", initial_mean=1.0,
                    initial_std=1.0, iterations=150, repetitions=2, optimizer_options={"stop_rules": False})
    alone = run(ExperimentConfig(name="x", settings=(curve,)), tmp_path / "alone", show_progress=False)
    table_only = run(ExperimentConfig(name="x", settings=(), function_table=TABLE), tmp_path / "table", show_progress=False)
    both = run(ExperimentConfig(name="x", settings=(curve,), function_table=TABLE), tmp_path / "both", show_progress=False)
    assert (both.run_dir / "metrics.csv").read_bytes() == (alone.run_dir / "metrics.csv").read_bytes()
    assert (both.run_dir / "function_table.md").read_bytes() == (table_only.run_dir / "function_table.md").read_bytes()
    # CMA-ES gets below 1e-10 on the sphere long before 150 iterations: only the table's jobs stop there
    assert both.results["sphere-cmaes"].mean_return.shape == (2, 150)
    assert np.isfinite(both.results["sphere-cmaes"].mean_return).all()
    assert (table_only.run_dir / "metrics.csv").read_text().count("\n") == 1  # the header only


def snapshots(monkeypatch):
    """(state.json, metrics.csv) after every commit: what a kill right after that commit leaves."""
    taken = []
    commit = Journal.commit

    def keeping(self, jobs, rows, finished=False):
        commit(self, jobs, rows, finished)
        taken.append(((self.run_dir / "checkpoints" / "state.json").read_bytes(), (self.run_dir / "metrics.csv").read_bytes()))

    monkeypatch.setattr(Journal, "commit", keeping)
    return taken


def as_killed(reference_dir, state: bytes, metrics: bytes | None, target):
    """``reference_dir`` as a kill would have left it at checkpoint ``state``: no table, no report."""
    shutil.copytree(reference_dir, target)
    (target / "checkpoints" / "state.json").write_bytes(state)
    if metrics is not None:
        (target / "metrics.csv").write_bytes(metrics + b"pg,1,39,400,-17.2,-3.0,5.0\r\npg,0,3")  # rows past it, one cut
    for path in [target / "function_table.md", target / "summary.md", *(target / "figures").iterdir()]:
        path.unlink()
    return target


def mixed_config():
    curve = Setting(key="pg", task="ball-throw", initial_std=5.0, iterations=40, repetitions=2,
                    optimizer_options={"learning_rate": 0.4, "baseline": "mean", "n_samples": 10})
    return ExperimentConfig(name="mixed", settings=(curve,), function_table=TABLE)


def test_a_kill_mid_table_then_resume_gives_the_same_table(tmp_path, monkeypatch):
    taken = snapshots(monkeypatch)
    ref = run(mixed_config(), tmp_path / "ref", show_progress=False, segment_seconds=1e-4)  # many short rounds
    monkeypatch.undo()
    def table_jobs_done(state):
        done = [j["done"] for j in json.loads(state)["jobs"] if j["setting"].startswith("function-table.")]
        return sum(done), len(done)

    mid = [(state, rows) for state, rows in taken if 0 < table_jobs_done(state)[0] < table_jobs_done(state)[1]]
    assert len(mid) >= 3
    for k, (state, rows) in enumerate((mid[0], mid[len(mid) // 2], mid[-1])):
        victim = as_killed(ref.run_dir, state, rows, tmp_path / f"victim{k}")
        result = resume(victim, show_progress=False, backend="processes" if k == 1 else "local", workers=2)
        assert (victim / "function_table.md").read_bytes() == (ref.run_dir / "function_table.md").read_bytes()
        assert result.function_table == ref.function_table
        assert (victim / "metrics.csv").read_bytes() == (ref.run_dir / "metrics.csv").read_bytes()
        assert (json.loads((victim / "checkpoints" / "state.json").read_text())["jobs"]
                == json.loads((ref.run_dir / "checkpoints" / "state.json").read_text())["jobs"])


def old_checkpoint(run_dir, cells_done):
    """The checkpoint older code wrote: no table jobs, the first ``cells_done`` cells' results as ``"cells"``."""
    table = load_run(run_dir).config.function_table
    state = json.loads((run_dir / "checkpoints" / "state.json").read_text())
    results, jobs = {}, []
    for entry in state["jobs"]:
        if not entry["setting"].startswith("function-table."):
            jobs.append({k: v for k, v in entry.items() if k != "reached_at"})
            continue
        n = int(entry["setting"].removeprefix("function-table."))
        if n < cells_done:
            value = float(entry["episodes"]) if entry["reached_at"] >= 0 else float("inf")
            results.setdefault("|".join(map(str, table_cells(table)[n])), {})[entry["repetition"]] = value
    state["jobs"], state["finished"] = jobs, cells_done == len(table_cells(table))
    state["cells"] = {key: [values[r] for r in sorted(values)] for key, values in results.items()}
    state["cells"]["CMA-ES|sphere|2"] = [7.0, float("inf"), 9.0]  # not what this code computes: read, not recomputed
    return json.dumps(state).encode()


@pytest.mark.parametrize("cells_done", [5, 12])  # part of the table (the old loop ran it cell by cell), all of it
def test_a_run_directory_whose_checkpoint_holds_cells_still_resumes_and_reports(tmp_path, cells_done):
    ref = run(mixed_config(), tmp_path / "ref", show_progress=False)
    assert len(table_cells(TABLE)) == 12
    old = as_killed(ref.run_dir, old_checkpoint(ref.run_dir, cells_done), None, tmp_path / "old")
    assert "function-table." not in (old / "checkpoints" / "state.json").read_text()
    assert load_run(old).results["pg"].mean_return.shape == (2, 40)  # reported as it is
    result = resume(old, show_progress=False)
    sphere_2 = next(line for line in ref.function_table.splitlines() if line.startswith("| sphere | 2 |"))
    first = sphere_2.split(" | ")[2]  # CMA-ES's entry
    expected = ref.function_table.replace(sphere_2, sphere_2.replace(f" | {first} | ", " | 8 [7-9] (2/3) | ", 1))
    assert expected != ref.function_table
    assert (old / "function_table.md").read_text() == result.function_table == expected
    assert (old / "metrics.csv").read_bytes() == (ref.run_dir / "metrics.csv").read_bytes()
    assert load_run(old).function_table == expected
    resume(old, show_progress=False)  # the new checkpoint it wrote keeps those results
    assert (old / "function_table.md").read_text() == expected


@pytest.mark.slow
def test_sigkill_during_the_table_then_resume_gives_the_same_table(tmp_path):
    ref = run(mixed_config(), tmp_path / "ref", show_progress=False)
    config_file = tmp_path / "mixed.toml"
    config_file.write_text(tomli_w.dumps(mixed_config().to_dict()))
    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "policysearch.cli", "run", "--config", str(config_file),
                             "--output", str(out), "--no-progress"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.time() + 120
    while not list(out.glob("mixed-*/checkpoints/state.json")):  # the first round is committed
        assert time.time() < deadline and proc.poll() is None, proc.stderr.read() if proc.poll() is not None else ""
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    (run_dir,) = out.glob("mixed-*")
    jobs = json.loads((run_dir / "checkpoints" / "state.json").read_text())["jobs"]
    assert not all(j["done"] for j in jobs if j["setting"].startswith("function-table."))  # killed mid-table
    resume(run_dir, show_progress=False)
    assert (run_dir / "function_table.md").read_bytes() == (ref.run_dir / "function_table.md").read_bytes()
    assert (run_dir / "metrics.csv").read_bytes() == (ref.run_dir / "metrics.csv").read_bytes()


def test_stop_below_on_an_ordinary_setting_ends_its_curve_at_the_target(tmp_path):
    from policysearch.experiments import load_config
    from policysearch.experiments.results import finished_repetitions, iterations_recorded

    setting = Setting(key="c", task="sphere", task_options={"dim": 2}, optimizer="cmaes", initial_mean=1.0,
                      initial_std=1.0, iterations=500, repetitions=2, stop_below=1e-6)
    result = run(ExperimentConfig(name="stop", settings=(setting,), on_divergence="stop"), tmp_path, show_progress=False)
    res = result.results["c"]
    counts = iterations_recorded(res)
    assert (counts < 500).all() and finished_repetitions(res).all()
    for rep, n in enumerate(counts):  # rows up to and including the iteration whose best sample is below 1e-6
        assert -res.max_return[rep, n - 1] < 1e-6 and (-res.max_return[rep, : n - 1] >= 1e-6).all()
    assert load_config(result.run_dir / "config.toml") == result.config
    with pytest.raises(ValueError, match="stop_below must be a number"):
        Setting(key="bad", stop_below="low")


def test_advance_leaves_out_the_rows_of_settings_from_recorded_on_and_nothing_else():
    """``recorded``: the run journals only its config's rows; the table's jobs end with the same state."""
    settings = table_settings(TABLE)
    jobs = {rec: [new_job(settings, i, r) for i in (0, 5) for r in range(2)] for rec in (None, 3)}
    rows = {rec: advance(jobs[rec], settings, 40, recorded=rec) for rec in jobs}
    assert {row[0] for row in rows[None]} == {0, 5} and {row[0] for row in rows[3]} == {0}
    assert rows[3] == [row for row in rows[None] if row[0] < 3]
    for a, b in zip(jobs[None], jobs[3]):
        assert (a.iteration, a.episodes, a.reached_at) == (b.iteration, b.episodes, b.reached_at)
        assert a.optimizer.mean.tobytes() == b.optimizer.mean.tobytes()

