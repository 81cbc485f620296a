"""Validation tasks and tables: planned episodes simulated on Talos.

`validate_episode_task(task, seed)` is the shard worker (module level, picklable). `task` holds
plain values: terrain patches (PATCH_SCHEMA rows), the episode's `trajectories.parquet` rows (the
rollouts stage's, self-describing: mass, gravity, world forces, patch ids), the `SimConfig` fields, and an optional perturbation
(`force_scale`, `com_offset`) that makes a deliberately infeasible plan: the planned episode
played open loop (`execution` "open-loop").
`validate_online_task(task, seed)`: the published release's planner plans the terrain online in
closed loop, every cycle from the simulated state (pipeline.sim.online, ours; variant "online",
`execution` "closed-loop", `feedback` the measured quantities).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np
import pandas as pd
import pyarrow as pa

from pipeline.checks import ConfigError, check_range
from pipeline.sim import cached_planner, rhp_pairs
from pipeline.sim.episode import SimConfig, simulate_episode
from pipeline.sim.metrics import FALL_CAUSES, Thresholds, past_large_slope, steps_past_large_slope
from pipeline.sim.online import FEEDBACK, check_feedback
from pipeline.sim.realtime import REALTIME_FEEDBACK
from pipeline.sim.plan import plan_from_rows
from pipeline.sim.talos_controller import ControllerGains
from pipeline.terrain import terrain_from_rows

F64 = pa.float64()
EPISODE_SCHEMA = pa.schema([
    ("terrain_id", pa.string()), ("family", pa.string()), ("method", pa.string()),
    ("prediction_steps", pa.int32()), ("variant", pa.string()),  # "plan" or the perturbation's name
    ("plan_success", pa.bool_()),  # the RHP episode itself succeeded (every cycle verified)
    ("cycles", pa.int32()), ("success", pa.bool_()), ("fell", pa.bool_()), ("fall_time", F64),
    ("fall_reason", pa.string()),
    # metrics.fall_cause: "-", "leg-terrain contact" (in the last second), "leg joint at its limit" or "other"; the share of
    # the last second before the fall (whole episode without one) with a leg joint at its URDF limit
    ("fall_cause", pa.string()), ("joint_limit_fraction", F64), ("joint_limit_joint", pa.string()),
    ("body_contact", pa.bool_()), ("body_contact_time", F64), ("body_contact_detail", pa.string()),
    ("sim_time", F64), ("plan_duration", F64),
    ("steps_planned", pa.int32()), ("steps_landed", pa.int32()),
    ("com_rms", F64), ("com_max", F64), ("L_rms", F64),  # m, m, kg m^2/s
    ("landing_error_mean", F64), ("landing_error_max", F64), ("slip_max", F64),  # m
    ("torque_ratio_max", F64), ("torque_ratio_joint", pa.string()),  # |tau| / URDF limit
    ("friction_violation_fraction", F64), ("friction_ratio_max", F64),
    ("qp_failures", pa.int32()), ("wall_time", F64), ("real_time_factor", F64), ("control_rate_hz", F64),
    # open-loop: the published plan played as planned; closed-loop: planned online from the simulated
    # state (feedback: which measured quantities, comma-separated; cycles_from_prediction: cycles the
    # planner could only solve from its prediction)
    ("execution", pa.string()), ("feedback", pa.string()), ("cycles_from_prediction", pa.int32()),
    ("large_step", pa.int32()), ("past_large_slope", pa.bool_()),  # metrics.past_large_slope; null off large terrains
    # the validator's repair of the plan, reported (metrics.py): footsteps it moved inside their patch, largest move (m)
    ("footsteps_moved", pa.int32()), ("footstep_move_max", F64),
    # real-time closed loop (variant realtime / realtime-change, pipeline.sim.realtime, ours): cycles whose plan
    # came in time, late (the previous plan's prediction walked, or the plan ended), failed solves, walked
    # predictions, the simulation's largest lag behind the wall clock (s), the terrain change applied
    ("cycles_in_time", pa.int32()), ("cycles_late", pa.int32()), ("cycles_failed", pa.int32()),
    ("cycles_on_prediction", pa.int32()), ("realtime_lag_max", F64), ("terrain_change", pa.string()),
])
SCHEMAS = {"episodes": EPISODE_SCHEMA}


SOURCES = ("rollouts", "lg-rollouts")  # stages whose trajectories.parquet validate simulates


@dataclass
class ValidateConfig:
    n_episodes: int = 2  # per (method, prediction steps, family); -1: every rolled-out episode
    # which planned episodes: the stages (same trajectories.parquet schema) and, optionally, only
    # these methods (empty: every method found, e.g. baseline, mf1..., lg, lg-fallback)
    sources: list = field(default_factory=lambda: ["rollouts", "lg-rollouts"])
    methods: list = field(default_factory=list)
    sim_rate_hz: float = 1000.0
    control_rate_hz: float = 1000.0
    settle_time: float = 1.0
    swing_height: float = 0.08
    swing_outward: float = 0.0  # m, ours: the swing sole bows this far away from the other foot's column at mid-swing; 0: off
    landing_margin: float = 0.01  # m, sole fitted this far inside the landing patch's front/back edges; < 0: off
    landing_margin_lateral: float = 0.03  # m, the same for the side edges (seam between left and right patches)
    max_cycles: int = -1  # cycles of each planned episode simulated; -1: all executed cycles
    # ours: on large terrains max_cycles / online_max_cycles are raised to the end of the large-slope
    # window (large_step + 3 cycles: metrics.steps_past_large_slope), so that a large row tests the slope
    large_to_window: bool = False
    gui: bool = False
    infeasible_force_scale: float = 0.5  # one perturbed copy per family (plan forces x this); 1: none
    gif: bool = True
    gif_fps: float = 10.0
    snapshots: bool = True
    # closed-loop online planning by the published release (pipeline.sim.online, ours): these
    # methods (baseline methods with 1 prediction step; lg / lg-fallback with the oracle) on the
    # first online_n_episodes test terrains of each family; [] = none
    online_methods: list = field(default_factory=list)
    online_feedback: list = field(default_factory=lambda: list(FEEDBACK))
    online_n_episodes: int = 2
    online_max_cycles: int = -1  # -1: the rollouts' rhp.max_cycles
    # ours: released RHP settings (pipeline.rhp.loop.RELEASED_KEYS) the online and real-time planner
    # plans with instead of the release's (Planner.with_rhp); {} = the release's own
    planner_rhp: dict = field(default_factory=dict)
    # real-time closed loop (ours, pipeline.sim.realtime): the online methods / terrains once more with the
    # simulation on its own clock and the planner in its own process (variant realtime); off by default
    realtime: bool = False
    realtime_factor: float = 1.0  # simulated seconds per wall-clock second
    realtime_budget_s: float = -1.0  # > 0: a plan must also be ready this long after its request (authors: 0.8); -1: off
    # measured quantities whose offset at a cycle's start is carried to the next one (realtime.REALTIME_FEEDBACK: not L)
    realtime_feedback: list = field(default_factory=lambda: list(REALTIME_FEEDBACK))
    # terrain changed on the fly (ours, pipeline.sim.terrain_change; needs realtime): each realtime episode once
    # more with the patch two steps ahead re-tilted at the start of cycle terrain_change_cycle (variant realtime-change)
    terrain_change: bool = False
    terrain_change_cycle: int = 2
    thresholds: Thresholds = field(default_factory=Thresholds)
    gains: ControllerGains = field(default_factory=ControllerGains)

    def __post_init__(self):
        if isinstance(self.thresholds, dict):
            self.thresholds = Thresholds(**self.thresholds)
        if isinstance(self.gains, dict):
            self.gains = ControllerGains(**self.gains)
        from pipeline.sim.talos_controller import check_gains
        check_gains(self.gains)
        self.sources, self.methods = [str(x) for x in self.sources], [str(x) for x in self.methods]
        bad = [x for x in self.sources if x not in SOURCES]
        if bad or not self.sources or len(set(self.sources)) != len(self.sources):
            raise ConfigError(f"validate.sources: got {self.sources}; allowed: a non-empty list of distinct "
                              f"names from {list(SOURCES)}")
        if self.n_episodes == 0 or self.n_episodes < -1:
            raise ConfigError(f"validate.n_episodes: got {self.n_episodes}; allowed: a positive count or -1 (all)")
        if self.max_cycles == 0 or self.max_cycles < -1:
            raise ConfigError(f"validate.max_cycles: got {self.max_cycles}; allowed: a positive count or -1 (all)")
        if self.online_n_episodes == 0 or self.online_n_episodes < -1:
            raise ConfigError(f"validate.online_n_episodes: got {self.online_n_episodes}; allowed: a positive count or -1")
        if self.online_max_cycles == 0 or self.online_max_cycles < -1:
            raise ConfigError(f"validate.online_max_cycles: got {self.online_max_cycles}; allowed: a positive count or -1")
        from pipeline.formulations.centroidal import METHODS
        from pipeline.sim.online import ONLINE_GUIDED

        allowed = list(METHODS) + list(ONLINE_GUIDED)
        self.online_methods = [str(m) for m in self.online_methods]
        bad = [m for m in self.online_methods if m not in allowed]
        if bad or len(set(self.online_methods)) != len(self.online_methods):
            raise ConfigError(f"validate.online_methods: got {self.online_methods}; allowed: distinct names from {allowed}")
        try:
            self.online_feedback = list(check_feedback(self.online_feedback))
        except ConfigError as e:
            raise ConfigError(f"validate.{e}") from None
        try:
            self.realtime_feedback = list(check_feedback(self.realtime_feedback))
        except ConfigError as e:
            raise ConfigError(f"validate.realtime_feedback: {str(e).split(': ', 1)[1]}") from None
        check_range("validate.realtime_factor", self.realtime_factor, lo=0.05, hi=20.0)
        if not (self.realtime_budget_s == -1.0 or 0.0 < self.realtime_budget_s <= 10.0):
            raise ConfigError(f"validate.realtime_budget_s: got {self.realtime_budget_s}; allowed: -1 (off) or (0, 10] s")
        check_range("validate.terrain_change_cycle", self.terrain_change_cycle, lo=0, hi=100)
        if self.terrain_change and not self.realtime:
            raise ConfigError("validate.terrain_change: needs validate.realtime=true (the change happens on the "
                              "simulator's clock)")
        if self.realtime and not self.online_methods:
            raise ConfigError("validate.realtime: needs validate.online_methods (the methods it plans with); got []")
        self.planner_rhp = check_planner_rhp(self.planner_rhp)
        check_range("validate.infeasible_force_scale", self.infeasible_force_scale, lo=0.0, hi=1.0)
        check_range("validate.gif_fps", self.gif_fps, lo=1.0, hi=60.0)
        try:
            self.sim_config()
        except ConfigError as e:
            raise ConfigError(f"validate.{e}") from None

    def sim_config(self) -> SimConfig:
        return SimConfig(sim_rate_hz=self.sim_rate_hz, control_rate_hz=self.control_rate_hz,
                         settle_time=self.settle_time, swing_height=self.swing_height, swing_outward=self.swing_outward,
                         landing_margin=self.landing_margin, landing_margin_lateral=self.landing_margin_lateral,
                         gui=self.gui,
                         thresholds=self.thresholds, gains=self.gains)


def sim_config_from_dict(d: dict) -> SimConfig:
    d = dict(d)
    d["thresholds"] = Thresholds(**d["thresholds"]) if isinstance(d.get("thresholds"), dict) else d.get("thresholds")
    d["gains"] = ControllerGains(**d["gains"]) if isinstance(d.get("gains"), dict) else d.get("gains")
    return SimConfig(**{k: v for k, v in d.items() if v is not None})


def build_plan(task: dict):
    terrain = terrain_from_rows(task["patches"])
    plan = plan_from_rows(task["trajectories"], terrain,
                          swing_height=float(task["sim"].get("swing_height", 0.08)),
                          swing_outward=float(task["sim"].get("swing_outward", 0.0)),
                          force_scale=float(task.get("force_scale", 1.0)),
                          com_offset=task.get("com_offset", (0.0, 0.0, 0.0)),
                          landing_margin=(float(task["sim"].get("landing_margin", -1.0)),
                                          float(task["sim"].get("landing_margin_lateral", -1.0))))
    return plan, terrain


def picture_names(family: str, terrain_id: str, variant: str = "plan") -> tuple[str, str]:
    """(snapshots PNG, episode GIF) file names of a picture episode (a variant other than the
    open-loop plan's is named in them)."""
    tag = "" if variant == "plan" else f"_{variant}"
    return f"snapshots_{family}{tag}.png", f"episode_{family}_{terrain_id}{tag}.gif"


def picture_title(terrain, method: str, prediction_steps: int, variant: str) -> str:
    large = "" if terrain.large_step is None else f", large slope (red) at step {terrain.large_step}"
    return f"{terrain.terrain_id} ({terrain.family}{large}) - {method}-ps{prediction_steps} {variant}"


def infeasible_called_failure(episodes: pd.DataFrame) -> bool | None:
    """Every deliberately infeasible copy (variant forces_x...) called a failure; None without one.
    Over those rows only: the plans and the closed-loop rows are not must-fail episodes."""
    bad = episodes[episodes.variant.astype(str).str.startswith("forces_x")]
    return bool((~bad.success.astype(bool)).all()) if len(bad) else None


def validate_episode_task(task: dict, seed=None) -> dict[str, list[dict]]:
    """One simulated episode; with task['pictures'] ({out_dir, snapshots, gif, fps}) the same
    simulation also renders its pictures (the camera does not step the physics)."""
    from pipeline.sim.episode import Camera, frame_labels, stride_frames, write_pictures
    plan, terrain = build_plan(task)
    pics = task.get("pictures")
    metrics, arrays, frames = simulate_episode(plan, terrain, sim_config_from_dict(task["sim"]),
                                               camera=Camera(fps=pics["fps"]) if pics else None)
    if pics:
        png, gif = picture_names(task["family"], task["terrain_id"])
        write_pictures(frames, pics["out_dir"], png if pics["snapshots"] else None, gif if pics["gif"] else None,
                       pics["fps"], title=picture_title(terrain, task["method"], task["prediction_steps"], task["variant"]),
                       frame_labels=frame_labels(arrays, len(plan.swings)),
                       period_frames=stride_frames(plan, pics["fps"]))
    row = {k: task[k] for k in ("terrain_id", "family", "method", "prediction_steps", "variant", "plan_success")}
    row["cycles"] = len(task["trajectories"])
    row.update({k: metrics[k] for k in EPISODE_SCHEMA.names if k in metrics})
    row.update(execution="open-loop", feedback="", cycles_from_prediction=None, large_step=terrain.large_step,
               past_large_slope=past_large_slope(metrics["fell"], metrics["steps_landed"], terrain.large_step))
    return {"episodes": [row]}




def validate_online_task(task: dict, seed=None) -> dict[str, list[dict]]:
    """One terrain planned online in closed loop by the release and walked (pipeline.sim.online)."""
    from pipeline.sim.online import method_args, simulate_online

    terrain = terrain_from_rows(task["patches"])
    method = task["method"]
    args = method_args(method)
    planner = cached_planner(task["release"], rhp_pairs(task.get("planner_rhp")))
    m, _, _, _ = simulate_online(planner, terrain, sim_config_from_dict(task["sim"]), **args,
                                 n_cycles=task["n_cycles"], feedback=task["feedback"])
    row = {"terrain_id": task["terrain_id"], "family": task["family"], "method": method,
           "prediction_steps": args["prediction_steps"] or 0, "variant": "online",
           "plan_success": bool(m["plan_success"]), "cycles": int(m["cycles_succeeded"])}
    row.update({k: m[k] for k in EPISODE_SCHEMA.names if k in m and k not in row})
    row.update(execution="closed-loop", feedback=",".join(task["feedback"]), large_step=terrain.large_step,
               past_large_slope=past_large_slope(m["fell"], m["steps_landed"], terrain.large_step))
    return {"episodes": [row]}


def validate_realtime_task(task: dict, seed=None) -> dict[str, list[dict]]:
    """One terrain walked in the real-time closed loop (pipeline.sim.realtime), the planner in its
    own process; with task['terrain_change'] a patch re-tilted mid-episode (pipeline.sim.terrain_change).
    With task['pictures'] ({out_dir, gif, fps}) the episode's GIF is rendered as it is walked (each
    frame costs wall time: the episode's real-time factor and lag are recorded as they come)."""
    import zlib

    from pipeline.sim.episode import Camera, frame_labels, write_pictures
    from pipeline.sim.online import n_cycles_available
    from pipeline.sim.realtime import realtime_client, simulate_realtime
    from pipeline.sim.terrain_change import TerrainChange

    terrain = terrain_from_rows(task["patches"])
    method = task["method"]
    client = realtime_client(task["release"], method, rhp_pairs(task.get("planner_rhp")))
    change = None
    try:
        n = min(int(task["n_cycles"]), n_cycles_available(None, terrain, client.mode, client.prediction_steps))
        if task.get("terrain_change") is not None:
            tc = task["terrain_change"]
            change = TerrainChange(at_cycle=int(tc["cycle"]), seed=zlib.crc32(terrain.terrain_id.encode()),
                                   moderate_deg=tuple(tc["moderate_deg"]), large_deg=tuple(tc["large_deg"]))
        pics = task.get("pictures")
        m, arrays, frames, _ = simulate_realtime(client, terrain, sim_config_from_dict(task["sim"]), label=method,
                                                 n_cycles=n, realtime_factor=float(task["realtime_factor"]),
                                                 budget_s=None if task["budget_s"] <= 0 else float(task["budget_s"]),
                                                 feedback=task["feedback"], terrain_change=change,
                                                 camera=Camera(fps=pics["fps"]) if pics else None)
    finally:
        client.close()
    variant = "realtime-change" if change is not None else "realtime"
    if pics and pics["gif"] and frames:
        _, gif = picture_names(task["family"], task["terrain_id"], variant)
        labels = frame_labels(arrays, int(m["steps_planned"]))
        if change is not None and change.applied_k >= 0:  # from the frame the scene changed
            t_change = change.applied_k / sim_config_from_dict(task["sim"]).sim_rate_hz
            labels = [f"{s}, patch {change.patch_index} re-tilted {change.new['tilt_axis']} {change.new['tilt_deg']:.0f} deg"
                      if t >= t_change else s
                      for s, t in zip(labels, arrays.get("frame_t", []))]
        write_pictures(frames, pics["out_dir"], None, gif, pics["fps"],
                       title=f"{terrain.terrain_id} ({terrain.family}) - {method}, real time", frame_labels=labels)
    row = {"terrain_id": task["terrain_id"], "family": task["family"], "method": method,
           "prediction_steps": client.prediction_steps if client.mode == "baseline" else 0,
           "variant": variant,
           "plan_success": bool(m["plan_success"]), "cycles": int(m["cycles_in_time"] + m["cycles_on_prediction"])}
    row.update({k: m[k] for k in EPISODE_SCHEMA.names if k in m and k not in row})
    row.update(execution="closed-loop real-time", feedback=",".join(task["feedback"]), large_step=terrain.large_step,
               past_large_slope=past_large_slope(m["fell"], m["steps_landed"], terrain.large_step),
               terrain_change=change.summary() if change is not None else "")
    return {"episodes": [row]}


def realtime_gif(tasks: list[dict], out_dir, fps: float) -> list[str]:
    """Marks one real-time task to render its GIF, the first with a terrain change (else the
    first); returns the GIF's name ([] without a task)."""
    if not tasks:
        return []
    t = next((t for t in tasks if "terrain_change" in t), tasks[0])
    t["pictures"] = {"out_dir": str(out_dir), "gif": True, "fps": float(fps)}
    return [picture_names(t["family"], t["terrain_id"], "realtime-change" if "terrain_change" in t else "realtime")[1]]


def check_planner_rhp(settings) -> dict:
    """validate.planner_rhp checked before work: keys of the release's RHP settings, values as
    RHPConfig accepts them (ConfigError naming the key and the allowed keys / values)."""
    from dataclasses import replace

    from pipeline.rhp.loop import RELEASED_KEYS, RHPConfig

    if not isinstance(settings, dict):
        raise ConfigError(f"validate.planner_rhp: got {settings!r}; allowed: a mapping of released RHP settings "
                          f"{list(RELEASED_KEYS)} to values")
    settings = {str(k): (list(v) if isinstance(v, (list, tuple)) else v) for k, v in settings.items()}
    unknown = sorted(k for k in settings if k not in RELEASED_KEYS)
    if unknown:
        raise ConfigError(f"validate.planner_rhp: unknown keys {unknown}; allowed: {list(RELEASED_KEYS)}")
    try:
        replace(RHPConfig(), **settings)
    except ConfigError as e:
        raise ConfigError(f"validate.planner_rhp: {e}") from None
    return settings


def realtime_tasks(online: list[dict], vcfg: ValidateConfig, terrain_ranges: dict | None = None) -> list[dict]:
    """The online tasks once more in real time (and, with terrain_change, once more with a change)."""
    r = terrain_ranges or {}
    change = {"cycle": vcfg.terrain_change_cycle,
              "moderate_deg": [r.get("moderate_min_deg", 5.0), r.get("moderate_max_deg", 12.0)],
              "large_deg": [r.get("large_min_deg", 17.0), r.get("large_max_deg", 26.0)]}
    out = []
    for t in online:
        base = {**t, "realtime": True, "realtime_factor": vcfg.realtime_factor, "budget_s": vcfg.realtime_budget_s,
                "feedback": list(vcfg.realtime_feedback)}
        out.append(base)
        if vcfg.terrain_change:
            out.append({**base, "terrain_change": change})
    return out


def online_tasks(episodes: pd.DataFrame, patches: pd.DataFrame, vcfg: ValidateConfig, release: str,
                 n_cycles: int) -> list[dict]:
    """One task per online method and terrain: per family, the first online_n_episodes terrains
    (by id) of the planned episodes' test split, i.e. the terrains the open-loop rows walk first."""
    sim = asdict(vcfg.sim_config())
    tasks = []
    test = episodes[episodes.split == "test"] if "split" in episodes else episodes
    for fam, g in test.groupby("family", sort=True):
        ids = sorted(set(g.terrain_id))
        if vcfg.online_n_episodes > 0:
            ids = ids[:vcfg.online_n_episodes]
        for method in vcfg.online_methods:
            for tid in ids:
                pt = patches[patches.terrain_id == tid]
                tasks.append({"terrain_id": tid, "family": fam, "method": method, "release": release,
                              "planner_rhp": dict(vcfg.planner_rhp),
                              "patches": pt.to_dict("records"), "feedback": list(vcfg.online_feedback),
                              "n_cycles": cycles_limit(n_cycles, pt, vcfg.large_to_window), "sim": sim})
    return tasks


def cycles_limit(limit: int, patches: pd.DataFrame, large_to_window: bool) -> int:
    """Cycles to simulate on a terrain (patch rows): `limit` (-1: all), raised on a large terrain
    to the end of its large-slope window when large_to_window (ValidateConfig)."""
    if not large_to_window or limit <= 0 or "large_slope" not in patches:
        return limit
    large = patches[patches.large_slope.astype(bool)]
    if large.empty:
        return limit
    return max(limit, steps_past_large_slope(int(large.patch_index.iloc[0]) - 2))


def episode_tasks(episodes: pd.DataFrame, trajectories: pd.DataFrame, patches: pd.DataFrame,
                  vcfg: ValidateConfig) -> list[dict]:
    """One task per selected planned episode (the first n_episodes with executed cycles per
    method / prediction steps / family, by terrain id), plus one perturbed copy per family."""
    sim = asdict(vcfg.sim_config())
    tasks, perturbed = [], set()
    for (method, ps, fam), group in episodes.sort_values("terrain_id").groupby(
            ["method", "prediction_steps", "family"], sort=True):
        chosen = 0
        for ep in group.itertuples():
            sel = ((trajectories.terrain_id == ep.terrain_id) & (trajectories.method == method)
                   & (trajectories.prediction_steps == ps))
            tr = trajectories[sel].sort_values("cycle")
            pt = patches[patches.terrain_id == ep.terrain_id]
            limit = cycles_limit(vcfg.max_cycles, pt, vcfg.large_to_window)
            if limit > 0:
                tr = tr[tr.cycle < limit]
            if tr.empty:
                continue
            base = {"terrain_id": ep.terrain_id, "family": fam, "method": method, "prediction_steps": int(ps),
                    "plan_success": bool(ep.success),
                    "patches": pt.to_dict("records"), "trajectories": tr.to_dict("records"), "sim": sim}
            tasks.append({**base, "variant": "plan"})
            if vcfg.infeasible_force_scale < 1.0 and fam not in perturbed:
                perturbed.add(fam)
                tasks.append({**base, "variant": f"forces_x{vcfg.infeasible_force_scale:g}",
                              "force_scale": vcfg.infeasible_force_scale})
            chosen += 1
            if vcfg.n_episodes > 0 and chosen >= vcfg.n_episodes:
                break
    return tasks


def summary_table(df: pd.DataFrame) -> pd.DataFrame:
    rows = []
    for (variant, method, ps, fam), g in df.groupby(["variant", "method", "prediction_steps", "family"], sort=True):
        rows.append({"variant": variant, "method": method, "prediction_steps": int(ps), "family": fam,
                     "episodes": len(g), "no_fall_pct": 100.0 * float((~g.fell).mean()),
                     "no_body_contact_pct": 100.0 * float((~g.body_contact).mean()),
                     "success_pct": 100.0 * float(g.success.mean()),
                     "steps_landed": f"{int(g.steps_landed.sum())}/{int(g.steps_planned.sum())}",
                     "plan_success_pct": 100.0 * float(g.plan_success.mean()),
                     # k/n walked past it, and how many of the n plans (as simulated) reach past it at all
                     "past_large_slope": (f"{int(g.past_large_slope.fillna(False).sum())}/{len(g)} "
                                          f"({int((g.steps_planned >= steps_past_large_slope(g.large_step)).sum())} planned past it)"
                                          if g.past_large_slope.notna().any() else "-"),
                     "falls_by_cause": _cause_counts(g),
                     "cycles_in_time": (f"{int(g.cycles_in_time.sum())}/{int((g.cycles_in_time + g.cycles_late + g.cycles_failed).sum())}"
                                        f" ({int(g.cycles_late.sum())} late, {int(g.cycles_failed.sum())} failed)"
                                        if "cycles_in_time" in g and g.cycles_in_time.notna().any() else "-"),
                     # the validator's repair, reported: footsteps sent inside their patch / steps, largest move
                     "footsteps_moved": (f"{int(g.footsteps_moved.fillna(0).sum())}/{int(g.steps_planned.sum())} "
                                         f"(max {100 * float(g.footstep_move_max.fillna(0).max()):.1f} cm)"),
                     "com_rms_mean": g.com_rms.mean(), "com_max": g.com_max.max(), "L_rms_mean": g.L_rms.mean(),
                     "landing_err_max": g.landing_error_max.max(), "slip_max": g.slip_max.max(),
                     "torque_ratio_max": g.torque_ratio_max.max(),
                     "friction_violation_pct": 100.0 * g.friction_violation_fraction.mean(),
                     "real_time_factor": g.real_time_factor.median()})
    return pd.DataFrame(rows)


def _moved(r) -> str:
    n = getattr(r, "footsteps_moved", None)
    if n is None or n != n:
        return "-"
    return f"{int(n)} (max {100 * float(r.footstep_move_max):.1f} cm)" if n else "0"


def _cause_counts(g: pd.DataFrame) -> str:
    """'leg joint at its limit 3, leg-terrain contact 1' over a group's falls ('-' without one)."""
    c = g.fall_cause[g.fell].value_counts()
    return ", ".join(f"{k} {v}" for k, v in c.items()) if len(c) else "-"


def _why_table(plan_rows: pd.DataFrame) -> pd.DataFrame:
    rows = []
    for (method, ps, fam), g in plan_rows.groupby(["method", "prediction_steps", "family"], sort=True):
        row = {"method": f"{method}-ps{ps}", "family": fam, "episodes": len(g), "no fall": int((~g.fell).sum())}
        for cause in FALL_CAUSES:
            row[f"fall: {cause}"] = int((g.fell & (g.fall_cause == cause)).sum())
        large = g.large_step.notna() & (g.large_step >= 0)
        row["plan ends before the large slope"] = (int((large & (g.steps_planned < steps_past_large_slope(g.large_step))).sum())
                                                   if large.any() else "-")
        row["past the large slope"] = int(g.past_large_slope.fillna(False).sum()) if large.any() else "-"
        rows.append(row)
    return pd.DataFrame(rows)


def _md_table(df: pd.DataFrame) -> str:
    cols = list(df.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(str(r[c]) for c in cols) + " |" for _, r in df.iterrows()]
    return "\n".join(lines)


EXECUTION_LABELS = {"plan": "open loop", "online": "closed loop (online, the sim waits)",
                    "realtime": "closed loop (real time)", "realtime-change": "closed loop (real time, terrain changed)"}


def side_by_side(summary: pd.DataFrame) -> pd.DataFrame:
    """One row per method and execution (open loop: the published plan; online: closed loop), one
    column group per family (the issue's baseline vs LG-RHP table)."""
    s = summary[summary.variant.isin(["plan", "online", "realtime", "realtime-change"])]
    if s.empty:
        return pd.DataFrame()
    rows = []
    for (variant, method, ps), g in s.groupby(["variant", "method", "prediction_steps"], sort=True):
        row = {"method": f"{method}-ps{ps}", "execution": EXECUTION_LABELS.get(variant, "open loop")}
        for r in g.itertuples():
            row[f"{r.family}: no fall"] = f"{r.no_fall_pct:.0f} % ({r.episodes})"
            if r.past_large_slope != "-":
                row[f"{r.family}: past the large slope"] = r.past_large_slope
            if r.cycles_in_time != "-":
                row[f"{r.family}: cycles in time"] = r.cycles_in_time
            row[f"{r.family}: no leg-terrain contact"] = f"{r.no_body_contact_pct:.0f} %"
            row[f"{r.family}: CoM RMS"] = f"{r.com_rms_mean:.3f}"
            row[f"{r.family}: steps"] = r.steps_landed
        rows.append(row)
    out = pd.DataFrame(rows).fillna("-")
    return out.sort_values(["method", "execution"], kind="stable").reset_index(drop=True)


def to_markdown(summary: pd.DataFrame, episodes: pd.DataFrame, notes: str = "") -> str:
    def fmt(v):
        if isinstance(v, float):
            return "-" if np.isnan(v) else f"{v:.3g}"
        return str(v)

    cols = list(summary.columns)
    side = side_by_side(summary)
    out = ["# Whole-body validation (Talos, PyBullet, placo torque control)", "",
           "## Side by side (planned episodes: variant `plan` open loop, `online` closed loop)", "",
           "`online` columns (ours): the published release plans each cycle from the simulated state "
           "(pipeline/sim/online.py; no latency: the simulation waits for the planner). "
           "`realtime` (ours, `validate.realtime`): the simulation on its own clock, the planner in its own process "
           "planning cycle i+1 while cycle i is walked; a plan not ready when its cycle ends is late (the previous "
           "plan's prediction walked, else the plan ends; pipeline/sim/realtime.py); `realtime-change`: the same with "
           "the patch two steps ahead re-tilted mid-episode (pipeline/sim/terrain_change.py). "
           "Past the large slope: no fall and the foot on the large patch landed beyond it "
           "(pipeline/sim/metrics.py); a plan that ends before does not count. "
           "Per family and method: episodes walked without a fall (%: pelvis height or trunk tilt), "
           "episodes without a non-foot link touching the terrain (%; recorded, the episode goes on), "
           "CoM tracking RMS (m, mean over episodes), steps landed / planned.", "",
           _md_table(side) if not side.empty else "(no planned episode)", "",
           "## Per method, prediction steps, family and variant", "",
           "One row per method, prediction steps and terrain family; `variant` `plan` is the planned "
           "episode as published by the rollouts stage, `online` planned in closed loop by the release, "
           "`forces_x...` the same plan with its contact "
           "forces scaled (a deliberately infeasible plan: the validator must call it a failure). "
           "Definitions in `pipeline/sim/metrics.py`. Lengths in m, L in kg m^2/s.", "",
           "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    out += ["| " + " | ".join(fmt(r[c]) for c in cols) + " |" for _, r in summary.iterrows()]
    out += ["", "## Episodes", "",
            "`leg joint at limit`: the share of the last second before the fall (of the whole episode "
            "without one) with a leg joint within 0.01 rad of its URDF limit, and the joint most often there.", "",
            "`footsteps moved`: planned footsteps the validator sent inside their landing patch "
            "(`validate.landing_margin`, `landing_margin_lateral`; < 0: off) and the largest move: the plan "
            "as walked differs from the plan as published by this much (landing errors are against the "
            "published footsteps).", "",
            "| terrain | method | variant | success | fell | reason | cause | first leg-terrain contact "
            "| leg joint at limit | CoM RMS | steps | footsteps moved |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in episodes.itertuples():
        touch = f"{r.body_contact_detail} (t {r.body_contact_time:.2f} s)" if r.body_contact else "-"
        limit = (f"{100 * r.joint_limit_fraction:.0f} % {r.joint_limit_joint or ''}".strip()
                 if r.joint_limit_fraction == r.joint_limit_fraction else "-")  # NaN: not simulated
        out.append(f"| {r.terrain_id} | {r.method}-ps{r.prediction_steps} | {r.variant} | {r.success} | {r.fell} "
                   f"| {r.fall_reason or '-'} | {r.fall_cause} | {touch} | {limit} | {fmt(r.com_rms)} "
                   f"| {r.steps_landed}/{r.steps_planned} | {_moved(r)} |")
    plan_rows = episodes[episodes.variant == "plan"]
    events = [(("fall: pelvis height" if r.fall_reason.startswith("pelvis") else "fall: trunk tilt")
               if r.fell else None) for r in plan_rows.itertuples()]
    touches = [("leg-terrain contact: " + r.body_contact_detail.split(" on patch")[0] if r.body_contact else None)
               for r in plan_rows.itertuples()]
    counts = pd.Series([e for e in events + touches if e]).value_counts()
    if len(counts):
        out += ["", "## Falls and leg-terrain contacts of the planned episodes", "",
                "`leg_*_4_link` is the shin/knee (its collision mesh reaches 7 cm inwards of the leg at "
                "ankle height); an episode can count in both rows (a contact, then a fall).", "",
                "| event | episodes |", "|---|---|"]
        out += [f"| {c} | {n} |" for c, n in counts.items()]
    why = _why_table(plan_rows)
    if not why.empty:
        out += ["", "## Why the planned episodes fall, or do not get past the large slope", "",
                "Per method and family: falls by `fall_cause` (metrics.py: a leg-terrain contact in the last "
                "second before the fall, else a leg joint at its limit for >= half of the last second, else other), and on "
                "large terrains how many plans end before the large slope (the RHP failed there: no "
                "controller can walk past it).", "", _md_table(why)]
    if notes:
        out += ["", notes]
    return "\n".join(out) + "\n"
