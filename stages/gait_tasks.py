"""Stage `gait-tasks`: the task set of the gait-pattern search (thesis ch. 9)."""
from __future__ import annotations

import pyarrow as pa

from pipeline.gait_tasks import GAIT_TASK_SCHEMA, GaitTasksConfig, gait_task_rows
from pipeline.stage import Stage, StageContext, execute

STAGE = Stage(
    name="gait-tasks",
    inputs=(),
    config={"gait_tasks": GaitTasksConfig},
    outputs=("tasks.parquet",),
    description="gait-search task set: speed v x cycle duration T x slope x objective (tasks.parquet)",
)


def compute(ctx: StageContext) -> dict:
    cfg: GaitTasksConfig = ctx.config["gait_tasks"]
    rows = gait_task_rows(cfg, ctx.rng("descriptors"))
    table = pa.Table.from_pylist(rows, schema=GAIT_TASK_SCHEMA)
    ctx.write_table("tasks", table)
    return {"n_tasks": table.num_rows, "models": list(cfg.models), "objectives": list(cfg.objectives),
            "slopes_deg": list(cfg.slopes_deg),
            "n_test": int(sum(r["split"] == "test" for r in rows))}


def run(cfg):
    return execute(STAGE, compute, cfg)
