"""The experiment loop: ``run`` and ``resume`` drive every job round by round, committing each
round to the run directory's journal, then write the report.

Run directory (design.md)::

    runs/<name>-<timestamp>/
      config.toml          exactly what ran (every option, the package version, the git commit)
      metrics.csv          one row per (setting, repetition, iteration); appended as produced,
                           sorted by (setting, repetition, iteration) when the run completes
      checkpoints/state.json   every job's optimizer + RNG state (``journal.py``)
      function_table.md    evaluations to target on test functions, when the config has a function_table
      figures/             PNG and PDF
      summary.md           the table a person reads first

The parts: ``jobs.py`` (jobs, lock-step rounds, scheduling on remote backends), ``journal.py``
(checkpoints: write, read, resume), ``results.py`` (results read back from disk), and this module,
which joins them. The function table's cells are settings with a stop rule (``jobs.run_settings``),
run as jobs by the same loop; their results, not their rows, are kept. A round advances the jobs
for ``segment_seconds``, or ten times what the round spends besides computing (its checkpoint,
and in jobs mode the jobs' trips to the workers) where that is more; at least one iteration of
every unfinished job, and exactly one in the first round (on disk before a later one can fail).
With a remote backend, either whole groups of jobs advance several iterations in a worker
(``parallel="jobs"``, many jobs) or the main process advances all jobs and the backend splits
their evaluation batches into chunks (``"evaluations"``, fewer jobs than workers); ``"auto"``
picks by that rule. The numbers do not depend on the backend, the
number of workers, or on being killed and resumed.
"""

from __future__ import annotations

import contextlib
import os
import time
from dataclasses import dataclass, replace
from pathlib import Path

from policysearch.errors import NonFiniteError, PolicySearchError
from policysearch.experiments.backends import EvaluationError, LocalBackend, make_backend
from policysearch.experiments.config import ExperimentConfig
from policysearch.experiments.figure_files import close_pool, warm_pool
from policysearch.experiments.figures import check_formats
from policysearch.experiments.function_table import cell_row, function_table_markdown, table_cells, table_evaluations
from policysearch.experiments.jobs import MAX_ROUND_ITERATIONS, advance, jobs_round, progress, run_settings, task_for
from policysearch.experiments.journal import STATE_FILE, Journal, fresh_start, read_state, restore_jobs, sort_metrics
from policysearch.experiments.registry import optimizer_for, optimizer_options_used, task_options_used
from policysearch.experiments.results import (
    POLICY_FILE,
    RunResult,
    SettingResult,
    load_run,
    policies_npz,
    read_config,
    result_from_disk,
)
from policysearch.experiments.rundir import atomic_write, config_toml, counting_task_warnings, locked_run_dir, make_run_dir
from policysearch.experiments.runs import write_status

PARALLEL_MODES = ("auto", "jobs", "evaluations")
__all__ = ["RunInterrupted", "RunResult", "SettingResult", "check_settings", "load_run", "resume", "rewrite_report", "run"]


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C during a run; ``run_dir`` holds every round finished before it."""

    def __init__(self, run_dir: Path) -> None:
        super().__init__(str(run_dir))
        self.run_dir = run_dir


def check_settings(config: ExperimentConfig) -> ExperimentConfig:
    """Build every setting's task (kept for the run) and optimizer once, so bad options fail
    before any output (the function table's too); returns the config with every option the run
    uses written out."""
    settings = []
    for n, setting in enumerate(run_settings(config)):
        try:
            task = task_for(setting)
            optimizer_for(setting, task)
            if n < len(config.settings):
                settings.append(replace(setting, task_options=task_options_used(setting.task, setting.task_options, task),
                                        optimizer_options=optimizer_options_used(setting.optimizer, setting.optimizer_options)))
        except (TypeError, ValueError) as exc:
            what = f"setting {setting.key!r}" if n < len(config.settings) else f"function_table {setting.display_label!r}"
            raise ValueError(f"{what}: {exc}") from None
    return replace(config, settings=tuple(settings))


def _backend(backend, workers, ray_address, chunk_seconds):
    if backend is None or isinstance(backend, str):
        return make_backend(backend or "local", workers, ray_address, chunk_seconds), True
    return backend, False  # the caller's: not closed here


@contextlib.contextmanager
def _writing(run_dir: Path, computing: bool = True):
    """The one writer of ``run_dir`` (lock); Ctrl-C becomes ``RunInterrupted`` naming it. While
    ``computing`` (a run or resume, not a redrawn report), how it stops is kept in status.json."""
    with locked_run_dir(run_dir):
        if computing:
            write_status(run_dir, "running")  # a resume clears how the run stopped before
        try:
            yield
        except KeyboardInterrupt as exc:
            if computing:
                write_status(run_dir, "interrupted")
            if isinstance(exc, RunInterrupted):
                raise
            raise RunInterrupted(run_dir) from None
        except Exception as exc:  # policysearch runs / show tell it from an interruption
            if computing:
                write_status(run_dir, "failed", f"{type(exc).__name__}: {exc}")
            raise


def run(config: ExperimentConfig, output: str | Path = "runs", show_progress: bool | None = None, *,
        backend="local", workers: int | None = None, ray_address: str | None = None, parallel: str = "auto",
        chunk_seconds: float = 0.1, segment_seconds: float = 0.5, formats=("png",), report: bool = True) -> RunResult:
    """Run an experiment, writing its run directory as it goes; returns the results.

    ``backend``: "local" | "processes" | "ray" or a backend object; ``parallel``: see the module
    docstring. The numbers are the same for every backend, worker count and mode. ``formats``:
    the figures' file types (``"png,pdf"``; PNG always); ``report=False``: no figures and no
    summary.md (``policysearch report`` draws them later), e.g. for the many runs of ``tune``.
    """
    config = check_settings(config)
    formats = check_formats(formats)
    if parallel not in PARALLEL_MODES:
        raise ValueError(f"parallel must be one of {', '.join(PARALLEL_MODES)}, got {parallel!r}")
    backend, owned = _backend(backend, workers, ray_address, chunk_seconds)  # fails (e.g. Ray missing) before any output
    try:
        run_dir = make_run_dir(output, config.name)
        with _writing(run_dir):
            atomic_write(run_dir / "config.toml", config_toml(config))
            work = _Work(run_dir, config, backend, parallel, segment_seconds, show_progress, formats, report)
            return _execute(work, fresh_start(run_dir, config))
    finally:
        if owned:
            backend.close()


def resume(run_dir: str | Path, show_progress: bool | None = None, *, backend="local", workers: int | None = None,
           ray_address: str | None = None, parallel: str = "auto", chunk_seconds: float = 0.1,
           segment_seconds: float = 0.5, formats=("png",)) -> RunResult:
    """Continue a run from its last checkpoint; finishes with exactly the numbers of an uninterrupted run.

    Rows of metrics.csv past the checkpoint are cut off (they are recomputed, identically);
    the backend may differ from the one the run started with. Refuses (``PolicySearchError``)
    while another process writes the run directory.
    """
    run_dir = Path(run_dir)
    config = check_settings(read_config(run_dir))
    formats = check_formats(formats)
    if not (run_dir / "metrics.csv").exists():
        raise PolicySearchError(f"{run_dir} has no metrics.csv: it is not a run directory written by policysearch")
    with _writing(run_dir):
        state = read_state(run_dir)  # before touching anything: a corrupted checkpoint changes nothing
        path = run_dir / "checkpoints" / STATE_FILE
        if state is None:
            jobs, keep = None, 0
        else:
            jobs = restore_jobs(state, config, path)
            keep = int(state["metrics_bytes"])
            if (run_dir / "metrics.csv").stat().st_size < keep:
                raise PolicySearchError(f"metrics.csv in {run_dir} is shorter than checkpoint {path} records; "
                                        f"delete {path} to start the run again from the beginning")
        backend, owned = _backend(backend, workers, ray_address, chunk_seconds)
        try:
            for stale in (run_dir / "checkpoints").glob(".*.tmp"):  # an atomic write that a kill interrupted
                stale.unlink(missing_ok=True)
            if jobs is None:
                jobs = fresh_start(run_dir, config)
            else:
                with open(run_dir / "metrics.csv", "r+b") as fh:
                    fh.truncate(keep)
            return _execute(_Work(run_dir, config, backend, parallel, segment_seconds, show_progress, formats), jobs)
        finally:
            if owned:
                backend.close()


@dataclass(frozen=True)
class _Work:
    """Where and how a run executes: everything the loop needs besides its jobs."""

    run_dir: Path
    config: ExperimentConfig
    backend: object
    parallel: str
    segment_seconds: float
    show_progress: bool | None
    formats: tuple[str, ...] = ("png",)
    report: bool = True

    @property
    def remote(self) -> bool:
        return not isinstance(self.backend, LocalBackend)


def _execute(work: _Work, jobs) -> RunResult:
    # a local run's report workers start now and import the plotting stack while the loop runs
    pool = warm_pool(min(os.cpu_count() or 1, len(work.config.figures) + 2)) if work.report and not work.remote else None
    try:
        result = _compute(work, jobs)
        if work.report:
            _write_report(result, work.show_progress, work.formats, work.backend, pool)
    except BaseException:
        close_pool(pool, wait=False)
        raise
    close_pool(pool)
    return result


def _compute(work: _Work, jobs) -> RunResult:
    """The loop, metrics.csv sorted, policies.npz and the function table: the run's results."""
    run_dir, config = work.run_dir, work.config
    settings, table = config.settings, config.function_table
    journal = Journal(run_dir, run_settings(config), len(settings))
    from threadpoolctl import threadpool_limits  # here: the CLI's start-up imports this module

    try:
        # one BLAS thread, as every remote worker has (backends.pin_blas_threads): the optimizers'
        # small matrices cost 2-3x more with threads, and a result must not depend on the backend
        with counting_task_warnings(run_dir), threadpool_limits(limits=1, user_api="blas"):
            _loop(work, jobs, journal)
    except (EvaluationError, NonFiniteError) as exc:
        journal.close()
        saved = f"the iterations finished before it are saved in {run_dir}{_report_partial(run_dir, config)}"
        if isinstance(exc, NonFiniteError):
            raise NonFiniteError(f"{exc.problem}; {saved}", exc.remedy) from None
        raise EvaluationError(f"{exc}. {saved}; fix the task, then continue with: policysearch resume {run_dir}") from None
    finally:
        journal.close()
    sort_metrics(run_dir, settings)
    result = result_from_disk(run_dir, config, jobs)
    atomic_write(run_dir / POLICY_FILE, policies_npz(result))
    if table is not None:
        found = table_evaluations(table, jobs, len(settings))
        rows = [cell_row(table, c, found[c]) for c in table_cells(table)]
        result.function_table = function_table_markdown(table, rows)
        atomic_write(run_dir / "function_table.md", result.function_table.encode())
    return result


def _report_partial(run_dir: Path, config: ExperimentConfig) -> str:
    """Figures and summary.md of what the checkpoint holds (a run stopped by an error); the
    words to add to the error message. metrics.csv stays unsorted: the checkpoint names its bytes."""
    try:
        _write_report(load_run(run_dir), False)
    except Exception as exc:  # the first error is the one to report
        return f" (summary.md could not be written: {type(exc).__name__}: {exc})"
    return ", with figures and summary.md of them"


def _write_report(result: RunResult, show_progress: bool | None, formats=("png",), backend=None, pool=None) -> None:
    """Figures and summary.md, with a second progress stage (drawing takes seconds); the
    figures drawn in ``backend``'s workers when it has a pool, else in ``pool`` (``figure_files``)."""
    from policysearch.experiments.report import write_report

    disable = not show_progress if show_progress is not None else None  # None: a bar only on a TTY
    with _bar(desc=f"{result.config.name} report", disable=disable, leave=False,
              bar_format="{desc}: {n_fmt}/{total_fmt} files [{elapsed}] {postfix}") as bar:
        def progress(done: int, total: int, name: str) -> None:
            bar.total, bar.n = total, done
            bar.set_postfix_str(name, refresh=True)

        write_report(result, progress=progress, formats=formats, backend=backend, pool=pool)


def _bar(**options):
    """A tqdm bar without tqdm's monitor thread: with no thread but the main one, the report's
    figure pool may fork (``figure_files``)."""
    from tqdm import tqdm

    class Bar(tqdm):
        monitor_interval = 0

    return Bar(**options)


def _loop(work: _Work, jobs, journal: Journal) -> None:
    """Rounds until every job (the function table's included) is done, committing each round to the journal."""
    config, backend, settings = work.config, work.backend, journal.settings
    disable = not work.show_progress if work.show_progress is not None else None  # None: a bar only on a TTY

    def show(bar) -> None:  # rollout budgets and stop rules make the total known only as jobs go
        bar.n, bar.total = progress(jobs, settings)
        bar.refresh()

    with _bar(total=progress(jobs, settings)[1], desc=config.name, disable=disable,
              bar_format="{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} iterations [{elapsed}<{remaining}]{postfix}") as bar:
        show(bar)
        seconds = 0.0  # a round's length; the first round makes one iteration, saved before a later one can fail
        while any(not j.done for j in jobs):
            active = [j for j in jobs if not j.done]
            mode = work.parallel if work.parallel != "auto" else ("jobs" if len(active) >= backend.workers else "evaluations")
            start = time.perf_counter()
            if work.remote and mode == "jobs":
                rows, computing = jobs_round(jobs, active, settings, backend, config.on_divergence, seconds,
                                             journal.recorded)
            else:
                rows = advance(active, settings, MAX_ROUND_ITERATIONS, backend.evaluate, config.on_divergence,
                               recorded=journal.recorded, seconds=seconds)
                computing = None
            advanced = time.perf_counter()
            journal.commit(jobs, rows)
            # what the round spent besides computing (its checkpoint; in jobs mode also the jobs'
            # trips to the workers and back) stays under a tenth of it: a round lasts segment_seconds,
            # or ten times that cost where it is more
            overhead = time.perf_counter() - (advanced if computing is None else start + computing)
            seconds = max(work.segment_seconds, 10 * overhead)
            show(bar)
    journal.commit(jobs, [], finished=True)


def rewrite_report(run_dir: str | Path, show_progress: bool | None = None, formats=("png",)) -> RunResult:
    """Redraw figures/ and summary.md of a run directory from what it holds on disk; refuses
    (``PolicySearchError``) while a run or resume writes it. ``formats``: as ``run``'s."""
    run_dir = Path(run_dir)
    formats = check_formats(formats)
    read_config(run_dir)  # a directory that is no run gets no lock file
    with _writing(run_dir, computing=False):
        result = load_run(run_dir)
        _write_report(result, show_progress, formats)
    return result
