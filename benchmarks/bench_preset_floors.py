"""The work of a preset and its compute floor: what its settings simulate, what that costs raw, and
what the learning loop costs on top, setting by setting.

For every setting of the preset (the function table's cells are left to
``bench_optimizers_preset.py``):

* **work**: its rollout budget (``episodes``, else ``iterations`` x the rollouts per iteration) x
  repetitions, and the simulated steps, counted over the first iterations (episodes that end early
  simulate fewer);
* **loop**: its first ``--iterations`` iterations through ``jobs.advance`` (ask, simulate, tell, the
  rows the journal writes) on one thread, per rollout, times the budget;
* **floor**: the same rollouts evaluated by the task in batches of ``--batch`` rows (the parameter
  vectors the setting asked for, repeated), i.e. the simulator alone at full vectorisation; for a
  step-based learner (its exploration lives inside the episodes) the episodes of its first
  iterations replayed by ``task.run`` with the learner's policy at ``--batch`` episodes a call;
* **optimizer**: the loop's time outside the task's calls (ask, tell, seeds, bookkeeping).

``loop / floor`` is what the optimizers and the runner add to the physics. The totals are per core
and, on W workers, the loop total / W (perfect balance, no report). Run from the repository root::

    python benchmarks/bench_preset_floors.py                      # hw5 and pole-balancing
    python benchmarks/bench_preset_floors.py --preset hw5 --iterations 20
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from _common import cpu_model  # noqa: E402  (run as a script from the repo root)


class _Timed:
    """Wraps a task: the seconds and calls spent in its ``evaluate_seeded``/``evaluate``/``run``."""

    def __init__(self, task) -> None:
        self.task, self.seconds, self.rollouts, self.steps = task, 0.0, 0, 0
        self.asked: list[np.ndarray] = []
        self.policies: list = []

    def __getattr__(self, name):
        return getattr(self.task, name)

    def _timed(self, fn, *args):
        start = time.perf_counter()
        out = fn(*args)
        self.seconds += time.perf_counter() - start
        return out

    def timed_evaluate(self, thetas, seeds):
        """``evaluate_seeded(task, ...)``, timed. (Not named ``evaluate_seeded``: the runner draws no
        seeds for a deterministic task without one, and must see the task as it is.)"""
        from policysearch.tasks.base import evaluate_seeded

        self.asked.append(np.array(thetas))
        self.rollouts += thetas.shape[0]
        return self._timed(evaluate_seeded, self.task, thetas, seeds)

    def run(self, policy, n_episodes, rng, initial=None):
        return self.run_many([(policy, n_episodes, rng)])[0]

    def run_many(self, requests):
        requests = list(requests)
        self.policies += [(policy, n) for policy, n, _ in requests]
        if callable(getattr(self.task, "run_many", None)):
            episodes = self._timed(self.task.run_many, requests)
        else:
            episodes = [self._timed(self.task.run, p, n, rng) for p, n, rng in requests]
        self.rollouts += sum(n for _, n, _ in requests)
        self.steps += sum(int(e.alive.sum()) for e in episodes)
        return episodes


def measure(settings, n_iterations: int, batch: int, repeats: int = 3, repetitions: int | None = None) -> dict:
    """Loop, task and floor seconds per rollout of the first ``n_iterations`` iterations of every
    repetition of ``settings``, advanced in lock-step as the local runner does (one evaluation
    call per task and iteration for all of them), and their rollout budget."""
    from policysearch.experiments import jobs
    from policysearch.experiments.registry import family
    from policysearch.tasks.base import evaluate_seeded

    settings = tuple(settings)
    timed = {}
    for s in settings:
        key = jobs.task_key(s)
        if key not in timed:
            timed[key] = (jobs.task_for(s), _Timed(jobs.task_for(s)))
    for task, _ in timed.values():  # compile and warm (the cart-pole kernel) before any timing
        if callable(getattr(task, "evaluate", None)):
            evaluate_seeded(task, np.zeros((2, task.dim)), np.arange(2, dtype=np.uint64))
    work = [jobs.new_job(settings, i, r) for i, s in enumerate(settings)
            for r in range(min(s.repetitions, repetitions or s.repetitions))]
    start = time.perf_counter()  # advance with the timed wrappers as the tasks
    jobs.advance(work, settings, n_iterations, lambda t, th, sd: t.timed_evaluate(th, sd), "stop",
                 {i: timed[jobs.task_key(s)][1] for i, s in enumerate(settings)})
    loop = time.perf_counter() - start
    rollouts = sum(w.rollouts for _, w in timed.values())
    floor = 0.0  # seconds of the rollouts done, re-simulated at full vectorisation
    for task, wrapper in timed.values():
        if wrapper.asked:
            thetas = np.concatenate(wrapper.asked)
            rows = np.resize(thetas, (batch, thetas.shape[1]))
            seeds = np.arange(batch, dtype=np.uint64)
            evaluate_seeded(task, rows, seeds)  # warm (a compiled kernel, caches)
            per = min(_seconds(lambda: evaluate_seeded(task, rows, seeds)) for _ in range(repeats)) / batch
            floor += per * thetas.shape[0]
        if wrapper.policies:
            floor += _replay_floor(task, wrapper.policies, batch, repeats) * sum(n for _, n in wrapper.policies)
    budget = 0.0
    for i, s in enumerate(settings):
        done = [j for j in work if j.setting_index == i]
        per_iteration = sum(j.episodes for j in done) / max(sum(j.iteration for j in done), 1)
        budget += (s.episodes if s.episodes is not None else s.iterations * per_iteration) * s.repetitions
    return {"loop": loop / rollouts, "task": sum(w.seconds for _, w in timed.values()) / rollouts,
            "floor": floor / rollouts, "rollouts": budget, "per_iteration": rollouts / max(sum(j.iteration for j in work), 1),
            "step_based": any(family(s.optimizer) == "step-based" for s in settings)}


def _replay_floor(task, policies, batch: int, repeats: int) -> float:
    """Seconds per episode of ``task.run`` with the last recorded policy at ``batch`` episodes a call."""
    policy, n = policies[-1]
    rng = np.random.default_rng(0)
    try:
        task.run(policy, batch, rng)
    except ValueError:  # a policy drawn for its n episodes (SDE's exploration matrices): replayed at that size
        batch = n
        task.run(policy, batch, rng)
    return min(_seconds(lambda: task.run(policy, batch, rng)) for _ in range(repeats)) / batch


def _seconds(fn) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def preset_table(name: str, n_iterations: int, batch: int, workers: int, repetitions: int | None = None) -> list[str]:
    from policysearch.experiments import load_preset

    config = load_preset(name)
    lines = [f"### {name}", "",
             "Per setting (its repetitions in lock-step); the total advances every setting together, as the local runner does.", "",
             "| settings | rollouts | per iteration | loop us/rollout | task us/rollout | floor us/rollout | "
             "loop / floor | optimizer share |", "|---|---|---|---|---|---|---|---|"]

    def row(label, m):
        share = 1 - m["task"] / m["loop"]
        return (f"| {label} | {m['rollouts']:,.0f} | {m['per_iteration']:.0f} | {1e6 * m['loop']:.1f} | "
                f"{1e6 * m['task']:.1f} | {1e6 * m['floor']:.2f} | {m['loop'] / m['floor']:.1f}x | {share:.0%} |")

    for s in config.settings:
        lines.append(row(s.key, measure([s], n_iterations, batch, repetitions=repetitions)))
    total = measure(config.settings, n_iterations, batch, repetitions=repetitions)
    lines.append(row("**all, lock-step**", total))
    loop, floor = total["loop"] * total["rollouts"], total["floor"] * total["rollouts"]
    lines += ["", f"**{name}**: {total['rollouts']:,.0f} rollouts; loop {loop:.1f} core-s, floor {floor:.2f} core-s: "
              f"**{loop / floor:.1f}x** the floor; on {workers} workers ~{loop / workers:.1f} s (floor "
              f"{floor / workers:.2f} s), without start-up and report.", "",
              f"result: {name} loop {loop / floor:.1f}x its physics floor ({loop:.1f} vs {floor:.2f} core-s)"]
    return lines


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", action="append", help="preset name, repeatable (default: hw5, pole-balancing)")
    parser.add_argument("--iterations", type=int, default=10, help="iterations timed per setting (default 10)")
    parser.add_argument("--batch", type=int, default=1000, help="rows per call of the floor's evaluations (default 1000)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--repetitions", type=int, default=None,
                        help="time at most this many repetitions per setting (default: all); the budget counts all")
    args = parser.parse_args(argv)
    from policysearch.experiments.backends import pin_blas_threads

    pin_blas_threads()  # one BLAS thread, as the runner's loop (and its workers) run: threads cost more here than they save
    print(f"machine: {cpu_model()}, {os.cpu_count()} cores; Python {sys.version.split()[0]}, numpy {np.__version__}; "
          "one BLAS thread, as the runner's loop\n")
    for name in args.preset or ["hw5", "pole-balancing"]:
        print("\n".join(preset_table(name, args.iterations, args.batch, args.workers, args.repetitions)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
