"""Stage `gait-search`: optimal gait pattern per gait task (thesis ch. 9.3.2), MINLP restarts.

One shard task per (gait task, restart) with Bonmin, or per gait task with the exhaustive IPOPT
enumeration (`gait_search.method: exhaustive`, 2-D) or the non-enumerating local search
(`gait_search.method: local`: seeds, neighbourhood moves, restarts; pipeline.gait.local_search). Outputs: every restart's raw outcome
(restarts.parquet), the best of each shard (solutions.parquet) and the best per gait task
(best.parquet: gait pattern, cost, phase durations, trajectories).
"""
from __future__ import annotations

from collections import Counter

import numpy as np
import pyarrow as pa

from pipeline.config import to_container
from pipeline.gait.search import SCHEMAS, SOLUTION_SCHEMA, GaitSearchConfig, gait_search_task, select_best
from pipeline.parallel import Task
from pipeline.stage import Stage, StageContext, execute

STAGE = Stage(
    name="gait-search",
    inputs=("gait-tasks",),
    config={"gait_search": GaitSearchConfig},
    outputs=("restarts.parquet", "solutions.parquet", "best.parquet"),
    description="MINLP gait search (Bonmin B-BB restarts, exhaustive IPOPT or local search): best gait per task",
)


def compute(ctx: StageContext) -> dict:
    cfg: GaitSearchConfig = ctx.config["gait_search"]
    scfg = to_container(cfg)
    tasks_df = ctx.inputs["gait-tasks"].read_table("tasks")
    tasks, owner = [], {}
    for row in tasks_df.to_dict("records"):
        base = {k: row[k] for k in ("task_id", "model", "v", "T", "slope_deg", "objective")}
        base["search"] = scfg
        mcfg = cfg.for_model(row["model"])  # gait_search.per_model overrides
        if mcfg.method in ("exhaustive", "local"):
            tid = f"{row['task_id']}-{'x' if mcfg.method == 'exhaustive' else 'l'}"
            tasks.append(Task(tid, base))
            owner[tid] = row["task_id"]
        else:
            for r in range(mcfg.n_restarts):
                tid = f"{row['task_id']}-r{r:03d}"
                tasks.append(Task(tid, dict(base, restarts=[r])))
                owner[tid] = row["task_id"]
    tables = ctx.map_tasks(gait_search_task, tasks, SCHEMAS)
    sols = tables["solutions"].to_pylist()
    for s in sols:  # shard id -> gait task id
        s["task_id"] = owner.get(s["task_id"], s["task_id"])
    best = select_best(sols, cfg.tie_tolerance)
    ctx.write_table("best", pa.Table.from_pylist(best, schema=SOLUTION_SCHEMA))
    rs = tables["restarts"].to_pandas()
    found = [b for b in best if b["found"]]
    per_model = {m: {"n_tasks": int(sum(b["model"] == m for b in best)),
                     "n_found": int(sum(b["model"] == m for b in found)),
                     "method": cfg.for_model(m).method}
                 for m in sorted({b["model"] for b in best})}
    return {"per_model": per_model,
        "n_tasks": int(len(tasks_df)), "n_found": len(found), "method": cfg.method,
        "restarts_per_task": 1 if cfg.method in ("exhaustive", "local") else cfg.n_restarts,
        "restart_success_rate": float(rs.success.mean()) if len(rs) else 0.0,
        "restart_verified_rate": float(rs.verified.mean()) if len(rs) else 0.0,
        "restart_time_median_s": float(np.median(rs.wall_time)) if len(rs) else 0.0,
        "gaits": dict(Counter(b["gait_name"] for b in found)),
    }


def run(cfg):
    return execute(STAGE, compute, cfg)
