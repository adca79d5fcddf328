"""Package names imported on first use (PEP 562): ``import policysearch.experiments`` or
``policysearch.search`` costs nothing until a name is used, so the CLI and a run of one optimizer
do not import every module's neighbours (scipy.optimize, matplotlib, ...)."""

from __future__ import annotations

import importlib
import sys


def lazy_exports(package: str, where: dict[str, str]):
    """``(__getattr__, __dir__)`` for the module ``package``: ``where`` maps each exported name to
    the module that defines it. Each lookup reads the name from that module (a dict lookup once it
    is imported), so a test that patches the defining module patches the package's name too."""

    def __getattr__(name: str):
        if name not in where:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        return getattr(importlib.import_module(where[name]), name)

    def __dir__() -> list[str]:
        return sorted(set(where) | set(vars(sys.modules[package])))

    return __getattr__, __dir__
