"""Config loading and validation (Hydra compose + typed sections).

Every config section is a dataclass owned by the module that uses it; `section()` turns the
composed OmegaConf node into that dataclass, rejecting unknown keys and wrong types (OmegaConf)
and out-of-range values (the dataclass's `__post_init__`), always naming the offending key.
"""
from __future__ import annotations

import dataclasses
import typing
from pathlib import Path
from typing import Any, TypeVar

from omegaconf import DictConfig, OmegaConf, open_dict
from omegaconf.errors import OmegaConfBaseException

from pipeline.checks import ConfigError, check_finite, check_range, check_unique  # noqa: F401  (re-exported)

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"
T = TypeVar("T")


def section(cfg: DictConfig, key: str, cls: type[T]) -> T:
    """Validate `cfg[key]` against dataclass `cls` and return an instance."""
    if key not in cfg:
        raise ConfigError(f"missing config section {key!r}")
    node = cfg[key]
    _check_keys(node, cls, key)
    try:
        schema = OmegaConf.structured(cls)
        # a dict-valued setting replaces the dataclass default instead of being merged into it
        # (else `terrain=flat` would sample flat terrains plus the default's moderate ones)
        for f in dataclasses.fields(cls):
            if (OmegaConf.is_dict(node) and f.name in node and OmegaConf.is_dict(node[f.name])
                    and OmegaConf.get_type(schema, f.name) is dict):
                schema[f.name] = {}
        merged = OmegaConf.merge(schema, node)
        _check_finite(merged, key)
        obj = OmegaConf.to_object(merged)
    except ConfigError:
        raise
    except OmegaConfBaseException as e:
        full_key = f"{key}.{e.full_key}" if getattr(e, "full_key", None) else key
        msg = str(e).splitlines()[0]
        fields = [f.name for f in dataclasses.fields(cls)]
        raise ConfigError(f"{full_key}: {msg} (allowed keys in {key!r}: {fields})") from None
    return obj


def _dataclass_of(tp) -> type | None:
    return tp if isinstance(tp, type) and dataclasses.is_dataclass(tp) else None


def _check_keys(node: Any, cls: type, path: str) -> None:
    """Unknown keys, named with their full path (list entries included: `rollouts.runs[0].familes`)
    and the keys allowed at that place."""
    if not OmegaConf.is_dict(node):
        return
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    for k in node.keys():
        if k not in names:
            raise ConfigError(f"{path}.{k}: unknown key; allowed keys in {path!r}: {names}")
        tp = hints.get(k)
        sub = _dataclass_of(tp)
        if sub is not None:
            _check_keys(node[k], sub, f"{path}.{k}")
        elif typing.get_origin(tp) in (list, tuple) and typing.get_args(tp):
            item = _dataclass_of(typing.get_args(tp)[0])
            value = node._get_node(k)
            if item is not None and OmegaConf.is_list(value):
                for i, v in enumerate(value):
                    _check_keys(v, item, f"{path}.{k}[{i}]")


def _check_finite(node: Any, path: str) -> None:
    """Every numeric setting, nested ones included, is finite: NaN/inf pass every range check."""
    if OmegaConf.is_dict(node):
        for k in node.keys():
            _check_finite(node._get_node(k), f"{path}.{k}")
    elif OmegaConf.is_list(node):
        for i in range(len(node)):
            _check_finite(node._get_node(i), f"{path}[{i}]")
    else:
        value = node._value() if OmegaConf.is_config(node) or hasattr(node, "_value") else node
        check_finite(path, value)


def compose(overrides: list[str] | None = None, config_name: str = "config") -> DictConfig:
    """Compose the Hydra config (configs/config.yaml) with command-line style overrides."""
    from hydra import compose as hydra_compose, initialize_config_dir
    from hydra.errors import HydraException

    overrides = list(overrides or [])
    try:
        with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
            cfg = hydra_compose(config_name=config_name, overrides=overrides)
        replace_dict_overrides(cfg, overrides)
    except HydraException as e:
        msg = str(e)
        if msg.startswith("Could not override"):
            key = msg.split("'")[1]
            fixed = _as_addition(overrides, key)
            if fixed is not None:  # a setting of the section's dataclass the YAML files do not list
                return compose(fixed, config_name)
            msg = f"{key}: unknown config key. " + _allowed_near(key, config_name)
        elif msg.startswith("Error merging override") and e.__cause__ is not None:
            # Hydra keeps the reason (wrong type, not a dict, ...) in the cause only
            reason = str(e.__cause__).splitlines()[0]
            msg = f"{msg}: {reason}"
        raise ConfigError(msg) from None
    except OmegaConfBaseException as e:
        raise ConfigError(str(e).splitlines()[0]) from None
    return cfg


def _as_addition(overrides: list[str], key: str) -> list[str] | None:
    """`overrides` with `key=...` turned into `+key=...` when `key` is a field of its section's
    dataclass (e.g. gait_search.per_model, absent from configs/solver/bonmin.yaml): a legal
    setting is not an unknown key. None when it is not such a field."""
    section_key, _, leaf = key.partition(".")
    if not leaf or "." in leaf:
        return None
    try:  # the registry imports neither this module nor the stage runner (no import circle)
        from pipeline.stage_registry import registry

        classes = {cls for m in registry().values() for k, cls in m.STAGE.config.items() if k == section_key}
    except Exception:  # noqa: BLE001 - no registry (a bare checkout): keep Hydra's verdict
        return None
    if not any(leaf in {f.name for f in dataclasses.fields(c)} for c in classes):
        return None
    out = [f"+{o}" if o.split("=", 1)[0] == key else o for o in overrides]
    return out if out != overrides else None


def replace_dict_overrides(cfg: DictConfig, overrides: list[str]) -> None:
    """`key={a: 1}` on the command line sets the dict, as the same override of a list or a
    number does; Hydra merges it into the composed dict, so `terrain.counts={moderate: 3}`
    silently kept `large: 10` and `terrain.counts={}` kept every count."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    for o in OverridesParser.create().parse_overrides(overrides):
        if o.is_delete() or o.package is not None or o.is_sweep_override():
            continue
        value = o.value()
        if isinstance(value, dict) and OmegaConf.select(cfg, o.key_or_group) is not None \
                and OmegaConf.is_dict(OmegaConf.select(cfg, o.key_or_group)):
            with open_dict(cfg):
                OmegaConf.update(cfg, o.key_or_group, value, merge=False)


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
