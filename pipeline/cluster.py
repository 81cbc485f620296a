"""Cluster batch runs: a stage's tasks as SLURM array jobs through hydra-submitit-launcher.

    python -m pipeline.cluster submit STAGE JOBS [launcher=slurm|local] [dry_run=true] [k=v ...]

(`make cluster STAGE=rollouts JOBS=64 ARGS="experiment=paper paths.artifacts=/shared/x
hydra.launcher.partition=cpu"`). Three steps, each a Hydra multirun of the `@hydra.main` job
below through the launcher (which blocks until its jobs end):

1. `inputs` (one job, only if an input of the stage is not published at this config),
2. `part` (JOBS jobs, `parallel.partition=i/JOBS`: each runs its tasks into the stage's shared
   staging folder; tasks are dealt out by affinity key, see `pipeline.parallel.partition_tasks`),
3. `collect` (one job): verifies every finished shard, runs any task still missing, publishes.

Rerunning the same command after a failed, killed or cancelled job redoes only the missing tasks:
finished shards carry `_done` markers (size + sha256) and are reused. `dry_run=true` prints the
jobs and the estimated core-hours per stage from the per-task wall times of published artifacts
(`task_times.parquet`, written by the shard runner for every mapped table).
"""
from __future__ import annotations

import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from pipeline.config import CONFIG_DIR, ConfigError

LAUNCHERS = ("slurm", "local")
STEPS = ("inputs", "part", "collect")


# --- the job (what the launcher runs) ------------------------------------------------------------
def run_job(cfg) -> str:
    """One job: the `cluster.step` of `cluster.stage` (see the module docstring)."""
    from omegaconf import open_dict

    from pipeline import stage as st

    try:  # the same config as `compose` gives the driver: a dict override replaces, not merges
        from hydra.core.hydra_config import HydraConfig

        from pipeline.config import replace_dict_overrides

        replace_dict_overrides(cfg, list(HydraConfig.get().overrides.task))
    except ValueError:  # HydraConfig not set: called directly
        pass
    c = cfg.cluster
    mods = st.registry()
    if c.stage not in mods:
        raise ConfigError(f"cluster.stage: got {c.stage!r}; stages: {sorted(mods)}")
    if c.step not in STEPS:
        raise ConfigError(f"cluster.step: got {c.step!r}; allowed: {list(STEPS)}")
    try:
        import submitit

        env = submitit.JobEnvironment()
        who = f"job {env.job_id}"
    except Exception:  # noqa: BLE001 - not inside a submitit job (e.g. the basic launcher)
        who = "job (no submitit)"
    st.say(f"cluster {who}: {c.stage} step {c.step}" + (f" {c.part}/{c.jobs}" if c.step == "part" else ""))
    if c.step == "inputs":
        for name in st.topological_order(mods, mods[c.stage].STAGE.inputs):
            mods[name].run(cfg)
        return "inputs"
    with open_dict(cfg):
        cfg.parallel.partition = f"{int(c.part)}/{int(c.jobs)}" if c.step == "part" else ""
    art = mods[c.stage].run(cfg)
    return str(art.path) if art is not None else f"part {c.part}/{c.jobs}"


def _hydra_main() -> None:
    import hydra

    hydra.main(config_path=str(CONFIG_DIR), config_name="config", version_base="1.3")(run_job)()


# --- the driver ----------------------------------------------------------------------------------
def _multirun(overrides: list[str], launcher: str, sweep_dir: Path) -> list[str]:
    return [sys.executable, "-m", "pipeline.cluster", "-m", f"hydra/launcher={launcher}",
            f"hydra.sweep.dir={sweep_dir}", *overrides]


def plan(stage: str, jobs: int, args: list[str], launcher: str = "slurm") -> tuple[list[tuple[str, list[str]]], dict]:
    """The steps to submit (name, command) and what is known about each upstream stage."""
    from pipeline import stage as st
    from pipeline.config import compose

    if jobs < 1:
        raise ConfigError(f"JOBS: got {jobs}; give the number of array jobs (>= 1)")
    if launcher not in LAUNCHERS:
        raise ConfigError(f"launcher: got {launcher!r}; allowed: {list(LAUNCHERS)}")
    cfg = compose([a for a in args if not a.startswith("hydra.")])
    mods = st.registry()
    if stage not in mods:
        raise ConfigError(f"unknown stage {stage!r}; stages: {sorted(mods)}")
    st.validate(cfg, [mods[stage].STAGE], mods)  # before any job is submitted
    store = st.store_of(cfg)
    sweep = store.root / ".cluster" / stage / time.strftime("%Y%m%d-%H%M%S")
    upstream = st.topological_order(mods, mods[stage].STAGE.inputs)
    missing = [n for n in upstream if not store.exists(n, st.version_of(n, cfg, mods))]
    base = [f"cluster.stage={stage}", f"cluster.jobs={jobs}", *args]
    steps = []
    if missing:
        steps.append(("inputs", _multirun(base + ["cluster.step=inputs"], launcher, sweep / "inputs")))
    steps.append(("part", _multirun(base + ["cluster.step=part", f"cluster.part=range(0,{jobs})"],
                                    launcher, sweep / "part")))
    steps.append(("collect", _multirun(base + ["cluster.step=collect"], launcher, sweep / "collect")))
    return steps, {"cfg": cfg, "mods": mods, "store": store, "missing": missing, "upstream": upstream}


class _Planned(Exception):
    pass


def planned_tasks(stage_name: str, cfg, mods, store) -> list | None:
    """The tasks of the stage's first task map at this config (None: its inputs are not built),
    found by running its `compute` up to `map_tasks` in a throw-away output folder."""
    from pipeline import stage as st

    stage = mods[stage_name].STAGE
    inputs = {}
    for dep in stage.inputs:
        v = st.version_of(dep, cfg, mods)
        if not store.exists(dep, v):
            return None
        inputs[dep] = store.load(dep, v)
    typed = st.validate(cfg, [stage], mods)
    seen: list = []

    class Recorder(st.StageContext):
        def map_tasks(self, fn, tasks, schemas, name="tasks", write=True):
            seen.extend(tasks)
            raise _Planned

    with tempfile.TemporaryDirectory() as tmp:
        ctx = Recorder(stage=stage, cfg=cfg, store=store, version="plan", inputs=inputs, out_dir=Path(tmp),
                       shard_root=Path(tmp) / "shards", root_seed=int(cfg.seed), parallel=typed["parallel"],
                       progress=False, config={k: typed[k] for k in stage.config})
        try:
            mods[stage_name].compute(ctx)
        except _Planned:
            pass
    return seen


def measured_task_seconds(store, stage: str) -> dict[str, float]:
    """Mean wall time per task by affinity key ('' = all tasks) over the stage's published
    artifacts in this store (any config: smoke, demo), from their task_times tables."""
    import pandas as pd

    frames = []
    for art in store.versions(stage):
        for name in art.manifest.get("files", {}):
            if name.startswith("task_times") and name.endswith(".parquet"):
                frames.append(pd.read_parquet(art.path / name))
    if not frames:
        return {}
    df = pd.concat(frames)
    df = df[df.ok]
    out = {"": float(df.wall_s.mean())} if len(df) else {}
    out.update({str(k): float(g.wall_s.mean()) for k, g in df.groupby("affinity") if k})
    return out


def estimate(stage: str, info: dict) -> list[dict]:
    """Estimated core-hours of every stage still to run (upstream first)."""
    from pipeline import stage as st

    cfg, mods, store = info["cfg"], info["mods"], info["store"]
    rows = []
    for name in info["upstream"] + [stage]:
        done = store.exists(name, st.version_of(name, cfg, mods))
        per = measured_task_seconds(store, name)
        tasks = None if done else planned_tasks(name, cfg, mods, store)
        if done:
            core_h = 0.0
        elif tasks is None or not per:
            core_h = math.nan
        else:
            core_h = sum(per.get(t.affinity, per[""]) for t in tasks) / 3600
        rows.append({"stage": name, "published": done, "tasks": None if tasks is None else len(tasks),
                     "measured_s_per_task": per.get(""), "core_hours": core_h})
    return rows


def submit(stage: str, jobs: int, args: list[str], launcher: str = "slurm", dry_run: bool = False) -> int:
    steps, info = plan(stage, jobs, args, launcher)
    if dry_run:
        for name, cmd in steps:
            print(f"[{name}] {' '.join(cmd)}")
        print(f"{'stage':14s} {'state':10s} {'tasks':>7s} {'s/task':>8s} {'core-h':>8s}")
        for r in estimate(stage, info):
            s_task = f"{r['measured_s_per_task']:.3f}" if r["measured_s_per_task"] is not None else "-"
            print(f"{r['stage']:14s} {'published' if r['published'] else 'to run':10s} "
                  f"{'-' if r['published'] else (r['tasks'] if r['tasks'] is not None else '?'):>7} {s_task:>8s} "
                  f"{r['core_hours']:>8.3f}")
        print("(tasks '?': its inputs are not built yet; s/task: mean of the store's task_times tables)")
        return 0
    for name, cmd in steps:
        print(f"[pipeline] cluster: submitting {name}: {' '.join(cmd[3:])}", file=sys.stderr, flush=True)
        rc = subprocess.run(cmd).returncode
        if rc != 0:
            print(f"error: cluster step {name!r} of {stage} failed (rc {rc}); finished shards are kept: "
                  f"rerun the same command to run only the missing tasks (logs: {cmd[5].split('=', 1)[1]})",
                  file=sys.stderr)
            return 1
    return 0


def main(argv: list[str]) -> int:
    if len(argv) < 3 or argv[0] != "submit":
        print(__doc__)
        return 2
    stage, rest = argv[1], argv[3:]
    try:
        jobs = int(argv[2])
    except ValueError:
        print(f"error: JOBS: got {argv[2]!r}; give the number of array jobs", file=sys.stderr)
        return 2
    opts = {a.split("=", 1)[0]: a.split("=", 1)[1] for a in rest if a.split("=", 1)[0] in ("launcher", "dry_run")}
    args = [a for a in rest if a.split("=", 1)[0] not in ("launcher", "dry_run")]
    if opts.get("dry_run", "false") not in ("true", "false"):
        print(f"error: dry_run: got {opts['dry_run']!r}; allowed: true, false", file=sys.stderr)
        return 2
    try:
        return submit(stage, jobs, args, opts.get("launcher", "slurm"), opts.get("dry_run") == "true")
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "submit":
        sys.exit(main(sys.argv[1:]))
    _hydra_main()
