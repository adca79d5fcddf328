"""Episodes per second of the batched cart-pole against stepping its gymnasium env one episode at a time.

Run from the repository root::

    python benchmarks/bench_cartpole.py           # full run (about 80 s on 2 cores; the env loops dominate)
    python benchmarks/bench_cartpole.py --quick   # the env loops on 200 episodes, scaled

All methods run the same controller, the LQR weights of ``lqr_weights()`` (``a = w^T o``), which
balances every episode for the full 200 steps, so every method integrates 200 RK4 steps per
episode. Before timing, the env loop's returns are checked to equal the batched simulator's for
the same initial states (they agree bit for bit).

``CartPoleBalance().evaluate``
    The batched ``EpisodicTask``: one numpy batch of N episodes, Python loop over time only.
``CartPoleBalance().run``
    The batched simulator, also recording observations, actions, rewards and states.
``gymnasium.make`` loop
    ``gymnasium.make("policysearch/CartPoleBalance-v0")`` (with gymnasium's default wrappers),
    ``reset(seed=...)`` and ``step`` until the episode ends, one episode after the other.
``CartPoleBalanceEnv`` loop
    The same without wrappers.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

import gymnasium
import numpy as np

from policysearch.policies.controllers import LinearController
from policysearch.tasks.cartpole import CartPoleBalance, lqr_weights
from policysearch.tasks.cartpole_env import ENV_ID, CartPoleBalanceEnv
from _common import best_time, cpu_model  # noqa: E402  (run as a script from the repo root)


def env_loop(env, w: np.ndarray, seeds) -> tuple[np.ndarray, np.ndarray]:
    """Returns and initial states of one episode per seed, stepped one at a time."""
    ctrl = LinearController()
    returns, initial = np.empty(len(seeds)), np.empty((len(seeds), 4))
    for i, seed in enumerate(seeds):
        obs, info = env.reset(seed=int(seed))
        initial[i] = info["state"]
        total, done = 0.0, False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(ctrl(w, obs[None])[0])
            total += reward
            done = terminated or truncated
        returns[i] = total
    return returns, initial


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="env loops on 200 episodes, scaled to 1,000")
    args = parser.parse_args(argv)
    n = 1000
    n_loop = 200 if args.quick else n
    repeats = 3 if args.quick else 10

    task = CartPoleBalance()
    w = lqr_weights()
    thetas = np.tile(w, (n, 1))
    seeds = np.random.default_rng(0).integers(0, 2**31, size=n_loop)

    # correctness first: the env loop and the batched simulator give the same returns
    made = gymnasium.make(ENV_ID)
    ref, initial = env_loop(made, w, seeds[:50])
    ctrl = LinearController()
    batch = task.run(lambda obs, t: ctrl(w, obs), 50, None, initial=initial)
    assert np.array_equal(ref, batch.returns), "env loop and batched simulator disagree"
    assert np.all(batch.lengths == 200)
    print(f"check: env loop returns == batched simulator returns on 50 episodes (all 200 steps long; "
          f"median return {np.median(ref):.0f})")

    rng = np.random.default_rng(1)
    task.evaluate(thetas[:10], rng)  # warm-up
    t_eval = {m: best_time(lambda m=m: task.evaluate(thetas[:m], rng), repeats * (5 if m <= 50 else 1))
              for m in (50, n)}
    t_eval_big = best_time(lambda: task.evaluate(np.tile(w, (10 * n, 1)), rng), max(1, repeats // 3))
    t_run = best_time(lambda: task.run(lambda obs, t: ctrl(w, obs), n, rng), max(1, repeats // 2))
    t0 = time.perf_counter()
    env_loop(made, w, seeds)
    t_made = (time.perf_counter() - t0) * n / n_loop
    t0 = time.perf_counter()
    env_loop(CartPoleBalanceEnv(), w, seeds)
    t_raw = (time.perf_counter() - t0) * n / n_loop

    affinity = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    print()
    print(f"Machine: {cpu_model()}, {os.cpu_count()} logical cores ({affinity} usable); Python "
          f"{platform.python_version()}, numpy {np.__version__}, gymnasium {gymnasium.__version__}, "
          f"{platform.system()} {platform.machine()}")
    print(f"Mode: {'quick' if args.quick else 'full'}. Batched: best of {repeats} calls ({repeats * 5} at N=50, "
          f"{max(1, repeats // 3)} at N=10,000). Env loops: one pass over {n_loop:,} episodes"
          + (", scaled linearly to 1,000." if n_loop != n else "."))
    print()
    print("| method | episodes | total time | episodes / s | vs `gymnasium.make` loop |")
    print("|---|---:|---:|---:|---:|")
    rows = [
        ("`gymnasium.make` env, one episode at a time", n, t_made, n_loop != n),
        ("`CartPoleBalanceEnv` (no wrappers), one episode at a time", n, t_raw, n_loop != n),
        ("`CartPoleBalance().run` (batched, records everything)", n, t_run, False),
        ("`CartPoleBalance().evaluate` (batched)", 50, t_eval[50], False),
        ("`CartPoleBalance().evaluate` (batched)", n, t_eval[n], False),
        ("`CartPoleBalance().evaluate` (batched)", 10 * n, t_eval_big, False),
    ]
    per_episode_made = t_made / n
    for name, m, total, scaled in rows:
        count = f"{m:,}" + (" (scaled)" if scaled else "")
        print(f"| {name} | {count} | {total:.3f} s | {m / total:,.0f} | {per_episode_made * m / total:,.1f}x |")
    speedup = t_made / t_eval[n]
    print()
    print(f"Batched evaluate vs gymnasium.make loop at 1,000 episodes: {speedup:,.0f}x "
          f"(target >= 50x: {'met' if speedup >= 50 else 'NOT met'}); vs the unwrapped env: {t_raw / t_eval[n]:,.0f}x.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
