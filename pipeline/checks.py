"""Value checks shared by every config dataclass and by the slim planner.

Kept free of omegaconf / hydra (and of anything but the standard library) so that
`pipeline.planner` and the formulations it imports can validate their inputs without pulling in
the offline stack; `pipeline.config` re-exports both names.
"""
from __future__ import annotations


class ConfigError(ValueError):
    """A config value is missing, unknown, of the wrong type or out of range."""


def check_range(key: str, value, lo=None, hi=None, choices=None) -> None:
    """Fail naming `key` and the allowed values when `value` is outside them."""
    if choices is not None and value not in choices:
        raise ConfigError(f"{key}: got {value!r}; allowed: {list(choices)}")
    if lo is not None and value < lo:
        raise ConfigError(f"{key}: got {value!r}; must be >= {lo}" + (f" and <= {hi}" if hi is not None else ""))
    if hi is not None and value > hi:
        raise ConfigError(f"{key}: got {value!r}; must be <= {hi}" + (f" and >= {lo}" if lo is not None else ""))
