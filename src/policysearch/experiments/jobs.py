"""Jobs and their scheduling: every repetition of every setting is a job that advances one
iteration at a time, in lock-step rounds.

Episodic jobs (the ``Optimizer`` protocol: ``ask(rng) -> thetas``, ``tell(thetas, returns)``)
that share a task are evaluated in one batch per round (so 40 repetitions of a 2-sample
cart-pole run cost about one batch of 80), each sample's simulation seed coming from (seed,
repetition, iteration, sample index). Step-based jobs (the ``StepLearner`` protocol:
``ask(rng) -> policy``, ``tell(episodes)``) run their episodes on the task in whichever process
advances them. Which protocol a job follows is its optimizer's ``family`` in the registry.

A job ends at its setting's ``iterations``, at its rollout budget ``episodes``, with a stop
rule ``stop_below``, at the first iteration whose best sample has ``-return < stop_below``
(checked before ``tell``: that iteration's samples count, its update is not made), or when its
optimizer says it stopped (its stopping rules, ``search.stopping``: ``optimizer_stop``, checked after ``tell``). The
function table's cells are such settings (``run_settings``): one kind of work for the runner.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass

import numpy as np

from policysearch._fastmath import mean
from policysearch.errors import NonFiniteError
from policysearch.experiments.config import ExperimentConfig, Setting
from policysearch.experiments.function_table import table_settings
from policysearch.experiments.registry import family, make_task, optimizer_for
from policysearch.experiments.seeding import sample_seeds, search_rng
from policysearch.tasks.base import evaluate_seeded, learning_and_reported


_TASK_CACHE: dict[tuple, object] = {}


def task_key(setting: Setting) -> tuple[str, str]:
    """Settings with equal keys share one task object (and so one evaluation batch)."""
    return setting.task, json.dumps(setting.task_options, sort_keys=True)


def run_settings(config: ExperimentConfig) -> tuple[Setting, ...]:
    """Every setting a run has jobs for: the config's (rows in metrics.csv, in this order first),
    then the function table's (``function_table.table_settings``: no rows, a result per job)."""
    table = table_settings(config.function_table) if config.function_table is not None else ()
    clash = {s.key for s in table} & {s.key for s in config.settings}
    if clash:
        raise ValueError(f"setting keys {sorted(clash)} are the function table's; rename those settings")
    return tuple(config.settings) + table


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
    optimizer_name: str  # registry name: which protocol the optimizer follows
    optimizer: object
    rng: np.random.Generator
    iteration: int = 0  # iterations finished
    episodes: int = 0  # rollouts used
    diverged_at: int = -1
    done: bool = False
    reached_at: int = -1  # iteration whose best sample met the setting's stop_below, -1 if none
    best_return: float = -np.inf  # the best (reported) return of any sample so far ...
    best_theta: np.ndarray | None = None  # ... and its parameters (episodic optimizers only)

    @property
    def step_based(self) -> bool:
        return family(self.optimizer_name) == "step-based"


def new_job(settings, index: int, rep: int) -> Job:
    s = settings[index]
    task = task_for(s)
    job = Job(index, rep, s.optimizer, optimizer_for(s, task), search_rng(s.seed, rep))
    if s.paired_seeds and not callable(getattr(job.optimizer, "seed_groups", None)):
        raise ValueError(f"setting {s.key!r}: paired_seeds needs an optimizer that pairs its samples (pgpe), "
                         f"not {s.optimizer!r}")
    mark_done(job, s)
    return job


def optimizer_stop(optimizer) -> dict:
    """The stopping rules that ended the optimizer's search (its ``stop()``, as pycma's),
    ``{}`` while it goes on or for an optimizer without such rules (the step-based learners)."""
    stop = getattr(optimizer, "stop", None)
    return stop() if callable(stop) else {}


def mark_done(job: Job, setting: Setting) -> None:
    budget = setting.episodes if setting.episodes is not None else np.inf
    if job.reached_at >= 0 or job.iteration >= setting.iterations or job.episodes >= budget:
        job.done = True
    elif optimizer_stop(job.optimizer):  # like the end of the budget: the repetition ends here
        job.done = True


def advance(jobs: list[Job], settings, n_iterations: int, evaluate=evaluate_seeded, on_divergence: str = "error",
            tasks: dict | None = None, recorded: int | None = None, seconds: float | None = None):
    """Advance unfinished ``jobs`` by up to ``n_iterations`` lock-step iterations, in place.

    ``evaluate(task, thetas, seeds)`` runs the episodic optimizers' samples, one call per task
    and iteration for all jobs together. ``tasks``: ``{setting index: task}`` (default: each
    setting's task from the registry, ``task_for``). Returns metric rows ``(setting index,
    repetition, iteration, episodes, mean, max, mean std)`` in the order they were produced, of the
    settings below index ``recorded`` (None: all; the run journals only its config's, not the
    function table's, and leaving those out saves ~5 us per job-iteration). ``seconds``: end after
    the lock-step iteration in which that much time has passed (None: run all ``n_iterations``).
    """
    rows, start = [], time.perf_counter()
    tasks = tasks or {j.setting_index: task_for(settings[j.setting_index]) for j in jobs}
    stepping = {i: family(settings[i].optimizer) == "step-based" for i in tasks}
    # a deterministic task without its own evaluate_seeded runs one evaluate call, seeds unused (tasks.base)
    seedless = {i: getattr(t, "deterministic", False) and not hasattr(t, "evaluate_seeded") for i, t in tasks.items()}
    stacked = _stacks(jobs, stepping)
    try:
        for k in range(n_iterations):
            active = [j for j in jobs if not j.done]
            if not active or (seconds is not None and k and time.perf_counter() - start >= seconds):
                break
            batches: dict[int, list] = {}
            together: dict[int, list] = {}  # step-based jobs on a task that runs many policies in one batch
            asked = _ask_stacks(active, stacked)
            for job in active:
                s, task = settings[job.setting_index], tasks[job.setting_index]
                if stepping[job.setting_index]:  # explores inside the episodes it runs
                    if callable(getattr(task, "run_many", None)):
                        together.setdefault(id(task), [task, []])[1].append(job)
                    else:
                        _finish_iteration(job, s, lambda: _step_iteration(job, s, task), _sink(rows, recorded, job),
                                          on_divergence)
                    continue
                thetas = asked.pop(id(job), None)
                if thetas is None:
                    thetas = job.optimizer.ask(job.rng)
                if seedless[job.setting_index]:  # its rows ignore seeds: skip drawing them (40 us an iteration)
                    seeds = np.zeros(thetas.shape[0], dtype=np.uint64)
                else:
                    seeds = sample_seeds(s.seed, job.repetition, job.iteration, thetas.shape[0])
                if s.paired_seeds:  # one seed per pair: sample i takes the seed of the pair it belongs to
                    seeds = seeds[job.optimizer.seed_groups(thetas.shape[0])]
                batches.setdefault(id(task), [task, []])[1].append((job, thetas, seeds))
            for task, group in together.values():
                _step_iterations(group, settings, task, rows, on_divergence, recorded)
            for task, items in batches.values():
                thetas, seeds = np.concatenate([t for _, t, _ in items]), np.concatenate([z for _, _, z in items])
                returns = evaluate(task, thetas, seeds)
                edges = np.cumsum([0] + [t.shape[0] for _, t, _ in items])
                _tell_all([(job, thetas, returns[a:b]) for (job, thetas, _), a, b in zip(items, edges[:-1], edges[1:])],
                          settings, rows, on_divergence, recorded, stacked)
    finally:  # the optimizers get their state back however the loop ends
        for stack in {id(stack): stack for stack, _ in stacked.values()}.values():
            stack.release()
    return rows


def _stacks(jobs: list[Job], stepping: dict) -> dict:
    """``{id(job): (stack, row)}`` for the unfinished episodic jobs of each setting whose optimizer
    class stacks its repetitions (``stacked(optimizers)``, ``search.stacking``); ``advance`` then
    asks and tells them as one batch, with the numbers of one job after the other."""
    groups: dict[int, list[Job]] = {}
    for job in jobs:
        if not job.done and not stepping[job.setting_index] and callable(getattr(type(job.optimizer), "stacked", None)):
            groups.setdefault(job.setting_index, []).append(job)
    out = {}
    for members in groups.values():
        stack = type(members[0].optimizer).stacked([job.optimizer for job in members])
        if stack is not None:
            out.update({id(job): (stack, row) for row, job in enumerate(members)})
    return out


def _ask_stacks(active: list[Job], stacked: dict) -> dict:
    """``{id(job): thetas (N, d)}``: the iteration's samples of the active jobs still in a stack."""
    by_stack: dict[int, tuple] = {}
    for job in active:
        entry = stacked.get(id(job))
        if entry is not None and entry[1] in entry[0].live:
            by_stack.setdefault(id(entry[0]), (entry[0], []))[1].append((entry[1], job))
    asked = {}
    for stack, members in by_stack.values():
        block = stack.ask([row for row, _ in members], [job.rng for _, job in members])
        asked.update({id(job): thetas for (_, job), thetas in zip(members, block)})
    return asked


def _sink(rows: list, recorded: int | None, job: Job) -> list | None:
    """Where the job's metric row goes: ``rows``, or None for a setting ``advance`` records no rows of."""
    return rows if recorded is None or job.setting_index < recorded else None


def _tell_all(told: list, settings, rows: list, on_divergence: str, recorded: int | None = None,
              stacked: dict | None = None) -> None:
    """Each job's evaluated samples ``(job, thetas, returns)`` told to its optimizer, as one
    ``tell`` after the other; the jobs in a stack (``stacked``, ``_stacks``) as one batch per
    stack, with the same numbers."""
    stacks = {}
    for job, thetas, mine in told:
        entry = (stacked or {}).get(id(job))
        if entry is not None and entry[1] in entry[0].live:
            stacks.setdefault(id(entry[0]), (entry[0], []))[1].append((entry[1], job, thetas, mine))
            continue
        learning, reported = learning_and_reported(mine)
        _keep_best(job, thetas, reported)
        tells = not _reached(job, settings[job.setting_index], np.maximum.reduce(reported))

        def update(job=job, thetas=thetas, learning=learning, reported=reported, tells=tells):
            if tells:
                job.optimizer.tell(thetas, learning)
            return reported

        _finish_iteration(job, settings[job.setting_index], update, _sink(rows, recorded, job), on_divergence)
    for stack, members in stacks.values():
        _tell_stack(stack, members, settings, rows, on_divergence, recorded)


def _tell_stack(stack, members: list, settings, rows: list, on_divergence: str, recorded: int | None) -> None:
    """``_tell_all`` for the jobs of one stack, ``members`` ``(row, job, thetas, returns)``: each step
    (best sample, stop rule, tell, metric row) for all of them at once. A row the stack cannot
    update (non-finite returns or state) leaves it and is told alone, as ``_tell_all`` would."""
    setting, block = settings[members[0][1].setting_index], np.stack([mine for *_, mine in members])
    # learning_and_reported, row by row
    learning, reported = (block, block) if block.ndim == 2 else (block[:, :, 0], block[:, :, 1])
    with np.errstate(invalid="ignore"):
        tops = np.maximum.reduce(reported, axis=1).tolist()
    telling = []
    for i, (_, job, thetas, _) in enumerate(members):
        if not tops[i] <= job.best_return:  # a new best, or NaN: _keep_best decides
            _keep_best(job, thetas, reported[i])
        if not _reached(job, setting, tops[i]):
            telling.append(i)
    every = len(telling) == len(members)
    told = stack.tell([members[i][0] for i in telling], learning if every else learning[telling]) if telling else []
    alone = {i for i, ok in zip(telling, told) if not ok}
    if alone:
        stack.release([members[i][0] for i in alone])
    sink = _sink(rows, recorded, members[0][1])
    if sink is not None:
        stack_rows = [row for row, *_ in members]
        with np.errstate(over="ignore", invalid="ignore"):
            stds = stack.marginal_stds(None if stack_rows == list(range(stack.size)) else stack_rows)
            stats = list(zip(mean(reported, axis=1).tolist(), tops, mean(stds, axis=1).tolist()))
    for i, (row, job, _, _) in enumerate(members):
        if i not in alone:
            _count_iteration(job, setting, reported.shape[1], sink, stats[i] if sink is not None else None)
            if job.done:
                stack.release([row])
    # their own tells (the best sample and the stop rule come out as above): an error, or a penalty
    _tell_all([members[i][1:] for i in sorted(alone)], settings, rows, on_divergence, recorded)


def _keep_best(job: Job, thetas: np.ndarray, reported: np.ndarray) -> None:
    """Remember the iteration's best sample if it beats every earlier one (NaN never does)."""
    k = int(reported.argmax())  # the first maximum; the first NaN if there is one
    if reported[k] != reported[k]:
        k = int(np.where(np.isnan(reported), -np.inf, reported).argmax())
    if reported[k] > job.best_return:
        job.best_return, job.best_theta = float(reported[k]), thetas[k].copy()


def _reached(job: Job, setting: Setting, best) -> bool:
    """The stop rule, checked before ``tell``: does this iteration's best return ``best`` (the
    maximum of the reported returns) have ``-best < stop_below``?"""
    if setting.stop_below is not None and -best < setting.stop_below:
        job.reached_at = job.iteration
    return job.reached_at >= 0


def _step_iteration(job: Job, setting: Setting, task) -> np.ndarray:
    """One StepLearner iteration: ask a policy, run its episodes, tell them; what the run records
    of them ``(N,)``: their returns, or the task's ``info["reported"]`` measure where it gives one."""
    policy = job.optimizer.ask(job.rng)
    return _tell_episodes(job, setting, task.run(policy, policy.n_episodes, job.rng))


def _tell_episodes(job: Job, setting: Setting, episodes) -> np.ndarray:
    reported = np.asarray(episodes.info.get("reported", episodes.returns), dtype=float)
    if not _reached(job, setting, np.maximum.reduce(reported)):
        job.optimizer.tell(episodes)
    return reported


def _step_iterations(group: list[Job], settings, task, rows: list, on_divergence: str, recorded: int | None = None) -> None:
    """One iteration of each step-based job in ``group``, their episodes run in one batch by
    ``task.run_many``: the numbers of one ``_step_iteration`` after the other (each job asks and
    draws from its own generator, in the same order)."""
    asked = []
    for job in group:
        s = settings[job.setting_index]
        try:
            asked.append((job, s, job.optimizer.ask(job.rng)))
        except NonFiniteError as exc:  # as _finish_iteration records it for a job alone
            _finish_iteration(job, s, lambda exc=exc: _raise(exc), _sink(rows, recorded, job), on_divergence)
    if not asked:
        return
    episodes = task.run_many([(policy, policy.n_episodes, job.rng) for job, _, policy in asked])
    for (job, s, _), mine in zip(asked, episodes):
        _finish_iteration(job, s, lambda job=job, s=s, mine=mine: _tell_episodes(job, s, mine), _sink(rows, recorded, job),
                          on_divergence)


def _raise(exc: BaseException):
    raise exc


def _finish_iteration(job: Job, setting: Setting, update, rows: list | None, on_divergence: str) -> None:
    """Run the iteration's ``update`` (its tell; returns the reported returns ``(N,)``), count it,
    append its metric row to ``rows`` (None: no row), and mark the job done where it ends."""
    it = job.iteration
    try:
        returns = update()
    except NonFiniteError as exc:
        if on_divergence == "error" and setting.stop_below is None:  # with a stop rule: never reached
            raise NonFiniteError(f"setting {setting.key!r}, repetition {job.repetition}, iteration {it}: {exc.problem}",
                                 "run with on_divergence = 'stop' to record diverged repetitions and go on") from None
        job.diverged_at, job.done = it, True
        return
    stats = None
    if rows is not None:
        with np.errstate(over="ignore", invalid="ignore"):
            stats = mean(returns), float(np.maximum.reduce(returns)), mean(np.asarray(job.optimizer.std, dtype=float))
    _count_iteration(job, setting, int(returns.shape[0]), rows, stats)


def _count_iteration(job: Job, setting: Setting, n_rollouts: int, rows: list | None, stats: tuple | None) -> None:
    """The end of a job's iteration of ``n_rollouts``: counted, its metric row ``(mean return, max
    return, mean std)`` = ``stats`` appended to ``rows`` (None: no row), the job marked done where it ends."""
    job.episodes += n_rollouts
    job.iteration += 1
    if rows is not None:
        rows.append((job.setting_index, job.repetition, job.iteration - 1, job.episodes, *stats))
    mark_done(job, setting)


def run_segment(work):
    """What a worker runs for ``parallel="jobs"``: ``(jobs, rows, seconds, divergence error or None)``."""
    jobs, settings, seconds, on_divergence, recorded = work
    start = time.perf_counter()
    try:
        rows = advance(jobs, settings, MAX_ROUND_ITERATIONS, evaluate_seeded, on_divergence, recorded=recorded,
                       seconds=seconds)
        error = None
    except NonFiniteError as exc:  # handed back as data: the main process raises it as a local run would
        rows, error = [], exc
    return jobs, rows, time.perf_counter() - start, error


def expected_iterations(job: Job, setting: Setting) -> int:
    """Iterations the job will run: its setting's, or fewer when a rollout budget ends it first
    (estimated from the rollouts per iteration so far); a divergence counts as the rest."""
    if job.done and job.diverged_at < 0:
        return job.iteration
    if setting.episodes is None or job.iteration == 0:
        return setting.iterations
    per_iteration = job.episodes / job.iteration
    return min(setting.iterations, job.iteration + math.ceil((setting.episodes - job.episodes) / per_iteration))


def progress(jobs, settings) -> tuple[int, int]:
    """(iterations done, iterations expected) over all jobs, for the one progress bar."""
    expected = [expected_iterations(j, settings[j.setting_index]) for j in jobs]
    return sum(e if j.diverged_at >= 0 else j.iteration for j, e in zip(jobs, expected)), sum(expected)


MAX_ROUND_ITERATIONS = 100_000  # lock-step iterations in one round at most (a round ends by its time)


def jobs_round(jobs, active, settings, backend, on_divergence, segment_seconds, recorded: int | None = None):
    """One map over one group of jobs per worker, each advancing for about ``segment_seconds``
    (lock-step iterations until that time has passed: the groups end together whatever their
    jobs cost, and no cost estimate can be stale). Returns ``(rows, seconds)``: the metric rows of
    the settings below index ``recorded`` (None: all), as ``advance``, and the longest group's time.

    Episodic jobs are dealt in contiguous blocks of (task, setting, repetition), so each
    worker evaluates its share of a task's jobs as one batch (a vectorised simulator costs
    about the same for 20 episodes as for 80); step-based jobs, each its own rollout, are
    dealt round-robin.
    """
    n_groups = min(len(active), backend.workers)
    episodic = sorted((j for j in active if not j.step_based),
                      key=lambda j: (task_key(settings[j.setting_index]), j.setting_index, j.repetition))
    step_based = [j for j in active if j.step_based]
    edges = np.linspace(0, len(episodic), n_groups + 1).round().astype(int)
    groups = [episodic[edges[g]:edges[g + 1]] + step_based[g::n_groups] for g in range(n_groups)]
    work = [(group, settings, segment_seconds, on_divergence, recorded) for group in groups if group]
    rows, longest = [], 0.0
    by_key = {(j.setting_index, j.repetition): k for k, j in enumerate(jobs)}
    for advanced, group_rows, seconds, error in backend.map(run_segment, work):
        if error is not None:
            raise error
        for job in advanced:
            jobs[by_key[(job.setting_index, job.repetition)]] = job
        rows.extend(group_rows)
        longest = max(longest, seconds)
    return rows, longest
