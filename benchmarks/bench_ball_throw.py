"""Speed of the batched ball-throw evaluation against plain per-sample loops.

Run from the repository root::

    python benchmarks/bench_ball_throw.py           # full run (about a minute on 2 cores)
    python benchmarks/bench_ball_throw.py --quick   # fewer repeats and samples

The two baselines below are written out here from the equations of the homework's course
environment ``Pend2dBallThrowDMP`` ([HW] in docs/references.md; the equations are in
docs/dmp.md) (they deliberately do not call any library internals):

``loop_numpy``
    One sample at a time, a Python ``for t in range(100)`` loop over small numpy
    arrays, in the style of the published course environment: DMP phase and basis
    activations with numpy, Euler step of the DMP, PD control, double integrator,
    forward kinematics, then the ball's explicit-Euler flight after the release step.
``loop_python``
    The same loop with Python floats and the ``math`` module only: about the fastest a
    plain per-sample loop in Python can be.

Before timing, both are checked against ``BallThrow().evaluate`` (relative 1e-9). Per-sample
loop costs are measured on a few hundred samples and scaled linearly to N = 10,000.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import tempfile
import time

import numpy as np

from policysearch.tasks import BallThrow
from _common import best_time, cpu_model  # noqa: E402  (run as a script from the repo root)

# ---- the task's default constants ([HW], course env Pend2dBallThrowDMP) ---------------
N_STEPS = 100
DT = 0.01
N_BASIS = 5
KP = 1400.0
KD = 2.0 * math.sqrt(KP)
MASS = (1.0, 1.0)
LINKS = (1.0, 1.0)
Q0 = (-math.pi, 0.0)
GOAL = (2.0, 1.0)
RELEASE = 50  # ball follows the hand while step index i <= 50
GRAVITY = 10.0
ALPHA = 25.0
BETA = ALPHA / 4.0
ALPHA_Z = 8.0 / 3.0
TAU = 1.0
TORQUE_COST = 1e-4
DISTANCE_COST = 1e4

# Basis centres and widths ([HW] course code: c_i = exp(-alpha_z i / (N-1)), h_i = 0.5 / (0.65 dc^2)).
_C = np.exp(-ALPHA_Z * np.arange(N_BASIS) / (N_BASIS - 1))
_H = np.append(0.5 / (0.65 * np.diff(_C) ** 2), 0.5 / (0.65 * (_C[-1] - _C[-2]) ** 2))
_C_LIST = [float(c) for c in _C]
_H_LIST = [float(h) for h in _H]


# ---- baseline 1: per-sample loop with small numpy arrays -------------------------------
def loop_numpy(theta: np.ndarray) -> float:
    """Return of one throw, time-stepped with numpy arrays of length 2 (course-env style)."""
    w = np.asarray(theta, dtype=float).reshape(2, N_BASIS)
    q0 = np.array(Q0)
    g = q0.copy()  # DMP goal = start pose
    m = np.array(MASS)
    l1, l2 = LINKS
    goal = np.array(GOAL)
    y, yd = q0.copy(), np.zeros(2)  # desired joint state (DMP)
    q, qd = q0.copy(), np.zeros(2)  # actual joint state
    x = 1.0  # DMP phase
    ball, ball_v = np.array([0.0, -2.0]), np.zeros(2)
    torque_sq = 0.0
    for t in range(N_STEPS):
        if t == N_STEPS - 1:
            break  # the last stored control is zero: adds nothing to the cost, no state 100
        # DMP: basis activations and forcing term at phase x_t, Euler step to t + 1
        psi = np.exp(-_H * (x - _C) ** 2)
        f = x * (w @ psi) / np.sum(psi)
        ydd = TAU**2 * (ALPHA * (BETA * (g - y) - yd / TAU) + f)
        # PD control on the desired state at t, then the double integrator
        u = KP * (y - q) + KD * (yd - qd)
        torque_sq += float(u @ u)
        qd = qd + u / m * DT
        q = q + qd * DT
        yd = yd + ydd * DT
        y = y + yd * DT
        x = x - ALPHA_Z * x * TAU * DT
        # ball state at t + 1
        if t <= RELEASE:
            a1, a2 = q[0], q[0] + q[1]
            w1, w2 = qd[0], qd[0] + qd[1]
            s1, c1, s2, c2 = np.sin(a1), np.cos(a1), np.sin(a2), np.cos(a2)
            ball = np.array([l1 * s1 + l2 * s2, l1 * c1 + l2 * c2])
            ball_v = np.array([l1 * c1 * w1 + l2 * c2 * w2, -l1 * s1 * w1 - l2 * s2 * w2])
        else:
            ball = ball + ball_v * DT  # explicit Euler: position uses the velocity of step t
            ball_v = ball_v + np.array([0.0, -GRAVITY * DT])
    miss = ball - goal
    return -TORQUE_COST * torque_sq - DISTANCE_COST * float(miss @ miss)


# ---- baseline 2: per-sample loop with Python floats ------------------------------------
def loop_python(theta) -> float:
    """The same equations with Python floats and ``math`` only."""
    th = [float(v) for v in theta]
    w1s, w2s = th[:N_BASIS], th[N_BASIS:]
    cs, hs = _C_LIST, _H_LIST
    g1, g2 = Q0
    m1, m2 = MASS
    l1, l2 = LINKS
    y1, y2, yd1, yd2 = Q0[0], Q0[1], 0.0, 0.0
    q1, q2, qd1, qd2 = Q0[0], Q0[1], 0.0, 0.0
    x = 1.0
    bx, by, bvx, bvy = 0.0, -2.0, 0.0, 0.0
    torque_sq = 0.0
    exp, sin, cos = math.exp, math.sin, math.cos
    for t in range(N_STEPS):
        if t == N_STEPS - 1:
            break  # the last stored control is zero
        s = f1 = f2 = 0.0
        for k in range(N_BASIS):
            d = x - cs[k]
            p = exp(-hs[k] * d * d)
            s += p
            f1 += p * w1s[k]
            f2 += p * w2s[k]
        f1, f2 = x * f1 / s, x * f2 / s
        ydd1 = TAU * TAU * (ALPHA * (BETA * (g1 - y1) - yd1 / TAU) + f1)
        ydd2 = TAU * TAU * (ALPHA * (BETA * (g2 - y2) - yd2 / TAU) + f2)
        u1 = KP * (y1 - q1) + KD * (yd1 - qd1)
        u2 = KP * (y2 - q2) + KD * (yd2 - qd2)
        torque_sq += u1 * u1 + u2 * u2
        qd1 += u1 / m1 * DT
        qd2 += u2 / m2 * DT
        q1 += qd1 * DT
        q2 += qd2 * DT
        yd1 += ydd1 * DT
        yd2 += ydd2 * DT
        y1 += yd1 * DT
        y2 += yd2 * DT
        x -= ALPHA_Z * x * TAU * DT
        if t <= RELEASE:
            a1, a2 = q1, q1 + q2
            w1, w2 = qd1, qd1 + qd2
            s1, c1, s2, c2 = sin(a1), cos(a1), sin(a2), cos(a2)
            bx, by = l1 * s1 + l2 * s2, l1 * c1 + l2 * c2
            bvx, bvy = l1 * c1 * w1 + l2 * c2 * w2, -l1 * s1 * w1 - l2 * s2 * w2
        else:
            bx += bvx * DT
            by += bvy * DT
            bvy -= GRAVITY * DT
    dx, dy = bx - GOAL[0], by - GOAL[1]
    return -TORQUE_COST * torque_sq - DISTANCE_COST * (dx * dx + dy * dy)


# ---- helpers ---------------------------------------------------------------------------


def per_sample_time(loop, thetas: np.ndarray, repeats: int) -> float:
    """Best-of-``repeats`` time per sample of ``loop`` run over ``thetas`` one at a time."""
    rows = [t for t in thetas]
    return best_time(lambda: [loop(t) for t in rows], repeats) / len(rows)


def fmt_time(seconds: float) -> str:
    if seconds < 1e-6:
        return f"{seconds * 1e9:.1f} ns"
    if seconds < 1e-3:
        return f"{seconds * 1e6:.2f} µs"
    if seconds < 1.0:
        return f"{seconds * 1e3:.2f} ms"
    return f"{seconds:.2f} s"


def check_baselines(task: BallThrow) -> None:
    thetas = np.random.default_rng(0).normal(0.0, 50.0, (20, 10))
    thetas = np.vstack([np.zeros(10), thetas])
    ref = task.evaluate(thetas, np.random.default_rng(0))
    for name, loop in (("loop_numpy", loop_numpy), ("loop_python", loop_python)):
        got = np.array([loop(t) for t in thetas])
        err = np.max(np.abs(got - ref) / np.abs(ref))
        assert np.allclose(got, ref, rtol=1e-9, atol=0.0), f"{name} disagrees with BallThrow.evaluate: max rel err {err:.3g}"
        print(f"check: {name} matches BallThrow().evaluate on {len(thetas)} thetas (max rel err {err:.1e})")


def time_hw5() -> tuple[float, int, int]:
    """Wall time of ``policysearch reproduce hw5``'s work, nominal and completed rollouts."""
    from policysearch.experiments import load_preset, run

    config = load_preset("hw5")
    nominal = sum(s.repetitions * s.iterations * s.optimizer_options.get("n_samples", 50) for s in config.settings)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        result = run(config, tmp, show_progress=False)
        wall = time.perf_counter() - t0
    done = sum(
        int(np.sum(np.isfinite(r.mean_return))) * r.setting.optimizer_options.get("n_samples", 50)
        for r in result.results.values()
    )
    return wall, nominal, done


# ---- main ------------------------------------------------------------------------------
def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats and samples (a few seconds)")
    parser.add_argument("--skip-hw5", action="store_true", help="do not time the hw5 reproduction")
    args = parser.parse_args(argv)

    n_big = 10_000
    if args.quick:
        batch_repeats, rollout_repeats, loop_samples, loop_repeats = 5, 2, 100, 1
    else:
        batch_repeats, rollout_repeats, loop_samples, loop_repeats = 30, 5, 400, 3

    task = BallThrow()
    rng = np.random.default_rng(1)
    check_baselines(task)

    # Baselines: per-sample cost on a few hundred samples, scaled to N = 10,000.
    loop_thetas = rng.normal(0.0, 50.0, (loop_samples, task.dim))
    loop_python(loop_thetas[0]), loop_numpy(loop_thetas[0])  # warm-up
    t_np = per_sample_time(loop_numpy, loop_thetas, loop_repeats)
    t_py = per_sample_time(loop_python, loop_thetas, loop_repeats)

    # Batched evaluate at one iteration's batch, 1000 and 10,000; rollout at 10,000.
    batched = {}
    for n in (50, 1000, n_big):
        thetas = rng.normal(0.0, 50.0, (n, task.dim))
        task.evaluate(thetas, rng)  # warm-up
        reps = batch_repeats * (20 if n == 50 else 1)
        batched[n] = best_time(lambda: task.evaluate(thetas, rng), reps)
    big = rng.normal(0.0, 50.0, (n_big, task.dim))
    task.rollout(big[:100])  # warm-up
    t_rollout = best_time(lambda: task.rollout(big), rollout_repeats)

    hw5 = None if args.skip_hw5 else time_hw5()

    # ---- report ------------------------------------------------------------------------
    ncpu = os.cpu_count()
    print()
    print(f"Machine: {cpu_model()} (platform.processor: {platform.processor() or 'n/a'}), "
          f"{ncpu} logical cores; Python {platform.python_version()}, numpy {np.__version__}, "
          f"{platform.system()} {platform.machine()}")
    print(f"Mode: {'quick' if args.quick else 'full'}. Batched timings: best of {batch_repeats} "
          f"({batch_repeats * 20} at N=50) evaluate / {rollout_repeats} rollout calls. Loop baselines: "
          f"best of {loop_repeats} passes over {loop_samples} samples, per-sample cost scaled linearly to N={n_big:,}.")
    print()
    print("| method | N | total time | time per rollout | batched `evaluate` faster by |")
    print("|---|---:|---:|---:|---:|")
    e_big = batched[n_big]
    rows = [  # (name, N, total seconds, scaled from fewer samples?)
        ("`loop_numpy` (per-sample, numpy arrays)", n_big, t_np * n_big, True),
        ("`loop_python` (per-sample, floats + math)", n_big, t_py * n_big, True),
        ("`BallThrow().rollout` (batched, time-stepped)", n_big, t_rollout, False),
        ("`BallThrow().evaluate` (batched)", 50, batched[50], False),
        ("`BallThrow().evaluate` (batched)", 1000, batched[1000], False),
        ("`BallThrow().evaluate` (batched)", n_big, e_big, False),
    ]
    for name, n, total, scaled in rows:
        n_text = f"{n:,}" + (" (scaled)" if scaled else "")
        ratio_text = f"{total / e_big:,.0f}x" if n == n_big else ""
        print(f"| {name} | {n_text} | {fmt_time(total)} | {fmt_time(total / n)} | {ratio_text} |")
    print()
    print("Speedups at N = 10,000 (time of the slower / time of the faster):")
    print(f"- batched evaluate vs loop_numpy:  {t_np * n_big / e_big:,.0f}x")
    print(f"- batched evaluate vs loop_python: {t_py * n_big / e_big:,.0f}x")
    print(f"- batched rollout  vs loop_numpy:  {t_np * n_big / t_rollout:,.0f}x")
    print(f"- batched rollout  vs loop_python: {t_py * n_big / t_rollout:,.1f}x")
    if hw5 is not None:
        wall, nominal, done = hw5
        print()
        print(f"hw5 reproduction (`run(load_preset('hw5'), tmpdir, show_progress=False)`, incl. checkpoints, "
              f"figures, summary): {wall:.1f} s wall for {nominal:,} rollouts nominal "
              f"(sum of repetitions x iterations x 50; {done:,} completed before any divergence stop), "
              f"{wall / nominal * 1e6:.1f} µs per nominal rollout; loop_numpy would need about "
              f"{t_np * nominal:.0f} s just for the rollouts, loop_python about {t_py * nominal:.0f} s.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
