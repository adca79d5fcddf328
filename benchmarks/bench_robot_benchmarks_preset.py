"""Cost of `policysearch reproduce robot-benchmarks`, setting by setting, against its physics floor.

For every setting of the preset: its first ``--iterations`` iterations (ask, simulate, tell) on one
thread, timed, with the physics steps they simulated (falls end biped episodes early, so the
steps are counted, not assumed); the setting's cost is that per rollout times its rollout budget
and repetitions. The floor is the same number of steps at raw ``mj_step(model, data, nstep)``
speed from the task's initial state (measured in the same process), so ``cost / floor`` is what
the controller, the tasks' Python and the learners add. The total on W workers is the sum / W
(a perfectly balanced ``--backend processes --workers W``, without the report).

    python benchmarks/bench_robot_benchmarks_preset.py [--workers 2] [--iterations 3]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from _common import cpu_model  # noqa: E402  (run as a script from the repo root)


def first_iterations(setting, n_iterations: int) -> tuple[float, int, int]:
    """(seconds, physics steps, rollouts) of the setting's first ``n_iterations`` iterations."""
    from policysearch.experiments.jobs import advance, new_job, task_for

    task = task_for(setting)
    job = new_job((setting,), 0, 0)
    counted = {"steps": 0}
    sim = task.sim
    rollout = sim.rollout

    def counting(initial_states, controls, sensors=False):  # every physics step goes through Simulation.rollout
        counted["steps"] += controls.shape[0] * controls.shape[1]
        return rollout(initial_states, controls, sensors)

    sim.rollout = counting
    try:
        start = time.perf_counter()
        advance([job], (setting,), n_iterations)
        return time.perf_counter() - start, counted["steps"], int(job.episodes)
    finally:
        sim.rollout = rollout


def raw_rate(task) -> float:
    """Raw ``mj_step`` steps/s of the task's model from its initial state, constant zero controls."""
    start = task.initial_states(1)[0][0]
    return max(task.sim.raw_steps_per_second(start, np.zeros(task.sim.model.nu), 1000, 16) for _ in range(3))


def main() -> None:
    import mujoco

    from policysearch.experiments import load_preset
    from policysearch.experiments.jobs import task_for

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--iterations", type=int, default=3)
    args = parser.parse_args()
    print(f"machine: {cpu_model()}, {os.cpu_count()} cores; Python {sys.version.split()[0]}, numpy {np.__version__}, "
          f"mujoco {mujoco.__version__}\n")
    config = load_preset("robot-benchmarks")
    rates = {}
    total_cost = total_floor = 0.0
    print(f"{'setting':<20} {'raw k steps/s':>13} {'ms/rollout':>10} {'steps/rollout':>13} {'x floor':>8} "
          f"{'rollouts':>9} {'setting s':>10} {'floor s':>8}")
    for s in config.settings:
        if s.task not in rates:
            rates[s.task] = raw_rate(task_for(s))
        seconds, steps, rollouts = first_iterations(s, args.iterations)
        budget = s.episodes * s.repetitions
        cost = seconds / rollouts * budget
        floor = steps / rates[s.task] / rollouts * budget
        total_cost, total_floor = total_cost + cost, total_floor + floor
        print(f"{s.key:<20} {rates[s.task] / 1e3:13.1f} {1e3 * seconds / rollouts:10.2f} {steps / rollouts:13.0f} "
              f"{cost / floor:8.2f} {budget:9,d} {cost:10.0f} {floor:8.0f}")
    print(f"\nwhole preset: {total_cost:.0f} core-s against a {total_floor:.0f} core-s physics floor "
          f"({total_cost / total_floor:.2f}x); on {args.workers} workers about {total_cost / args.workers / 60:.1f} min "
          f"(floor {total_floor / args.workers / 60:.1f} min)")


if __name__ == "__main__":
    main()
