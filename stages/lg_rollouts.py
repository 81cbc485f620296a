"""Stage `lg-rollouts`: locally-guided RHP episodes with the published oracle (thesis ch. 6.2.3,
7.3.3, 7.4.3): `lg` as the thesis, and `lg-fallback` (ours: a cycle that fails to converge or
verify is re-planned with the baseline 1-step-prediction RHP). The oracle is the `augment`
stage's final one per family. Same tables as `rollouts` (pipeline.rhp.rollout), on the train
terrains (as the thesis reports) and the held-out test terrains (the `split` column). `lg` on the
train terrains is augment's evaluation of that oracle, reused (`lg_rollouts.reuse_augment`).
With `lg_rollouts.every_iteration` (ours) also `lg` with every augmentation iteration's oracle on
the test terrains: by_iteration.parquet (those episodes, an `iteration` column) and by_iteration.md,
thesis Table 6 on held-out terrains beside augment's train one (rhp-report shows both)."""
from __future__ import annotations

import json
from dataclasses import dataclass, field

import pandas as pd
import pyarrow as pa

from pipeline.config import ConfigError, check_range, to_container
from pipeline.formulations.centroidal import FormulationConfig
from pipeline.oracle.table6 import heldout_by_iteration, heldout_markdown
from pipeline.parallel import Task
from pipeline.rhp.loop import GUIDED_METHODS, RHPConfig
from pipeline.rhp.rollout import SCHEMAS, rollout_episode_task, shared_task_params
from pipeline.solvers.nlp import SolverConfig
from pipeline.stage import Stage, StageContext, execute
from pipeline.terrain import FAMILIES


@dataclass
class LGRolloutsConfig:
    """Config section `lg_rollouts`."""

    methods: list[str] = field(default_factory=lambda: ["lg", "lg-fallback", "lg-lookahead"])
    families: list[str] = field(default_factory=lambda: ["moderate", "large"])
    split: str = "all"  # train, test or all
    max_terrains_per_family: int = -1  # per split
    # `lg` episodes augment already rolled out with the final oracle (its train terrains) are
    # taken from augment, not re-solved (the same rollout; their timings are augment's); false:
    # every episode solved here
    reuse_augment: bool = True
    # ours (evaluation only): `lg` also with each augmentation iteration's oracle on the test
    # terrains, Table 6 held out (by_iteration.parquet / by_iteration.md); augment still trains and
    # chooses its oracle on the train terrains alone
    every_iteration: bool = False

    def __post_init__(self):
        if not self.methods:
            raise ConfigError(f"lg_rollouts.methods: give at least one of {list(GUIDED_METHODS)}")
        for m in self.methods:
            check_range("lg_rollouts.methods", m, choices=GUIDED_METHODS)
        if len(set(self.methods)) != len(self.methods):
            raise ConfigError(f"lg_rollouts.methods: duplicates in {list(self.methods)}")
        for f in self.families:
            check_range("lg_rollouts.families", f, choices=FAMILIES)
        check_range("lg_rollouts.split", self.split, choices=("train", "test", "all"))
        check_range("lg_rollouts.every_iteration", self.every_iteration, choices=(True, False))
        if self.every_iteration and self.split == "train":
            raise ConfigError("lg_rollouts.every_iteration: scores each iteration's oracle on the test terrains; "
                              "give lg_rollouts.split test or all (got train)")
        if self.max_terrains_per_family == 0 or self.max_terrains_per_family < -1:
            raise ConfigError(f"lg_rollouts.max_terrains_per_family: got {self.max_terrains_per_family}; "
                              "allowed: a positive count or -1 (all)")


STAGE = Stage(
    name="lg-rollouts",
    inputs=("terrains", "kinematics", "augment"),
    config={"lg_rollouts": LGRolloutsConfig, "rhp": RHPConfig, "formulation": FormulationConfig,
            "solver": SolverConfig},
    outputs=("cycles.parquet", "episodes.parquet", "trajectories.parquet", "failures.parquet"),
    description="LG-RHP and LG-fallback episodes with the final augmented oracle, train and test terrains",
)


def compute(ctx: StageContext) -> dict:
    cfg: LGRolloutsConfig = ctx.config["lg_rollouts"]
    patches = ctx.inputs["terrains"].read_table("patches")
    if cfg.split != "all":
        patches = patches[patches.split == cfg.split]
    final = ctx.inputs["augment"].path / "final"
    shared = shared_task_params(ctx)
    tasks = []
    for fam in cfg.families:
        oracle = final / f"oracle_{fam}.safetensors"
        if not oracle.is_file():
            raise ConfigError(f"lg_rollouts.families: no oracle for {fam!r} in {final} (augment trained "
                              f"{sorted(p.stem[7:] for p in final.glob('oracle_*.safetensors'))})")
        for split, g in patches[patches.family == fam].groupby("split", sort=True):
            ids = sorted(g.terrain_id.unique())
            if cfg.max_terrains_per_family > 0:
                ids = ids[:cfg.max_terrains_per_family]
            for m in cfg.methods:
                for tid in ids:
                    rows = g[g.terrain_id == tid].to_dict("records")
                    tasks.append(Task(f"{m}-{tid}", dict(shared, patches=rows, method=m, prediction_steps=0,
                                                        oracle=str(oracle)), affinity=m))
    if not tasks:
        raise ConfigError("lg_rollouts: no terrain matches lg_rollouts.families and lg_rollouts.split")
    tasks, reused = _reuse_augment_episodes(ctx, tasks) if cfg.reuse_augment else (tasks, {})
    tables = ctx.map_tasks(rollout_episode_task, tasks, SCHEMAS)
    if reused:
        for name, schema in SCHEMAS.items():
            full = tables[name].schema
            extra = pa.Table.from_pandas(reused[name][full.names], schema=full, preserve_index=False)
            tables[name] = pa.concat_tables([tables[name], extra])
            ctx.write_table(name, tables[name])
    ep, cy = tables["episodes"].to_pandas(), tables["cycles"].to_pandas()
    if cfg.every_iteration:
        by_it = _every_iteration(ctx, cfg, patches, shared, ep)
        ctx.write_table("by_iteration", by_it)
        heldout = heldout_by_iteration(by_it)
        final = ctx.inputs["augment"].manifest["metrics"].get("final_oracle_iteration", {})
        (ctx.out_dir / "by_iteration.md").write_text(
            heldout_markdown(heldout, ctx.inputs["augment"].read_table("iterations"), final))
    summary = {}
    for (m, fam, split), g in ep.groupby(["method", "family", "split"]):
        c = cy[(cy.method == m) & (cy.family == fam) & (cy.split == split)]
        summary[f"{m}-{fam}-{split}"] = {"episodes": int(len(g)), "episode_success": float(g.success.mean()),
                                         "cycles": int(len(c)), "median_solve_time": float(c.solve_time.median()),
                                         "fallback_cycles": int(c.fallback_used.sum())}
    return {"runs": summary, "oracle_version": ctx.inputs["augment"].version,
            "reused_augment_episodes": int(len(reused["episodes"])) if reused else 0}


def _every_iteration(ctx: StageContext, cfg: LGRolloutsConfig, patches, shared: dict, ep):
    """`lg` episodes on the test terrains with each augmentation iteration's oracle (iter_<i>/),
    with an `iteration` column. The published iteration's are this stage's own `lg` test episodes
    when it ran them (the same oracle and terrain), else solved here with the others."""
    aug = ctx.inputs["augment"]
    its = sorted(int(r["iteration"]) for r in aug.manifest["metrics"].get("iterations", []))
    final = aug.manifest["metrics"].get("final_oracle_iteration", {})
    test = patches[patches.split == "test"]
    have = ep[(ep.method == "lg") & (ep.split == "test")]
    tasks, kept = [], []
    for fam in cfg.families:
        g = test[test.family == fam]
        ids = sorted(g.terrain_id.unique())
        if cfg.max_terrains_per_family > 0:
            ids = ids[:cfg.max_terrains_per_family]
        for it in its:
            if it == final.get(fam) and "lg" in cfg.methods:
                kept.append(have[have.family == fam].assign(iteration=it))
                continue
            oracle = aug.path / f"iter_{it}" / f"oracle_{fam}.safetensors"
            if not oracle.is_file():
                raise ConfigError(f"lg_rollouts.every_iteration: augment {aug.version} has no oracle {oracle.name} "
                                  f"for iteration {it}")
            for tid in ids:
                tasks.append(Task(f"lg-iter{it}-{tid}", dict(shared, patches=g[g.terrain_id == tid].to_dict("records"),
                                                             method="lg", prediction_steps=0, oracle=str(oracle),
                                                             iteration=it), affinity="lg"))
    if not tasks and not kept:
        raise ConfigError("lg_rollouts.every_iteration: no test terrain of lg_rollouts.families")
    out = kept
    if tasks:
        t = ctx.map_tasks(rollout_episode_task, tasks, SCHEMAS, name="by_iteration", write=False)["episodes"].to_pandas()
        it_of = {task.task_id: task.params["iteration"] for task in tasks}
        out.append(t.assign(iteration=t.task_id.map(it_of)))
    return pd.concat(out, ignore_index=True).sort_values(["family", "iteration", "terrain_id"], ignore_index=True)


def _reuse_augment_episodes(ctx: StageContext, tasks: list) -> tuple[list, dict]:
    """`lg` on a terrain augment evaluated with the same (final) oracle is the same rollout (same
    terrain, oracle, RHP / formulation / solver config; the task seed is unused): its cycles,
    episode and trajectories are taken from augment, not solved again (timings are augment's)."""
    aug = ctx.inputs["augment"]
    if "lg_trajectories.parquet" not in aug.manifest["files"]:  # an augment from before this reuse
        return tasks, {}
    final = aug.manifest["metrics"].get("final_oracle_iteration", {})
    same = {n: _same_section(ctx, aug, n) for n in ("rhp", "formulation", "solver")}
    if not all(same.values()):
        return tasks, {}
    tables = {n: aug.read_table(f"lg_{n}") for n in ("cycles", "episodes", "trajectories")}
    done = {(r.family, r.terrain_id) for r in tables["episodes"].itertuples()
            if final.get(r.family) == r.iteration}
    keep, hit = [], set()
    for t in tasks:
        p = t.params
        key = (p["patches"][0]["family"], p["patches"][0]["terrain_id"])
        if p["method"] == "lg" and key in done:
            hit.add(key)
        else:
            keep.append(t)
    if not hit:
        return tasks, {}
    out = {}
    for n, df in tables.items():
        sel = [(f, tid) in hit and final.get(f) == it for f, tid, it in zip(df.family, df.terrain_id, df.iteration)]
        df = df[sel].drop(columns=["iteration"])
        out[n] = df.assign(task_id="lg-" + df.terrain_id.astype(str))
    return keep, out


def _same_section(ctx: StageContext, aug, name: str) -> bool:
    """This stage's config section `name` is the one augment ran with (manifest form)."""
    mine = json.loads(json.dumps(to_container(ctx.cfg[name]), sort_keys=True, default=str))
    return aug.manifest["config"].get(name) == mine


def run(cfg):
    return execute(STAGE, compute, cfg)
