"""Stage `rhp-report`: thesis Tables 2/5 and 3 from the rollouts, plus two figures."""
from __future__ import annotations

from pipeline.rhp.report import plot_episode, plot_solve_time_vs_budget, success_table, timing_table, to_markdown
from pipeline.stage import Stage, StageContext, execute
from pipeline.terrain import terrain_from_rows

STAGE = Stage(
    name="rhp-report",
    inputs=("rollouts", "terrains"),
    config={},
    outputs=("report.md", "success.csv", "timing.csv", "episode.png", "solve_time_vs_budget.png"),
    description="Tables 2/5 (success offline/online) and 3 (solve time vs budget) + figures",
)


def compute(ctx: StageContext) -> dict:
    ro = ctx.inputs["rollouts"]
    episodes, cycles, trajs = ro.read_table("episodes"), ro.read_table("cycles"), ro.read_table("trajectories")
    success, timing = success_table(episodes, cycles), timing_table(cycles)
    success.to_csv(ctx.out_dir / "success.csv", index=False)
    timing.to_csv(ctx.out_dir / "timing.csv", index=False)
    (ctx.out_dir / "report.md").write_text(to_markdown(success, timing))
    # the figure shows the longest successful baseline episode (else the longest episode)
    ranked = episodes.assign(base=episodes.method == "baseline").sort_values(
        ["success", "base", "cycles_run"], ascending=False)
    best = ranked.iloc[0]
    sel = lambda df: df[(df.terrain_id == best.terrain_id) & (df.method == best.method)  # noqa: E731
                        & (df.prediction_steps == best.prediction_steps)]
    patches = ctx.inputs["terrains"].read_table("patches")
    terrain = terrain_from_rows(patches[patches.terrain_id == best.terrain_id].to_dict("records"))
    title = (f"{best.terrain_id}: {best.method}, {best.prediction_steps}-step PH, "
             f"{best.cycles_run} cycles, {'success' if best.success else 'failed: ' + str(best.failure_reason)}")
    ctx.savefig(plot_episode(terrain, sel(trajs), sel(cycles), title), "episode.png")
    ctx.savefig(plot_solve_time_vs_budget(cycles), "solve_time_vs_budget.png")
    return {"success": success.to_dict("records"), "timing": timing.to_dict("records")}


def run(cfg):
    return execute(STAGE, compute, cfg)
