"""PGPE's two updates (issue 17, item 3): does exploration stay alive, and does a batch pay?

Run from the repository root::

    python benchmarks/bench_pgpe.py             # 10 seeds, 3 with one pair (about 5 minutes on 2 cores)
    python benchmarks/bench_pgpe.py --seeds 3 --seeds-one-pair 1   # a quick look

Rosenbrock d = 10 from x0 = 0, sigma0 = 0.5 (``Rosenbrock.default_start``), 5 pairs (population 10)
per update, and 1 pair on fewer seeds (50,000 updates take ~25 s a run), 100,000 evaluations: f at
the mean after 50,000 and 100,000 evaluations and sigma at both (the geometric mean over
coordinates, and at the end its smallest coordinate over the floor ``std_min`` = 1e-8 sigma0),
for PGPE's default update (``update="pybrain"``) and ``update="normalized"``.
Sphere d = 10 from x0 = 1, sigma0 = 1: evaluations until an update's best sample has f < 1e-10
(docs/optimizers.md's function-table target; the whole batch counts), budget 40,000, with 1 and
5 pairs per update in both updates. Seeds: ``np.random.default_rng(seed)``, seed = 0, 1, ...
Cells: median [min-max] over the seeds (and successes / seeds for the sphere).
"""

from __future__ import annotations

import argparse
import platform
import sys
import time

import numpy as np

from _common import cpu_model  # noqa: E402  (run as a script from the repo root)
from policysearch.search.pgpe import PGPE  # noqa: E402
from policysearch.tasks.functions import Rosenbrock, Sphere  # noqa: E402

UPDATES = ("pybrain", "normalized")
ROSENBROCK_BUDGET = 100_000
SPHERE_BUDGET = 40_000
TARGET = 1e-10


def rosenbrock_run(update: str, seed: int, n_pairs: int = 5) -> dict:
    """f(mean) and sigma after half and all of the budget (one seed)."""
    task = Rosenbrock(10)
    x0, sigma0 = task.default_start
    rng = np.random.default_rng(seed)
    opt = PGPE(np.full(10, x0), sigma0, update=update, n_pairs=n_pairs)
    out, evals = {}, 0
    while evals < ROSENBROCK_BUDGET:
        thetas = opt.ask(rng)
        opt.tell(thetas, task.evaluate(thetas))
        evals += len(thetas)
        if evals in (ROSENBROCK_BUDGET // 2, ROSENBROCK_BUDGET):
            std = opt.std
            out[evals] = (float(task.cost(opt.mean[None])[0]), float(np.exp(np.mean(np.log(std)))),
                          float(np.min(std / opt.std_min)))
    return out


def sphere_run(update: str, seed: int, n_pairs: int) -> int | None:
    """Evaluations until an update's best sample has f < TARGET, None within the budget."""
    task = Sphere(10)
    rng = np.random.default_rng(seed)
    opt = PGPE(np.ones(10), 1.0, update=update, n_pairs=n_pairs)
    evals = 0
    while evals < SPHERE_BUDGET:
        thetas = opt.ask(rng)
        returns = task.evaluate(thetas)
        evals += len(thetas)
        if -returns.max() < TARGET:
            return evals
        opt.tell(thetas, returns)
    return None


def cell(values, fmt: str = "{:.3g}") -> str:
    values = np.asarray(values, dtype=float)
    return f"{fmt.format(np.median(values))} [{fmt.format(values.min())}-{fmt.format(values.max())}]"


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--seeds-one-pair", type=int, default=3, help="seeds of the 1-pair Rosenbrock rows")
    args = parser.parse_args(argv)
    seeds = range(args.seeds)
    start = time.perf_counter()
    print(f"machine: {cpu_model()}, Python {platform.python_version()}, numpy {np.__version__}; {args.seeds} seeds\n")

    print(f"Rosenbrock d = 10, {ROSENBROCK_BUDGET:,} evaluations\n")
    print("| update | pairs (seeds) | f(mean) at 50k | f(mean) at 100k | sigma at 50k | sigma at 100k "
          "| min sigma / floor at 100k |")
    print("|---|---|---|---|---|---|---|")
    rows = [(update, n_pairs, n_seeds) for n_pairs, n_seeds in ((5, args.seeds), (1, args.seeds_one_pair))
            for update in UPDATES]
    for update, n_pairs, n_seeds in rows:
        runs = [rosenbrock_run(update, s, n_pairs) for s in range(n_seeds)]
        half, full = ROSENBROCK_BUDGET // 2, ROSENBROCK_BUDGET
        print(f"| {update} | {n_pairs} ({n_seeds}) | {cell([r[half][0] for r in runs])} "
              f"| {cell([r[full][0] for r in runs])} "
              f"| {cell([r[half][1] for r in runs], '{:.2g}')} | {cell([r[full][1] for r in runs], '{:.2g}')} "
              f"| {cell([r[full][2] for r in runs], '{:.3g}')} |", flush=True)

    print(f"\nSphere d = 10, evaluations to f < {TARGET:g} (best sample of an update), budget {SPHERE_BUDGET:,}\n")
    print("| update | 1 pair per update | 5 pairs per update | 5 pairs / 1 pair (medians) |")
    print("|---|---|---|---|")
    ratios = {}
    for update in UPDATES:
        counts = {k: [sphere_run(update, s, k) for s in seeds] for k in (1, 5)}
        cells, medians = [], []
        for k in (1, 5):
            reached = [c for c in counts[k] if c is not None]
            cells.append((cell(reached, "{:.0f}") if reached else "-") + f" ({len(reached)}/{len(counts[k])})")
            medians.append(np.median([np.inf if c is None else c for c in counts[k]]))
        print(f"| {update} | {cells[0]} | {cells[1]} | {medians[1] / medians[0]:.2f} |", flush=True)
        ratios[update] = medians[1] / medians[0]
    print("\nresult: sphere d = 10, evaluations to target of 5 pairs / 1 pair per update (medians; bar <= 1): "
          + ", ".join(f"{update} {ratio:.2f}" for update, ratio in ratios.items()))
    print(f"\n{time.perf_counter() - start:.0f} s", file=sys.stderr)


if __name__ == "__main__":
    main()
