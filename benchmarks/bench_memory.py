"""Resident memory over a run of 10^6 rollouts: flat, because metrics stream to disk.

Run from the repository root::

    python benchmarks/bench_memory.py           # 10^6 ball-throw rollouts, about 10 s
    python benchmarks/bench_memory.py --quick   # 10^5

One setting, 4 repetitions x 2,500 iterations x 100 rollouts (policy gradient, mean baseline),
through ``run`` with every per-iteration checkpoint and metrics row written. A thread samples
VmRSS from /proc/self/status every 50 ms; the table shows it at each tenth of the loop. The
baseline is the resident memory after the first tenth (imports, task, optimizers): the loop is
flat if the rest stays within a few MiB of it. After the loop, sorting metrics.csv and
building the results hold O(rows) (one row per iteration, not per rollout), then the figures.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import threading
import time

import numpy as np

from policysearch.experiments import ExperimentConfig, Setting, run, runner
from _common import cpu_model  # noqa: E402  (run as a script from the repo root)


def rss_mib() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS in /proc/self/status")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="10^5 rollouts")
    args = parser.parse_args()
    iterations = 250 if args.quick else 2500
    setting = Setting(key="pg", initial_std=5.0, iterations=iterations, repetitions=4,
                      optimizer_options={"learning_rate": 0.4, "baseline": "mean", "n_samples": 100})
    config = ExperimentConfig(name="memory", settings=(setting,))
    samples: list[tuple[float, float]] = []
    stop = threading.Event()

    def sample() -> None:
        while not stop.is_set():
            samples.append((time.perf_counter(), rss_mib()))
            time.sleep(0.05)

    report_started = []
    sort_metrics = runner.sort_metrics

    def timed_sort(*args):  # marks where the loop ends: sorting metrics.csv, results, figures follow
        report_started.append(time.perf_counter())
        sort_metrics(*args)

    runner.sort_metrics = timed_sort
    before = rss_mib()
    thread = threading.Thread(target=sample, daemon=True)
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        thread.start()
        result = run(config, out, show_progress=False)
        stop.set()
        thread.join()
        seconds = time.perf_counter() - start
        rollouts = int(np.nansum(result.results["pg"].episodes[:, -1]))
        csv_bytes = os.path.getsize(result.run_dir / "metrics.csv")
        rows = sum(1 for _ in open(result.run_dir / "metrics.csv")) - 1
    times = np.array([t for t, _ in samples]) - start
    rss = np.array([r for _, r in samples])
    print(f"machine: {cpu_model()}, {os.cpu_count()} cores; Python {sys.version.split()[0]}, numpy {np.__version__}")
    print(f"{rollouts:,} rollouts in {seconds:.1f} s (incl. figures); metrics.csv {csv_bytes / 2**20:.1f} MiB; "
          f"RSS before the run {before:.1f} MiB")
    loop_end = report_started[0] - start
    loop = rss[times < loop_end]
    print("| fraction of the loop | elapsed s | RSS MiB |")
    print("|---|---|---|")
    for k in range(1, 11):
        i = min(len(loop) - 1, int(k / 10 * (len(loop) - 1)))
        print(f"| {k / 10:.1f} | {times[i]:.1f} | {loop[i]:.1f} |")
    tenth = loop[: max(1, len(loop) // 10)]
    print(f"loop {loop_end:.1f} s: RSS growth after its first tenth {loop[len(tenth):].max() - tenth.max():+.1f} MiB; "
          f"sorting metrics.csv ({rows} rows), loading the results and the figures afterwards peak at {rss.max():.1f} MiB")


if __name__ == "__main__":
    main()
