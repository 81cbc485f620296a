"""Stage `validate`: the planned episodes walked by Talos in PyBullet (whole-body torque control).

Plans come from the stages named in `validate.sources` (`rollouts`: baseline / MF-RHP;
`lg-rollouts`: LG-RHP, methods `lg` and `lg-fallback`), same `trajectories.parquet` schema; both
are declared inputs, so a missing one is produced first and its version is part of this stage's.
`validate.online_methods` (ours): the `publish` release's planner also plans the first terrains
of each family online in closed loop, every cycle from the simulated state (variant `online`)."""
from __future__ import annotations

import os

import pandas as pd

from pipeline.checks import ConfigError
from pipeline.sim.validate import (SCHEMAS, ValidateConfig, episode_tasks, infeasible_called_failure, online_tasks,
                                   picture_names, realtime_gif,
                                   realtime_tasks, summary_table, to_markdown, validate_episode_task,
                                   validate_online_task, validate_realtime_task)
from pipeline.parallel import Task
from pipeline.stage import Stage, StageContext, execute

STAGE = Stage(
    name="validate",
    inputs=("terrains", "rollouts", "lg-rollouts", "publish"),
    config={"validate": ValidateConfig},
    outputs=("episodes.parquet", "summary.csv", "report.md", "failures.parquet"),
    description="Talos whole-body validation of the planned episodes (baseline and LG-RHP): falls, tracking, "
                "slip, torque, friction",
)


def _planned(ctx: StageContext, vcfg: ValidateConfig) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Episodes and trajectories of every configured source, filtered to `validate.methods`."""
    eps, trs = [], []
    for src in vcfg.sources:
        art = ctx.inputs[src]
        e, t = art.read_table("episodes"), art.read_table("trajectories")
        e, t = e.assign(source=src), t.assign(source=src)
        eps.append(e)
        trs.append(t)
    episodes, trajectories = pd.concat(eps, ignore_index=True), pd.concat(trs, ignore_index=True)
    if vcfg.methods:
        found = sorted(set(episodes.method))
        missing = [m for m in vcfg.methods if m not in found]
        if missing:
            raise ConfigError(f"validate.methods: {missing} not in the sources {vcfg.sources} (they hold {found})")
        episodes = episodes[episodes.method.isin(vcfg.methods)]
    return episodes, trajectories


def _episode_or_online(task: dict, seed=None):
    if task.get("realtime"):
        return validate_realtime_task(task, seed)
    return (validate_online_task if "release" in task else validate_episode_task)(task, seed)


def compute(ctx: StageContext) -> dict:
    vcfg: ValidateConfig = ctx.config["validate"]
    patches = ctx.inputs["terrains"].read_table("patches")
    episodes_in, trajectories = _planned(ctx, vcfg)
    raw = episode_tasks(episodes_in, trajectories, patches, vcfg)
    if not raw:
        raise RuntimeError(f"validate: the sources {vcfg.sources} have no executed cycle to simulate")
    pictures = []
    if vcfg.gif or vcfg.snapshots:  # the first plan of each family renders (GIF: the first family)
        seen = set()
        for t in raw:
            if t["variant"] != "plan" or t["family"] in seen:
                continue
            t["pictures"] = {"out_dir": str(ctx.out_dir), "snapshots": vcfg.snapshots,
                             "gif": vcfg.gif and not seen, "fps": vcfg.gif_fps}
            seen.add(t["family"])
            png, gif = picture_names(t["family"], t["terrain_id"])
            pictures += [n for n, on in ((png, vcfg.snapshots), (gif, t["pictures"]["gif"])) if on]
    tasks = [Task.of(t, task_id=f"{t['method']}-ps{t['prediction_steps']}-{t['terrain_id']}-{t['variant']}",
                     cost=float(sum(len(r["time"]) for r in t["trajectories"])))
             for t in raw]
    if vcfg.online_methods:
        n_cycles = vcfg.online_max_cycles
        if n_cycles == -1:  # as many cycles as the rollouts planned per episode
            n_cycles = int(ctx.inputs["rollouts"].manifest["config"]["rhp"]["max_cycles"])
        online = online_tasks(episodes_in[episodes_in.source == "rollouts"], patches, vcfg,
                              str(ctx.inputs["publish"].path), n_cycles)
        tasks += [Task.of(t, task_id=f"online-{t['method']}-{t['terrain_id']}", cost=400.0 * n_cycles) for t in online]
        if vcfg.realtime:
            ranges = ctx.inputs["terrains"].manifest.get("config", {}).get("terrain", {})
            rts = realtime_tasks(online, vcfg, ranges)
            if vcfg.gif:
                pictures += realtime_gif(rts, ctx.out_dir, vcfg.gif_fps)
            tasks += [Task.of(t, task_id=f"realtime{'-change' if 'terrain_change' in t else ''}-{t['method']}-"
                                         f"{t['terrain_id']}", cost=400.0 * n_cycles)
                      for t in rts]
    tables = ctx.map_tasks(_episode_or_online, tasks, SCHEMAS)
    episodes = tables["episodes"].to_pandas()
    if episodes.empty:
        raise RuntimeError("validate: every episode task failed (see failures.parquet)")
    summary = summary_table(episodes)
    summary.to_csv(ctx.out_dir / "summary.csv", index=False)
    pictures = [p for p in pictures if (ctx.out_dir / p).is_file()]  # a failed task leaves none
    notes = "Pictures: " + ", ".join(pictures) if pictures else ""
    (ctx.out_dir / "report.md").write_text(to_markdown(summary, episodes, notes))
    plan_rows = episodes[episodes.variant == "plan"]
    by_method = {m: {"episodes": int(len(g)), "no_fall_pct": float(100 * (~g.fell).mean()),
                     "no_body_contact_pct": float(100 * (~g.body_contact).mean()),
                     "com_rms_mean": float(g.com_rms.mean())} for m, g in plan_rows.groupby("method")}
    on = episodes[episodes.variant == "online"]
    online = {m: {"episodes": int(len(g)), "no_fall_pct": float(100 * (~g.fell).mean()),
                  "plan_success_pct": float(100 * g.plan_success.mean()),
                  "past_large_slope": int(g.past_large_slope.fillna(False).sum()),
                  "large_episodes": int(g.past_large_slope.notna().sum())} for m, g in on.groupby("method")}
    rt = episodes[episodes.variant.isin(["realtime", "realtime-change"])]
    realtime = {f"{v}/{m}": {"episodes": int(len(g)), "no_fall_pct": float(100 * (~g.fell).mean()),
                             "cycles_in_time": int(g.cycles_in_time.sum()), "cycles_late": int(g.cycles_late.sum()),
                             "cycles_failed": int(g.cycles_failed.sum()),
                             "past_large_slope": int(g.past_large_slope.fillna(False).sum()),
                             "large_episodes": int(g.past_large_slope.notna().sum()),
                             "lag_max_s": float(g.realtime_lag_max.max())}
                for (v, m), g in rt.groupby(["variant", "method"])}
    return {"episodes": len(episodes), "sources": list(vcfg.sources), "realtime": realtime,
            "load_average": list(os.getloadavg()),
            "no_fall_pct_plan": float(100 * (~plan_rows.fell).mean()),
            "no_body_contact_pct_plan": float(100 * (~plan_rows.body_contact).mean()),
            "success_pct_plan": float(100 * plan_rows.success.mean()),
            "com_rms_mean_plan": float(plan_rows.com_rms.mean()), "by_method": by_method, "online": online,
            "real_time_factor_median": float(episodes.real_time_factor.median()),
            "infeasible_called_failure": infeasible_called_failure(episodes),
            "footsteps_moved": int(episodes.footsteps_moved.fillna(0).sum()),
            "footstep_move_max": float(episodes.footstep_move_max.max()),
            "pictures": pictures}


def run(cfg):
    return execute(STAGE, compute, cfg)
