"""Evaluations to reach a target on the standard test functions: median and range over seeds.

Each (algorithm, function, dim) cell is a setting (``table_settings``) with a stop rule: its jobs,
one per seed, run in the runner's loop beside every other job and end at the first iteration
whose best sample has ``f < target``, or when the budget is used or the optimizer stops (its
stopping rules, ``search.stopping``, where they are on). ``evaluations_to_target`` is
the same search as one plain loop, for one seed."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from policysearch.errors import NonFiniteError
from policysearch.experiments.registry import FUNCTION_NAMES, TASKS, make_optimizer


@dataclass(frozen=True)
class FunctionTable:
    """Which optimizers, functions and dimensions to tabulate, and when a run counts as solved."""

    algorithms: dict  # label -> {"optimizer": name, "options": {...}}
    functions: tuple[str, ...] = ("sphere", "ellipsoid", "rosenbrock", "rastrigin")
    dims: tuple[int, ...] = (2, 10, 30)
    target: float = 1e-10  # f of the best sample of an iteration, as the NES benchmarks ([GSYS10], [SGS11])
    budget_per_dim: int = 2000  # evaluations allowed per run: budget_per_dim * d
    seeds: int = 10
    seed: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "functions", tuple(self.functions))
        object.__setattr__(self, "dims", tuple(self.dims))
        unknown = set(self.functions) - set(FUNCTION_NAMES)
        if unknown:
            raise ValueError(f"function_table: unknown functions {sorted(unknown)}; available: {sorted(FUNCTION_NAMES)}")
        for label, spec in self.algorithms.items():
            if "optimizer" not in spec:
                raise ValueError(f"function_table algorithm {label!r} needs an 'optimizer' name")


def evaluations_to_target(optimizer: str, options: dict, function: str, dim: int, target: float, budget: int, rng) -> float:
    """Evaluations until the best sample of an iteration has ``f < target``; inf if not within ``budget``."""
    task = TASKS[function](dim)
    x0, sigma0 = task.default_start
    opt = make_optimizer(optimizer, options, dim, x0, sigma0)
    used = 0
    while used < budget:
        thetas = opt.ask(rng)
        returns = task.evaluate(thetas)
        used += thetas.shape[0]
        if -np.max(returns) < target:
            return float(used)
        try:
            opt.tell(thetas, returns)
        except NonFiniteError:
            return np.inf
        stop = getattr(opt, "stop", None)  # stopping rules end the search, as in the runner (jobs.mark_done)
        if callable(stop) and stop():
            return np.inf
    return np.inf


def table_cells(table: FunctionTable) -> list[tuple[str, str, int]]:
    """The grid's cells ``(algorithm label, function, dim)``, in table order."""
    return [
        (label, function, dim)
        for function in table.functions
        for dim in table.dims
        if dim >= TASKS[function].min_dim  # the task says where it is defined
        for label in table.algorithms
    ]


TABLE_KEY_PREFIX = "function-table."  # the keys of ``table_settings`` (cell n: "function-table.n"), in the journal


def table_settings(table: FunctionTable) -> tuple:
    """One ``Setting`` per cell, in table order: repetition ``i`` is seed ``i`` (``search_rng(table.seed,
    i)``, as ``evaluations_to_target`` is given), from the function's default start, with the budget
    as rollout budget and the target as stop rule. Its jobs run in the runner's loop like every
    other job; their rows stay out of metrics.csv and ``job_evaluations`` is their result."""
    from policysearch.experiments.config import Setting  # config imports this module

    settings = []
    for n, (label, function, dim) in enumerate(table_cells(table)):
        spec, budget = table.algorithms[label], table.budget_per_dim * dim
        x0, sigma0 = TASKS[function].default_start
        settings.append(Setting(
            key=f"{TABLE_KEY_PREFIX}{n}", label=f"{label}, {function}, d = {dim}", task=function,
            task_options={"dim": dim}, optimizer=spec["optimizer"], optimizer_options=dict(spec.get("options", {})),
            initial_mean=x0, initial_std=sigma0, repetitions=table.seeds, seed=table.seed, episodes=budget,
            iterations=budget,  # never the limit: every iteration uses at least one evaluation
            stop_below=table.target))
    return tuple(settings)


def job_evaluations(job) -> float:
    """A table job's result: the evaluations it had used when its best sample went below the
    target (counted in whole iterations), inf if the budget ran out or the search diverged first."""
    return float(job.episodes) if job.reached_at >= 0 else np.inf


def table_evaluations(table: FunctionTable, jobs, first: int) -> dict:
    """``{cell: evaluations (seeds,)}`` of the jobs of ``table_settings`` (setting indices from ``first``)."""
    cells = table_cells(table)
    found = {cell: np.full(table.seeds, np.inf) for cell in cells}
    for job in jobs:
        if job.setting_index >= first:
            found[cells[job.setting_index - first]][job.repetition] = job_evaluations(job)
    return found


def legacy_cells(table: FunctionTable, state: dict) -> dict:
    """``{(cell index, seed): evaluations}`` of the cells an older run directory's checkpoint holds
    (``"cells": {"label|function|dim": [evaluations per seed]}``, run after every other job)."""
    index = {"|".join(map(str, cell)): n for n, cell in enumerate(table_cells(table))}
    return {(index[key], seed): float(value) for key, values in state.get("cells", {}).items()
            for seed, value in enumerate(values)}


def cell_row(table: FunctionTable, cell: tuple[str, str, int], evaluations) -> dict:
    label, function, dim = cell
    return {"algorithm": label, "function": function, "dim": dim, "budget": table.budget_per_dim * dim,
            "evaluations": np.asarray(evaluations, dtype=float)}


def function_table_markdown(table: FunctionTable, rows: list[dict]) -> str:
    lines = [
        f"Evaluations until the best sample of an iteration has f < {table.target:g}; median [min-max] over the "
        f"successful runs of {table.seeds} seeds, and successes/seeds. Budget {table.budget_per_dim} x d evaluations. "
        "Starts: " + ", ".join(f"{name} x0 = {TASKS[name].default_start[0]:g}, sigma0 = {TASKS[name].default_start[1]:g}"
                               for name in table.functions) + ".",
        "",
    ]
    labels = list(table.algorithms)
    lines.append("| function | d | " + " | ".join(labels) + " |")
    lines.append("|---|---|" + "---|" * len(labels))
    cells = {(r["function"], r["dim"], r["algorithm"]): r["evaluations"] for r in rows}
    for function in table.functions:
        for dim in table.dims:
            entries = []
            for label in labels:
                evals = cells.get((function, dim, label))
                if evals is None:
                    entries.append("")
                    continue
                ok = evals[np.isfinite(evals)]
                if ok.size:
                    entries.append(f"{np.median(ok):.0f} [{ok.min():.0f}-{ok.max():.0f}] ({ok.size}/{evals.size})")
                else:
                    entries.append(f"- (0/{evals.size})")
            lines.append(f"| {function} | {dim} | " + " | ".join(entries) + " |")
    return "\n".join(lines) + "\n"
