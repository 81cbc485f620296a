"""Stage `kinematics`: Talos reachability polytopes K (c - p) <= k from sampled standing configurations."""
from __future__ import annotations

import dataclasses

import numpy as np
import pyarrow as pa

from pipeline.kinematics.polytopes import POLYTOPE_NAMES, POLYTOPE_SCHEMA, KinematicsConfig, compute_polytopes, plot_polytopes
from pipeline.robots.config import RobotConfig, robot_model
from pipeline.stage import Stage, StageContext, execute

STAGE = Stage(
    name="kinematics",
    inputs=(),
    config={"robot": RobotConfig, "kinematics": KinematicsConfig},
    outputs=("polytopes.parquet", "samples.parquet", "robot.json", "polytopes.png"),
    description="Talos kinematic polytopes (CoM in each foot frame, foot in the other's; eq. 15-16)",
)

SAMPLE_SCHEMA = pa.schema([("polytope", pa.string()), ("x", pa.float64()), ("y", pa.float64()),
                           ("z", pa.float64())])


def compute(ctx: StageContext) -> dict:
    kcfg: KinematicsConfig = ctx.config["kinematics"]
    robot = robot_model(ctx.config["robot"])
    polytopes, samples = compute_polytopes(kcfg, ctx.rng("configurations"))
    ctx.write_table("polytopes", pa.Table.from_pylist(polytopes.to_rows(), schema=POLYTOPE_SCHEMA))
    ctx.write_table("samples", pa.Table.from_pylist(
        [{"polytope": n, "x": float(p[0]), "y": float(p[1]), "z": float(p[2])}
         for n in POLYTOPE_NAMES for p in samples[n]], schema=SAMPLE_SCHEMA))
    ctx.write_json("robot.json", dataclasses.asdict(robot))
    plot_polytopes(polytopes, samples, ctx.out_dir / "polytopes.png")
    # every sample must lie inside its (outer-approximating) polytope
    inside = {n: float(np.mean(getattr(polytopes, n).contains(samples[n], tol=1e-9))) for n in POLYTOPE_NAMES}
    return {"mass": robot.mass, "foot": [robot.foot_length, robot.foot_width],
            "n_samples": {n: int(len(samples[n])) for n in POLYTOPE_NAMES},
            "facets": {n: int(len(getattr(polytopes, n).b)) for n in POLYTOPE_NAMES},
            "fraction_samples_inside": inside}


def run(cfg):
    return execute(STAGE, compute, cfg)
