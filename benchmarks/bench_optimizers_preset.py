"""Cost of `policysearch reproduce optimizers`, setting by setting and cell by cell, against its compute floor.

The preset's work: 20 ball-throw settings x 10 repetitions x 5,000 rollouts, and a function table of
7 algorithms x 4 functions x d in {2, 10, 30} (Rosenbrock from d = 2) x 10 seeds, each run until its
best sample has f < 1e-10 or 2000 d evaluations are used. Here every setting's repetitions (every
cell's seeds) run together to the end, as the runner advances them (``jobs.advance``: ask, seeds,
one evaluation per iteration for all of them, tell, the metric rows; stacked where the optimizer
offers it), timed in CPU seconds of this process (``process_time``: on a shared machine, wall time
counts the other processes too; best of ``--repeats``).

The floor is the same evaluations without any optimizer: the batches the runner evaluated (an
iteration's samples of every repetition together), replayed through ``evaluate_seeded`` one per
iteration ("floor"), and all of them as one batch ("1 batch", the raw vectorised cost). ``x floor`` =
cost / floor is what the optimizers and the loop add: on these cheap tasks (a ball throw costs
~2 us, a test function less) the optimizers' own arithmetic is most of the work, which no
runner can take away. "loop ms/it" is the runner's loop alone (seeds, evaluation, metric rows)
around optimizers that ask a fixed batch and learn nothing, so ms/job-iteration minus it is the
optimizer's own cost. The total on W workers is the sum / W (perfectly balanced ``--backend
processes --workers W``, without the report; the runner evaluates the settings that share a
task in one batch, a little cheaper than a setting at a time).

    python benchmarks/bench_optimizers_preset.py [--workers 2] [--repeats 1] [--only main|table]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from _common import cpu_model  # noqa: E402  (run as a script from the repo root)


def run_setting(settings, index: int, repeats: int, on_divergence: str = "stop"):
    """(best seconds, rollouts, job-iterations, batches) of every repetition of ``settings[index]``
    run to its end together; ``batches``: the ``(task, thetas, seeds)`` evaluated, one per iteration."""
    from policysearch.experiments.jobs import advance, new_job
    from policysearch.tasks.base import evaluate_seeded

    best, batches = np.inf, []
    for attempt in range(repeats):
        recorded = []

        def evaluate(task, thetas, seeds):
            if attempt == 0:
                recorded.append((task, thetas, seeds))
            return evaluate_seeded(task, thetas, seeds)

        jobs = [new_job(settings, index, r) for r in range(settings[index].repetitions)]
        start = time.process_time()
        advance(jobs, settings, 10**7, evaluate, on_divergence)
        best = min(best, time.process_time() - start)
        batches = batches or recorded
    return best, sum(j.episodes for j in jobs), sum(j.iteration for j in jobs), batches


class _FreeOptimizer:
    """Asks one fixed batch ``(N, d)`` every iteration and learns nothing: the runner's loop with an
    optimizer that costs (almost) nothing."""

    def __init__(self, thetas: np.ndarray) -> None:
        self.thetas, self.std = thetas, np.ones(thetas.shape[1])

    def ask(self, rng) -> np.ndarray:
        return self.thetas.copy()

    def tell(self, thetas, returns) -> None:
        pass


def loop_seconds(settings, index: int, batches, iterations: int, repeats: int) -> float:
    """CPU seconds of the runner's loop (``jobs.advance``: seeds, evaluation, metric rows) around a
    ``_FreeOptimizer`` per repetition, each asking its share of the first batch, for ``iterations``
    job-iterations in all; best of ``repeats``."""
    from policysearch.experiments.jobs import advance, new_job

    if not batches:
        return 0.0
    n_jobs, best = settings[index].repetitions, np.inf
    share = max(batches[0][1].shape[0] // n_jobs, 1)
    for _ in range(repeats):
        jobs = [new_job(settings, index, r) for r in range(n_jobs)]
        for job in jobs:
            job.optimizer = _FreeOptimizer(batches[0][1][:share])
        start = time.process_time()
        advance(jobs, settings, max(iterations // n_jobs, 1), on_divergence="stop")
        best = min(best, time.process_time() - start)
    return best


def floor_seconds(batches, repeats: int) -> tuple[float, float]:
    """(seconds of the batches evaluated one by one, seconds of all of them as one batch), best of ``repeats``."""
    from policysearch.tasks.base import evaluate_seeded

    if not batches:
        return 0.0, 0.0
    task = batches[0][0]
    thetas = np.concatenate([b[1] for b in batches])
    seeds = np.concatenate([b[2] for b in batches])
    one_by_one = one_batch = np.inf
    for _ in range(repeats):
        start = time.process_time()
        for _, t, s in batches:
            evaluate_seeded(task, t, s)
        one_by_one = min(one_by_one, time.process_time() - start)
        start = time.process_time()
        evaluate_seeded(task, thetas, seeds)
        one_batch = min(one_batch, time.process_time() - start)
    return one_by_one, one_batch


def main() -> None:
    from policysearch.experiments import load_preset
    from policysearch.experiments.jobs import run_settings, task_for
    from policysearch.experiments.runner import check_settings

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=1, help="time each job this many times, keep the best")
    parser.add_argument("--only", choices=("main", "table"), default=None)
    args = parser.parse_args()
    from policysearch.experiments.backends import pin_blas_threads

    pin_blas_threads()  # as a processes worker runs: BLAS threads on these small matrices cost 2-20x (xNES d = 30)
    print(f"machine: {cpu_model()}, {os.cpu_count()} cores; Python {sys.version.split()[0]}, numpy {np.__version__}; "
          "one BLAS thread, as the runner's workers\n")
    config = check_settings(load_preset("optimizers"))
    settings = run_settings(config)
    n_main = len(config.settings)
    print("| setting / cell | batch | job-iterations | rollouts | ms/job-iteration | loop ms/it | x floor | x 1 batch | "
          "preset s | share |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    rows, totals, by_optimizer = [], {"main": [0.0] * 4, "table": [0.0] * 4}, {}
    for index, setting in enumerate(settings):
        part = "main" if index < n_main else "table"
        if args.only not in (None, part):
            continue
        task_for(setting)
        seconds, rollouts, iterations, batches = run_setting(settings, index, args.repeats, config.on_divergence)
        floor, one_batch = floor_seconds(batches, max(args.repeats, 3))
        loop = loop_seconds(settings, index, batches, iterations, args.repeats)
        scale = 1  # every repetition (seed) ran
        rows.append((setting.display_label if part == "table" else setting.key, rollouts / max(iterations, 1),
                     iterations, rollouts, seconds, loop, floor, one_batch, seconds * scale))
        for k, value in enumerate((seconds, floor, one_batch, loop)):
            totals[part][k] += value * scale
        mine = by_optimizer.setdefault(setting.optimizer, {"main": 0.0, "table": 0.0, "loop": 0.0})
        mine[part] += seconds * scale
        mine["loop"] += loop * scale
    grand = sum(t[0] for t in totals.values())
    for label, batch, iterations, rollouts, seconds, loop, floor, one_batch, preset in rows:
        per = 1e3 / max(iterations, 1)
        print(f"| {label} | {batch:.0f} | {iterations} | {rollouts} | {seconds * per:.3f} | {loop * per:.3f} | "
              f"{seconds / floor:.1f} | {seconds / one_batch:.0f} | {preset:.1f} | {100 * preset / grand:.1f}% |")
    print()
    for part, (cost, floor, one_batch, loop) in totals.items():
        if cost:
            print(f"{part}: {cost:.0f} core-s; the loop around a free optimizer {loop:.0f} core-s, so the optimizers "
                  f"{cost - loop:.0f} core-s; floor {floor:.1f} core-s ({cost / floor:.1f}x), "
                  f"one batch {one_batch:.2f} core-s ({cost / one_batch:.0f}x)")
    print("\n| optimizer | ball throw s | function table s | share | of it the loop's |")
    print("|---|---|---|---|---|")
    for name, mine in sorted(by_optimizer.items(), key=lambda item: -(item[1]["main"] + item[1]["table"])):
        own = mine["main"] + mine["table"]
        print(f"| {name} | {mine['main']:.0f} | {mine['table']:.0f} | {100 * own / grand:.1f}% | "
              f"{100 * mine['loop'] / max(own, 1e-12):.0f}% |")
    floor_all = sum(t[1] for t in totals.values())
    print(f"whole preset (sampled parts): {grand:.0f} core-s against a {floor_all:.1f} core-s floor "
          f"({grand / max(floor_all, 1e-12):.1f}x); on {args.workers} workers about {grand / args.workers:.0f} s "
          f"(without the report)")


if __name__ == "__main__":
    main()
