"""Small stages used by the tests of the runner (same `execute` path as the real stages)."""
from __future__ import annotations

import os
import time

import numpy as np
import pyarrow as pa

from pipeline.parallel import Task
from pipeline.stage import Stage, StageContext, execute

DRAW_SCHEMA = pa.schema([("i", pa.int64()), ("draw", pa.float64()), ("pid", pa.int64())])


def draw_task(params: dict, seed: np.random.SeedSequence) -> dict:
    """Sleep a little (so a run can be killed mid-way), then draw from the task's own seed."""
    time.sleep(params["sleep"])
    if params.get("fail"):
        raise RuntimeError(f"task {params['i']} asked to fail")
    return {"draws": [{"i": params["i"], "draw": float(np.random.default_rng(seed).uniform()),
                       "pid": os.getpid()}]}


def counting_stage(n: int = 8, sleep: float = 0.0, fail: tuple = ()) -> tuple[Stage, callable]:
    stage = Stage(name="toy-draws", inputs=("terrains",), config={}, outputs=("draws.parquet",))

    def compute(ctx: StageContext) -> dict:
        n_patches = len(ctx.inputs["terrains"].read_table("patches"))
        tasks = [Task(f"t{i:03d}", {"i": i, "sleep": sleep, "fail": i in fail}) for i in range(n)]
        ctx.map_tasks(draw_task, tasks, {"draws": DRAW_SCHEMA})
        return {"n_patches_in": n_patches}

    return stage, compute


def run_counting(cfg, **kw):
    stage, compute = counting_stage(**kw)
    return execute(stage, compute, cfg)
