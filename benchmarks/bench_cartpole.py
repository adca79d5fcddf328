"""Episodes per second of the batched cart-pole against stepping its gymnasium env one episode at a
time, and the cost per episode of small batches in the compiled kernel against the numpy batch.

Run from the repository root::

    python benchmarks/bench_cartpole.py           # full run (about 2 minutes on 2 cores; the env loops dominate)
    python benchmarks/bench_cartpole.py --quick   # the env loops on 200 episodes, scaled; fewer repeats

All methods run the same controller, the LQR weights of ``lqr_weights()`` (``a = w^T o``), which
balances every episode for the full 200 steps, so every method integrates 200 RK4 steps per
episode. Before timing, the env loop's returns are checked to equal the batched simulator's for
the same initial states (they agree bit for bit).

``CartPoleBalance().evaluate``
    The ``EpisodicTask``: with this linear controller, each episode in the compiled kernel
    (``tasks/cartpole_kernel.py``); with ``compiled = False``, one numpy batch of N episodes,
    Python loop over time only (the reference path).
``CartPoleBalance().run``
    The batched simulator, also recording observations, actions, rewards and states.
``gymnasium.make`` loop
    ``gymnasium.make("policysearch/CartPoleBalance-v0")`` (with gymnasium's default wrappers),
    ``reset(seed=...)`` and ``step`` until the episode ends, one episode after the other.
``CartPoleBalanceEnv`` loop
    The same without wrappers.

Small batches: ms per episode of ``evaluate`` and ``evaluate_seeded`` at N = 1, 2, 10, 100, 1000,
kernel and numpy path in the same process, and the first call's cost in a fresh process (numba
import plus compiling, or loading the compiled code from an empty or a filled cache directory).
[RS10]'s PyBrain took about 17 ms per 200-step episode; the bars: N = 1 at least 20x faster
(<= 0.85 ms), and N = 2 within 5x of N = 1000 per episode.

Step-based: ms per episode of ``CartPoleBalance().run`` with the policy ``StepREINFORCE.ask`` gives
(LQR weights, held noise p = 0.25, std 0.2, so every episode lasts 200 steps) at N = 1, 2, 50,
1000, compiled (``tasks/cartpole_steps.py``) against ``compiled = False`` in the same process,
after checking that both give the same episodes and generator states bit for bit.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time

import gymnasium
import numpy as np

from policysearch.policies.controllers import LinearController
from policysearch.policies.explorers import HeldActionNoise
from policysearch.search.step_based import StepREINFORCE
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


PYBRAIN_MS = 17.0  # [RS10]'s PyBrain: ms per 200-step cart-pole episode (the issue's reference)
_FIRST_CALL = """
import time
t0 = time.perf_counter()
import numpy as np
from policysearch.tasks.cartpole import CartPoleBalance
t1 = time.perf_counter()
CartPoleBalance().evaluate(np.zeros((1, 4)), np.random.default_rng(0))
t2 = time.perf_counter()
CartPoleBalance().evaluate(np.zeros((1, 4)), np.random.default_rng(0))
print(t2 - t1, time.perf_counter() - t2)
"""


def per_episode(fn, n: int, seconds: float) -> float:
    """Best seconds per episode of ``fn()`` (one batch of ``n``): best of 3 runs of about ``seconds`` each."""
    start = time.perf_counter()
    fn()
    calls = max(1, int(seconds / max(time.perf_counter() - start, 1e-6)))
    return best_time(lambda: [fn() for _ in range(calls)], 3) / calls / n


def first_calls() -> dict:
    """Seconds of the first and second ``evaluate`` in fresh processes: a cold numba cache, then a filled one."""
    out = {}
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}  # numba's cache goes here instead of beside the module
        for label in ("cold cache (compiles)", "cached (loads)"):
            done = subprocess.run([sys.executable, "-c", _FIRST_CALL], env=env, capture_output=True, text=True, check=True)
            out[label] = [float(v) for v in done.stdout.split()]
    return out


def small_batches(w: np.ndarray, quick: bool) -> dict:
    """The kernel against the numpy path per episode at small N (the issue's bars), and the compile cost."""
    kernel, numpy_path = CartPoleBalance(), CartPoleBalance()
    numpy_path.compiled = False
    assert kernel.uses_kernel() and not numpy_path.uses_kernel()
    rng = np.random.default_rng(3)
    seconds = 0.1 if quick else 0.4
    rows = {}
    for n in (1, 2, 10, 100, 1000):
        thetas, seeds = np.tile(w, (n, 1)), np.arange(n)
        a, b = kernel.evaluate(thetas, np.random.default_rng(n)), numpy_path.evaluate(thetas, np.random.default_rng(n))
        assert np.array_equal(a, b), f"kernel and numpy path disagree at N={n}"
        rows[n] = (per_episode(lambda: kernel.evaluate(thetas, rng), n, seconds),
                   per_episode(lambda: numpy_path.evaluate(thetas, rng), n, seconds),
                   per_episode(lambda: kernel.evaluate_seeded(thetas, seeds), n, seconds),
                   per_episode(lambda: numpy_path.evaluate_seeded(thetas, seeds), n, seconds))
    print()
    print("Small batches, ms per 200-step episode (best of 3 runs of ~%.1f s each; kernel == numpy returns "
          "checked at every N):" % seconds)
    print()
    print("| N | `evaluate` kernel | `evaluate` numpy | numpy / kernel | kernel vs its N=1000 | "
          "`evaluate_seeded` kernel | `evaluate_seeded` numpy | numpy / kernel |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|")
    big = rows[1000][0]
    for n, (k, p, ks, ps) in rows.items():
        print(f"| {n:,} | {k * 1e3:.4f} | {p * 1e3:.3f} | {p / k:,.0f}x | {k / big:.2f}x | {ks * 1e3:.4f} | "
              f"{ps * 1e3:.3f} | {ps / ks:,.0f}x |")
    print()
    for label, key in (("evaluate", 0), ("evaluate_seeded", 2)):
        ratio, one = rows[2][key] / rows[1000][key], rows[1][key] * 1e3
        print(f"`{label}` kernel: N=2 costs {ratio:.2f}x N=1000 per episode (bar <= 5x: "
              f"{'met' if ratio <= 5 else 'NOT met'}); N=1 {one:.3f} ms = {PYBRAIN_MS / one:,.0f}x faster than "
              f"PyBrain's {PYBRAIN_MS:.0f} ms (bar >= 20x: {'met' if PYBRAIN_MS / one >= 20 else 'NOT met'}).")
    print()
    for label, (first, second) in first_calls().items():
        print(f"Fresh process, {label}: first `evaluate` {first:.2f} s (numba import + kernel), second {second * 1e3:.2f} ms.")
    return rows


def step_based(w: np.ndarray, quick: bool) -> dict:
    """``run`` of a StepREINFORCE policy per episode, compiled against the numpy path."""
    compiled, numpy_path = CartPoleBalance(), CartPoleBalance()
    numpy_path.compiled = False
    seconds = 0.1 if quick else 0.4
    rows = {}
    for n in (1, 2, 50, 1000):
        learner = StepREINFORCE(LinearController(), w, HeldActionNoise(1, 0.2, p=0.25), n_episodes=max(n, 2))
        (a_rng, b_rng), rng = [np.random.default_rng(n) for _ in range(2)], np.random.default_rng(0)
        a = compiled.run(learner.ask(a_rng), n, a_rng)
        b = numpy_path.run(learner.ask(b_rng), n, b_rng)
        same = all(np.array_equal(getattr(a, f), getattr(b, f)) for f in ("observations", "actions", "rewards", "alive"))
        assert same and a_rng.bit_generator.state == b_rng.bit_generator.state, f"paths disagree at N={n}"
        assert np.all(a.lengths == 200)
        policy = learner.ask(rng)  # one policy, reused: its held noise restarts at t = 0
        rows[n] = (per_episode(lambda: compiled.run(policy, n, rng), n, seconds),
                   per_episode(lambda: numpy_path.run(policy, n, rng), n, seconds))
    print()
    print("Step-based `run` (StepREINFORCE policy, held noise p = 0.25), ms per 200-step episode (best of 3 runs "
          "of ~%.1f s each; compiled == numpy episodes checked at every N):" % seconds)
    print()
    print("| N | compiled | numpy | numpy / compiled |")
    print("|---:|---:|---:|---:|")
    for n, (k, p) in rows.items():
        print(f"| {n:,} | {k * 1e3:.4f} | {p * 1e3:.4f} | {p / k:,.1f}x |")
    return rows


def summary_line(small: dict, steps: dict) -> str:
    """The ``result:`` line of run_all.py: the issue's bars and the step-based speed-up."""
    ratio, one = small[2][0] / small[1000][0], small[1][0] * 1e3
    return (f"result: evaluate N=2 {ratio:.1f}x N=1000 per episode (bar <= 5x), N=1 {one:.3f} ms = "
            f"{PYBRAIN_MS / one:,.0f}x faster than PyBrain (bar >= 20x); step-based run compiled vs numpy: "
            + ", ".join(f"N={n:,} {p / k:,.0f}x" for n, (k, p) in steps.items()))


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
    assert np.array_equal(ref, task.evaluate_seeded(np.tile(w, (50, 1)), seeds[:50])), "env loop and kernel disagree"
    print(f"check: env loop returns == batched simulator returns == compiled evaluate_seeded on 50 episodes "
          f"(all 200 steps long; median return {np.median(ref):.0f})")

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
        ("`CartPoleBalance().evaluate` (compiled kernel)", 50, t_eval[50], False),
        ("`CartPoleBalance().evaluate` (compiled kernel)", n, t_eval[n], False),
        ("`CartPoleBalance().evaluate` (compiled kernel)", 10 * n, t_eval_big, False),
    ]
    per_episode_made = t_made / n
    for name, m, total, scaled in rows:
        count = f"{m:,}" + (" (scaled)" if scaled else "")
        print(f"| {name} | {count} | {total:.3f} s | {m / total:,.0f} | {per_episode_made * m / total:,.1f}x |")
    speedup = t_made / t_eval[n]
    print()
    print(f"evaluate (compiled) vs gymnasium.make loop at 1,000 episodes: {speedup:,.0f}x "
          f"(target >= 50x: {'met' if speedup >= 50 else 'NOT met'}); vs the unwrapped env: {t_raw / t_eval[n]:,.0f}x.")
    small = small_batches(w, args.quick)
    print("\n" + summary_line(small, step_based(w, args.quick)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
