"""Evaluations to target and time per generation of our CMA-ES against pycma, without and with
restarts (issue 17).

Run from the repository root::

    python benchmarks/bench_vs_pycma.py            # 10 seeds, d = 10 and 30 (several minutes on 2 cores)
    python benchmarks/bench_vs_pycma.py --quick    # 3 seeds, d = 10
    python benchmarks/bench_vs_pycma.py --seeds 5 --dims 10

Each run starts at the function's ``default_start`` (``policysearch.tasks.functions``: x0 in
every coordinate and sigma0; Rastrigin x0 = 3, sigma0 = 2) with the default population size, and
counts evaluations until a generation's best sample has ``f < 1e-8`` (the whole generation
counts), within a budget of ``--budget-per-dim`` x d evaluations. "no restarts": both stop by
their stopping rules (pycma's defaults; ours the same rules, ``policysearch.search.cmaes``) or at
the budget; "IPOP": ``CMAES(..., restarts="ipop")`` against ``cma.fmin2(..., restarts=9,
bipop=False)``, both up to 9 restarts from x0 with the population doubled each time.
Evaluations: median [min-max] over the seeds that reached the target, and successes / seeds;
"ratio" = our median / pycma's where both reached it in a majority of seeds (a seed that failed
counts as infinitely many evaluations in the median). Time per generation: wall time of the
whole run (ask, tell, the vectorised function, pycma's restart loop) over its generations,
median over seeds. BLAS runs single-threaded (as ``bench_cmaes.py``: set before numpy loads).
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import time

from bench_cmaes import BLAS_VARIABLES, fmt_time  # noqa: E402  (sets BLAS threads on import)

import numpy as np  # noqa: E402

from _common import cpu_model  # noqa: E402  (run as a script from the repo root)
from policysearch.search.cmaes import CMAES  # noqa: E402
from policysearch.tasks.functions import FUNCTIONS  # noqa: E402

try:
    import cma
except ImportError:  # pragma: no cover - pycma is a test/bench-only dependency
    cma = None

TARGET = 1e-8


def run_ours(name: str, d: int, seed: int, restarts: str | None, budget: int) -> tuple[int | None, int, float]:
    """(evaluations to target or None, generations, seconds) of our CMA-ES on ``name`` in ``d``."""
    fn = FUNCTIONS[name](d)
    x0, sigma0 = fn.default_start
    opt = CMAES(np.full(d, x0), sigma0, restarts=restarts, max_restarts=9)
    rng = np.random.default_rng(seed)
    evals = generations = 0
    start = time.perf_counter()
    found = None
    while evals < budget:
        thetas = opt.ask(rng)
        costs = fn.cost(thetas)
        evals += thetas.shape[0]
        generations += 1
        if costs.min() < TARGET:
            found = evals
            break
        opt.tell(thetas, -costs)  # we maximise -f
        if opt.stop():
            break
    return found, generations, time.perf_counter() - start


def run_pycma(name: str, d: int, seed: int, restarts: str | None, budget: int) -> tuple[int | None, int, float]:
    """The same for pycma: ``CMAEvolutionStrategy`` with its default stopping rules, or
    ``cma.fmin2(restarts=9)`` for IPOP; pycma minimises f."""
    fn = FUNCTIONS[name](d)
    x0, sigma0 = fn.default_start
    calls = {"evals": 0, "generations": 0, "found": None}

    def batch(xs):
        costs = fn.cost(np.asarray(xs))
        calls["evals"] += len(xs)
        calls["generations"] += 1
        if calls["found"] is None and costs.min() < TARGET:
            calls["found"] = calls["evals"]
        return costs.tolist()

    options = {"verbose": -9, "seed": seed + 1, "maxfevals": budget}
    start = time.perf_counter()
    if restarts is None:
        es = cma.CMAEvolutionStrategy(np.full(d, x0), sigma0, options)
        while not es.stop() and calls["found"] is None and calls["evals"] < budget:
            xs = es.ask()
            es.tell(xs, batch(xs))
    else:
        def stop_now(es) -> bool:  # across restarts: the target or the total budget
            return calls["found"] is not None or calls["evals"] >= budget

        cma.fmin2(None, np.full(d, x0), sigma0, dict(options, ftarget=TARGET, termination_callback=stop_now),
                  parallel_objective=batch, restarts=9, bipop=restarts == "bipop")
    return calls["found"], calls["generations"], time.perf_counter() - start


def summarise(results: list[tuple[int | None, int, float]]) -> dict:
    found = [r[0] for r in results if r[0] is not None]
    per_gen = [r[2] / max(r[1], 1) for r in results]
    median = float(np.median([math.inf if r[0] is None else r[0] for r in results]))
    return {"n": len(found), "seeds": len(results), "median": median, "range": (min(found), max(found)) if found else None,
            "per_generation": float(np.median(per_gen))}


def evaluations_text(s: dict) -> str:
    if not s["n"]:
        return f"— (0/{s['seeds']})"
    lo, hi = s["range"]
    median = "inf" if math.isinf(s["median"]) else f"{s['median']:,.0f}"
    return f"{median} [{lo:,}-{hi:,}] ({s['n']}/{s['seeds']})"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="3 seeds, d = 10")
    parser.add_argument("--seeds", type=int, default=None, help="seeds 0..N-1 (default 10; quick 3)")
    parser.add_argument("--dims", type=int, nargs="+", default=None, help="dimensions (default 10 30; quick 10)")
    parser.add_argument("--functions", nargs="+", default=list(FUNCTIONS), choices=list(FUNCTIONS))
    parser.add_argument("--budget-per-dim", type=int, default=20_000, help="evaluations per dimension (default 20,000)")
    parser.add_argument("--blas-threads", type=int, default=1, help="BLAS threads (read before numpy loads; 0 = default)")
    args = parser.parse_args(argv)
    if cma is None:
        print("pycma is not installed (pip install cma): this benchmark compares against it", file=sys.stderr)
        return 1
    seeds = args.seeds or (3 if args.quick else 10)
    dims = args.dims or ([10] if args.quick else [10, 30])
    threads = ", ".join(f"{name}={os.environ.get(name, 'unset')}" for name in BLAS_VARIABLES)
    print(f"Machine: {cpu_model()}, {len(os.sched_getaffinity(0))} cores available; Python {platform.python_version()}, "
          f"numpy {np.__version__}, pycma {cma.__version__}; {threads}.")
    print(f"Target f < {TARGET:g}; budget {args.budget_per_dim:,} x d evaluations; seeds 0-{seeds - 1}; "
          "start x0, sigma0 = the function's default_start.")
    print()
    print("| function | d | restarts | ours: evaluations median [range] (successes) | pycma | ratio ours / pycma "
          "| ours: time / generation | pycma |")
    print("|---|---:|---|---|---|---:|---:|---:|")
    worst = 0.0
    for name in args.functions:
        for d in dims:
            for restarts in (None, "ipop"):
                budget = args.budget_per_dim * d
                ours = summarise([run_ours(name, d, s, restarts, budget) for s in range(seeds)])
                ref = summarise([run_pycma(name, d, s, restarts, budget) for s in range(seeds)])
                both = math.isfinite(ours["median"]) and math.isfinite(ref["median"])
                ratio = ours["median"] / ref["median"] if both else math.nan
                if both:
                    worst = max(worst, ratio)
                print(f"| {name} | {d} | {restarts or 'none'} | {evaluations_text(ours)} | {evaluations_text(ref)} | "
                      f"{'—' if not both else f'{ratio:.2f}'} | {fmt_time(ours['per_generation'])} | "
                      f"{fmt_time(ref['per_generation'])} |", flush=True)
    print()
    print(f"Worst ratio of median evaluations (ours / pycma) where both reach the target: {worst:.2f} "
          f"(target <= 1.0: {'met' if worst <= 1.0 else 'NOT met'}).")
    return 0


if __name__ == "__main__":
    sys.exit(main())
