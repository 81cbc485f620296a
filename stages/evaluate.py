"""Stage `evaluate`: held-out gait tasks and terrains through the PUBLISHED planner
(pipeline.evaluation; Planner.load of the `publish` artifact, hashes verified).

Outputs: gait.parquet (per task x warm start), rhp.parquet (per terrain x variant), report.md
(thesis Tables 7/8 and 2/4/5 layout, thesis numbers beside ours), summary.json, gait_times.png.
"""
from __future__ import annotations

from pipeline.evaluation import (EvaluateConfig, evaluate_gaits, evaluate_rhp, gait_summary, plot_gait_times,
                                 report_markdown, rhp_summary)
from pipeline.planner import Planner
from pipeline.stage import Stage, StageContext, execute
from pipeline.terrain import terrains_from_table

STAGE = Stage(
    name="evaluate",
    inputs=("publish", "gait-tasks", "gait-search", "terrains"),
    config={"evaluate": EvaluateConfig},
    outputs=("gait.parquet", "rhp.parquet", "report.md", "summary.json", "gait_times.png"),
    description="held-out gait tasks (Tables 7/8) and terrains (Tables 2/4/5) through the published planner",
)


def compute(ctx: StageContext) -> dict:
    import pandas as pd

    cfg: EvaluateConfig = ctx.config["evaluate"]
    planner = Planner.load(ctx.inputs["publish"].path)
    tasks = ctx.inputs["gait-tasks"].read_table("tasks")
    best = ctx.inputs["gait-search"].read_table("best")
    grows = evaluate_gaits(planner, tasks, best, cfg)
    if not grows:
        raise RuntimeError(f"evaluate: no {cfg.gait_split} gait task with a verified gait-search answer")
    terrains = terrains_from_table(ctx.inputs["terrains"].read_table("patches"))
    rrows = evaluate_rhp(planner, terrains, cfg)
    ctx.write_table("gait", pd.DataFrame(grows))
    ctx.write_table("rhp", pd.DataFrame(rrows, columns=["variant", "terrain_id", "family", "available", "success",
                                                        "cycles_run", "cycles_succeeded", "fallback_cycles",
                                                        "median_solve_time_s", "note"]))
    gsum, rsum = gait_summary(grows), rhp_summary(rrows)
    ctx.write_json("summary.json", {"gait": gsum, "rhp": rsum, "release": planner.name})
    (ctx.out_dir / "report.md").write_text(report_markdown(planner.name, gsum, rsum))
    plot_gait_times(grows, ctx.out_dir / "gait_times.png")
    return {"gait": gsum.get("all"), "rhp": rsum, "release": planner.name}


def run(cfg):
    return execute(STAGE, compute, cfg)
