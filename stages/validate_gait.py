"""Stage `validate-gait`: ANYmal executes the release's map-selected gaits in PyBullet (issue 13, item 4).

Input: the `publish` release (Planner.load, hashes verified). Every configured (v, T, slope) point
is checked against the release's maps before any work (pipeline.sim.anymal.validate.check_points).
"""
from __future__ import annotations

import numpy as np

from pipeline.parallel import Task
from pipeline.sim.anymal.validate import (SCHEMAS, ValidateGaitConfig, _planner, build, check_points,
                                          episode_tasks, to_markdown, validate_gait_task)
from pipeline.stage import Stage, StageContext, execute

STAGE = Stage(
    name="validate-gait",
    inputs=("publish",),
    config={"validate_gait": ValidateGaitConfig},
    outputs=("episodes.parquet", "report.md"),
    description="ANYmal executes map-selected gaits (flat, slope) in PyBullet: falls, base tracking, GIF",
)


def compute(ctx: StageContext) -> dict:
    import imageio.v2 as imageio

    from pipeline.sim.anymal.episode import simulate_gait
    from pipeline.sim.episode import Camera

    cfg: ValidateGaitConfig = ctx.config["validate_gait"]
    release = str(ctx.inputs["publish"].path)
    planner = _planner(release)
    checked = check_points(planner, cfg)  # fails before work, naming the point and the maps held
    raw = episode_tasks(release, checked, cfg)
    tasks = [Task.of(t, task_id=f"p{t['point']}-{t['variant']}") for t in raw]
    df = ctx.map_tasks(validate_gait_task, tasks, SCHEMAS)["episodes"].to_pandas()
    if df.empty:
        raise RuntimeError("validate-gait: every episode task failed (see failures.parquet)")
    pictures = []
    if cfg.gif or cfg.snapshots:  # point 0's planned episode (and its com_lowered variant), with a camera
        shown = [raw[0]] + [t for t in raw if t["point"] == 0 and t["variant"].startswith("com_lowered")]
        cam = Camera(fps=cfg.gif_fps, distance=1.8, yaw=40.0, pitch=-15.0)
        for t in shown:
            _, plan = build(t)
            if plan is None:
                continue
            _, _, frames = simulate_gait(plan, cfg.sim_config(), camera=cam)
            tag = "point0" if t["variant"] == "plan" else f"point0_{t['variant']}"
            if cfg.snapshots and frames:
                picks = [frames[i] for i in np.linspace(0, len(frames) - 1, 4).round().astype(int)]
                imageio.imwrite(ctx.out_dir / f"snapshots_{tag}.png", np.concatenate(picks, axis=1))
                pictures.append(f"snapshots_{tag}.png")
            if cfg.gif and frames:
                imageio.mimsave(ctx.out_dir / f"episode_{tag}.gif", frames, duration=1000.0 / cfg.gif_fps, loop=0)
                pictures.append(f"episode_{tag}.gif")
    notes = ("Pictures (point 0: the planned episode; `_com_lowered_...`: its diagnostic variant): "
             + ", ".join(pictures)) if pictures else ""
    (ctx.out_dir / "report.md").write_text(to_markdown(df, notes))
    plans = df[df.variant == "plan"]
    bad = df[df.variant.str.contains("forces_x")]
    return {"points": len(plans), "falls": int(plans.fell.sum()), "success": int(plans.success.sum()),
            "com_rms": {f"p{r.point}": float(r.com_rms) for r in plans.itertuples()},
            "real_time_factor_median": float(df.real_time_factor.median()),
            "infeasible_called_failure": bool((~bad.success).all()) if len(bad) else None,
            "pictures": pictures, "release": planner.name}


def run(cfg):
    return execute(STAGE, compute, cfg)
