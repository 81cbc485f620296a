"""Stage `rhp-report`: thesis Tables 2/5 and 3 from the rollouts, plus two figures."""
from __future__ import annotations

import pandas as pd

from pipeline.oracle.table6 import heldout_by_iteration, plot_success_per_iteration
from pipeline.rhp.report import (fallback_table, iterations_table, large_slope_section, lg_timing_table, plot_episode,
                                 plot_solve_time_vs_budget, success_table, timing_table, to_markdown)
from pipeline.stage import Stage, StageContext, execute
from pipeline.terrain import terrain_from_rows

STAGE = Stage(
    name="rhp-report",
    inputs=("rollouts", "terrains", "lg-rollouts", "augment"),
    config={},
    outputs=("report.md", "success.csv", "timing.csv", "lg_timing.csv", "fallback.csv", "iterations.csv", "episode.png",
             "solve_time_vs_budget.png", "augment_success_per_iteration.png"),
    description="Tables 2/5 (success offline/online), 3, 4 (solve time vs budget), 6 (augmentation), "
                "iterations by cycle start + figures",
)


def compute(ctx: StageContext) -> dict:
    ro, lg, aug = ctx.inputs["rollouts"], ctx.inputs["lg-rollouts"], ctx.inputs["augment"]
    episodes = pd.concat([ro.read_table("episodes"), lg.read_table("episodes")], ignore_index=True)
    cycles = pd.concat([ro.read_table("cycles"), lg.read_table("cycles")], ignore_index=True)
    trajs = pd.concat([ro.read_table("trajectories"), lg.read_table("trajectories")], ignore_index=True)
    success, timing, lg_timing = success_table(episodes, cycles), timing_table(cycles), lg_timing_table(cycles)
    success.to_csv(ctx.out_dir / "success.csv", index=False)
    timing.to_csv(ctx.out_dir / "timing.csv", index=False)
    lg_timing.to_csv(ctx.out_dir / "lg_timing.csv", index=False)
    fallback = fallback_table(cycles)
    fallback.to_csv(ctx.out_dir / "fallback.csv", index=False)
    iterations = iterations_table(cycles)
    iterations.to_csv(ctx.out_dir / "iterations.csv", index=False)
    patches = ctx.inputs["terrains"].read_table("patches")
    # the formulation the rollouts were planned with (mu, single-support bounds): from their manifest
    slopes = large_slope_section(episodes, patches, ro.manifest["config"]["formulation"])
    # Table 6 on the train terrains (augment) and, when lg-rollouts measured it, on the test terrains
    table6, by_it = aug.file("table6.md").read_text(), None
    if "by_iteration.parquet" in lg.manifest["files"]:
        table6 += "\n" + lg.file("by_iteration.md").read_text()
        by_it = heldout_by_iteration(lg.read_table("by_iteration"))
    (ctx.out_dir / "report.md").write_text(to_markdown(success, timing, lg_timing, table6, fallback, iterations)
                                           + ("\n" + slopes if slopes else ""))
    train = aug.read_table("iterations")
    families = sorted(c[len("success_"):] for c in train.columns if c.startswith("success_"))
    ctx.savefig(plot_success_per_iteration(train, families, by_it), "augment_success_per_iteration.png")
    # the figure shows the longest successful baseline episode (else the longest episode)
    ranked = episodes.assign(base=episodes.method == "baseline").sort_values(
        ["success", "base", "cycles_run"], ascending=False)
    best = ranked.iloc[0]
    sel = lambda df: df[(df.terrain_id == best.terrain_id) & (df.method == best.method)  # noqa: E731
                        & (df.prediction_steps == best.prediction_steps)]
    terrain = terrain_from_rows(patches[patches.terrain_id == best.terrain_id].to_dict("records"))
    title = (f"{best.terrain_id}: {best.method}, {best.prediction_steps}-step PH, "
             f"{best.cycles_run} cycles, {'success' if best.success else 'failed: ' + str(best.failure_reason)}")
    ctx.savefig(plot_episode(terrain, sel(trajs), sel(cycles), title), "episode.png")
    ctx.savefig(plot_solve_time_vs_budget(cycles), "solve_time_vs_budget.png")
    return {"success": success.to_dict("records"), "timing": timing.to_dict("records")}


def run(cfg):
    return execute(STAGE, compute, cfg)
