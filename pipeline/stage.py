"""Stage runner: resolve inputs, version, cache, stage, compute, publish.

A stage module in ``stages/`` declares ``STAGE = Stage(...)`` (name, inputs, the config
sections it reads with their dataclasses, its outputs) and a ``compute(ctx) -> metrics``
function; its ``run(cfg)`` is ``execute(STAGE, compute, cfg)``.

The version id is a hash of the stage name, the stage's resolved config sections, the root seed
and the version ids of its inputs, each input's id computed the same way from the same config.
So ``experiment=smoke`` and ``experiment=demo`` never mix, and an input is found without any
pointer; a missing input is produced first (like ``make``).
"""
from __future__ import annotations

import dataclasses
import fcntl
import hashlib
import importlib
import json
import pkgutil
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from omegaconf import DictConfig

from pipeline.artifacts.store import Artifact, ArtifactError, ArtifactStore
from pipeline.config import ConfigError, check_range, check_unique, section, to_container
from pipeline.parallel import (MapResult, StageFailure, Task, TaskFn, collect_table, failures_table,
                               map_shards, partition_tasks, task_times_table)

REPO_ROOT = Path(__file__).resolve().parent.parent
TRACKED_PACKAGES = ("casadi", "numpy", "scipy", "pandas", "pyarrow", "scikit-learn", "torch", "joblib",
                    "hydra-core", "pybullet", "pin", "example-robot-data", "matplotlib", "tqdm")
BASE_KEYS = {"seed", "force", "paths", "parallel", "progress", "verify", "hydra", "cluster", "check_sizes"}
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


class PartitionDone(Exception):
    """Raised by map_tasks in partition mode once this partition's tasks are done."""


@dataclass
class PathsConfig:
    artifacts: str = "artifacts"  # relative paths are relative to the repository root

    def __post_init__(self):
        if not str(self.artifacts).strip():
            raise ConfigError("paths.artifacts: empty; give the store folder (relative to the repository "
                              "root or absolute), e.g. paths.artifacts=artifacts")


@dataclass(frozen=True)
class Stage:
    name: str
    inputs: tuple[str, ...] = ()
    config: dict[str, type] = field(default_factory=dict)  # section name -> dataclass
    outputs: tuple[str, ...] = ()  # files it publishes (documentation + check)
    description: str = ""
    # checks across config sections (the stage's and its inputs'), run with the rest of the
    # config validation before any input is built: `check(typed_sections_by_key)`
    check: Callable[[dict[str, Any]], None] | None = None
    in_all: bool = True  # run by `python -m pipeline all` (false: a diagnostic run on its own target)

    @property
    def module_name(self) -> str:
        return self.name.replace("-", "_")


@dataclass
class StageContext:
    """What `compute` gets: typed config, verified inputs, the output folder, seeds, workers."""

    stage: Stage
    cfg: DictConfig
    store: ArtifactStore
    version: str
    inputs: dict[str, Artifact]
    out_dir: Path
    shard_root: Path
    root_seed: int
    parallel: ParallelConfig
    progress: bool = True
    config: dict[str, Any] = field(default_factory=dict)
    task_stats: dict[str, dict] = field(default_factory=dict)
    _maps: list[MapResult] = field(default_factory=list)

    def rng(self, purpose: str = "") -> np.random.Generator:
        """A generator for work done in the parent process (not per task)."""
        from pipeline.parallel import task_seed

        return np.random.default_rng(task_seed(self.root_seed, self.stage.name, f"parent:{purpose}"))

    def map_tasks(self, fn: TaskFn, tasks: Iterable[Task], schemas: dict[str, pa.Schema],
                  name: str = "tasks", write: bool = True) -> dict[str, pa.Table]:
        """Run tasks in parallel (resumably) and return the collected tables.

        With `write`, each table is also written to ``<name_of_table>.parquet`` in the
        artifact, plus ``failures.parquet`` (every failed task: id, exception, message)."""
        tasks = list(tasks)
        part = self.parallel.partition_index
        if part is not None:
            i, n = part
            res = map_shards(fn, partition_tasks(tasks, i, n), self.shard_root / name, schemas, root_seed=self.root_seed,
                             stage=f"{self.stage.name}:{name}", n_jobs=self.parallel.n_jobs,
                             max_failure_fraction=self.parallel.max_failure_fraction,
                             desc=f"{self.stage.name}:{name} [{i}/{n}]", progress=self.progress)
            raise PartitionDone(f"{res.n_ran} ran, {res.n_reused} already done, {res.n_failed} failed "
                                f"of the {res.n_tasks} tasks of partition {i}/{n}")
        res = map_shards(fn, tasks, self.shard_root / name, schemas, root_seed=self.root_seed,
                         stage=f"{self.stage.name}:{name}", n_jobs=self.parallel.n_jobs,
                         max_failure_fraction=self.parallel.max_failure_fraction,
                         desc=f"{self.stage.name}:{name}", progress=self.progress)
        self._maps.append(res)
        self.task_stats[name] = {"tasks": res.n_tasks, "reused": res.n_reused, "ran": res.n_ran,
                                 "failed": res.n_failed}
        ids = [t.task_id for t in tasks]
        tables = {t: collect_table(self.shard_root / name, t, s, ids) for t, s in schemas.items()}
        if write:
            for t, table in tables.items():
                self.write_table(t, table)
            fail_name = "failures.parquet" if name == "tasks" else f"failures_{name}.parquet"
            pq.write_table(failures_table(res), self.out_dir / fail_name)
            times_name = "task_times.parquet" if name == "tasks" else f"task_times_{name}.parquet"
            pq.write_table(task_times_table(self.shard_root / name, tasks), self.out_dir / times_name)
        return tables

    def write_table(self, name: str, table) -> Path:
        """Write a pyarrow Table or pandas DataFrame as ``<name>.parquet``."""
        if not isinstance(table, pa.Table):
            table = pa.Table.from_pandas(table, preserve_index=False)
        path = self.out_dir / f"{name}.parquet"
        pq.write_table(table, path)
        return path

    def write_json(self, name: str, obj) -> Path:
        path = self.out_dir / name
        path.write_text(json.dumps(obj, indent=2, sort_keys=True, default=_json_default))
        return path

    def savefig(self, fig, name: str, dpi: int = 120) -> Path:
        import matplotlib.pyplot as plt

        path = self.out_dir / name
        fig.savefig(path, dpi=dpi, bbox_inches="tight", metadata={"Software": None})
        plt.close(fig)
        return path


def _json_default(o):
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if dataclasses.is_dataclass(o):
        return dataclasses.asdict(o)
    return str(o)


# --- registry ----------------------------------------------------------------------------------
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


# --- config ------------------------------------------------------------------------------------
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


def verify_mode(cfg: DictConfig) -> str:
    return str(cfg.get("verify", "full"))


def store_of(cfg: DictConfig) -> ArtifactStore:
    section(cfg, "paths", PathsConfig)  # an empty path would make the repository the store
    root = Path(str(cfg.paths.artifacts))
    return ArtifactStore(root if root.is_absolute() else REPO_ROOT / root)


def version_of(stage: Stage | str, cfg: DictConfig, mods: dict[str, Any]) -> str:
    """Hash of stage name, its config sections, the root seed and its inputs' version ids."""
    st = mods[stage].STAGE if isinstance(stage, str) else stage
    key = {
        "stage": st.name,
        "seed": int(cfg.seed),
        "config": {k: to_container(cfg[k]) for k in sorted(st.config)},
        "inputs": {dep: version_of(dep, cfg, mods) for dep in st.inputs},
    }
    return hashlib.sha256(json.dumps(key, sort_keys=True, default=str).encode()).hexdigest()[:16]


def git_info() -> dict:
    def git(*args):
        try:
            return subprocess.run(["git", "-C", str(REPO_ROOT), *args], capture_output=True, text=True,
                                  timeout=10).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return ""

    commit = git("rev-parse", "HEAD")
    return {"commit": commit or None, "dirty": bool(git("status", "--porcelain")) if commit else None}


def package_versions() -> dict:
    out = {"python": sys.version.split()[0]}
    for p in TRACKED_PACKAGES:
        try:
            out[p] = metadata.version(p)
        except metadata.PackageNotFoundError:
            out[p] = None
    return out


def _row_counts(out_dir: Path) -> dict:
    return {str(f.relative_to(out_dir)): pq.ParquetFile(f).metadata.num_rows
            for f in sorted(out_dir.rglob("*.parquet"))}


def say(msg: str) -> None:
    print(f"[pipeline] {msg}", file=sys.stderr, flush=True)


# --- execution ---------------------------------------------------------------------------------
def execute(stage: Stage, compute: Callable[[StageContext], dict], cfg: DictConfig, *,
            force: bool | None = None, _mods: dict | None = None) -> Artifact | None:
    """Run one stage (and any missing input first); return the published artifact.

    With ``parallel.partition=i/n`` only that slice of the tasks runs and nothing is published
    (returns None)."""
    mods = _mods if _mods is not None else registry()
    upstream = [mods[n].STAGE for n in topological_order(mods, stage.inputs)] + [stage]
    typed = validate(cfg, upstream, mods)
    force = bool(cfg.get("force", False)) if force is None else force
    store = store_of(cfg)
    version = version_of(stage, cfg, mods)

    mode = verify_mode(cfg)
    if store.exists(stage.name, version) and not force:
        try:  # a cache hit is a read like any other: it verifies (size, and sha256 unless fast)
            art = store.load(stage.name, version, verify=mode)
        except ArtifactError as e:
            raise ArtifactError(f"{stage.name}: the cached {version} is damaged: {e}. Re-run with "
                                f"force=true to rebuild it.") from None
        say(f"{stage.name}: cache hit {version} ({art.path}, verified{' (sizes only)' if mode == 'fast' else ''})")
        return art

    inputs = {}
    for dep in stage.inputs:
        dep_version = version_of(dep, cfg, mods)
        if not store.exists(dep, dep_version):
            if typed["parallel"].partition_index is not None:
                raise ArtifactError(f"{stage.name}: input {dep} {dep_version} is not published; a partitioned "
                                    f"run needs its inputs first: run `make {dep}` with the same config")
            say(f"{stage.name}: input {dep} {dep_version} missing, producing it first")
            dep_mod = mods[dep]
            execute(dep_mod.STAGE, dep_mod.compute, cfg, force=False, _mods=mods)
        try:
            inputs[dep] = store.load(dep, dep_version, verify=mode)
        except ArtifactError as e:
            raise ArtifactError(f"{stage.name}: refusing input {dep}/{dep_version}: {e}. "
                                f"Re-run `make {dep} ARGS=force=true` to rebuild it.") from None

    staging = store.staging(stage.name, version)
    staging.mkdir(parents=True, exist_ok=True)
    part = typed["parallel"].partition_index
    suffix = "" if part is None else f"-part{part[0]}of{part[1]}"
    lock = open(staging / f".lock{suffix}", "w")
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        raise ArtifactError(f"{stage.name} {version} is being produced by another process "
                            f"(lock {lock.name})") from None
    try:
        out_dir = staging / f"out{suffix}"
        if out_dir.exists():  # outputs are rebuilt from the shards, which are kept
            shutil.rmtree(out_dir)
        out_dir.mkdir()
        shard_root = staging / "shards"
        n_done = sum(1 for _ in shard_root.glob("*/_done/*.json")) if shard_root.exists() else 0
        say(f"{stage.name}: computing {version}" + (f" (resuming: {n_done} finished task(s) kept, each "
                                                     f"checked before reuse)" if n_done else ""))
        ctx = StageContext(stage=stage, cfg=cfg, store=store, version=version, inputs=inputs,
                           out_dir=out_dir, shard_root=shard_root, root_seed=int(cfg.seed),
                           parallel=typed["parallel"], progress=bool(cfg.get("progress", True)),
                           config={k: typed[k] for k in stage.config})
        t0 = time.perf_counter()
        try:
            metrics = compute(ctx) or {}
        except PartitionDone as done:
            shutil.rmtree(out_dir, ignore_errors=True)
            say(f"{stage.name} {version}: {done}; run without parallel.partition to collect and publish")
            return None
        wall = time.perf_counter() - t0
        missing = [o for o in stage.outputs if not (out_dir / o).exists()]
        if missing:
            raise ArtifactError(f"stage {stage.name} did not write its declared outputs {missing}")
        refuse_all_failed(stage.name, out_dir)
        rows = _row_counts(out_dir)
        data_rows = {k: v for k, v in rows.items() if not k.startswith(("failures", "task_times"))}
        if data_rows and not any(data_rows.values()):  # never publish an empty result as a success
            raise StageFailure(f"stage {stage.name} produced no rows ({', '.join(sorted(data_rows))} are "
                               f"empty): nothing to publish; check the config that selects its tasks")
        manifest = {
            "stage": stage.name,
            "version": version,
            "created_at": datetime.now(timezone.utc).isoformat(),
            "config": {k: to_container(cfg[k]) for k in sorted(stage.config)},
            "root_seed": int(cfg.seed),
            "inputs": {k: a.version for k, a in inputs.items()},
            "git": git_info(),
            "packages": package_versions(),
            "row_counts": rows,
            "tasks": ctx.task_stats,
            "wall_s": round(wall, 3),
            "metrics": json.loads(json.dumps(metrics, default=_json_default)),
        }
        art = store.publish(stage.name, version, out_dir, manifest)
    finally:
        fcntl.flock(lock, fcntl.LOCK_UN)
        lock.close()
    shutil.rmtree(staging, ignore_errors=True)
    _prune_staging(store, stage.name)
    say(f"{stage.name}: published {version} in {wall:.1f} s -> {art.path}")
    return art


# the setting that most likely made every solve end with this status (IPOPT / Bonmin statuses)
LIKELY_SETTING = {
    "build_error": "solver.name / solver.extra (the NLP's solver could not be built)",
    "exception": "solver.extra / formulation (CasADi raised inside the solve)",
    "Invalid_Option": "solver.extra (an option IPOPT accepts by name but cannot run, e.g. linear_solver)",
    "Maximum_Iterations_Exceeded": "solver.max_iter",
    "Maximum_WallTime_Exceeded": "solver.max_wall_time",
    "Maximum_CpuTime_Exceeded": "solver.max_wall_time",
    "Infeasible_Problem_Detected": "rhp.initial_com / rhp.initial_foot_y / the terrain (an infeasible NLP)",
    "Restoration_Failed": "rhp.initial_com / rhp.initial_foot_y / the terrain (an infeasible NLP)",
    "Solve_Succeeded": "solver.tol / solver.constr_viol_tol (solved but not verified: the verifier's "
                       "tolerances are tighter)",
}


def refuse_all_failed(stage_name: str, out_dir: Path) -> None:
    """A table of solves (columns status + verified: RHP cycles, gait-search restarts) in which not
    one solve verified is a failed run, not a result: refuse to publish it, naming the most common
    status and the setting most likely behind it."""
    from collections import Counter

    for f in sorted(out_dir.glob("*.parquet")):
        names = set(pq.read_schema(f).names)
        if not {"status", "verified"} <= names:
            continue
        t = pq.read_table(f, columns=["status", "verified"])
        if t.num_rows == 0 or any(bool(v) for v in t.column("verified").to_pylist()):
            continue
        counts = Counter(str(s) for s in t.column("status").to_pylist())
        status, k = counts.most_common(1)[0]
        hint = LIKELY_SETTING.get(status, "the solver section (solver.*) and the initial state (rhp.*)")
        raise StageFailure(f"stage {stage_name}: every solve failed (0 of {t.num_rows} rows of {f.name} "
                           f"verified; most common status {status!r}, {k} of {t.num_rows}); likely setting: "
                           f"{hint}. Nothing was published.")


def _prune_staging(store: ArtifactStore, stage: str) -> None:
    d = store.stage_dir(stage) / ".staging"
    if d.is_dir() and not any(d.iterdir()):
        d.rmdir()


def run_by_name(name: str, cfg: DictConfig) -> Artifact:
    mods = registry()
    if name not in mods:
        raise ConfigError(f"unknown stage {name!r}; stages: {sorted(mods)}")
    return mods[name].run(cfg)


def run_all(cfg: DictConfig, names: list[str] | None = None) -> list[Artifact]:
    mods = registry()
    if names is None:
        names = [n for n, m in mods.items() if m.STAGE.in_all]
    order = topological_order(mods, names)
    validate(cfg, [mods[n].STAGE for n in order], mods)  # fail before any work
    return [mods[n].run(cfg) for n in order]


def verify_store(store: ArtifactStore) -> list[str]:
    """Problems across every published artifact (empty = all good)."""
    problems = []
    store.check_root()
    for st in store.stages():
        for art in store.versions(st):
            problems += store.verify(art)
        for d in sorted(store.stage_dir(st).iterdir()):  # publishing renames a folder with its
            #   manifest inside: a version folder without one was damaged afterwards
            if d.is_dir() and not d.name.startswith(".") and not (d / "manifest.json").exists():
                problems.append(f"{st}/{d.name}: no manifest.json (damaged; rebuild with force=true)")
        try:
            latest = store.latest(st)
        except ArtifactError as e:
            problems.append(str(e))
            continue
        if latest and not store.exists(st, latest):
            problems.append(f"{st}/LATEST points to {latest}, which is not a complete artifact")
    problems += [why for _, why in sorted(store.broken.items())]
    return problems
