"""Stage `augment`: the oracle's incremental training (thesis ch. 6.2.2, Fig. 20-21, Table 6).

Iteration i = 1..augment.iterations: train O_i on D_i (one oracle per family, as train-oracle),
roll out LG-RHP (`lg`) with O_i on the training terrains, then (except after the last iteration)
add recovery demonstrations of the ground-truth RHP from the states the strategy picks:
D_{i+1} = D_i + new. The loop is pipeline.oracle.dagger.run_augmentation; this stage reads its
inputs and writes what it returns. Every LG rollout, recovery and trained oracle is kept in the
stage's shards, so a killed run resumes at the iteration and shard where it stopped.

Outputs: iterations.parquet + table6.md (episodic LG success per iteration and family, dataset
size, points added, recovery lengths), lg_cycles / lg_episodes / recoveries.parquet (with an
`iteration` column), lg_trajectories.parquet (the episodes of each family's published oracle:
lg-rollouts reuses them for its train terrains), dataset.parquet (D of the last iteration, rows tagged by origin),
iter_<i>/oracle_<family>.{safetensors,json} for every iteration and final/ = the iteration with
the best episodic success per family, large slopes over their window (later iterations win ties;
the thesis uses "the oracle with the best prediction accuracy"), success_per_iteration.png.
"""
from __future__ import annotations

import shutil

import pandas as pd

from pipeline.formulations.centroidal import FormulationConfig
from pipeline.oracle.dagger import AugmentConfig, run_augmentation, window_end  # noqa: F401 (window_end re-exported)
from pipeline.oracle.dataset import OracleDatasetConfig
from pipeline.oracle.table6 import plot_success_per_iteration, table6_markdown
from pipeline.oracle.training import OracleConfig
from pipeline.rhp.loop import CHAIN_ONLY_KEYS, RHPConfig
from pipeline.solvers.nlp import SolverConfig
from pipeline.stage import Stage, StageContext, execute

STAGE = Stage(
    name="augment",
    inputs=("terrains", "kinematics", "ground-truth", "oracle-dataset"),
    config={"augment": AugmentConfig, "oracle": OracleConfig, "oracle_dataset": OracleDatasetConfig,
            "rhp": RHPConfig, "formulation": FormulationConfig, "solver": SolverConfig},
    outputs=("iterations.parquet", "table6.md", "lg_cycles.parquet", "lg_episodes.parquet", "lg_trajectories.parquet",
             "recoveries.parquet", "dataset.parquet"),
    description="DAgger-style targeted augmentation: O_i on D_i, LG rollouts, recoveries, Table 6",
    unused_keys=CHAIN_ONLY_KEYS,  # runs no method with a fallback chain
)


def compute(ctx: StageContext) -> dict:
    gt = ctx.inputs["ground-truth"]
    run = run_augmentation(ctx, ctx.config["augment"], ctx.config["oracle"], ctx.config["oracle_dataset"],
                           ctx.inputs["terrains"].read_table("patches"),
                           ctx.inputs["oracle-dataset"].read_table("dataset"), gt.read_table("cycles"),
                           gt.manifest["config"]["ground_truth"])
    final = ctx.out_dir / "final"
    final.mkdir()
    for fam, (_, it) in run.best.items():
        for ext in ("safetensors", "json"):
            shutil.copy2(ctx.out_dir / f"iter_{it}" / f"oracle_{fam}.{ext}", final / f"oracle_{fam}.{ext}")
    table = pd.DataFrame(run.rows)
    ctx.write_table("iterations", table)
    ctx.write_table("lg_cycles", pd.concat(run.lg_cycles, ignore_index=True).drop(columns=["task_id"]))
    ctx.write_table("lg_episodes", pd.concat(run.lg_episodes, ignore_index=True).drop(columns=["task_id"]))
    # the trajectories of each family's published oracle (lg-rollouts reuses these train episodes)
    tr = run.lg_trajectories
    kept = [tr[it][tr[it].family == fam] for fam, (_, it) in sorted(run.best.items())]
    ctx.write_table("lg_trajectories", pd.concat(kept or [tr[max(tr)].iloc[:0]], ignore_index=True)
                    .drop(columns=["task_id"]))
    ctx.write_table("recoveries", pd.DataFrame(run.recoveries, columns=[
        "iteration", "task_id", "terrain_id", "family", "start_cycle", "cycles", "succeeded", "rejoined"]))
    ctx.write_table("dataset", run.dataset)
    (ctx.out_dir / "table6.md").write_text(table6_markdown(table, run.families, run.best))
    ctx.savefig(plot_success_per_iteration(table, run.families), "success_per_iteration.png")
    return {"iterations": run.rows, "final_oracle_iteration": {f: it for f, (_, it) in run.best.items()},
            "dataset_rows": int(len(run.dataset))}


def run(cfg):
    return execute(STAGE, compute, cfg)
