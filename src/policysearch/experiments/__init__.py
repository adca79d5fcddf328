"""The loop that joins tasks and optimizers: repetitions, seeds, run directories, reports.

Names are imported on first use, so ``policysearch --help`` does not pay for numpy's
neighbours (scipy, matplotlib, gymnasium).
"""

import importlib

_EXPORTS = {
    "ExperimentConfig": "config",
    "Setting": "config",
    "load_config": "config",
    "load_preset": "config",
    "preset_names": "config",
    "quick_version": "config",
    "make_backend": "backends",
    "RunResult": "results",
    "SettingResult": "results",
    "load_run": "results",
    "resume": "runner",
    "run": "runner",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module 'policysearch.experiments' has no attribute {name!r}")
    return getattr(importlib.import_module(f"policysearch.experiments.{_EXPORTS[name]}"), name)


def __dir__():
    return __all__
