"""Per-iteration overhead (``ask`` + ``tell``) of our CMA-ES against pycma's.

Run from the repository root::

    python benchmarks/bench_cmaes.py           # full run (about a minute on 2 cores)
    python benchmarks/bench_cmaes.py --quick   # fewer iterations
    python benchmarks/bench_cmaes.py --blas-threads 0   # BLAS's own default thread count

BLAS runs single-threaded by default here (``--blas-threads 1``, set through
``OPENBLAS_NUM_THREADS``/``OMP_NUM_THREADS``/``MKL_NUM_THREADS`` before numpy is imported,
unless they are already set): on a shared 2-core machine a multi-threaded ``eigh`` of a
100 x 100 matrix was seen to slow down up to 100x whenever another process held a core,
which swamps the comparison. For d <= 1000 one thread is about as fast anyway.

Both optimise the sphere from ``x0 = 1``, ``sigma0 = 1`` with the same population size. Only
the ``ask`` and ``tell`` calls are timed (the sphere is evaluated outside the timer), after a
few untimed warm-up generations; each setting reports the best of ``--repeats`` runs of
``--iterations`` generations, divided by the number of generations. The number of timed
generations is rounded up to a multiple of our eigendecomposition interval, so the O(n^3)
``eigh`` is amortised exactly as in a long run.

pycma runs with its defaults (``CMA_active=True``); ours in both variants: "ours" with positive
weights only (``active=False``, as pycma's ``cma/purecma.py``) and "ours, active" (our default, ``active=True``). "ratio" = ours / pycma: below 1 means ours is faster. The
target is a ratio below 2 at d = 100. d = 1000 is run for ours only (pycma is not timed there).
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import time

BLAS_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def _set_blas_threads(argv: list[str]) -> None:
    """Apply ``--blas-threads N`` (default 1; 0 = leave BLAS alone) before numpy is imported."""
    threads = "1"
    for i, arg in enumerate(argv):
        if arg == "--blas-threads" and i + 1 < len(argv):
            threads = argv[i + 1]
        elif arg.startswith("--blas-threads="):
            threads = arg.split("=", 1)[1]
    if threads != "0":
        for name in BLAS_VARIABLES:
            os.environ.setdefault(name, threads)


_set_blas_threads(sys.argv[1:])

import numpy as np  # noqa: E402

from policysearch.search.cmaes import CMAES  # noqa: E402
from _common import cpu_model  # noqa: E402  (run as a script from the repo root)

try:
    import cma
except ImportError:  # pragma: no cover - pycma is a test/bench-only dependency
    cma = None

SETTINGS = [  # (d, population or None for the default, time pycma too)
    (10, None, True),
    (10, 50, True),
    (100, None, True),
    (100, 50, True),
    (1000, None, False),
    (1000, 50, False),
]


def sphere(x: np.ndarray) -> np.ndarray:
    return np.sum(x**2, axis=1)


def time_ours(d: int, population: int | None, iterations: int, warmup: int, active: bool) -> float:
    """Seconds per ``ask`` + ``tell`` of our CMA-ES after ``warmup`` untimed generations."""
    opt = CMAES(np.ones(d), 1.0, population_size=population, active=active)
    rng = np.random.default_rng(0)
    timed = 0.0
    for it in range(warmup + iterations):
        t0 = time.perf_counter()
        thetas = opt.ask(rng)
        t1 = time.perf_counter()
        returns = -sphere(thetas)
        t2 = time.perf_counter()
        opt.tell(thetas, returns)
        t3 = time.perf_counter()
        if it >= warmup:
            timed += (t1 - t0) + (t3 - t2)
    return timed / iterations


def time_pycma(d: int, population: int, iterations: int, warmup: int) -> float:
    """Seconds per ``ask`` + ``tell`` of pycma's CMAEvolutionStrategy (minimises the sphere)."""
    options = {"verbose": -9, "seed": 1, "tolfun": 0, "tolx": 0, "popsize": population}
    es = cma.CMAEvolutionStrategy(np.ones(d), 1.0, options)
    timed = 0.0
    for it in range(warmup + iterations):
        t0 = time.perf_counter()
        xs = es.ask()
        t1 = time.perf_counter()
        costs = sphere(np.asarray(xs)).tolist()
        t2 = time.perf_counter()
        es.tell(xs, costs)
        t3 = time.perf_counter()
        if it >= warmup:
            timed += (t1 - t0) + (t3 - t2)
    return timed / iterations


def best_of(fn, repeats: int) -> float:
    return min(fn() for _ in range(repeats))


def fmt_time(seconds: float) -> str:
    if seconds < 1e-3:
        return f"{seconds * 1e6:.0f} µs"
    if seconds < 1.0:
        return f"{seconds * 1e3:.2f} ms"
    return f"{seconds:.2f} s"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer generations and repeats")
    parser.add_argument("--repeats", type=int, default=None, help="runs per setting, best kept (default 3; quick 1)")
    parser.add_argument("--blas-threads", type=int, default=1, help="BLAS threads (read before numpy loads; 0 = default)")
    args = parser.parse_args(argv)
    repeats = args.repeats or (1 if args.quick else 3)
    if cma is None:
        print("pycma is not installed (pip install cma); timing ours only", file=sys.stderr)

    try:
        ncpu = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        ncpu = os.cpu_count()
    print(
        f"Machine: {cpu_model()}, {ncpu} cores available ({os.cpu_count()} logical); "
        f"Python {platform.python_version()}, numpy {np.__version__}, "
        f"pycma {getattr(cma, '__version__', 'n/a')}, {platform.system()} {platform.machine()}"
    )
    mode = "quick" if args.quick else "full"
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg()) if hasattr(os, "getloadavg") else "n/a"
    threads = ", ".join(f"{name}={os.environ.get(name, 'unset')}" for name in BLAS_VARIABLES)
    print(f"Load average before the run: {load}; {threads}.")
    print(f"Mode: {mode}, best of {repeats} run(s) per setting; sphere, x0 = 1, sigma0 = 1.")
    print()
    print(
        "| d | population | eigh every | generations timed | ours | ours, active | pycma "
        "| ratio ours / pycma | ratio active / pycma |"
    )
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    ratios_at_100 = []
    for d, population, with_pycma in SETTINGS:
        probe = CMAES(np.ones(d), 1.0, population_size=population)
        lam, interval = probe.population_size, probe.eigen_interval
        base = {10: 300, 100: 100}.get(d, 24) // (5 if args.quick else 1)
        iterations = interval * math.ceil(base / interval)
        warmup = 5 if d <= 100 else interval
        ours = best_of(lambda: time_ours(d, lam, iterations, warmup, False), repeats)
        ours_active = best_of(lambda: time_ours(d, lam, iterations, warmup, True), repeats)
        if with_pycma and cma is not None:
            ref = best_of(lambda: time_pycma(d, lam, iterations, warmup), repeats)
            ref_text, ratio, ratio_active = fmt_time(ref), f"{ours / ref:.2f}", f"{ours_active / ref:.2f}"
            if d == 100:
                ratios_at_100 += [ours / ref, ours_active / ref]
        else:
            ref_text = ratio = ratio_active = "—"
        print(
            f"| {d} | {lam}{'' if population else ' (default)'} | {interval} | {iterations} | {fmt_time(ours)} | "
            f"{fmt_time(ours_active)} | {ref_text} | {ratio} | {ratio_active} |",
            flush=True,
        )
    if ratios_at_100:
        worst = max(ratios_at_100)
        verdict = "met" if worst <= 2 else "NOT met"
        print()
        print(f"Target (ours within 2x of pycma's time per iteration at d = 100): {verdict}; worst ratio {worst:.2f}.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
