"""Run every benchmark and write ``benchmarks/RESULTS.md``: each one's baseline, its result (a ratio
against that baseline, measured in the same process) and its full output, with the machine.

    python benchmarks/run_all.py            # the quick variants (~15 min on 2 cores)
    python benchmarks/run_all.py --full     # the full ones (hours: the preset floors simulate minutes each)
    python benchmarks/run_all.py bench_cartpole bench_ball_throw   # some of them

Each benchmark runs in a fresh interpreter, one after the other (timings on a shared machine vary:
RESULTS.md says when and where they were taken). The result column is the benchmark's lines that
start with ``result:`` or, without them, its last line.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

from _common import cpu_model  # noqa: E402  (run as a script from the repo root)

HERE = Path(__file__).resolve().parent

# (script, its baseline, quick arguments, full arguments)
BENCHMARKS = [
    ("bench_ball_throw", "per-sample loops of the same equations (numpy; floats)", ["--quick"], []),
    ("bench_cartpole", "the compiled kernel at N = 1000, PyBrain's 17 ms/episode, the gym env loop", ["--quick"], []),
    ("bench_preset_floors", "the presets' rollouts simulated alone in batches of 1,000", ["--iterations", "5"], []),
    ("bench_preset_floors", "the ball-catching preset's episodes simulated alone", ["--preset", "ball-catching",
     "--iterations", "1", "--repetitions", "4", "--batch", "100"], ["--preset", "ball-catching", "--iterations", "2",
                                                                     "--repetitions", "10"]),
    ("bench_optimizers_preset", "the optimizers preset's rollouts and function evaluations alone", ["--only", "main"], []),
    ("bench_optimizers", "a 50-rollout ball-throw batch", ["--quick"], []),
    ("bench_cmaes", "pycma per generation", ["--quick"], []),
    ("bench_vs_pycma", "pycma's evaluations to target and time per generation", ["--quick"], []),
    ("bench_pgpe", "PGPE's PyBrain update at 1 and 5 pairs", ["--seeds", "3", "--seeds-one-pair", "1"], []),
    ("bench_backends", "one local call", ["--quick"], []),
    ("bench_memory", "RSS after the first tenth of the loop", ["--quick"], []),
    ("bench_cli_start", "python -c pass; import numpy", ["--repeats", "3"], []),
    ("bench_mujoco", "raw mj_step of the ball-bouncing model", ["--episodes", "16", "--repeats", "1"], []),
    ("bench_ball_catching", "raw mj_step of the ball-catching model", ["--episodes", "10", "--repeats", "1"], []),
    ("bench_biped_standing", "raw mj_step of the biped", ["--episodes", "4", "--repeats", "1"], []),
    ("bench_object_grasping", "raw mj_step; a raw replay of the same episodes", ["--episodes", "10", "--repeats", "1"], []),
    ("bench_ball_bouncing_preset", "the ball-bouncing preset's physics floor", None, []),
    ("bench_robot_benchmarks_preset", "the robot-benchmarks preset's physics floor", ["--iterations", "1"], []),
]


def result_lines(output: str) -> str:
    lines = [line.strip() for line in output.splitlines() if line.strip()]
    marked = [line[len("result:"):].strip() for line in lines if line.lower().startswith("result:")]
    return "; ".join(marked) if marked else (lines[-1] if lines else "(no output)")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", help="benchmarks to run (default: all)")
    parser.add_argument("--full", action="store_true", help="the full variants instead of the quick ones")
    parser.add_argument("--output", default=str(HERE / "RESULTS.md"))
    args = parser.parse_args(argv)
    chosen = [b for b in BENCHMARKS if not args.names or b[0] in args.names]
    unknown = set(args.names) - {b[0] for b in BENCHMARKS}
    if unknown:
        parser.error(f"unknown benchmarks {sorted(unknown)}; known: {', '.join(b[0] for b in BENCHMARKS)}")
    import numpy

    machine = (f"{cpu_model()}, {os.cpu_count()} cores; {platform.system()} {platform.release()}; Python "
               f"{sys.version.split()[0]}, numpy {numpy.__version__}")
    rows, sections = [], []
    for name, baseline, quick, full in chosen:
        arguments = full if args.full else quick
        if arguments is None:  # no quick variant: minutes of physics
            rows.append(f"| `{name}` | {baseline} | skipped in the quick run (`--full`) | |")
            continue
        command = [sys.executable, str(HERE / f"{name}.py"), *arguments]
        print(f"running {name} {' '.join(arguments)}", flush=True)
        start = time.perf_counter()
        done = subprocess.run(command, capture_output=True, text=True, cwd=HERE.parent)
        seconds = time.perf_counter() - start
        output = done.stdout + (f"\n[stderr]\n{done.stderr[-3000:]}" if done.returncode else "")
        result = result_lines(done.stdout) if done.returncode == 0 else f"FAILED (exit {done.returncode})"
        rows.append(f"| `{name} {' '.join(arguments)}` | {baseline} | {result} | {seconds:.0f} |")
        sections += [f"## {name} {' '.join(arguments)}", "", "```", output.rstrip(), "```", ""]
    stamp = dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    text = "\n".join([
        "# Benchmark results", "",
        f"Written by `python benchmarks/run_all.py{' --full' if args.full else ''}` on {stamp}.", "",
        f"**Machine:** {machine}. Each benchmark compares against its baseline in the same process; "
        "absolute times on a shared machine vary by 25-35 % between runs, the ratios less.", "",
        "| benchmark | baseline | result | s |", "|---|---|---|---|", *rows, "", *sections])
    Path(args.output).write_text(text + "\n")
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
