"""Cost of `policysearch reproduce ball-bouncing`, sweep by sweep, against its physics floor.

For every setting of the preset: one iteration (ask, simulate, tell) on one thread, timed, with the
physics steps it simulated; the setting's cost is that times its iterations and repetitions.
The floor is the same number of steps at raw ``mj_step(model, data, nstep)`` speed (measured in
the same process), so ``cost / floor`` is what the tasks, learners and DMP integration add.
Settings are grouped by the first figure that draws them (a sweep); the total on W workers is
the sum / W (what a perfectly balanced ``--backend processes --workers W`` would take, without
the report).

    python benchmarks/bench_ball_bouncing_preset.py [--workers 2]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from _common import cpu_model  # noqa: E402  (run as a script from the repo root)


def one_iteration(setting) -> tuple[float, int]:
    """(seconds, physics steps) of the setting's first iteration."""
    from policysearch.experiments.jobs import advance, new_job, task_for

    task = task_for(setting)
    job = new_job((setting,), 0, 0)
    counted = {"steps": 0}
    sim = task.physics.sim
    rollout = sim.rollout

    def counting(initial_states, controls):  # every step goes through Simulation.rollout
        counted["steps"] += controls.shape[0] * controls.shape[1]
        return rollout(initial_states, controls)

    sim.rollout = counting
    try:
        start = time.perf_counter()
        advance([job], (setting,), 1)
        return time.perf_counter() - start, counted["steps"]
    finally:
        sim.rollout = rollout


def main() -> None:
    import mujoco

    from policysearch.experiments import load_preset
    from policysearch.tasks.ball_bouncing import Q0, BallBouncing

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    print(f"machine: {cpu_model()}, {os.cpu_count()} cores; Python {sys.version.split()[0]}, numpy {np.__version__}, "
          f"mujoco {mujoco.__version__}")
    task = BallBouncing()
    raw = max(task.physics.sim.raw_steps_per_second(task.physics.initial_state(), Q0, 5000, 16) for _ in range(3))
    print(f"raw mj_step: {raw / 1e3:.1f} k steps/s (one thread)\n")

    config = load_preset("ball-bouncing")
    sweep_of = {}
    for figure in config.figures:
        for key in figure.settings:
            sweep_of.setdefault(key, figure.name)
    sweeps: dict[str, list[float]] = {}
    print(f"{'setting':<22} {'s/iteration':>11} {'steps/iteration':>15} {'x floor':>8} {'setting s':>10}")
    for s in config.settings:
        seconds, steps = one_iteration(s)
        total = seconds * s.iterations * s.repetitions
        floor = steps / raw * s.iterations * s.repetitions
        print(f"{s.key:<22} {seconds:11.2f} {steps:15,d} {seconds / (steps / raw):8.2f} {total:10.0f}")
        cost = sweeps.setdefault(sweep_of.get(s.key, "other"), [0.0, 0.0])
        cost[0] += total
        cost[1] += floor
    print(f"\n{'sweep':<26} {'cost s (1 core)':>15} {'floor s':>8} {'ratio':>6}")
    for name, (cost, floor) in sweeps.items():
        print(f"{name:<26} {cost:15.0f} {floor:8.0f} {cost / floor:6.2f}")
    cost, floor = (sum(v[i] for v in sweeps.values()) for i in (0, 1))
    print(f"{'all':<26} {cost:15.0f} {floor:8.0f} {cost / floor:6.2f}")
    print(f"\non {args.workers} workers: about {cost / args.workers / 60:.1f} min (floor {floor / args.workers / 60:.1f} min)")


if __name__ == "__main__":
    main()
