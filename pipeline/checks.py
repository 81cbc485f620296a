"""Value checks shared by every config dataclass and by the slim planner.

Kept free of omegaconf / hydra (and of anything but the standard library) so that
`pipeline.planner` and the formulations it imports can validate their inputs without pulling in
the offline stack; `pipeline.config` re-exports both names.
"""
from __future__ import annotations

import math
from numbers import Real


class ConfigError(ValueError):
    """A config value is missing, unknown, of the wrong type or out of range."""


def _bounds(lo, hi) -> str:
    parts = ([f">= {lo}"] if lo is not None else []) + ([f"<= {hi}"] if hi is not None else [])
    return " and ".join(parts)


def check_finite(key: str, value) -> None:
    """NaN and +-inf compare False with everything, so every range check would let them
    through: reject them first (a non-finite setting is never meant)."""
    if isinstance(value, Real) and not isinstance(value, bool) and not math.isfinite(value):
        raise ConfigError(f"{key}: got {value!r}; must be a finite number")


def check_range(key: str, value, lo=None, hi=None, choices=None) -> None:
    """Fail naming `key` and the allowed values when `value` is outside them (NaN/inf never pass)."""
    if choices is not None and value not in choices:
        raise ConfigError(f"{key}: got {value!r}; allowed: {list(choices)}")
    if lo is None and hi is None:
        if choices is None:
            check_finite(key, value)
        return
    if isinstance(value, bool) or not isinstance(value, Real):
        raise ConfigError(f"{key}: got {value!r}; must be a number {_bounds(lo, hi)}")
    if not math.isfinite(value):
        raise ConfigError(f"{key}: got {value!r}; must be a finite number {_bounds(lo, hi)}")
    if lo is not None and value < lo:
        raise ConfigError(f"{key}: got {value!r}; must be {_bounds(lo, hi)}")
    if hi is not None and value > hi:
        raise ConfigError(f"{key}: got {value!r}; must be {_bounds(lo, hi)}")


def check_unique(key: str, values) -> None:
    """Repeated entries would give duplicate task ids long after the inputs were built."""
    seen, dup = [], []
    for v in values:
        (dup if v in seen else seen).append(v)
    if dup:
        raise ConfigError(f"{key}: {dup[0]!r} is given more than once; list each value once")
