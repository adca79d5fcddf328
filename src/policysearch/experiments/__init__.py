"""The loop that joins tasks and optimizers: repetitions, seeds, run directories, reports."""

from policysearch.experiments.config import (
    ExperimentConfig,
    Setting,
    load_config,
    load_preset,
    preset_names,
    quick_version,
)
from policysearch.experiments.backends import make_backend
from policysearch.experiments.runner import RunResult, SettingResult, load_run, resume, run

__all__ = [
    "ExperimentConfig",
    "RunResult",
    "Setting",
    "SettingResult",
    "load_config",
    "load_preset",
    "load_run",
    "preset_names",
    "quick_version",
    "run",
    "make_backend",
    "resume",
]
