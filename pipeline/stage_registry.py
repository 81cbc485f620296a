"""The stages: every module in ``stages/`` that declares ``STAGE``, and their dependency order.

Imports nothing of the stage runner (pipeline.stage) nor of the config loader (pipeline.config),
so both can use it: the loader asks it which dataclass a config section is, the runner which
stages come before which.
"""
from __future__ import annotations

import importlib
import pkgutil
from typing import Any, Iterable

from pipeline.checks import ConfigError


def registry() -> dict[str, Any]:
    """Every module in ``stages/`` that declares STAGE, keyed by stage name."""
    import stages

    mods = {}
    for info in pkgutil.iter_modules(stages.__path__):
        mod = importlib.import_module(f"stages.{info.name}")
        if hasattr(mod, "STAGE"):
            mods[mod.STAGE.name] = mod
    return mods


def topological_order(mods: dict[str, Any], names: Iterable[str] | None = None) -> list[str]:
    """`names` (default: every stage) and all their upstream stages, in dependency order."""
    order: list[str] = []

    def visit(name, path=()):
        if name in path:
            raise ConfigError(f"stage dependency cycle: {' -> '.join(path + (name,))}")
        if name in order:
            return
        if name not in mods:
            raise ConfigError(f"unknown stage {name!r}; stages: {sorted(mods)}")
        for dep in mods[name].STAGE.inputs:
            visit(dep, path + (name,))
        order.append(name)

    for n in (sorted(mods) if names is None else names):
        visit(n)
    return order
