"""Stage `oracle-dataset`: D_0 of the oracle (thesis ch. 6.2.1-6.2.2) from the ground truth.

One row per verified successful ground-truth cycle: ids (terrain, family, split, cycle, origin
"ground_truth"), the 85 inputs and 14 outputs of pipeline.oracle.features in the stance-foot
contact frame, outliers (the thesis's limits) dropped and counted. `feature_layout.json` is
features.LAYOUT with its hash.
"""
from __future__ import annotations

from pipeline.oracle import features
from pipeline.oracle.dataset import OracleDatasetConfig, dataset_from_cycles, drop_outliers
from pipeline.stage import Stage, StageContext, execute

STAGE = Stage(
    name="oracle-dataset",
    inputs=("ground-truth",),
    config={"oracle_dataset": OracleDatasetConfig},
    outputs=("dataset.parquet", "feature_layout.json"),
    description="oracle dataset: 85 inputs / 14 outputs per verified ground-truth cycle (contact frame)",
)


def compute(ctx: StageContext) -> dict:
    cfg: OracleDatasetConfig = ctx.config["oracle_dataset"]
    cycles = ctx.inputs["ground-truth"].read_table("cycles")
    df = dataset_from_cycles(cycles, origin="ground_truth")
    rejected = df.attrs["rejected_unverified"]
    per_family = {}
    kept = []
    for fam, g in df.groupby("family", sort=True):
        n0 = len(g)
        if cfg.drop_outliers:
            g, dropped = drop_outliers(g, cfg.outlier_limits)
        else:
            dropped = 0
        kept.append(g)
        per_family[fam] = {"rows": int(len(g)), "outliers_dropped": dropped, "verified_cycles": int(n0),
                           "terrains": int(g.terrain_id.nunique())}
    if not kept or sum(len(g) for g in kept) == 0:
        raise RuntimeError(f"oracle-dataset: no row left ({len(cycles)} cycles, {rejected} not verified, "
                           f"outliers {per_family})")
    import pandas as pd

    out = pd.concat(kept, ignore_index=True)
    ctx.write_table("dataset", out)
    ctx.write_json("feature_layout.json", {"layout_hash": features.layout_hash(), **features.LAYOUT})
    return {"rows": int(len(out)), "per_family": per_family, "rejected_unverified_cycles": int(rejected),
            "layout_hash": features.layout_hash(),
            "outlier_limits": vars(cfg.outlier_limits) if cfg.drop_outliers else None}


def run(cfg):
    return execute(STAGE, compute, cfg)
