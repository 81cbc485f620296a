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
from pipeline.oracle.training import OracleConfig
from pipeline.rhp.loop import RHPConfig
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
    ctx.savefig(_plot(table, run.families), "success_per_iteration.png")
    return {"iterations": run.rows, "final_oracle_iteration": {f: it for f, (_, it) in run.best.items()},
            "dataset_rows": int(len(run.dataset))}


THESIS_TABLE6 = {"moderate": [67.2, 76.2, 80.3, 81.8, 82.1], "large": [71.5, 75.3, 79.5, 80.4, 81.0]}


def table6_markdown(table: pd.DataFrame, families, best) -> str:
    out = ["# Incremental training of the oracle (thesis Table 6)", "",
           "LG-RHP episodic success on the training terrains with the oracle of each iteration "
           f"(strategy {table.strategy.iloc[0]}); thesis numbers in brackets (3852 moderate / 6245 large "
           "training terrains; ours: the counts in the columns). Large slopes are scored over their "
           "window (ch. 7.4: the episodes that reached it; whole-episode success in parentheses), "
           "and each family's published oracle is its best iteration on this score.", "",
           "| iteration | " + " | ".join(f"{f} success [thesis] | {f} episodes" for f in families)
           + " | dataset rows | points added | recoveries (rejoined) | recovery cycles (median) |",
           "|---|" + "---|---|" * len(families) + "---|---|---|---|"]
    for r in table.to_dict("records"):
        cells = []
        for f in families:
            th = THESIS_TABLE6.get(f, [])
            t = f" [{th[r['iteration'] - 1]:.1f}%]" if r["iteration"] <= len(th) else ""
            whole = r.get(f"whole_episode_success_{f}")
            extra = f" ({100 * whole:.1f}% whole)" if f == "large" and whole is not None else ""
            cells.append(f"{100 * r[f'success_{f}']:.1f}%{t}{extra} | {r[f'episodes_{f}']}")
        out.append(f"| {r['iteration']} | " + " | ".join(cells)
                   + f" | {r['dataset_rows']} | {r['points_added']} | {r['recoveries']} ({r['recoveries_rejoined']}) | "
                   f"{r['recovery_cycles_median']:.1f} |")
    out += ["", "Published oracle (final/): " + ", ".join(f"{f}: iteration {it}" for f, (_, it) in sorted(best.items()))]
    return "\n".join(out) + "\n"


def _plot(table: pd.DataFrame, families):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 3.5), layout="constrained")
    for f in families:
        ax.plot(table.iteration, 100 * table[f"success_{f}"], "o-", label=f"{f} (ours)")
        th = THESIS_TABLE6.get(f)
        if th:
            ax.plot(range(1, len(th) + 1), th, "x--", alpha=0.6, label=f"{f} (thesis)")
    ax.set_xlabel("iteration")
    ax.set_ylabel("LG-RHP episodic success [%]")
    ax.set_ylim(0, 100)
    ax.legend(fontsize=8)
    return fig


def run(cfg):
    return execute(STAGE, compute, cfg)
