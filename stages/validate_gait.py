"""Stage `validate-gait`: ANYmal executes the release's map-selected gaits in PyBullet.

Input: the `publish` release (Planner.load, hashes verified). Every configured (v, T, slope) point
is checked against the release's maps before any work (pipeline.sim.anymal.validate.check_points).
"""
from __future__ import annotations

from pipeline.parallel import Task
from pipeline.sim import cached_planner
from pipeline.sim.anymal.validate import (SCHEMAS, ValidateGaitConfig, check_points, episode_tasks,
                                          to_markdown, validate_gait_task)
from pipeline.stage import Stage, StageContext, execute

STAGE = Stage(
    name="validate-gait",
    inputs=("publish",),
    config={"validate_gait": ValidateGaitConfig},
    outputs=("episodes.parquet", "report.md"),
    description="ANYmal executes map-selected gaits (flat, slope) in PyBullet: falls, base tracking, GIF",
)


def compute(ctx: StageContext) -> dict:
    cfg: ValidateGaitConfig = ctx.config["validate_gait"]
    release = str(ctx.inputs["publish"].path)
    planner = cached_planner(release)
    checked = check_points(planner, cfg)  # fails before work, naming the point and the maps held
    raw = episode_tasks(release, checked, cfg)
    pictures = []
    if cfg.gif or cfg.snapshots:  # point 0's planned episode, its com_lowered variant and the first sloped point render
        sloped = next((p["point"] for p in checked if abs(p["slope_deg"]) > 1e-9), None)
        for t in raw:
            if ((t["point"] == 0 and (t["variant"] == "plan" or t["variant"].startswith("com_lowered")))
                    or (t["point"] == sloped and t["variant"] == "plan")):
                tag = f"point{t['point']}" if t["variant"] == "plan" else f"point{t['point']}_{t['variant']}"
                t["pictures"] = {"out_dir": str(ctx.out_dir), "tag": tag, "snapshots": cfg.snapshots,
                                 "gif": cfg.gif, "fps": cfg.gif_fps}
                pictures += ([f"snapshots_{tag}.png"] if cfg.snapshots else []) + \
                    ([f"episode_{tag}.gif"] if cfg.gif else [])
    tasks = [Task.of(t, task_id=f"p{t['point']}-{t['variant']}") for t in raw]
    df = ctx.map_tasks(validate_gait_task, tasks, SCHEMAS)["episodes"].to_pandas()
    if df.empty:
        raise RuntimeError("validate-gait: every episode task failed (see failures.parquet)")
    pictures = [p for p in pictures if (ctx.out_dir / p).is_file()]  # an unverified plan renders none
    notes = ("Pictures (point 0 and the first sloped point: the planned episodes; `_com_lowered_...`: point 0's diagnostic variant): "
             + ", ".join(pictures)) if pictures else ""
    (ctx.out_dir / "report.md").write_text(to_markdown(df, notes))
    plans = df[df.variant == "plan"]
    bad = df[df.variant.str.contains("forces_x")]
    return {"points": len(plans), "falls": int(plans.fell.sum()), "success": int(plans.success.sum()),
            "com_rms": {f"p{r.point}": float(r.com_rms) for r in plans.itertuples()},
            "real_time_factor_median": float(df.real_time_factor.median()),
            # what the x0.5 copies' failure measures: the simulated contact forces disagree with the
            # halved plan's (force_rms, episode.py); the whole-body QP still tracks the motion, so they
            # need not fall (the fall detection is tested on a constructed fall in tests/test_sim_anymal.py)
            "infeasible_force_mismatch_detected": bool((~bad.success).all()) if len(bad) else None,
            "infeasible_copies_fell": f"{int(bad.fell.sum())}/{len(bad)}" if len(bad) else None,
            "pictures": pictures, "release": planner.name}


def run(cfg):
    return execute(STAGE, compute, cfg)
