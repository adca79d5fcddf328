"""Throughput of the ``processes`` and ``ray`` backends against ``local``, their per-call overhead,
and the parallel efficiency the design predicts at 100 machines.

Run from the repository root on an otherwise idle machine::

    python benchmarks/bench_backends.py            # about 3 minutes on 2 cores
    python benchmarks/bench_backends.py --quick

Tasks, each under the LQR controller scaled per row (every episode balances for all its steps):

``env``
    The cart-pole stepped through its gymnasium env one episode at a time
    (``GymEpisodicTask``), ~30 ms per 200-step rollout: the cost grows linearly with the
    batch, as for a physics simulator.
``batched``
    ``CartPoleBalance`` with 2000-step episodes: one numpy batch whose cost is mostly Python
    overhead per time step, so a chunk of 10 episodes costs nearly what 100 do.

Every backend's returns are checked to equal ``local``'s bit for bit first. ``speed-up`` =
one ``local`` call on the whole batch / the backend's time; ``efficiency`` = speed-up /
workers. Per-call overhead = time of a remote call on a 1-sample batch of the ball throw
(~50 us of work) minus that work; ``driver`` = driver time per call when many are in flight.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from policysearch.experiments.backends import LocalBackend, ProcessBackend, RayBackend, plan_chunks
from policysearch.experiments.seeding import sample_seeds
from policysearch.tasks.ball_throw import BallThrow
from policysearch.policies.controllers import LinearController
from policysearch.tasks.cartpole import CartPoleBalance, lqr_weights
from policysearch.tasks.gym_adapter import GymEpisodicTask
from _common import best_time, cpu_model  # noqa: E402  (run as a script from the repo root)


def throughput(make_backend, task, thetas, seeds, workers: int, chunk_seconds: float, repeats: int):
    """(best backend seconds, best local seconds, chunks), the two timed alternately.

    This VM's speed drifts by up to 2x over seconds (other tenants), so local and remote
    calls alternate and each keeps its best of ``repeats``.
    """
    backend = make_backend(workers, chunk_seconds)
    local = LocalBackend()
    try:
        first = backend.evaluate(task, thetas, seeds)  # starts the pool, measures the cost per sample
        assert np.array_equal(first, local.evaluate(task, thetas, seeds)), "backend changed the numbers"
        backend.evaluate(task, thetas, seeds)
        chunks = plan_chunks(len(thetas), backend.cost(task), workers, chunk_seconds)
        remote_best = local_best = float("inf")
        for _ in range(repeats):
            local_best = min(local_best, best_time(lambda: local.evaluate(task, thetas, seeds), 1))
            remote_best = min(remote_best, best_time(lambda: backend.evaluate(task, thetas, seeds), 1))
        return remote_best, local_best, chunks
    finally:
        backend.close()


def overhead(make_backend, calls: int):
    """(seconds per sequential call beyond the work, driver seconds per call with many in flight)."""
    task = BallThrow()
    thetas, seeds = np.zeros((1, task.dim)), sample_seeds(0, 0, 0, 1)
    work = best_time(lambda: LocalBackend().evaluate(task, thetas, seeds), 50)
    backend = make_backend(1, 0.1)
    try:
        backend.evaluate(task, thetas, seeds)
        sequential = best_time(lambda: [backend.evaluate(task, thetas, seeds) for _ in range(calls)], 3) / calls
        many = [(task, thetas, seeds)] * calls
        start = time.perf_counter()
        backend._run_chunks(task, [(t, s) for _, t, s in many], [(0, 1)] * calls)
        dispatch = (time.perf_counter() - start) / calls
    finally:
        backend.close()
    return sequential - work, dispatch


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="smaller batches and fewer repeats")
    args = parser.parse_args()
    repeats = 2 if args.quick else 5
    controller = LinearController(4, 1, bias=False)
    tasks = {
        "env": (GymEpisodicTask("policysearch/CartPoleBalance-v0", controller), 16 if args.quick else 64, (0.1, 0.3)),
        "batched": (CartPoleBalance(n_steps=2000), 128, (0.1,)),
    }
    print(f"machine: {cpu_model()}, {os.cpu_count()} cores; Python {sys.version.split()[0]}, numpy {np.__version__}")
    makers = {
        "processes": lambda w, c: ProcessBackend(workers=w, chunk_seconds=c),
        "ray": lambda w, c: RayBackend(workers=w, chunk_seconds=c),
    }
    import ray

    for label, (task, n, targets) in tasks.items():
        thetas = lqr_weights()[None] * np.random.default_rng(0).uniform(0.8, 1.2, size=(n, 4))
        seeds = sample_seeds(0, 0, 0, n)
        assert np.all(LocalBackend().evaluate(task, thetas, seeds) > -400), "every episode should balance"
        print(f"\ntask {label}: {type(task).__name__}, batch of {n}\n")
        print("| backend | workers | chunk target | chunks | rollouts per chunk | local s | backend s | ms per rollout (local) | rollouts/s | speed-up vs local | efficiency |")
        print("|---|---|---|---|---|---|---|---|---|---|---|")
        for name, make in makers.items():
            for workers in (1, 2):
                for chunk_seconds in targets:
                    remote, local, chunks = throughput(make, task, thetas, seeds, workers, chunk_seconds, repeats)
                    sizes = sorted({b - a for a, b in chunks})
                    print(f"| {name} | {workers} | {chunk_seconds:.1f} s | {len(chunks)} | {sizes[0]}-{sizes[-1]} | "
                          f"{local:.3f} | {remote:.3f} | {local / n * 1e3:.2f} | {n / remote:.0f} | {local / remote:.2f}x | "
                          f"{local / (workers * remote):.2f} |", flush=True)
    print()
    calls = 200 if args.quick else 1000
    print("| backend | per-call overhead (sequential) | driver time per call (many in flight) |")
    print("|---|---|---|")
    measured = {}
    for name, make in makers.items():
        o, d = overhead(make, calls)
        measured[name] = (o, d)
        print(f"| {name} | {o * 1e3:.2f} ms | {d * 1e3:.3f} ms |")
        if name == "ray":
            ray.shutdown()
    print()
    # Model (design: one driver, M workers, chunks of c seconds): a chunk costs c + o on its worker,
    # and the driver spends d per chunk, so it keeps at most (c + o) / d workers busy:
    #   E(M, c) = c / (c + o) * min(1, (c + o) / (M d)).
    machines = 100
    for name, (o, d) in measured.items():
        lines = []
        for c in (0.1, 0.3, 1.0):
            e = c / (c + o) * min(1.0, (c + o) / (machines * d))
            lines.append(f"c = {c:.1f} s -> E = {e:.3f}")
        need = max(9.0 * o, machines * d - o)  # c / (c + o) >= 0.9 and the driver keeps up
        print(f"{name}: predicted efficiency at {machines} workers (one per machine): " + "; ".join(lines)
              + f"; E >= 0.9 needs chunks >= {need:.3f} s (plus the network round trip, not measured here)")


if __name__ == "__main__":
    main()
