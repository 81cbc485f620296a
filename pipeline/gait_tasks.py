"""Gait-search task set (thesis ch. 9.3.3): speed v, cycle duration T, slope, objective."""
from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np
import pyarrow as pa

from pipeline.checks import ConfigError, check_range, check_unique

MODELS = ("half_cheetah", "anymal")
OBJECTIVES = ("J1", "J2", "J3")  # eq. 36, 37, 38
SAMPLINGS = ("grid", "uniform")
SPLITS = ("train", "test", "calibration")

GAIT_TASK_SCHEMA = pa.schema([
    ("task_id", pa.string()),
    ("model", pa.string()),
    ("objective", pa.string()),
    ("slope_deg", pa.float64()),
    ("v", pa.float64()),  # forward speed along the slope [m/s]
    ("T", pa.float64()),  # cycle duration [s]
    ("split", pa.string()),
])


@dataclass
class GaitTasksConfig:
    """Config group `gait_tasks/` (half-cheetah defaults from the thesis figures)."""

    models: list[str] = field(default_factory=lambda: ["half_cheetah"])
    objectives: list[str] = field(default_factory=lambda: ["J1", "J2"])
    slopes_deg: list[float] = field(default_factory=lambda: [0.0, 20.0])
    sampling: str = "grid"
    n_speeds: int = 12  # grid
    n_durations: int = 7  # grid
    n_samples: int = 100  # uniform
    speed_min: float = 0.1
    speed_max: float = 2.3
    duration_min: float = 0.4
    duration_max: float = 1.6
    test_fraction: float = 0.2  # held out for the gait-map classifier (when n_test_random = 0)
    # independent held-out tasks (ours): per (model, slope, objective), tasks drawn
    # uniformly in the (v, T) box from `heldout_seed` (no grid uses it): `n_calibration_random`
    # for the map's temperature scaling (split "calibration"), then `n_test_random` scored only
    # (split "test"). With n_test_random > 0 every grid task is "train" (the map sees them all).
    n_test_random: int = 0
    n_calibration_random: int = 0
    heldout_seed: int = 9191
    # further task groups with their own ranges (ours): each a dict of the fields above that
    # replace this section's for that group, e.g. the demo's ANYmal map
    # {models: [anymal], objectives: [J3], slopes_deg: [0.0], speed_min: 0.2, ...}
    extra_groups: list = field(default_factory=list)

    def __post_init__(self):
        if not self.models:
            raise ConfigError(f"gait_tasks.models: name at least one of {list(MODELS)}")
        for m in self.models:
            check_range("gait_tasks.models", m, choices=MODELS)
        if not self.objectives:
            raise ConfigError(f"gait_tasks.objectives: name at least one of {list(OBJECTIVES)}")
        for o in self.objectives:
            check_range("gait_tasks.objectives", o, choices=OBJECTIVES)
        if not self.slopes_deg:
            raise ConfigError("gait_tasks.slopes_deg: give at least one slope angle")
        for s in self.slopes_deg:
            check_range("gait_tasks.slopes_deg", s, lo=-45.0, hi=45.0)
        check_range("gait_tasks.sampling", self.sampling, choices=SAMPLINGS)
        check_range("gait_tasks.n_speeds", self.n_speeds, lo=1)
        check_range("gait_tasks.n_durations", self.n_durations, lo=1)
        check_range("gait_tasks.n_samples", self.n_samples, lo=1)
        check_range("gait_tasks.speed_min", self.speed_min, lo=0.0)
        check_range("gait_tasks.duration_min", self.duration_min, lo=0.05)
        check_range("gait_tasks.test_fraction", self.test_fraction, lo=0.0, hi=1.0)
        check_range("gait_tasks.n_test_random", self.n_test_random, lo=0, hi=100000)
        check_range("gait_tasks.n_calibration_random", self.n_calibration_random, lo=0, hi=100000)
        check_range("gait_tasks.heldout_seed", self.heldout_seed, lo=0)
        if self.n_calibration_random > 0 and self.n_test_random == 0:
            raise ConfigError("gait_tasks.n_calibration_random > 0 needs gait_tasks.n_test_random > 0 "
                              "(calibration tasks come with an independent test set)")
        if self.speed_min > self.speed_max:
            raise ConfigError(f"gait_tasks.speed_min ({self.speed_min}) must be <= gait_tasks.speed_max ({self.speed_max})")
        if self.duration_min > self.duration_max:
            raise ConfigError(f"gait_tasks.duration_min ({self.duration_min}) must be <= "
                              f"gait_tasks.duration_max ({self.duration_max})")
        check_range("gait_tasks.speed_max", self.speed_max, lo=self.speed_min)
        check_range("gait_tasks.duration_max", self.duration_max, lo=self.duration_min)
        # repeated values would give the same task ids (found only after inputs were built)
        check_unique("gait_tasks.models", self.models)
        check_unique("gait_tasks.objectives", self.objectives)
        check_unique("gait_tasks.slopes_deg", [f"{s:g}" for s in self.slopes_deg])
        for i, g in enumerate(self.extra_groups or []):
            self.group(i)  # validates names and ranges of the group's fields
        if self.sampling == "grid":  # ids keep 4 decimals of v and T: grid points must differ there
            for name, lo, hi, n in (("speed", self.speed_min, self.speed_max, self.n_speeds),
                                    ("duration", self.duration_min, self.duration_max, self.n_durations)):
                if n > 1 and (hi - lo) / (n - 1) < 1e-4:
                    raise ConfigError(f"gait_tasks.n_{name}s: {n} grid points between gait_tasks.{name}_min "
                                      f"{lo} and gait_tasks.{name}_max {hi} are closer than 1e-4 (the same "
                                      f"task ids); use n_{name}s=1 or widen the range")


def _group(self, i: int) -> "GaitTasksConfig":
    """Extra group i as a full config (this section's fields with the group's on top)."""
    over = dict(self.extra_groups[i] or {})
    base = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "extra_groups"}
    unknown = sorted(set(over) - set(base))
    if unknown:
        raise ConfigError(f"gait_tasks.extra_groups[{i}]: unknown field(s) {unknown}; allowed: {sorted(base)}")
    try:
        return GaitTasksConfig(**{**base, **{k: (list(v) if isinstance(v, (list, tuple)) or
                                                 type(v).__name__ == "ListConfig" else v)
                                             for k, v in over.items()}})
    except ConfigError as e:
        raise ConfigError(f"gait_tasks.extra_groups[{i}]: {e}") from None


GaitTasksConfig.group = _group


def task_descriptors(cfg: GaitTasksConfig, rng: np.random.Generator) -> np.ndarray:
    """(v, T) pairs: a full grid, or uniform samples of the task-descriptor box."""
    if cfg.sampling == "grid":
        vs = np.linspace(cfg.speed_min, cfg.speed_max, cfg.n_speeds)
        Ts = np.linspace(cfg.duration_min, cfg.duration_max, cfg.n_durations)
        return np.array([(v, T) for v in vs for T in Ts])
    return np.column_stack([rng.uniform(cfg.speed_min, cfg.speed_max, cfg.n_samples),
                            rng.uniform(cfg.duration_min, cfg.duration_max, cfg.n_samples)])


def heldout_descriptors(cfg: GaitTasksConfig) -> tuple[np.ndarray, list]:
    """(v, T) of the independent calibration + test tasks and their splits: uniform in the box,
    from the generator seeded by `heldout_seed` alone (not the stage seed, not the grid)."""
    n_cal, n_test = int(cfg.n_calibration_random), int(cfg.n_test_random)
    rng = np.random.default_rng([int(cfg.heldout_seed), 16])
    n = n_cal + n_test
    vt = np.column_stack([rng.uniform(cfg.speed_min, cfg.speed_max, n),
                          rng.uniform(cfg.duration_min, cfg.duration_max, n)]).reshape(n, 2)
    return vt, ["calibration"] * n_cal + ["test"] * n_test


def gait_task_rows(cfg: GaitTasksConfig, rng: np.random.Generator) -> list[dict]:
    """One row per (model, slope, objective, v, T); the same (v, T) set for every case; then the
    rows of each extra group (its own ranges)."""
    rows = _group_rows(cfg, rng)
    for i in range(len(cfg.extra_groups or [])):
        rows += _group_rows(cfg.group(i), rng)
    ids = [r["task_id"] for r in rows]
    if len(set(ids)) != len(ids):
        dup = sorted({t for t in ids if ids.count(t) > 1})[:3]
        raise ConfigError(f"gait_tasks.extra_groups: tasks repeat another group's (v, T, model, objective, "
                          f"slope), e.g. {dup}; give each group its own model/objective/slope or ranges")
    return rows


def _group_rows(cfg: GaitTasksConfig, rng: np.random.Generator) -> list[dict]:
    vt = task_descriptors(cfg, rng)
    split = np.where(rng.uniform(size=len(vt)) < cfg.test_fraction, "test", "train")
    if cfg.n_test_random > 0:  # an independent test set: the grid is all training data
        split = np.array(["train"] * len(vt))
    hv, hs = heldout_descriptors(cfg) if cfg.n_test_random > 0 else (np.zeros((0, 2)), [])
    rows = []
    for model in cfg.models:
        for slope in cfg.slopes_deg:
            for obj in cfg.objectives:
                for (v, T), sp in zip(vt, split):
                    rows.append({
                        "task_id": f"{model}-{obj}-slope{slope:g}-v{v:.4f}-T{T:.4f}",
                        "model": model, "objective": obj, "slope_deg": float(slope),
                        "v": float(v), "T": float(T), "split": str(sp),
                    })
                for i, ((v, T), sp) in enumerate(zip(hv, hs)):
                    rows.append({
                        "task_id": f"{model}-{obj}-slope{slope:g}-{sp[:3]}{i:03d}-v{v:.4f}-T{T:.4f}",
                        "model": model, "objective": obj, "slope_deg": float(slope),
                        "v": float(v), "T": float(T), "split": sp,
                    })
    return rows
