"""Optimizer overhead per iteration (ask + tell) beside the cost of evaluating the same batch.

Run from the repository root::

    python benchmarks/bench_optimizers.py            # d = 10, 100, 1000
    python benchmarks/bench_optimizers.py --quick    # fewer repeats

Every optimizer draws 50 samples per iteration (its batch-size option set to 50). The
baseline in the same process is the batched ball-throw evaluation of 50 rollouts (d = 10)
and, for every d, a plain ``numpy`` sampling of the batch (``mean + std * z``), the least
any optimizer must do. A second table gives the cost of the stopping rules
(``search.stopping``): each optimizer with its default batch at d = 30, as the function table
runs it, with ``stop_rules=True`` against the same optimizer with the rules off.
"""

from __future__ import annotations

import argparse
import os
import platform

import numpy as np

from policysearch.experiments.registry import OPTIMIZERS, make_optimizer
from policysearch.tasks import BallThrow
from _common import best_time, cpu_model  # noqa: E402  (run as a script from the repo root)

BATCH = 50
# the option that sets each optimizer's samples per iteration to BATCH
BATCH_OPTION = {
    "policy-gradient": {"n_samples": BATCH},
    "pgpe": {"n_pairs": BATCH // 2},
    "xnes": {"population_size": BATCH},
    "snes": {"population_size": BATCH},
    "finite-differences": {"n_samples": BATCH},
    "cmaes": {"population_size": BATCH},
    "reps": {"n_samples": BATCH},
    "rwr": {"n_samples": BATCH},
    "power": {"n_samples": BATCH},
    "pibb": {"n_samples": BATCH},
}


def time_optimizer(name: str, dim: int, iterations: int, options: dict | None = None) -> float:
    """Seconds per ask + tell on the sphere, best of three runs of ``iterations``; ``options``
    (None: a batch of 50) are the optimizer's."""
    rng = np.random.default_rng(0)
    if options is None:
        options = BATCH_OPTION.get(name, {})
        if name == "finite-differences" and dim + 1 > BATCH:
            options = {"n_samples": dim + 1}  # the regression needs d + 1 rows
    opt = make_optimizer(name, options, dim, 1.0, 1.0)
    thetas = opt.ask(rng)
    returns = -np.sum(thetas**2, axis=1)
    opt.tell(thetas, returns)  # warm-up (lazy decompositions, first-update special cases)

    def loop():
        for _ in range(iterations):
            th = opt.ask(rng)
            opt.tell(th, -np.sum(th**2, axis=1))

    return best_time(loop, 3) / iterations


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    dims = (10, 100) if args.quick else (10, 100, 1000)
    print(f"Machine: {cpu_model()}, {os.cpu_count()} logical cores; Python {platform.python_version()}, numpy {np.__version__}")
    task = BallThrow()
    batch = np.random.default_rng(1).normal(0, 50, (BATCH, task.dim))
    rollout = best_time(lambda: [task.evaluate(batch) for _ in range(200)], 5) / 200
    print(f"Baseline: BallThrow.evaluate of {BATCH} rollouts (d = 10): {rollout * 1e6:.1f} us per batch\n")
    header = "| optimizer | " + " | ".join(f"d = {d}: us / iter (x sampling)" for d in dims) + " | d = 10 vs ball-throw batch |"
    print(header)
    print("|---|" + "---|" * (len(dims) + 1))
    sampling = {}
    for d in dims:
        rng = np.random.default_rng(0)
        mean, std = np.ones(d), np.ones(d)
        sampling[d] = best_time(lambda: [mean + std * rng.standard_normal((BATCH, d)) for _ in range(200)], 5) / 200
    for name in OPTIMIZERS:
        cells = []
        per_iter = {}
        for d in dims:
            iterations = max(3, int(200 / (1 + d / 50)))
            per_iter[d] = time_optimizer(name, d, iterations)
            cells.append(f"{per_iter[d] * 1e6:,.0f} ({per_iter[d] / sampling[d]:,.0f}x)")
        print(f"| {name} | " + " | ".join(cells) + f" | {per_iter[10] / rollout:.2f}x |")
    print("\n(x sampling) = ask + tell time over the time to draw the batch with numpy alone.")
    print("finite-differences uses d + 1 samples where d + 1 > 50 (its regression needs them).")

    print("\nStopping rules, d = 30, default batch, on the sphere from x = 1 (every rule is tested, none fires):\n")
    print("| optimizer | rules off: us / iter | stop_rules=True: us / iter | ratio |")
    print("|---|---|---|---|")
    iterations = 100 if args.quick else 400
    costs = {}
    for name in OPTIMIZERS:
        if name == "cmaes":
            continue  # its rules are on by default (bench_cmaes.py times it against pycma's)
        off = time_optimizer(name, 30, iterations, {})
        on = time_optimizer(name, 30, iterations, {"stop_rules": True})
        costs[name] = (on - off, on / off)
        print(f"| {name} | {off * 1e6:,.0f} | {on * 1e6:,.0f} | {on / off:.2f}x |")
    extra = float(np.median([c for c, _ in costs.values()]))
    ratios = [r for _, r in costs.values()]
    print(f"\nresult: stopping rules on: {min(ratios):.2f}-{max(ratios):.2f}x the time per iteration with them off "
          f"(median +{extra * 1e6:.0f} us) at d = 30, over {len(costs)} optimizers")


if __name__ == "__main__":
    main()
