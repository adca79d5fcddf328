"""The loop that joins tasks and optimizers: repetitions, seeds, run directories, reports.

Names are imported on first use, so ``policysearch --help`` does not pay for numpy's
neighbours (scipy, matplotlib, gymnasium).
"""

from policysearch._lazy import lazy_exports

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
__getattr__, __dir__ = lazy_exports(__name__, {name: f"{__name__}.{module}" for name, module in _EXPORTS.items()})
