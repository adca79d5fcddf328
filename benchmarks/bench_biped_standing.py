"""Simulated steps per second of the biped-standing task against raw MuJoCo on the same model.

Raw: ``mujoco.mj_step(model, data, 1000)`` in C, one 5 s episode after another with constant
controls (the standing pose). Against it, in the same process and on one thread:
``BipedStanding.run`` of a batch of episodes without pushes (so every episode runs its full
1000 steps), with the numpy Jordan controller (41-20-11, 1291 parameters) in the loop at 100 Hz

* deterministic (``evaluate``'s controller, small random weights that keep standing), and
* as a learner runs it: the controller perturbed by Gaussian action noise (``StochasticPolicy``).

The remaining cost is split into time in ``mujoco.rollout`` (physics in C, 2 steps per call and
row, with the sensors) and the rest (observations, controller, recording), measured by wrapping
the rollout. The per-episode cost of the pushed task (``evaluate`` with the default pushes, whose
falls end episodes early) is printed last.

    python benchmarks/bench_biped_standing.py [--episodes 20] [--repeats 3]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from _common import best_time, cpu_model  # noqa: E402  (run as a script from the repo root)


def main() -> None:
    import mujoco

    from policysearch.policies.explorers import GaussianActionNoise
    from policysearch.policies.stochastic import StochasticPolicy
    from policysearch.tasks.biped_standing import N_CONTROL, N_PUSHES, SUBSTEPS, BipedStanding

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    n, steps = args.episodes, N_CONTROL * SUBSTEPS
    print(f"machine: {cpu_model()}, {os.cpu_count()} cores; Python {sys.version.split()[0]}, numpy {np.__version__}, "
          f"mujoco {mujoco.__version__}")

    task = BipedStanding()
    start = task.initial_states(1)[0][0]

    def raw_rate() -> float:  # best of repeats; measured before and after the task (this VM's speed drifts)
        return max(task.sim.raw_steps_per_second(start, np.zeros(task.sim.model.nu), steps, n)
                   for _ in range(args.repeats))

    raw = raw_rate()
    print(f"model biped_standing.xml: {steps} steps per episode, batch of {n}")

    theta = np.random.default_rng(0).normal(0.0, 0.005, task.dim)  # small weights: stands for the whole episode
    quiet = np.zeros((n, N_PUSHES, 2))
    greedy, _ = task.controller.greedy(np.repeat(theta[None], n, axis=0))

    def explorative():
        policy = StochasticPolicy(task.controller, theta, GaussianActionNoise(11, 0.005), n, np.random.default_rng(1))
        return task.run(policy, n, None, pushes=quiet)

    in_rollout = [0.0]
    real_rollout = task.sim.rollout

    def timed_rollout(states, controls, sensors=False):
        started = time.perf_counter()
        out = real_rollout(states, controls, sensors=sensors)
        in_rollout[0] += time.perf_counter() - started
        return out

    measured = []
    for label, fn in (("deterministic Jordan controller", lambda: task.run(greedy, n, None, pushes=quiet)),
                      ("Jordan controller + Gaussian noise (learner)", explorative)):
        episodes = fn()
        simulated = int(episodes.lengths.sum()) * SUBSTEPS
        seconds = best_time(fn, args.repeats)
        task.sim.rollout, in_rollout[0] = timed_rollout, 0.0
        started = time.perf_counter()
        fn()
        share = in_rollout[0] / (time.perf_counter() - started)
        task.sim.rollout = real_rollout
        measured.append((label, simulated, seconds, share))
    raw = max(raw, raw_rate())
    print(f"raw mj_step(model, data, {steps}):          {raw / 1e3:7.1f} k steps/s")
    for label, simulated, seconds, share in measured:
        print(f"run, {label}: {simulated / seconds / 1e3:7.1f} k steps/s = {simulated / seconds / raw:4.2f}x raw "
              f"({simulated // (n * SUBSTEPS)} of {N_CONTROL} control steps per episode on average; "
              f"{share * 100:3.0f}% of the time in mujoco.rollout); {seconds / n * 1e3:5.1f} ms per episode")
    thetas = np.zeros((n, task.dim))
    seconds = best_time(lambda: task.evaluate(thetas, np.random.default_rng(2)), args.repeats)
    print(f"evaluate(theta = 0) with the default pushes (falls end episodes early): {seconds / n * 1e3:5.1f} ms per episode")


if __name__ == "__main__":
    main()
