"""Stage runner: resolve inputs, version, cache, stage, compute, publish.

A stage module in ``stages/`` declares ``STAGE = Stage(...)`` (name, inputs, the config
sections it reads with their dataclasses, its outputs) and a ``compute(ctx) -> metrics``
function; its ``run(cfg)`` is ``execute(STAGE, compute, cfg)``.

The version id is a hash of the stage name, the stage's resolved config sections, the root seed
and the version ids of its inputs, each input's id computed the same way from the same config.
So ``experiment=smoke`` and ``experiment=demo`` never mix, and an input is found without any
pointer; a missing input is produced first (like ``make``).

The stages and their order live in pipeline.stage_registry, the run-wide config sections and the
check of a whole config before any work in pipeline.stage_config (both re-exported here).
"""
from __future__ import annotations

import dataclasses
import fcntl
import hashlib
import json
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
from pipeline.config import ConfigError, section, to_container
from pipeline.parallel import (MapResult, StageFailure, Task, TaskFn, collect_table, failures_table,
                               map_shards, partition_tasks, task_times_table)
from pipeline.stage_config import (BASE_KEYS, REPO_ROOT, SIZE_LIMITS, VERIFY_MODES,  # noqa: F401 (re-exported)
                                   ParallelConfig, PathsConfig, check_initial_state, check_selections,
                                   check_sizes, validate)
from pipeline.stage_registry import registry, topological_order

TRACKED_PACKAGES = ("casadi", "numpy", "scipy", "pandas", "pyarrow", "scikit-learn", "torch", "joblib",
                    "hydra-core", "pybullet", "pin", "example-robot-data", "matplotlib", "tqdm")


class PartitionDone(Exception):
    """Raised by map_tasks in partition mode once this partition's tasks are done."""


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
    # (section, key) pairs of its config sections its output never depends on, left out of its
    # version id at any value (e.g. a setting only the guided methods with a fallback chain read,
    # in a stage that runs none of them), so setting one does not recompute it
    unused_keys: tuple[tuple[str, str], ...] = ()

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
def verify_mode(cfg: DictConfig) -> str:
    return str(cfg.get("verify", "full"))


def store_of(cfg: DictConfig) -> ArtifactStore:
    section(cfg, "paths", PathsConfig)  # an empty path would make the repository the store
    root = Path(str(cfg.paths.artifacts))
    return ArtifactStore(root if root.is_absolute() else REPO_ROOT / root)


# Options added after stores were published, hashed only when they differ from this value (the
# behaviour before they existed), so adding one leaves every version id, and every store, as it was.
VERSION_NEUTRAL = {("formulation", "steep_single_support"): None, ("rhp", "gate_quantile"): {"moderate": 0.95, "large": 0.75, "flat": 0.95},
                   ("rhp", "gate_chain"): ["baseline-2", "baseline-1"], ("oracle", "symmetry"): "none",
                   ("oracle", "early_stopping"): "mean",
                   ("rhp", "lg_guess"): "shifted", ("rhp", "lg_retry_cold"): True,
                   ("rhp", "lg_max_iter"): None, ("validate", "planner_rhp"): {},
                   ("validate", "swing_outward"): 0.0, ("formulation", "seam_clearance"): 0.0,
                   ("formulation", "seam_rise"): 0.05, ("rhp", "start_projection"): 0.0,
                   ("rhp", "start_projection_margin"): 0.003, ("formulation", "front_clearance"): 0.0,
                   ("formulation", "front_rise"): 0.05, ("ground_truth", "solver"): {},
                   ("lg_rollouts", "every_iteration"): False,
                   ("augment", "recovery_rescue"): None, ("rhp", "fallback_budget"): None}


def hashed_section(name: str, section, unused_keys=()) -> Any:
    """A config section as version_of hashes it: VERSION_NEUTRAL keys at their value and the
    stage's `unused_keys` left out."""
    if not isinstance(section, dict):
        return section
    return {k: v for k, v in section.items() if (name, k) not in unused_keys
            and ((name, k) not in VERSION_NEUTRAL or v != VERSION_NEUTRAL[name, k])}


def version_of(stage: Stage | str, cfg: DictConfig, mods: dict[str, Any]) -> str:
    """Hash of stage name, its config sections, the root seed and its inputs' version ids."""
    st = mods[stage].STAGE if isinstance(stage, str) else stage
    key = {
        "stage": st.name,
        "seed": int(cfg.seed),
        "config": {k: hashed_section(k, to_container(cfg[k]), st.unused_keys) for k in sorted(st.config)},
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
    "Budget_Spent": "rhp.fallback_budget (the cycle's time budget left no time for the solve)",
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
