"""Stage `validate`: the rolled-out plans walked by Talos in PyBullet (whole-body torque control)."""
from __future__ import annotations

import numpy as np

from pipeline.sim.episode import Camera, simulate_episode
from pipeline.sim.validate import (SCHEMAS, ValidateConfig, build_plan, episode_tasks, sim_config_from_dict,
                                   summary_table, to_markdown, validate_episode_task)
from pipeline.parallel import Task
from pipeline.stage import Stage, StageContext, execute

STAGE = Stage(
    name="validate",
    inputs=("terrains", "rollouts"),
    config={"validate": ValidateConfig},
    outputs=("episodes.parquet", "summary.csv", "report.md", "failures.parquet"),
    description="Talos whole-body validation of the planned episodes: falls, tracking, slip, torque, friction",
)


def compute(ctx: StageContext) -> dict:
    import imageio.v2 as imageio

    vcfg: ValidateConfig = ctx.config["validate"]
    ro = ctx.inputs["rollouts"]
    patches = ctx.inputs["terrains"].read_table("patches")
    raw = episode_tasks(ro.read_table("episodes"), ro.read_table("trajectories"), patches, vcfg)
    if not raw:
        raise RuntimeError("validate: the rollouts artifact has no executed cycle to simulate")
    tasks = [Task.of(t, task_id=f"{t['method']}-ps{t['prediction_steps']}-{t['terrain_id']}-{t['variant']}",
                     cost=float(sum(len(r["time"]) for r in t["trajectories"])))
             for t in raw]
    tables = ctx.map_tasks(validate_episode_task, tasks, SCHEMAS)
    episodes = tables["episodes"].to_pandas()
    if episodes.empty:
        raise RuntimeError("validate: every episode task failed (see failures.parquet)")
    summary = summary_table(episodes)
    summary.to_csv(ctx.out_dir / "summary.csv", index=False)
    pictures = []
    if vcfg.gif or vcfg.snapshots:
        seen = set()
        for t in raw:
            if t["variant"] != "plan" or t["family"] in seen:
                continue
            gif = vcfg.gif and not seen
            seen.add(t["family"])
            plan, terrain = build_plan(t)
            _, _, frames = simulate_episode(plan, terrain, sim_config_from_dict(t["sim"]),
                                            camera=Camera(fps=vcfg.gif_fps))
            if vcfg.snapshots and frames:
                picks = [frames[i] for i in np.linspace(0, len(frames) - 1, 4).round().astype(int)]
                name = f"snapshots_{t['family']}.png"
                imageio.imwrite(ctx.out_dir / name, np.concatenate(picks, axis=1))
                pictures.append(name)
            if gif and frames:
                name = f"episode_{t['family']}_{t['terrain_id']}.gif"
                imageio.mimsave(ctx.out_dir / name, frames, duration=1000.0 / vcfg.gif_fps, loop=0)
                pictures.append(name)
    notes = "Pictures: " + ", ".join(pictures) if pictures else ""
    (ctx.out_dir / "report.md").write_text(to_markdown(summary, episodes, notes))
    plan_rows = episodes[episodes.variant == "plan"]
    return {"episodes": len(episodes), "no_fall_pct_plan": float(100 * (~plan_rows.fell).mean()),
            "success_pct_plan": float(100 * plan_rows.success.mean()),
            "com_rms_mean_plan": float(plan_rows.com_rms.mean()),
            "real_time_factor_median": float(episodes.real_time_factor.median()),
            "infeasible_called_failure": bool((~episodes[episodes.variant != "plan"].success).all()),
            "pictures": pictures}


def run(cfg):
    return execute(STAGE, compute, cfg)
