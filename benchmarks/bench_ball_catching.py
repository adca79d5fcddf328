"""Simulated steps per second of the ball-catching task against raw MuJoCo on the same model.

Raw: ``mujoco.mj_step(model, data, 1000)`` in C, one 2 s episode after another with constant
controls. Against it, in the same process and on one thread: ``BallCatching.run`` of a batch of
episodes of a policy that catches (so every episode runs its full 1000 steps), with the numpy
controller in the loop at 50 Hz

* deterministic (the linear controller alone), and
* as a learner runs it: the controller perturbed by SDE (``StochasticPolicy``, one exploration
  matrix per episode).

The remaining cost is split into time in ``mujoco.rollout`` (physics in C, 10 steps per call and
row) and the rest (observations, controller, recording), measured by wrapping the rollout.

    python benchmarks/bench_ball_catching.py [--episodes 50] [--repeats 3]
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

    from policysearch.policies.explorers import StateDependentExploration
    from policysearch.policies.stochastic import StochasticPolicy
    from policysearch.tasks.ball_catching import N_CONTROL, SUBSTEPS, BallCatching

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    n, steps = args.episodes, N_CONTROL * SUBSTEPS
    print(f"machine: {cpu_model()}, {os.cpu_count()} cores; Python {sys.version.split()[0]}, numpy {np.__version__}, "
          f"mujoco {mujoco.__version__}")

    task = BallCatching()
    start = task.initial_states(np.zeros((1, 2)))[0]
    def raw_rate() -> float:  # best of repeats; measured before and after the task (this VM's speed drifts)
        return max(task.sim.raw_steps_per_second(start, np.zeros(4), steps, n) for _ in range(args.repeats))

    raw = raw_rate()
    print(f"model ball_catching.xml: {steps} steps per episode, batch of {n}")

    weights = np.zeros((4, 15))
    weights[3, 10], weights[3, 14] = -2.0, 2.0  # closes as the ball arrives: full-length episodes
    theta = weights.ravel()
    offsets = task.release_offsets(np.random.default_rng(0), n)
    greedy = lambda obs, t: task.controller(theta, obs)  # noqa: E731
    explorer = StateDependentExploration(15, 4, 0.05)

    def explorative():
        policy = StochasticPolicy(task.controller, theta, explorer, n, np.random.default_rng(1))
        return task.run(policy, n, None, offsets=offsets)

    in_rollout = [0.0]
    real_rollout = task.sim.rollout

    def timed_rollout(states, controls):
        started = time.perf_counter()
        out = real_rollout(states, controls)
        in_rollout[0] += time.perf_counter() - started
        return out

    measured = []
    for label, fn in (("deterministic linear controller", lambda: task.run(greedy, n, None, offsets=offsets)),
                      ("linear controller + SDE (learner)", explorative)):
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
              f"{share * 100:3.0f}% of the time in mujoco.rollout)")


if __name__ == "__main__":
    main()
