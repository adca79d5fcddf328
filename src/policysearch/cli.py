"""The ``policysearch`` command: reproduce a named preset, or run one experiment from flags."""

from __future__ import annotations

import argparse
import sys
import tomllib
from dataclasses import replace

from policysearch.errors import PolicySearchError

EPILOG = "Every command writes a run directory (config.toml, metrics.csv, figures/, summary.md)."


def _parse_value(text: str):
    """A TOML value (number, bool, string, array); bare words are strings."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def _key_values(pairs: list[str], flag: str) -> dict:
    out = {}
    for pair in pairs or []:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise ValueError(f"{flag} expects KEY=VALUE, got {pair!r}")
        out[key.strip().replace("-", "_")] = _parse_value(value.strip())
    return out


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {value}")
    return value


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def _add_backend_flags(parser) -> None:
    from policysearch.experiments.backends import BACKENDS

    group = parser.add_argument_group("where rollouts run (the numbers are the same on every backend)")
    group.add_argument("--backend", choices=BACKENDS, default="local", help="local (default, in-process), processes (a local pool) or ray")
    group.add_argument("--workers", type=_positive_int, help="worker processes (default: the machine's cores; ray: the cluster's CPUs)")
    group.add_argument("--ray-address", metavar="HOST:PORT", help="join this Ray cluster instead of starting a local one (--backend ray)")
    group.add_argument("--chunk-seconds", type=_positive_float, default=0.1, metavar="S",
                       help="work per remote call when a batch is split (default 0.1; ~0.3 on a cluster)")


def build_parser() -> argparse.ArgumentParser:
    from policysearch.experiments.config import preset_names
    from policysearch.experiments.registry import OPTIMIZERS, STEP_LEARNERS, TASKS

    parser = argparse.ArgumentParser(
        prog="policysearch", description="Policy search over movement primitives.", epilog=EPILOG
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    rep = sub.add_parser("reproduce", help="run a named reproduction preset", description="Run a named preset and write its figures and summary.md.", epilog=EPILOG)
    rep.add_argument("preset", choices=preset_names(), help="preset name")
    rep.add_argument("--output", default="runs", help="parent folder of the run directory (default: runs)")
    rep.add_argument("--repetitions", type=_positive_int, help="override the repetitions of every setting")
    rep.add_argument("--iterations", type=_positive_int, help="override the iterations of every setting")
    rep.add_argument("--seed", type=int, help="override the base seed of every setting")
    rep.add_argument("--quick", action="store_true", help="a small run: 3 repetitions and seeds, dimensions <= 10")
    rep.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_backend_flags(rep)

    run = sub.add_parser("run", help="run one experiment from flags", description="Run one setting, e.g. policysearch run --baseline mean --learning-rate 0.4", epilog=EPILOG)
    run.add_argument("--config", help="a TOML file in the preset format (other flags are then ignored)")
    run.add_argument("--name", default="run", help="run name (default: run)")
    run.add_argument("--task", default="ball-throw", choices=sorted(TASKS), help="task (default: ball-throw)")
    run.add_argument("--task-option", action="append", metavar="KEY=VALUE", help="task constructor option, repeatable (e.g. release_step=40)")
    run.add_argument("--optimizer", default="policy-gradient", choices=sorted([*OPTIMIZERS, *STEP_LEARNERS]), help="optimizer (default: policy-gradient)")
    run.add_argument("--learning-rate", type=float, help="optimizer learning rate")
    run.add_argument("--baseline", choices=["none", "mean", "optimal"], help="policy-gradient baseline")
    run.add_argument("--samples", type=_positive_int, help="rollouts per iteration")
    run.add_argument("--learn-std", action="store_true", help="learn the exploration std as well")
    run.add_argument("--natural", action="store_true", help="natural gradient")
    run.add_argument("--option", action="append", metavar="KEY=VALUE", help="any other optimizer hyperparameter, repeatable (e.g. std_min=0.5)")
    std = run.add_mutually_exclusive_group()
    std.add_argument("--std", type=float, default=None, help="initial exploration std (default 5)")
    std.add_argument("--variance", type=float, default=None, help="initial exploration variance instead of std")
    run.add_argument("--initial-mean", type=float, default=0.0, help="initial mean of every parameter (default 0)")
    run.add_argument("--iterations", type=_positive_int, default=100, help="iterations (default 100)")
    run.add_argument("--repetitions", type=_positive_int, default=10, help="repetitions (default 10)")
    run.add_argument("--seed", type=int, default=0, help="base seed (default 0)")
    run.add_argument("--on-divergence", choices=["error", "stop"], default="error", help="stop a diverged repetition instead of failing (default: error)")
    run.add_argument("--output", default="runs", help="parent folder of the run directory (default: runs)")
    run.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_backend_flags(run)

    res = sub.add_parser("resume", help="continue an interrupted run from its last checkpoint",
                         description="Continue a run directory from checkpoints/state.json; the finished run equals an uninterrupted one exactly.", epilog=EPILOG)
    res.add_argument("run_dir", help="a run directory written by reproduce or run")
    res.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_backend_flags(res)

    report = sub.add_parser("report", help="redraw the figures and summary.md of a run directory", description="Rebuild figures/ and summary.md from a run directory's config.toml, metrics.csv and checkpoints/.")
    report.add_argument("run_dir", help="a run directory written by reproduce or run")

    sub.add_parser("list", help="list presets, tasks and optimizers", description="List what the other commands accept.")
    return parser


def _config_from_flags(args):
    from policysearch.experiments.config import ExperimentConfig, Setting, load_config

    if args.config:
        return load_config(args.config)
    options = _key_values(args.option, "--option")
    for flag, key in (("learning_rate", "learning_rate"), ("baseline", "baseline"), ("samples", "n_samples")):
        if getattr(args, flag) is not None:
            options[key] = getattr(args, flag)
    if args.learn_std:
        options["learn_std"] = True
    if args.natural:
        options["natural"] = True
    spread = {"initial_variance": args.variance} if args.variance is not None else {"initial_std": args.std if args.std is not None else 5.0}
    setting = Setting(
        key=args.name,
        task=args.task,
        task_options=_key_values(args.task_option, "--task-option"),
        optimizer=args.optimizer,
        optimizer_options=options,
        initial_mean=args.initial_mean,
        iterations=args.iterations,
        repetitions=args.repetitions,
        seed=args.seed,
        **spread,
    )
    return ExperimentConfig(name=args.name, settings=(setting,), on_divergence=args.on_divergence)


def _override(config, args):
    changes = {k: getattr(args, k) for k in ("repetitions", "iterations", "seed") if getattr(args, k) is not None}
    if not changes:
        return config
    return replace(config, settings=tuple(replace(s, **changes) for s in config.settings))


def _list() -> None:
    from policysearch.experiments.config import preset_names
    from policysearch.experiments.registry import EXPLORERS, OPTIMIZERS, STEP_LEARNERS, TASKS

    print("presets:      " + ", ".join(preset_names()))
    print("tasks:        " + ", ".join(TASKS))
    print("optimizers:   " + ", ".join(OPTIMIZERS))
    print("step-based:   " + ", ".join(STEP_LEARNERS) + " (cart-pole; --option exploration=" + "|".join(EXPLORERS) + ")")


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.command == "list":
            _list()
            return 0
        from policysearch.experiments import load_preset, run
        from policysearch.experiments.config import quick_version

        if args.command == "report":
            from policysearch.experiments.report import write_report
            from policysearch.experiments.runner import load_run

            result = load_run(args.run_dir)
            write_report(result)
        else:
            where = {"backend": args.backend, "workers": args.workers, "ray_address": args.ray_address,
                     "chunk_seconds": args.chunk_seconds, "show_progress": False if args.no_progress else None}
            if args.command == "resume":
                from policysearch.experiments import resume

                result = resume(args.run_dir, **where)
            else:
                if args.command == "reproduce":
                    config = load_preset(args.preset)
                    config = _override(quick_version(config) if args.quick else config, args)
                else:
                    config = _config_from_flags(args)
                result = run(config, args.output, **where)
    except (PolicySearchError, ValueError, OSError) as exc:
        print(f"policysearch: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        where = getattr(exc, "run_dir", "RUN_DIR")
        print(f"policysearch: interrupted; every finished round is saved: continue with 'policysearch resume {where}'",
              file=sys.stderr)
        return 130
    print(f"summary: {result.summary_path}")
    for path in result.figures:
        if path.suffix == ".png":
            print(f"figure:  {path}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
