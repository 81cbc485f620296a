"""The run-wide config sections (parallel, paths) and the check of a whole config before any
work: top-level keys, each stage's sections, sizes, the initial state, selections across sections.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable

import numpy as np
from omegaconf import DictConfig

from pipeline.config import ConfigError, check_range, check_unique, section
from pipeline.stage_registry import registry, topological_order

if TYPE_CHECKING:
    from pipeline.stage import Stage

REPO_ROOT = Path(__file__).resolve().parent.parent
BASE_KEYS = {"seed", "force", "paths", "parallel", "progress", "verify", "hydra", "cluster", "check_sizes",
             "rti"}  # rti: read by no stage (benchmarks.rhp), checked below
# upper bounds on the settings that size the work (10-100x the thesis scale of experiment=paper):
# beyond them a value is a typo (terrain.n_steps=100000000 takes 1 GB per worker before failing);
# a cluster run past them says so with `+check_sizes=false`. "a.b.*": every value of a dict,
# "a.b[]": every entry of a list.
SIZE_LIMITS = {
    "terrain.n_steps": 1000, "terrain.counts.*": 100_000, "terrain.test_counts.*": 100_000,
    "kinematics.n_samples": 1_000_000, "kinematics.max_tries_factor": 10_000,
    "gait_tasks.n_speeds": 1000, "gait_tasks.n_durations": 1000,
    "gait_search.n_restarts": 10_000, "gait_search.n_phases": 12, "gait_search.knots_per_phase": 100,
    "rhp.max_cycles": 1000, "formulation.knots_per_phase": 100, "solver.max_iter": 100_000,
    "oracle.epochs": 100_000, "oracle.hidden[]": 4096, "oracle.batch_size": 1_000_000,
    "augment.iterations": 100, "augment.max_recovery_cycles": 1000,
    "gait_map.hidden_layers[]": 4096, "gait_map.max_iter": 1_000_000,
    "validate.n_episodes": 10_000, "validate.max_cycles": 1000,
    "ground_truth.max_terrains_per_family": 100_000, "lg_rollouts.max_terrains_per_family": 100_000,
    "rollouts.max_terrains_per_family": 100_000,
}
VERIFY_MODES = ("full", "fast")  # every read of an artifact: size + sha256, or size only


@dataclass
class ParallelConfig:
    n_jobs: int = -1  # joblib convention: -1 = all cores
    max_failure_fraction: float = 0.0  # the stage fails at the end if more tasks than this fail
    # "i/n" (cluster array jobs): run only every n-th task from the i-th of the stage's first
    # task map into the shared staging folder and stop; a final run without it publishes.
    partition: str = ""

    def __post_init__(self):
        if self.n_jobs == 0 or self.n_jobs < -1:
            raise ConfigError(f"parallel.n_jobs: got {self.n_jobs}; allowed: a positive worker count or -1 (all cores)")
        check_range("parallel.max_failure_fraction", self.max_failure_fraction, lo=0.0, hi=1.0)
        self.partition_index  # validates

    @property
    def partition_index(self) -> tuple[int, int] | None:
        if not self.partition:
            return None
        try:
            i, n = (int(x) for x in str(self.partition).split("/"))
        except ValueError:
            i, n = -1, 0
        if not (n >= 1 and 0 <= i < n):
            raise ConfigError(f"parallel.partition: got {self.partition!r}; allowed: 'i/n' with 0 <= i < n, or ''")
        return i, n


@dataclass
class PathsConfig:
    artifacts: str = "artifacts"  # relative paths are relative to the repository root

    def __post_init__(self):
        if not str(self.artifacts).strip():
            raise ConfigError("paths.artifacts: empty; give the store folder (relative to the repository "
                              "root or absolute), e.g. paths.artifacts=artifacts")


def validate(cfg: DictConfig, stages: Iterable[Stage], mods: dict[str, Any] | None = None) -> dict[str, Any]:
    """Check the whole config before any work: top-level keys, then each section used."""
    mods = mods if mods is not None else registry()
    stages = list(stages)
    inputs = [d for s in stages for d in s.inputs]  # their inputs' sections are checked too
    stages = [mods[n].STAGE for n in topological_order(mods, inputs) if all(n != s.name for s in stages)] + stages
    known = set(BASE_KEYS)
    for st in [m.STAGE for m in mods.values()] + stages:
        known |= set(st.config)
    for key in cfg:
        if key not in known:
            raise ConfigError(f"unknown config key {key!r}; allowed top-level keys: {sorted(known)}")
    seed = cfg.get("seed")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"seed: got {seed!r}; must be a non-negative integer")
    for key in ("force", "progress"):  # `force=no` or `force='false'` are strings, and truthy
        if key in cfg and not isinstance(cfg.get(key), bool):
            raise ConfigError(f"{key}: got {cfg.get(key)!r}; allowed: true, false")
    check_range("verify", cfg.get("verify", "full"), choices=VERIFY_MODES)
    typed = {"parallel": section(cfg, "parallel", ParallelConfig), "paths": section(cfg, "paths", PathsConfig)}
    if "rti" in cfg:  # ours (lg-rti): a bad rti section fails before work too
        from pipeline.solvers.rti import RTIConfig

        typed["rti"] = section(cfg, "rti", RTIConfig)
    for st in stages:
        for key, cls in st.config.items():
            if key not in typed:
                typed[key] = section(cfg, key, cls)
    check_sizes(typed, cfg.get("check_sizes", True))
    check_initial_state(typed)
    check_selections(typed)
    for st in stages:
        if st.check is not None:
            st.check(typed)
    return typed


def check_sizes(typed: dict[str, Any], enabled) -> None:
    """SIZE_LIMITS, each naming its key and how to lift the bounds."""
    if not isinstance(enabled, bool):
        raise ConfigError(f"check_sizes: got {enabled!r}; allowed: true, false")
    if not enabled:
        return
    for key, hi in SIZE_LIMITS.items():
        sec, _, attr = key.partition(".")
        name = attr.rstrip("*[]").rstrip(".")
        obj = typed.get(sec)
        value = getattr(obj, name, None) if obj is not None else None
        if value is None:
            continue
        if key.endswith(".*"):
            items = [(f"{sec}.{name}.{k}", v) for k, v in dict(value).items()]
        elif key.endswith("[]"):
            items = [(f"{sec}.{name}[{i}]", v) for i, v in enumerate(value)]
        else:
            items = [(key, value)]
        for k, v in items:
            if isinstance(v, (int, float)) and not isinstance(v, bool) and v > hi:
                raise ConfigError(f"{k}: got {v}; at most {hi} (a size past it is most likely a typo; a run "
                                  f"meant to be this large sets +check_sizes=false)")


def check_selections(typed: dict[str, Any]) -> None:
    """What a stage selects from its inputs exists, checked before the inputs are built: terrain
    families listed once and sampled at all in the chosen split, enough terrains per family for
    the oracle's train / validation split, a gait map to seed from."""
    terr = typed.get("terrain")
    avail = None
    if terr is not None:
        from pipeline.terrain.sampling import split_of, terrain_ids

        try:
            ids = terrain_ids(dict(terr.counts), dict(getattr(terr, "test_counts", {}) or {}))
        except TypeError:  # an older two-argument-free signature
            ids = terrain_ids(dict(terr.counts))
        avail = {}
        for fam, tid in ids:
            avail.setdefault((fam, split_of(tid, terr.test_fraction)), 0)
            avail[(fam, split_of(tid, terr.test_fraction))] += 1

    def n_terrains(fam, split):
        return sum(n for (f, s), n in avail.items() if f == fam and split in (s, "all"))

    for sec in ("ground_truth", "lg_rollouts"):
        obj = typed.get(sec)
        fams = getattr(obj, "families", None)
        if fams is None:
            continue
        if not list(fams):
            raise ConfigError(f"{sec}.families: empty; give at least one terrain family")
        check_unique(f"{sec}.families", list(fams))
        split = getattr(obj, "split", "all")
        if avail is not None:
            for fam in fams:
                if n_terrains(fam, split) == 0:
                    raise ConfigError(f"{sec}.families: {fam!r} has no {split} terrain (terrain.counts "
                                      f"{dict(terr.counts)}, terrain.test_fraction {terr.test_fraction:g}); "
                                      f"sampled families: {sorted({f for f, _ in avail})}")
    gt, oracle = typed.get("ground_truth"), typed.get("oracle")
    if avail is not None and gt is not None and oracle is not None and hasattr(oracle, "min_terrains"):
        for fam in gt.families:
            n = n_terrains(fam, gt.split)
            if gt.max_terrains_per_family > 0:
                n = min(n, gt.max_terrains_per_family)
            if n < oracle.min_terrains:
                raise ConfigError(f"oracle.min_terrains: {oracle.min_terrains}, but the ground truth holds at most "
                                  f"{n} {fam} terrain(s) (terrain.counts, ground_truth.split "
                                  f"{gt.split!r}, ground_truth.max_terrains_per_family {gt.max_terrains_per_family})")
    aug, rhp = typed.get("augment"), typed.get("rhp")
    if aug is not None and rhp is not None and getattr(aug, "cycles_before", None):
        for k in aug.cycles_before:
            if k > rhp.max_cycles:
                raise ConfigError(f"augment.cycles_before: {k} cycles before a failure is more than an episode "
                                  f"has (rhp.max_cycles {rhp.max_cycles}); allowed: 1 .. {rhp.max_cycles}")
    gs = typed.get("gait_search")
    seed_map = str(getattr(gs, "seed_map", "") or "")
    if seed_map:
        p = Path(seed_map)
        if not (p if p.is_absolute() else Path.cwd() / p).is_dir() and not (REPO_ROOT / p).is_dir():
            raise ConfigError(f"gait_search.seed_map: {seed_map!r} is not a folder (a published gait map "
                              f"group folder, e.g. <store>/gait-map/<version>/<group>)")


def check_initial_state(typed: dict[str, Any]) -> None:
    """The RHP's initial state is physical (before work, else every cycle of every episode fails):
    both feet (0, +-rhp.initial_foot_y) wholly on their initial patches (eq. 14), the feet apart
    within the relative-foot polytopes (eq. 15) and the CoM rhp.initial_com above each foot within
    the CoM polytopes (eq. 16): bounding boxes of default_polytopes() (the URDF sampled, cached)."""
    rhp = typed.get("rhp")
    if rhp is None:
        return
    from pipeline.kinematics import default_polytopes
    from pipeline.robots.config import RobotConfig, robot_model

    robot = robot_model(typed.get("robot") or RobotConfig())
    y, com = float(rhp.initial_foot_y), np.asarray(rhp.initial_com, float)
    hl, hw = robot.foot_length / 2, robot.foot_width / 2
    P = default_polytopes()
    V = P.right_in_left.vertices()
    y_lo, y_hi = -V[:, 1].max() / 2, -V[:, 1].min() / 2  # the feet 2y apart, eq. 15
    why = "the feet 2y apart within the relative-foot reach (eq. 15)"
    terr = typed.get("terrain")
    if terr is not None:  # the initial patches: x in [init_x_min, init_x_max], |y| in [0, patch_width]
        y_lo, y_hi = max(y_lo, hw), min(y_hi, terr.patch_width - hw)
        why += (f" and the {robot.foot_width:.3f} m wide feet wholly on their initial patches "
                f"(|y| in [0, terrain.patch_width {terr.patch_width:g}])")
        for key, x, ok in (("init_x_min", terr.init_x_min, terr.init_x_min <= -hl),
                           ("init_x_max", terr.init_x_max, terr.init_x_max >= hl)):
            if not ok:
                raise ConfigError(f"terrain.{key}: got {x:g}; the initial patches must hold the "
                                  f"{robot.foot_length:.3f} m long feet centred at x = 0 "
                                  f"(|terrain.{key}| >= {hl:.3f})")
    if not y_lo <= y <= y_hi:
        raise ConfigError(f"rhp.initial_foot_y: got {y:g}; the feet stand at (0, +-y): {why}; allowed "
                          f"{y_lo:.3f} .. {y_hi:.3f} m")
    for side, foot, poly in (("left", np.array([0.0, y, 0.0]), P.com_in_left),
                             ("right", np.array([0.0, -y, 0.0]), P.com_in_right)):
        V = poly.vertices()
        rel = com - foot
        for j, axis in enumerate("xyz"):
            lo, hi = V[:, j].min(), V[:, j].max()
            if not lo <= rel[j] <= hi:
                raise ConfigError(f"rhp.initial_com[{j}]: got {com[j]:g}; the CoM at {rel[j]:.3f} m ({axis}) from "
                                  f"the {side} foot is outside the kinematic range {lo:.3f} .. {hi:.3f} m "
                                  f"(CoM polytope, eq. 16): allowed {lo + foot[j]:.3f} .. {hi + foot[j]:.3f}")
