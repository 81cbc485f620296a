"""Config loading and validation (Hydra compose + typed sections).

Every config section is a dataclass owned by the module that uses it; `section()` turns the
composed OmegaConf node into that dataclass, rejecting unknown keys and wrong types (OmegaConf)
and out-of-range values (the dataclass's `__post_init__`), always naming the offending key.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, TypeVar

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from pipeline.checks import ConfigError, check_range  # noqa: F401  (re-exported)

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"
T = TypeVar("T")


def section(cfg: DictConfig, key: str, cls: type[T]) -> T:
    """Validate `cfg[key]` against dataclass `cls` and return an instance."""
    if key not in cfg:
        raise ConfigError(f"missing config section {key!r}")
    node = cfg[key]
    try:
        schema = OmegaConf.structured(cls)
        merged = OmegaConf.merge(schema, node)
        obj = OmegaConf.to_object(merged)
    except ConfigError:
        raise
    except OmegaConfBaseException as e:
        full_key = f"{key}.{e.full_key}" if getattr(e, "full_key", None) else key
        msg = str(e).splitlines()[0]
        fields = [f.name for f in dataclasses.fields(cls)]
        raise ConfigError(f"{full_key}: {msg} (allowed keys in {key!r}: {fields})") from None
    return obj


def compose(overrides: list[str] | None = None, config_name: str = "config") -> DictConfig:
    """Compose the Hydra config (configs/config.yaml) with command-line style overrides."""
    from hydra import compose as hydra_compose, initialize_config_dir
    from hydra.errors import HydraException

    try:
        with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
            cfg = hydra_compose(config_name=config_name, overrides=list(overrides or []))
    except HydraException as e:
        msg = str(e)
        if msg.startswith("Could not override"):
            key = msg.split("'")[1]
            msg = f"{key}: unknown config key. " + _allowed_near(key, config_name)
        raise ConfigError(msg) from None
    except OmegaConfBaseException as e:
        raise ConfigError(str(e)) from None
    return cfg


def _allowed_near(key: str, config_name: str) -> str:
    """'allowed keys under X: [...]' for the deepest existing parent of a dotted key."""
    base = compose([], config_name)
    parts = key.split(".")
    node, parent = base, ""
    for p in parts[:-1]:
        if not OmegaConf.is_dict(node) or p not in node:
            break
        node, parent = node[p], f"{parent}.{p}" if parent else p
    keys = sorted(node.keys()) if OmegaConf.is_dict(node) else []
    return f"Allowed keys under {parent or 'the root'!r}: {keys}"


def to_container(node: Any) -> Any:
    """Plain python containers (for hashing / manifests)."""
    if isinstance(node, DictConfig) or OmegaConf.is_config(node):
        return OmegaConf.to_container(node, resolve=True)
    if dataclasses.is_dataclass(node):
        return dataclasses.asdict(node)
    return node
