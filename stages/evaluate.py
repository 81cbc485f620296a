"""Stage `evaluate`: held-out gait tasks and terrains through the PUBLISHED planner
(pipeline.evaluation; Planner.load of the `publish` artifact, hashes verified).

Outputs: gait.parquet (per task x warm start), rhp.parquet (per terrain x variant), report.md
(thesis Tables 7/8 and 2/4/5 layout, thesis numbers beside ours), summary.json, gait_times.png.
"""
from __future__ import annotations

from pipeline.evaluation import (EvaluateConfig, evaluate_task, gait_summary, heldout_terrains, plot_gait_times,
                                 report_markdown, rhp_summary)
from pipeline.parallel import Task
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
    import dataclasses
    import json

    import pandas as pd
    import pyarrow as pa

    cfg: EvaluateConfig = ctx.config["evaluate"]
    release = str(ctx.inputs["publish"].path)
    planner = Planner.load(release)
    tasks = ctx.inputs["gait-tasks"].read_table("tasks")
    best = ctx.inputs["gait-search"].read_table("best")
    terrains = heldout_terrains(terrains_from_table(ctx.inputs["terrains"].read_table("patches")), cfg)
    base = {"release": release, "cfg": dataclasses.asdict(cfg)}
    # the gait half and each terrain's RHP variants are tasks: two workers, one planner each
    work = [Task("gait", dict(base, part="gait", tasks=tasks, best=best), cost=10.0 * len(tasks))]
    work += [Task(f"rhp-{t.terrain_id}", dict(base, part="rhp", terrain=t), cost=float(len(cfg.rhp_variants)))
             for t in terrains]
    schema = {"rows": pa.schema([("part", pa.string()), ("row", pa.string())])}
    out = ctx.map_tasks(evaluate_task, work, schema, write=False)["rows"].to_pylist()
    grows = [json.loads(r["row"]) for r in out if r["part"] == "gait"]
    rrows = [json.loads(r["row"]) for r in out if r["part"] == "rhp"]
    if not grows:
        raise RuntimeError(f"evaluate: no {cfg.gait_split} gait task with a verified gait-search answer")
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
