"""Simulated steps per second of the MuJoCo ball-bouncing tasks against raw MuJoCo on the same model.

Raw: ``mujoco.mj_step(model, data, nstep)`` in C, one episode after another, the arm's servos
holding a constant target. Against it, in the same process:

* ``ball-bouncing`` ``evaluate`` of a batch of 64 episodes (5000 steps each: the rhythmic DMP is
  integrated in numpy, then the episodes run through ``mujoco.rollout``), on 1 and 2 threads;
* a closed-loop numpy PD controller over the whole batch every step (``Simulation.lockstep``),
  the form a feedback controller needs;
* ``ball-bouncing-hits`` ``run`` of 64 episodes of the designed hit, simulating each hit's whole
  1 s window (the baseline) and in two stages (the first 0.5 s, then the rest only where no apex
  came yet: the default).

    python benchmarks/bench_mujoco.py [--episodes 64] [--repeats 3]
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

    from policysearch.tasks.ball_bouncing import Q0, BallBouncing
    from policysearch.tasks.ball_bouncing_steps import BallBouncingHits

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=64)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    n = args.episodes
    print(f"machine: {cpu_model()}, {os.cpu_count()} cores; Python {sys.version.split()[0]}, numpy {np.__version__}, "
          f"mujoco {mujoco.__version__}")

    task = BallBouncing()
    sim, steps = task.physics.sim, task.steps_per_episode
    start = task.physics.initial_state()
    print(f"model {task.model_path.name}: {steps} steps per episode, batch of {n}")
    raw = max(sim.raw_steps_per_second(start, Q0, steps, n) for _ in range(args.repeats))
    print(f"raw mj_step(model, data, {steps}):        {raw / 1e3:7.1f} k steps/s")

    thetas = 0.01 * np.random.default_rng(0).standard_normal((n, task.dim))
    for threads in (1, 2):
        threaded = BallBouncing(threads=threads)
        seconds = best_time(lambda: threaded.evaluate(thetas), args.repeats)
        print(f"ball-bouncing evaluate, {threads} thread(s):     {n * steps / seconds / 1e3:7.1f} k steps/s = "
              f"{n * steps / seconds / raw:4.2f}x raw (one thread)")

    kp, kv = task.physics.kp, task.physics.kv
    qpos, qvel = task.physics.joint_qpos, task.physics.joint_qvel
    target = Q0 + 0.02 * np.sin(np.linspace(0, 2 * np.pi, 7))

    def pd(states, k):  # servo targets of a PD law on joint error: one numpy call per step for the batch
        return target + (kv / kp) * (0.0 - states[:, qvel]) + 0.0 * (states[:, qpos] - target)

    loop_steps = 1000
    seconds = best_time(lambda: sim.lockstep(np.tile(start, (n, 1)), pd, loop_steps), args.repeats)
    print(f"closed-loop numpy PD per step (lockstep):   {n * loop_steps / seconds / 1e3:7.1f} k steps/s = "
          f"{n * loop_steps / seconds / raw:4.2f}x raw")

    hits = BallBouncingHits()
    designed = lambda obs, t: np.zeros((obs.shape[0], hits.action_dim))  # noqa: E731
    for label, probe in (("one stage, whole 1 s window", hits.window_steps), ("two stages (default)", hits.probe_steps)):
        hits.probe_steps = probe  # the baseline: every hit simulates its whole window
        started = time.perf_counter()
        episodes = hits.run(designed, n, np.random.default_rng(0))
        seconds = time.perf_counter() - started
        n_hits = int(episodes.alive.sum())
        print(f"ball-bouncing-hits run, {label}: {n_hits} hits in {seconds:.2f} s = {n_hits / seconds:6.0f} hits/s, "
              f"{n_hits * probe / seconds / raw:4.2f}x raw steps/s")


if __name__ == "__main__":
    main()
