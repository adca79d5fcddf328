"""Start-up time of the ``policysearch`` command against a bare Python interpreter.

``policysearch --help`` and ``policysearch list`` import only what parsing needs (numpy and
gymnasium, which registers the environments); scipy, matplotlib, tqdm and the optimizers are
imported by the commands that use them. Each command runs in a fresh interpreter, best of N.

    python benchmarks/bench_cli_start.py [--repeats 7]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys

import numpy as np

from _common import best_time, cpu_model  # noqa: E402  (run as a script from the repo root)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    print(f"machine: {cpu_model()}, {os.cpu_count()} cores; Python {sys.version.split()[0]}, numpy {np.__version__}")

    def command(*argv):
        return lambda: subprocess.run([sys.executable, *argv], check=True, stdout=subprocess.DEVNULL)

    bare = best_time(command("-c", "pass"), args.repeats)
    numpy_only = best_time(command("-c", "import numpy"), args.repeats)
    print(f"python -c pass:            {bare * 1e3:7.1f} ms")
    print(f"python -c 'import numpy':  {numpy_only * 1e3:7.1f} ms")
    for argv in (["--help"], ["list"], ["run", "--help"]):
        seconds = best_time(command("-m", "policysearch.cli", *argv), args.repeats)
        print(f"policysearch {' '.join(argv):12s} {seconds * 1e3:7.1f} ms = {seconds / bare:4.1f}x bare python, "
              f"{seconds / numpy_only:4.1f}x importing numpy")


if __name__ == "__main__":
    main()
