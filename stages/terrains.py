"""Stage `terrains`: sample terrains (flat / moderate / large slopes), split train/test by id."""
from __future__ import annotations

import numpy as np

from pipeline.parallel import Task
from pipeline.stage import Stage, StageContext, execute
from pipeline.terrain import PATCH_SCHEMA, TerrainConfig, sample_terrain, terrain_ids, terrain_rows, terrains_from_table

STAGE = Stage(
    name="terrains",
    inputs=(),
    config={"terrain": TerrainConfig},
    outputs=("patches.parquet", "terrains.png"),
    description="sample terrains: 2 initial + K tilted stepping patches each (patches.parquet, terrains.png)",
)


def sample_task(params: dict, seed: np.random.SeedSequence) -> dict:
    cfg = TerrainConfig(**params["terrain"])
    t = sample_terrain(cfg, params["family"], params["terrain_id"], np.random.default_rng(seed))
    return {"patches": terrain_rows(t)}


def compute(ctx: StageContext) -> dict:
    cfg: TerrainConfig = ctx.config["terrain"]
    from pipeline.config import to_container

    tcfg = to_container(cfg)
    tasks = [Task(tid, {"family": fam, "terrain_id": tid, "terrain": tcfg}) for fam, tid in terrain_ids(cfg.counts, cfg.test_counts)]
    tables = ctx.map_tasks(sample_task, tasks, {"patches": PATCH_SCHEMA})
    df = tables["patches"].to_pandas()
    terrains = terrains_from_table(df)
    from pipeline.terrain.plot import plot_terrains

    shown = []
    for fam in sorted(cfg.counts):  # a few of each family
        shown += [t for t in terrains if t.family == fam][:2]
    ctx.savefig(plot_terrains(shown[:6], max_deg=max(cfg.large_max_deg, cfg.moderate_max_deg)), "terrains.png")
    per = df.drop_duplicates("terrain_id")
    steps = df[df.role == "step"]
    return {
        "n_terrains": int(len(per)),
        "n_train": int((per.split == "train").sum()),
        "n_test": int((per.split == "test").sum()),
        "per_family": {k: int(v) for k, v in per.family.value_counts().items()},
        "max_tilt_deg": float(np.rad2deg(steps.tilt_angle.max())) if len(steps) else 0.0,
    }


def run(cfg):
    return execute(STAGE, compute, cfg)
