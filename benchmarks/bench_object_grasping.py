"""Simulated steps per second of the object-grasping task against raw MuJoCo on the same model.

Raw: ``mujoco.mj_step(model, data, 500)`` in C, one 2 s episode after another from the start
state with constant controls. Against it, in the same process and on one thread:
``ObjectGrasping.simulate`` of a batch of episodes of the deterministic Jordan controller (numpy,
in the loop at 50 Hz, its output fed back; every episode runs its full 500 steps), as
``evaluate`` runs it, from a small random parameter vector and from a scripted grasp-and-lift
(a policy that closes the gripper on the object, so contacts are in the loop).

Because contacts (pads on the object, a random arm on the table) cost physics time that a
contact-free constant-control episode does not, each policy is also compared with a raw replay of
its own episodes: ``mj_step(model, data, 5)`` per recorded control, one episode after another.

The remaining cost is split into time in ``mujoco.rollout`` (physics in C, 5 steps per call and
row) and the rest (observations, controller, reflex, rewards), measured by wrapping the rollout.

    python benchmarks/bench_object_grasping.py [--episodes 50] [--repeats 3]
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

    from policysearch.tasks.object_grasping import N_CONTROL, Q_GRASP, Q_START, SPAN, SUBSTEPS, ObjectGrasping

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    n, steps = args.episodes, N_CONTROL * SUBSTEPS
    print(f"machine: {cpu_model()}, {os.cpu_count()} cores; Python {sys.version.split()[0]}, numpy {np.__version__}, "
          f"mujoco {mujoco.__version__}")

    task = ObjectGrasping()
    start = task.initial_states(1)[0][0]
    ctrl = task.controls(np.zeros((1, 7)), np.zeros(1, dtype=bool))[0]

    def raw_rate() -> float:  # best of repeats; measured before and after the task (this VM's speed drifts)
        return max(task.sim.raw_steps_per_second(start, ctrl, steps, n) for _ in range(args.repeats))

    raw = raw_rate()
    print(f"model object_grasping.xml: {steps} steps per episode, batch of {n}")

    thetas = np.random.default_rng(0).normal(0.0, 0.2, (n, task.dim))
    a_grasp = (Q_GRASP - Q_START) / SPAN

    def scripted(obs, t):
        a = np.repeat((min(t / 25, 1.0) * a_grasp)[None], len(obs), axis=0)
        a[obs[:, 7] > 0.5] = 0.0  # closed: back up, lifting the object
        return a

    def greedy():
        policy, _ = task.controller.greedy(thetas)
        return task.simulate(policy, n, record=False)

    in_rollout = [0.0]
    real_rollout = task.sim.rollout

    def timed_rollout(states, controls, sensors=False):
        started = time.perf_counter()
        out = real_rollout(states, controls, sensors=sensors)
        in_rollout[0] += time.perf_counter() - started
        return out

    def raw_replay_rate(policy) -> float:
        """Raw ``mj_step`` steps/s replaying the controls of ``policy``'s episodes (same contacts)."""
        episodes = task.simulate(policy, n)
        states = episodes.info["states"]
        ctrls = np.stack([task.controls(episodes.actions[:, t], task.latched(states[:, t]))
                          for t in range(N_CONTROL)], axis=1)
        model, data = task.sim.model, task.sim.datas[0]
        best = 0.0
        for _ in range(args.repeats):
            started = time.perf_counter()
            for i in range(n):
                mujoco.mj_setState(model, data, states[i, 0], mujoco.mjtState.mjSTATE_FULLPHYSICS)
                for t in range(N_CONTROL):
                    data.ctrl[:] = ctrls[i, t]
                    data.act[0] = states[i, t, task._latch]  # the reflex's latch, as control_step sets it
                    mujoco.mj_step(model, data, SUBSTEPS)
            best = max(best, n * steps / (time.perf_counter() - started))
        return best

    measured = []
    for label, fn, policy in (("Jordan controller, random theta (evaluate)", greedy, task.controller.greedy(thetas)[0]),
                              ("scripted grasp and lift", lambda: task.simulate(scripted, n, record=False), scripted)):
        seconds = best_time(fn, args.repeats)
        task.sim.rollout, in_rollout[0] = timed_rollout, 0.0
        started = time.perf_counter()
        fn()
        share = in_rollout[0] / (time.perf_counter() - started)
        task.sim.rollout = real_rollout
        measured.append((label, n * steps, seconds, share, raw_replay_rate(policy)))
    raw = max(raw, raw_rate())
    print(f"raw mj_step(model, data, {steps}):          {raw / 1e3:7.1f} k steps/s")
    for label, simulated, seconds, share, replay in measured:
        rate = simulated / seconds
        print(f"{label}: {rate / 1e3:7.1f} k steps/s = {rate / raw:4.2f}x raw constant-control, "
              f"{rate / replay:4.2f}x raw replay of the same episodes ({replay / 1e3:.1f} k steps/s); "
              f"{seconds / n * 1e3:5.1f} ms per episode ({share * 100:3.0f}% of the time in mujoco.rollout)")


if __name__ == "__main__":
    main()
