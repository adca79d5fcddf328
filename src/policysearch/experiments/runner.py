"""The experiment loop: every repetition of every setting as a job, checkpointed as it goes.

Run directory (design.md)::

    runs/<name>-<timestamp>/
      config.toml          exactly what ran
      metrics.csv          one row per (setting, repetition, iteration); appended as produced,
                           sorted by (setting, repetition, iteration) when the run completes
      checkpoints/state.json   every job's optimizer + RNG state and the metrics.csv length they
                           belong to, rewritten atomically (temp file, fsync, rename) per round
      figures/             PNG and PDF
      summary.md           the table a person reads first

Jobs advance in lock-step rounds. Samples of all jobs that share a task are evaluated in one
batch (so 40 repetitions of a 2-sample cart-pole run cost about one batch of 80), and each
sample's simulation seed comes from (seed, repetition, iteration, sample index), so the numbers
do not depend on the backend, the number of workers, or on being killed and resumed.

With a remote backend, either whole groups of jobs advance several iterations in a worker
(``parallel="jobs"``, many jobs) or the main process advances all jobs and the backend splits
their evaluation batches into chunks (``"evaluations"``, fewer jobs than workers); ``"auto"``
picks by that rule. Step-based learners (which explore inside the episode) always evaluate in
whichever process advances them.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from policysearch.errors import NonFiniteError, PolicySearchError
from policysearch.experiments.backends import EvaluationError, LocalBackend, make_backend
from policysearch.experiments.config import ExperimentConfig, Setting, load_config
from policysearch.experiments.function_table import cell_row, function_table_markdown, run_cell, table_cells
from policysearch.experiments.registry import (
    make_optimizer,
    make_task,
    optimizer_options_used,
    restore_optimizer,
    task_options_used,
)
from policysearch.experiments.rundir import atomic_write, config_toml, locked_run_dir, make_run_dir
from policysearch.experiments.seeding import sample_seeds, search_rng
from policysearch.tasks.base import evaluate_seeded

METRIC_COLUMNS = ("setting", "repetition", "iteration", "episodes", "mean_return", "max_return", "mean_std")
PARALLEL_MODES = ("auto", "jobs", "evaluations")
STATE_FILE = "state.json"
STATE_VERSION = 1


@dataclass
class SettingResult:
    """Per-iteration metrics of one setting; arrays are ``(R, I)``, NaN after a divergence."""

    setting: Setting
    episodes: np.ndarray  # cumulative rollouts after each iteration
    mean_return: np.ndarray  # average return of the iteration's rollouts
    max_return: np.ndarray  # best return of the iteration's rollouts
    mean_std: np.ndarray  # mean exploration std after the iteration's update
    diverged_at: np.ndarray  # (R,) iteration index of divergence, -1 if none
    final_means: list = field(default_factory=list)  # (R,) final search-distribution means

    @property
    def n_diverged(self) -> int:
        return int(np.sum(self.diverged_at >= 0))


@dataclass
class RunResult:
    run_dir: Path
    config: ExperimentConfig
    results: dict[str, SettingResult]
    figures: list[Path] = field(default_factory=list)
    function_table: str | None = None  # markdown, when the config asked for one

    @property
    def summary_path(self) -> Path:
        return self.run_dir / "summary.md"


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C during a run; ``run_dir`` holds every round finished before it."""

    def __init__(self, run_dir: Path) -> None:
        super().__init__(str(run_dir))
        self.run_dir = run_dir


# ---- jobs ---------------------------------------------------------------------------------------
_TASK_CACHE: dict[tuple, object] = {}


def task_key(setting: Setting) -> tuple[str, str]:
    """Settings with equal keys share one task object (and so one evaluation batch)."""
    return setting.task, json.dumps(setting.task_options, sort_keys=True)


def task_for(setting: Setting):
    """The setting's task, built once per process and shared by settings with the same spec."""
    key = task_key(setting)
    if key not in _TASK_CACHE:
        _TASK_CACHE[key] = make_task(setting.task, setting.task_options)
    return _TASK_CACHE[key]


@dataclass
class Job:
    """One repetition of one setting: its optimizer, search generator and progress."""

    setting_index: int
    repetition: int
    optimizer: object
    rng: np.random.Generator
    iteration: int = 0  # iterations finished
    episodes: int = 0  # rollouts used
    diverged_at: int = -1
    done: bool = False
    seconds_per_iteration: float | None = None  # measured, to size job segments


def new_job(settings, index: int, rep: int) -> Job:
    s = settings[index]
    task = task_for(s)
    opt = make_optimizer(s.optimizer, s.optimizer_options, task.dim, s.initial_mean, s.std(), task)
    job = Job(index, rep, opt, search_rng(s.seed, rep))
    _mark_done(job, s)
    return job


def _mark_done(job: Job, setting: Setting) -> None:
    budget = setting.episodes if setting.episodes is not None else np.inf
    if job.iteration >= setting.iterations or job.episodes >= budget:
        job.done = True


def advance(jobs: list[Job], settings, n_iterations: int, evaluate=evaluate_seeded, on_divergence: str = "error"):
    """Advance unfinished ``jobs`` by up to ``n_iterations`` lock-step iterations, in place.

    ``evaluate(task, thetas, seeds)`` runs the episodic optimizers' samples, one call per task
    and iteration for all jobs together. Returns metric rows ``(setting index, repetition,
    iteration, episodes, mean, max, mean std)`` in the order they were produced.
    """
    rows = []
    for _ in range(n_iterations):
        active = [j for j in jobs if not j.done]
        if not active:
            break
        batches: dict[int, list] = {}
        for job in active:
            s = settings[job.setting_index]
            task = task_for(s)
            if hasattr(job.optimizer, "iterate"):  # step-based: explores and updates inside the episodes
                _finish_iteration(job, s, lambda: job.optimizer.iterate(task, job.rng), rows, on_divergence)
                continue
            thetas = job.optimizer.ask(job.rng)
            seeds = sample_seeds(s.seed, job.repetition, job.iteration, thetas.shape[0])
            batches.setdefault(id(task), [task, []])[1].append((job, thetas, seeds))
        for task, items in batches.values():
            returns = evaluate(task, np.concatenate([t for _, t, _ in items]), np.concatenate([z for _, _, z in items]))
            start = 0
            for job, thetas, _ in items:
                mine = returns[start : start + thetas.shape[0]]
                start += thetas.shape[0]

                def tell(job=job, thetas=thetas, mine=mine):
                    job.optimizer.tell(thetas, mine)
                    return mine

                _finish_iteration(job, settings[job.setting_index], tell, rows, on_divergence)
    return rows


def _finish_iteration(job: Job, setting: Setting, update, rows: list, on_divergence: str) -> None:
    it = job.iteration
    try:
        returns = update()
    except NonFiniteError as exc:
        if on_divergence == "error":
            raise NonFiniteError(f"setting {setting.key!r}, repetition {job.repetition}, iteration {it}: {exc.problem}",
                                 "run with on_divergence = 'stop' to record diverged repetitions and go on") from None
        job.diverged_at, job.done = it, True
        return
    job.episodes += int(returns.shape[0])
    job.iteration += 1
    with np.errstate(over="ignore", invalid="ignore"):
        rows.append((job.setting_index, job.repetition, it, job.episodes, float(np.mean(returns)),
                     float(np.max(returns)), float(np.mean(job.optimizer.std))))
    _mark_done(job, setting)


def run_segment(work):
    """What a worker runs for ``parallel="jobs"``: ``(jobs, rows, seconds, divergence error or None)``."""
    jobs, settings, n_iterations, on_divergence = work
    start = time.perf_counter()
    try:
        rows, error = advance(jobs, settings, n_iterations, evaluate_seeded, on_divergence), None
    except NonFiniteError as exc:  # handed back as data: the main process raises it as a local run would
        rows, error = [], exc
    return jobs, rows, time.perf_counter() - start, error


def _run_cell(work):
    table, cell = work
    return run_cell(table, cell)


# ---- checkpoints --------------------------------------------------------------------------------
def _jsonable(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"cannot store {type(obj).__name__} in a checkpoint")


def _job_state(job: Job, settings) -> dict:
    return {"setting": settings[job.setting_index].key, "repetition": job.repetition, "iteration": job.iteration,
            "episodes": job.episodes, "diverged_at": job.diverged_at, "done": job.done,
            "optimizer": job.optimizer.state_dict(), "rng": job.rng.bit_generator.state}


class _Journal:
    """metrics.csv appended per round, then ``checkpoints/state.json`` naming the bytes it covers.

    A kill at any point leaves either the previous state (whose ``metrics_bytes`` cuts off any
    row written after it) or the new one; ``state.json`` is never half-written (atomic_write).
    """

    def __init__(self, run_dir: Path, settings, cells: dict) -> None:
        self.run_dir, self.settings, self.cells = run_dir, settings, cells
        self.metrics = open(run_dir / "metrics.csv", "a", newline="")
        self.writer = csv.writer(self.metrics)
        self._fragments: dict[tuple[int, int], tuple[tuple, str]] = {}

    def commit(self, jobs: list[Job], rows: list, finished: bool = False) -> None:
        for index, rep, it, *values in rows:
            self.writer.writerow((self.settings[index].key, rep, it, *values))
        self.metrics.flush()
        os.fsync(self.metrics.fileno())
        parts = []
        for job in jobs:
            key, mark = (job.setting_index, job.repetition), (job.iteration, job.done, job.diverged_at)
            cached = self._fragments.get(key)
            if cached is None or cached[0] != mark:  # a job that did not move keeps its text
                cached = (mark, json.dumps(_job_state(job, self.settings), default=_jsonable))
                self._fragments[key] = cached
            parts.append(cached[1])
        head = json.dumps({"version": STATE_VERSION, "metrics_bytes": self.metrics.tell(), "finished": finished,
                           "cells": {"|".join(map(str, k)): v for k, v in self.cells.items()}}, default=_jsonable)
        atomic_write(self.run_dir / "checkpoints" / STATE_FILE, (head[:-1] + ', "jobs": [' + ",\n".join(parts) + "]}").encode())

    def close(self) -> None:
        self.metrics.close()


def _read_state(run_dir: Path) -> dict | None:
    path = run_dir / "checkpoints" / STATE_FILE
    if not path.exists():
        return None
    fix = f"delete {path} to start the run again from the beginning (metrics.csv is rewritten then)"
    try:
        state = json.loads(path.read_text())
        if state.get("version") != STATE_VERSION or not isinstance(state.get("jobs"), list):
            raise ValueError(f"unknown checkpoint version {state.get('version')!r}")
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        raise PolicySearchError(f"checkpoint {path} is corrupted ({exc}); {fix}") from None
    return state


def _restore_jobs(state: dict, config: ExperimentConfig, path: Path) -> list[Job]:
    index = {s.key: i for i, s in enumerate(config.settings)}
    jobs = []
    try:
        for entry in state["jobs"]:
            i = index[entry["setting"]]
            s = config.settings[i]
            rng = np.random.default_rng()
            rng.bit_generator.state = entry["rng"]
            opt = restore_optimizer(s.optimizer, entry["optimizer"], task_for(s))
            jobs.append(Job(i, int(entry["repetition"]), opt, rng, int(entry["iteration"]), int(entry["episodes"]),
                            int(entry["diverged_at"]), bool(entry["done"])))
    except (KeyError, TypeError, ValueError) as exc:
        raise PolicySearchError(f"checkpoint {path} does not match config.toml ({type(exc).__name__}: {exc}); "
                                "resume needs the run directory exactly as the run left it") from None
    return jobs


# ---- the loop -----------------------------------------------------------------------------------
def check_settings(config: ExperimentConfig) -> ExperimentConfig:
    """Build every setting's task (kept for the run) and optimizer once, so bad options fail
    before any output; returns the config with every option the run uses written out."""
    settings = []
    for setting in config.settings:
        try:
            task = task_for(setting)
            make_optimizer(setting.optimizer, setting.optimizer_options, task.dim, setting.initial_mean, setting.std(), task)
            settings.append(replace(setting, task_options=task_options_used(setting.task, setting.task_options, task),
                                    optimizer_options=optimizer_options_used(setting.optimizer, setting.optimizer_options)))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"setting {setting.key!r}: {exc}") from None
    return replace(config, settings=tuple(settings))


def _backend(backend, workers, ray_address, chunk_seconds):
    if backend is None or isinstance(backend, str):
        return make_backend(backend or "local", workers, ray_address, chunk_seconds), True
    return backend, False  # the caller's: not closed here


@contextlib.contextmanager
def _writing(run_dir: Path):
    """The one writer of ``run_dir`` (lock); Ctrl-C becomes ``RunInterrupted`` naming it."""
    with locked_run_dir(run_dir):
        try:
            yield
        except RunInterrupted:
            raise
        except KeyboardInterrupt:
            raise RunInterrupted(run_dir) from None


def run(config: ExperimentConfig, output: str | Path = "runs", show_progress: bool | None = None, *,
        backend="local", workers: int | None = None, ray_address: str | None = None, parallel: str = "auto",
        chunk_seconds: float = 0.1, segment_seconds: float = 0.5) -> RunResult:
    """Run an experiment, writing its run directory as it goes; returns the results.

    ``backend``: "local" | "processes" | "ray" or a backend object; ``parallel``: see the module
    docstring. The numbers are the same for every backend, worker count and mode.
    """
    config = check_settings(config)
    if parallel not in PARALLEL_MODES:
        raise ValueError(f"parallel must be one of {', '.join(PARALLEL_MODES)}, got {parallel!r}")
    backend, owned = _backend(backend, workers, ray_address, chunk_seconds)  # fails (e.g. Ray missing) before any output
    try:
        run_dir = make_run_dir(output, config.name)
        with _writing(run_dir):
            atomic_write(run_dir / "config.toml", config_toml(config))
            return _execute(run_dir, config, _fresh_start(run_dir, config), {}, backend, parallel, segment_seconds,
                            show_progress)
    finally:
        if owned:
            backend.close()


def resume(run_dir: str | Path, show_progress: bool | None = None, *, backend="local", workers: int | None = None,
           ray_address: str | None = None, parallel: str = "auto", chunk_seconds: float = 0.1,
           segment_seconds: float = 0.5) -> RunResult:
    """Continue a run from its last checkpoint; finishes with exactly the numbers of an uninterrupted run.

    Rows of metrics.csv past the checkpoint are cut off (they are recomputed, identically);
    the backend may differ from the one the run started with. Refuses (``PolicySearchError``)
    while another process writes the run directory.
    """
    run_dir = Path(run_dir)
    config = check_settings(_read_config(run_dir))
    if not (run_dir / "metrics.csv").exists():
        raise PolicySearchError(f"{run_dir} has no metrics.csv: it is not a run directory written by policysearch")
    with _writing(run_dir):
        state = _read_state(run_dir)  # before touching anything: a corrupted checkpoint changes nothing
        path = run_dir / "checkpoints" / STATE_FILE
        if state is None:
            jobs, cells, keep = None, {}, 0
        else:
            jobs = _restore_jobs(state, config, path)
            cells = {tuple(_cell_key(k)): v for k, v in state.get("cells", {}).items()}
            keep = int(state["metrics_bytes"])
            if (run_dir / "metrics.csv").stat().st_size < keep:
                raise PolicySearchError(f"metrics.csv in {run_dir} is shorter than checkpoint {path} records; "
                                        f"delete {path} to start the run again from the beginning")
        backend, owned = _backend(backend, workers, ray_address, chunk_seconds)
        try:
            for stale in (run_dir / "checkpoints").glob(".*.tmp"):  # an atomic write that a kill interrupted
                stale.unlink(missing_ok=True)
            if jobs is None:
                jobs = _fresh_start(run_dir, config)
            else:
                with open(run_dir / "metrics.csv", "r+b") as fh:
                    fh.truncate(keep)
            return _execute(run_dir, config, jobs, cells, backend, parallel, segment_seconds, show_progress)
        finally:
            if owned:
                backend.close()


def _fresh_start(run_dir: Path, config: ExperimentConfig) -> list[Job]:
    """A header-only metrics.csv and every job at iteration 0."""
    atomic_write(run_dir / "metrics.csv", (",".join(METRIC_COLUMNS) + "\r\n").encode())
    return [new_job(config.settings, i, r) for i, s in enumerate(config.settings) for r in range(s.repetitions)]


def _cell_key(text: str):
    label, function, dim = text.rsplit("|", 2)
    return label, function, int(dim)


def _expected_iterations(job: Job, setting: Setting) -> int:
    """Iterations the job will run: its setting's, or fewer when a rollout budget ends it first."""
    if job.done:
        return job.iteration if job.diverged_at < 0 else setting.iterations  # a divergence counts as the rest
    if setting.episodes is None or job.iteration == 0:
        return setting.iterations
    per_iteration = job.episodes / job.iteration
    return min(setting.iterations, job.iteration + math.ceil((setting.episodes - job.episodes) / per_iteration))


def _progress(jobs, settings) -> tuple[int, int]:
    """(iterations done, iterations expected) over all jobs, for the one progress bar."""
    done = sum(settings[j.setting_index].iterations if j.diverged_at >= 0 else j.iteration for j in jobs)
    return done, sum(_expected_iterations(j, settings[j.setting_index]) for j in jobs)


def _execute(run_dir, config, jobs, cells, backend, parallel, segment_seconds, show_progress) -> RunResult:
    settings = config.settings
    table = config.function_table
    todo = [c for c in table_cells(table) if c not in cells] if table is not None else []
    journal = _Journal(run_dir, settings, cells)
    remote = not isinstance(backend, LocalBackend)
    try:
        _loop(jobs, cells, todo, settings, table, config, journal, backend, remote, parallel, segment_seconds, show_progress)
    except (EvaluationError, NonFiniteError) as exc:
        journal.close()
        saved = f"the iterations finished before it are saved in {run_dir}{_report_partial(run_dir, config)}"
        if isinstance(exc, NonFiniteError):
            raise NonFiniteError(f"{exc.problem}; {saved}", exc.remedy) from None
        raise EvaluationError(f"{exc}. {saved}; fix the task, then continue with: policysearch resume {run_dir}") from None
    finally:
        journal.close()
    _sort_metrics(run_dir, settings)
    result = _result_from_disk(run_dir, config, jobs)
    if table is not None:
        rows = [cell_row(table, c, cells[c]) for c in table_cells(table)]
        result.function_table = function_table_markdown(table, rows)
        atomic_write(run_dir / "function_table.md", result.function_table.encode())
    _write_report(result, show_progress)
    return result


def _report_partial(run_dir: Path, config: ExperimentConfig) -> str:
    """Figures and summary.md of what the checkpoint holds (a run stopped by an error); the
    words to add to the error message. metrics.csv stays unsorted: the checkpoint names its bytes."""
    try:
        _write_report(load_run(run_dir), False)
    except Exception as exc:  # the first error is the one to report
        return f" (summary.md could not be written: {type(exc).__name__}: {exc})"
    return ", with figures and summary.md of them"


def _write_report(result: RunResult, show_progress: bool | None) -> None:
    """Figures and summary.md, with a second progress stage (drawing takes seconds)."""
    from tqdm import tqdm

    from policysearch.experiments.report import write_report

    disable = not show_progress if show_progress is not None else None  # None: a bar only on a TTY
    with tqdm(desc=f"{result.config.name} report", disable=disable, leave=False,
              bar_format="{desc}: {n_fmt}/{total_fmt} files [{elapsed}] {postfix}") as bar:
        def progress(done: int, total: int, name: str) -> None:
            bar.total, bar.n = total, done
            bar.set_postfix_str(name, refresh=True)

        write_report(result, progress=progress)


def _loop(jobs, cells, todo, settings, table, config, journal, backend, remote, parallel, segment_seconds,
          show_progress) -> None:
    """Rounds until every job and table cell is done, committing each round to the journal."""
    disable = not show_progress if show_progress is not None else None  # None: a bar only on a TTY
    n_cells = len(table_cells(table)) if table is not None else 0

    def show(bar) -> None:  # rollout budgets make the total known only once batch sizes are
        done, expected = _progress(jobs, settings)
        bar.total, bar.n = expected + n_cells, done + len(cells)
        bar.refresh()

    from tqdm import tqdm

    unit = "iterations" + (" and test-function runs" if n_cells else "")
    with tqdm(total=_progress(jobs, settings)[1] + n_cells, desc=config.name, disable=disable,
              bar_format="{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} " + unit + " [{elapsed}<{remaining}]{postfix}") as bar:
        show(bar)
        while any(not j.done for j in jobs):
            active = [j for j in jobs if not j.done]
            mode = parallel if parallel != "auto" else ("jobs" if len(active) >= backend.workers else "evaluations")
            if remote and mode == "jobs":
                rows = _jobs_round(jobs, active, settings, backend, config.on_divergence, segment_seconds)
            else:
                rows = advance(active, settings, 1, backend.evaluate, config.on_divergence)
            journal.commit(jobs, rows)
            show(bar)
        if todo:
            bar.set_postfix_str("test functions")
        per_round = 2 * backend.workers if remote else 1
        while todo:
            batch, todo = todo[:per_round], todo[per_round:]
            for cell, evaluations in zip(batch, backend.map(_run_cell, [(table, c) for c in batch])):
                cells[cell] = np.asarray(evaluations, dtype=float).tolist()
            journal.commit(jobs, [])
            show(bar)
    journal.commit(jobs, [], finished=True)


def _jobs_round(jobs, active, settings, backend, on_divergence, segment_seconds) -> list:
    """One map over one group of jobs per worker, each advancing about ``segment_seconds``.

    Episodic jobs are dealt in contiguous blocks of (task, setting, repetition), so each
    worker evaluates its share of a task's jobs as one batch (a vectorised simulator costs
    about the same for 20 episodes as for 80); step-based jobs, each its own rollout, are
    dealt round-robin.
    """
    n_groups = min(len(active), backend.workers)
    episodic = sorted((j for j in active if not hasattr(j.optimizer, "iterate")),
                      key=lambda j: (task_key(settings[j.setting_index]), j.setting_index, j.repetition))
    step_based = [j for j in active if hasattr(j.optimizer, "iterate")]
    edges = np.linspace(0, len(episodic), n_groups + 1).round().astype(int)
    groups = [episodic[edges[g]:edges[g + 1]] + step_based[g::n_groups] for g in range(n_groups)]
    groups = [g for g in groups if g]
    work = []
    for group in groups:
        costs = [j.seconds_per_iteration for j in group]
        if any(c is None for c in costs):
            n = 1
        else:
            n = int(np.clip(segment_seconds / max(sum(costs), 1e-9), 1, 100_000))
        work.append((group, settings, n, on_divergence))
    rows = []
    by_key = {(j.setting_index, j.repetition): k for k, j in enumerate(jobs)}
    for (group, _, n, _), (advanced, group_rows, seconds, error) in zip(work, backend.map(run_segment, work)):
        if error is not None:
            raise error
        per_job = seconds / max(n * len(group), 1)
        for job in advanced:
            job.seconds_per_iteration = per_job
            jobs[by_key[(job.setting_index, job.repetition)]] = job
        rows.extend(group_rows)
    return rows


def _sort_metrics(run_dir: Path, settings) -> None:
    """Rewrite metrics.csv in (setting, repetition, iteration) order: the same bytes on every backend."""
    order = {s.key: i for i, s in enumerate(settings)}
    with open(run_dir / "metrics.csv", newline="") as fh:
        reader = csv.reader(fh)
        header = next(reader)
        rows = sorted(reader, key=lambda r: (order[r[0]], int(r[1]), int(r[2])))
    out = io.StringIO()
    writer = csv.writer(out)
    writer.writerow(header)
    writer.writerows(rows)
    atomic_write(run_dir / "metrics.csv", out.getvalue().encode())


def _read_config(run_dir: Path) -> ExperimentConfig:
    if not (run_dir / "config.toml").is_file():
        raise PolicySearchError(f"{str(run_dir)!r} is not a readable run directory: it has no config.toml "
                                "(give a directory that policysearch run or reproduce wrote)")
    try:
        return load_config(run_dir / "config.toml")
    except PolicySearchError as exc:
        raise PolicySearchError(f"{str(run_dir)!r} is not a readable run directory: {exc}") from None


def _result_from_disk(run_dir: Path, config: ExperimentConfig, jobs: list[Job] | None,
                      committed_bytes: int | None = None) -> RunResult:
    """Results from metrics.csv, read up to ``committed_bytes`` (what the checkpoint covers: rows a
    kill left past it, perhaps half-written, are not results)."""
    try:
        with open(run_dir / "metrics.csv", "rb") as fh:
            text = fh.read(committed_bytes if committed_bytes is not None else -1).decode()
        rows = list(csv.DictReader(io.StringIO(text, newline="")))
    except OSError as exc:
        raise PolicySearchError(f"{str(run_dir)!r} is not a readable run directory (metrics.csv): {exc}") from None
    results = {}
    for index, setting in enumerate(config.settings):
        mine = [r for r in rows if r["setting"] == setting.key]
        iters = max((int(r["iteration"]) for r in mine), default=-1) + 1
        arrays = {c: np.full((setting.repetitions, max(iters, 1)), np.nan) for c in METRIC_COLUMNS[3:]}
        for r in mine:
            for column, values in arrays.items():
                values[int(r["repetition"]), int(r["iteration"])] = float(r[column])
        diverged_at, finals = np.full(setting.repetitions, -1), []
        for job in sorted((j for j in jobs or [] if j.setting_index == index), key=lambda j: j.repetition):
            diverged_at[job.repetition] = job.diverged_at
            finals.append(np.asarray(job.optimizer.mean, dtype=float).copy())
        results[setting.key] = SettingResult(
            setting, arrays["episodes"], arrays["mean_return"], arrays["max_return"], arrays["mean_std"], diverged_at, finals
        )
    table = (run_dir / "function_table.md").read_text() if (run_dir / "function_table.md").exists() else None
    return RunResult(run_dir, config, results, function_table=table)


def load_run(run_dir: str | Path) -> RunResult:
    """Rebuild a run's results from its directory (config.toml, metrics.csv, checkpoints/state.json)."""
    run_dir = Path(run_dir)
    config = _read_config(run_dir)
    state = _read_state(run_dir)
    if state is None:
        return _result_from_disk(run_dir, config, None)
    jobs = _restore_jobs(state, config, run_dir / "checkpoints" / STATE_FILE)
    return _result_from_disk(run_dir, config, jobs, int(state["metrics_bytes"]))


def rewrite_report(run_dir: str | Path, show_progress: bool | None = None) -> RunResult:
    """Redraw figures/ and summary.md of a run directory from what it holds on disk; refuses
    (``PolicySearchError``) while a run or resume writes it."""
    run_dir = Path(run_dir)
    _read_config(run_dir)  # a directory that is no run gets no lock file
    with _writing(run_dir):
        result = load_run(run_dir)
        _write_report(result, show_progress)
    return result
