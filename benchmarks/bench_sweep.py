"""A whole preset as a sweep: ``run`` on ``local`` (one process, lock-step batches) against the
``processes`` backend with 2 workers (groups of repetitions advancing in workers), and against
the first release's loop (one repetition after the other, one batch per repetition).

Run from the repository root on an otherwise idle machine::

    python benchmarks/bench_sweep.py                  # pole-balancing, 8 repetitions: ~10 minutes
    python benchmarks/bench_sweep.py --repetitions 2  # ~3 minutes

Checks that both backends write byte-identical metrics.csv before reporting times. Times are
of ``run`` without its report (figures and summary.md are the same work on every backend),
so they include metrics.csv, every per-round checkpoint and, for processes, starting the
pool. The sequential baseline is ``advance`` on one job at a time (what ``run`` did before
jobs ran in lock-step), without any files, timed on the same settings in this process.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from dataclasses import replace

import numpy as np

from policysearch.experiments import load_preset, run
from policysearch.experiments import runner
from policysearch.experiments.jobs import advance, new_job
from _common import cpu_model  # noqa: E402  (run as a script from the repo root)


def sequential_seconds(config) -> float:
    """One repetition after the other, each with its own batches (the first release's loop)."""
    start = time.perf_counter()
    for index, setting in enumerate(config.settings):
        for rep in range(setting.repetitions):
            job = new_job(config.settings, index, rep)
            while not job.done:
                advance([job], config.settings, 1, on_divergence=config.on_divergence)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--preset", default="pole-balancing")
    parser.add_argument("--repetitions", type=int, default=8)
    args = parser.parse_args()
    config = load_preset(args.preset)
    config = replace(config, settings=tuple(replace(s, repetitions=args.repetitions) for s in config.settings))
    print(f"machine: {cpu_model()}, {os.cpu_count()} cores; Python {sys.version.split()[0]}, numpy {np.__version__}")
    print(f"preset {args.preset}, {args.repetitions} repetitions per setting "
          f"({sum(s.repetitions for s in config.settings)} jobs); run times without the report\n")
    runner._write_report = lambda result, show_progress: None  # the report is the same work on every backend
    times, metrics = {}, {}
    with tempfile.TemporaryDirectory() as out:
        for name, kwargs in (("local", {}), ("processes x2", {"backend": "processes", "workers": 2})):
            start = time.perf_counter()
            result = run(config, os.path.join(out, name.split()[0]), show_progress=False, **kwargs)
            times[name] = time.perf_counter() - start
            metrics[name] = (result.run_dir / "metrics.csv").read_bytes()
    assert metrics["local"] == metrics["processes x2"], "the backends wrote different numbers"
    times["sequential (first release's loop, no files)"] = sequential_seconds(config)
    base = times["sequential (first release's loop, no files)"]
    print("| how | seconds | speed-up vs sequential |")
    print("|---|---|---|")
    for name, seconds in times.items():
        print(f"| {name} | {seconds:.1f} | {base / seconds:.2f}x |")
    print(f"\nprocesses x2 vs local: {times['local'] / times['processes x2']:.2f}x "
          f"(parallel efficiency {times['local'] / (2 * times['processes x2']):.2f})")


if __name__ == "__main__":
    main()
