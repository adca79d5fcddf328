"""Evaluations to reach a target on the standard test functions: median and range over seeds."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from policysearch.errors import NonFiniteError
from policysearch.experiments.registry import FUNCTION_NAMES, TASKS, make_optimizer
from policysearch.experiments.seeding import search_rng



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


def run_cell(table: FunctionTable, cell: tuple[str, str, int]) -> np.ndarray:
    """Evaluations to target ``(seeds,)`` of one cell; seed ``i`` searches with repetition ``i``'s generator."""
    label, function, dim = cell
    spec = table.algorithms[label]
    return np.array(
        [
            evaluations_to_target(spec["optimizer"], spec.get("options", {}), function, dim, table.target,
                                  table.budget_per_dim * dim, search_rng(table.seed, i))
            for i in range(table.seeds)
        ]
    )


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
