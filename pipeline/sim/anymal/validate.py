"""Stage `validate-gait` science: map-selected ANYmal gaits executed in PyBullet.

Per configured point (v, T, slope_deg): `Planner.select_gait('anymal', objective, slope, v, T)` of
the release (gait map -> gait pattern; warm-started periodic SRB TO), the N-cycle reference
(pipeline.sim.anymal.plan), the whole-body torque controller (pipeline.sim.anymal.controller) and
the episode metrics (pipeline.sim.anymal.episode). Plus one copy of the first point's plan with
its forces scaled (`infeasible_force_scale`): the validator must call it a failure. It is called one
because the simulated contact forces disagree with the halved plan's (`force_rms`): the QP tracks
the motion with the forces the robot needs, so the copy need not fall (the stage reports
`infeasible_force_mismatch_detected` and how many copies fell).

`slope_fallback: flat_map` (ours, not the thesis): a slope without a map in the release takes the
gait selected on the flat (0 deg) map and solves the periodic TO at the requested slope, warm-
started from the flat map's region (the thesis has one map per slope).
`com_drop` (ours, diagnostic): each plan once more with its CoM lowered by com_drop along the
normal (footholds, timing and forces as planned). With eq. 34's box alone the flat plans' footholds
lay beyond the URDF legs' reach (reach.py) and only this variant walked; the SRB model now bounds
the hip-foothold distance too (robots.quadruped.AnymalConfig.reach_ratio, ours).
`controller_check` (ours): per slope one extra episode on a synthetic trot at that slope's first
(v, T) (nominal footholds, 25 % swing phases, not a plan): separates controller failures from plan
properties.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np
import pyarrow as pa

from pipeline.checks import ConfigError, check_range
from pipeline.sim import cached_planner
from pipeline.sim.anymal.controller import AnymalGains
from pipeline.sim.anymal.episode import AnymalSimConfig, AnymalThresholds, simulate_gait
from pipeline.sim.anymal.plan import GaitPlan, gait_plan, nominal_trot
from pipeline.sim.anymal.reach import plan_reach
from pipeline.sim.episode import Camera, write_pictures

FALLBACKS = ("none", "flat_map")
F64 = pa.float64()
EPISODE_SCHEMA = pa.schema([
    ("point", pa.int32()), ("v", F64), ("T", F64), ("slope_deg", F64),  # m/s, s, deg
    ("variant", pa.string()),  # "plan", "forces_x<scale>" (must fail), "controller-check"
    ("map", pa.string()), ("selected_on", pa.string()),  # the release map used; "flat_map fallback (ours)"
    ("gait_name", pa.string()), ("gait_key", pa.string()), ("gait_probability", F64),
    ("plan_success", pa.bool_()), ("plan_status", pa.string()), ("plan_cost", F64), ("solve_time", F64),
    ("phase_durations", pa.list_(F64)), ("swing_min", F64),  # s: the shortest swing of the plan
    ("reach_ratio_max", F64), ("reach_leg", pa.string()),  # planned hip-foothold distance / leg length (reach.py)
    ("n_cycles", pa.int32()), ("success", pa.bool_()), ("fell", pa.bool_()), ("fall_time", F64),
    ("fall_reason", pa.string()), ("sim_time", F64), ("plan_duration", F64),
    ("com_rms", F64), ("com_max", F64), ("com_rms_x", F64), ("com_rms_z", F64),  # m
    ("orientation_rms_deg", F64), ("orientation_max_deg", F64),
    ("force_rms", F64),  # |sum f_sim - sum f_plan| / (m g), RMS
    ("slip_max", F64), ("torque_ratio_max", F64), ("torque_ratio_joint", pa.string()),
    ("qp_failures", pa.int32()), ("wall_time", F64), ("real_time_factor", F64), ("control_rate_hz", F64),
    ("force_scale", F64),
])
SCHEMAS = {"episodes": EPISODE_SCHEMA}


@dataclass
class GaitPoint:
    v: float = 0.45  # m/s
    T: float = 0.75  # s, gait cycle
    slope_deg: float = 0.0


@dataclass
class ValidateGaitConfig:
    robot: str = "anymal"
    objective: str = "J3"
    points: list[GaitPoint] = field(default_factory=lambda: [GaitPoint(0.45, 0.75, 0.0), GaitPoint(0.45, 0.75, 20.0)])
    slope_fallback: str = "none"  # "none" (fail before work) or "flat_map" (ours, see the module docstring)
    warm_start: str = "knn"
    n_cycles: int = 3
    swing_height: float = 0.03  # m: the plans' swings last 0.10-0.11 s (10 % phase minimum); 0.05 m tipped the 20 deg point over
    infeasible_force_scale: float = 0.5  # one copy of point 0's plan with forces x this; 1: none
    controller_check: bool = True
    # ours (diagnostic, not the plan): per point one more episode of the plan with its CoM lowered
    # by this much along the slope normal (m; 0: off), testing whether the leg reach is why it fails
    com_drop: float = 0.07
    sim_rate_hz: float = 1000.0
    control_rate_hz: float = 1000.0
    mu: float = 0.6  # ground friction = the gait model's mu (robot/anymal)
    gif: bool = True
    gif_fps: float = 12.0
    snapshots: bool = True
    thresholds: AnymalThresholds = field(default_factory=AnymalThresholds)
    gains: AnymalGains = field(default_factory=AnymalGains)

    def __post_init__(self):
        if isinstance(self.thresholds, dict):
            self.thresholds = AnymalThresholds(**self.thresholds)
        if isinstance(self.gains, dict):
            self.gains = AnymalGains(**self.gains)
        self.points = [GaitPoint(**p) if isinstance(p, dict) else p for p in self.points]
        check_range("validate_gait.robot", self.robot, choices=("anymal",))
        check_range("validate_gait.objective", self.objective, choices=("J1", "J2", "J3"))
        if not self.points:
            raise ConfigError("validate_gait.points: give at least one (v, T, slope_deg) point")
        for i, p in enumerate(self.points):
            check_range(f"validate_gait.points[{i}].v", p.v, lo=1e-3, hi=5.0)
            check_range(f"validate_gait.points[{i}].T", p.T, lo=0.05, hi=5.0)
            check_range(f"validate_gait.points[{i}].slope_deg", p.slope_deg, lo=-45.0, hi=45.0)
        check_range("validate_gait.slope_fallback", self.slope_fallback, choices=FALLBACKS)
        check_range("validate_gait.warm_start", self.warm_start, choices=("knn", "mean", "none"))
        check_range("validate_gait.n_cycles", self.n_cycles, lo=1, hi=50)
        check_range("validate_gait.swing_height", self.swing_height, lo=0.0, hi=0.3)
        check_range("validate_gait.com_drop", self.com_drop, lo=0.0, hi=0.2)
        check_range("validate_gait.infeasible_force_scale", self.infeasible_force_scale, lo=0.0, hi=1.0)
        check_range("validate_gait.gif_fps", self.gif_fps, lo=1.0, hi=60.0)
        self.sim_config()

    def sim_config(self) -> AnymalSimConfig:
        return AnymalSimConfig(sim_rate_hz=self.sim_rate_hz, control_rate_hz=self.control_rate_hz, mu=self.mu,
                               thresholds=self.thresholds, gains=self.gains)


# --- selection ---------------------------------------------------------------------------------
def check_points(planner, cfg: ValidateGaitConfig) -> list[dict]:
    """Before any work: per point the release map it uses, or ConfigError naming the field, the
    missing (robot, objective, slope) and the maps the release holds."""
    from pipeline.planner.inputs import PlannerInputError

    held = [(g.model, g.objective, g.slope_deg) for g in planner.gait_groups]
    out = []
    for i, p in enumerate(cfg.points):
        want = (cfg.robot, cfg.objective, float(p.slope_deg))
        group = next((g for g in planner.gait_groups if (g.model, g.objective) == want[:2]
                      and abs(g.slope_deg - p.slope_deg) <= 1e-6), None)
        via = "map"
        if group is None and cfg.slope_fallback == "flat_map":
            group = next((g for g in planner.gait_groups if (g.model, g.objective) == want[:2]
                          and abs(g.slope_deg) <= 1e-6), None)
            via = "flat_map fallback (ours)"
        if group is None:
            hint = "" if cfg.slope_fallback == "flat_map" else " (validate_gait.slope_fallback=flat_map solves it on the flat map)"
            raise ConfigError(f"validate_gait.points[{i}].slope_deg: release {planner.name!r} has no gait map for "
                              f"(robot={want[0]}, objective={want[1]}, slope={want[2]:g} deg)"
                              f"{'' if via == 'map' else ' nor a flat one'}; it holds {held}{hint}")
        try:
            planner.check_gait_task(cfg.robot, cfg.objective, group.slope_deg, p.v, p.T, cfg.warm_start)
        except PlannerInputError as e:
            field_ = "v" if "(v=" in str(e) else ("T" if "(T=" in str(e) else "slope_deg")
            raise ConfigError(f"validate_gait.points[{i}].{field_}: {e}") from None
        out.append({"point": i, "v": float(p.v), "T": float(p.T), "slope_deg": float(p.slope_deg),
                    "map": group.name, "selected_on": via})
    return out


def select_at_slope(planner, cfg_robot: str, objective: str, map_slope: float, slope_deg: float, v: float, T: float,
                    warm_start: str = "knn"):
    """GaitSelection on the map of `map_slope`; with slope_deg != map_slope (the flat_map fallback)
    the periodic TO is solved at slope_deg, warm-started from that map's gait region."""
    from dataclasses import replace

    from pipeline.planner.gait import select

    g, v, T = planner.check_gait_task(cfg_robot, objective, map_slope, v, T, warm_start)
    if abs(map_slope - slope_deg) <= 1e-9:
        return select(g, planner.gait_models[g.model], v, T, warm_start)
    return select(replace(g, slope_deg=float(slope_deg), _map=g._map, _regions=g._regions),
                  planner.gait_models[g.model], v, T, warm_start)




def swing_min(plan: GaitPlan) -> float:
    return float(min((w.t1 - w.t0) for w in plan.swings)) if plan.swings else float("nan")


def build(task: dict):
    """(selection or None, plan) of one task (plain values, see episode_tasks)."""
    vc = task["cfg"]
    if task["variant"].startswith("controller-check"):
        from pipeline.gait.search import gait_model

        m = gait_model(vc["robot"])
        plan = nominal_trot(m, task["v"], task["T"], math.radians(task["slope_deg"]), n_cycles=vc["n_cycles"],
                            swing_height=vc["swing_height"])
        return None, plan.scaled(float(task.get("force_scale", 1.0)))
    planner = cached_planner(task["release"])
    map_slope = planner.gait_groups[[g.name for g in planner.gait_groups].index(task["map"])].slope_deg
    sel = select_at_slope(planner, vc["robot"], vc["objective"], map_slope, task["slope_deg"], task["v"], task["T"],
                          vc["warm_start"])
    if not sel.success:
        return sel, None
    mass = planner.gait_models[vc["robot"]].mass
    traj = sel.trajectory
    if task.get("com_drop"):  # the diagnostic variant (ours): CoM lowered along the normal
        n = np.array([-math.sin(math.radians(task["slope_deg"])), 0.0, math.cos(math.radians(task["slope_deg"]))])
        traj = dict(traj, c=np.asarray(traj["c"]) - float(task["com_drop"]) * n)
    plan = gait_plan(traj, sel.gait_pattern, sel.v, sel.T, math.radians(task["slope_deg"]), mass,
                     n_cycles=vc["n_cycles"], swing_height=vc["swing_height"],
                     force_scale=float(task.get("force_scale", 1.0)))
    return sel, plan


def validate_gait_task(task: dict, seed=None) -> dict[str, list[dict]]:
    vc = task["cfg"]
    sel, plan = build(task)
    row = {k: task[k] for k in ("point", "v", "T", "slope_deg", "variant", "map", "selected_on")}
    row["force_scale"] = float(task.get("force_scale", 1.0))
    row["n_cycles"] = int(vc["n_cycles"])
    if sel is not None:
        row.update(gait_name=sel.gait_name, gait_key=sel.gait_key,
                   gait_probability=float(sel.probabilities.get(sel.gait_key, np.nan)), plan_success=bool(sel.success),
                   plan_status=sel.status, plan_cost=float(sel.cost), solve_time=float(sel.solve_time),
                   phase_durations=[float(x) for x in np.asarray(sel.trajectory["phase_durations"])])
    else:
        row.update(gait_name="walking-trot (synthetic)", gait_key="", gait_probability=np.nan, plan_success=True,
                   plan_status="synthetic reference (not a plan)", plan_cost=np.nan, solve_time=0.0,
                   phase_durations=[float(x) for x in plan.phase_durations])
    if plan is None:  # the TO failed or was not verified: not executed, a failure
        row.update(success=False, fell=False, fall_reason="plan not verified: not executed", swing_min=np.nan)
        return {"episodes": [row]}
    row["swing_min"] = swing_min(plan)
    row.update(plan_reach(plan))
    pics = task.get("pictures")  # {out_dir, tag, snapshots, gif, fps}: rendered in this simulation
    cam = Camera(fps=pics["fps"], distance=1.8, yaw=40.0, pitch=-15.0) if pics else None
    metrics, arrays, frames = simulate_gait(plan, _sim_config(vc), camera=cam)
    if pics:
        title = (f"ANYmal v {task['v']:g} m/s, T {task['T']:g} s, slope {task['slope_deg']:g} deg - "
                 f"{row.get('gait_name', '')} - {task['variant']}")
        labels = [f"t {t:.2f} s, cycle {min(int(t // plan.T) + 1, plan.n_cycles)}/{plan.n_cycles}"
                  for t in arrays["frame_t"]]
        write_pictures(frames, pics["out_dir"], f"snapshots_{pics['tag']}.png" if pics["snapshots"] else None,
                       f"episode_{pics['tag']}.gif" if pics["gif"] else None, pics["fps"], title=title,
                       frame_labels=labels, period_frames=plan.T * pics["fps"])
    row.update({k: metrics[k] for k in EPISODE_SCHEMA.names if k in metrics and k not in row})
    row["success"], row["fell"] = metrics["success"], metrics["fell"]
    return {"episodes": [row]}


def _sim_config(vc: dict) -> AnymalSimConfig:
    return AnymalSimConfig(sim_rate_hz=vc["sim_rate_hz"], control_rate_hz=vc["control_rate_hz"], mu=vc["mu"],
                           thresholds=AnymalThresholds(**vc["thresholds"]), gains=AnymalGains(**vc["gains"]))


def episode_tasks(release: str, checked: list[dict], cfg: ValidateGaitConfig) -> list[dict]:
    vc = asdict(cfg)
    vc.pop("points")
    tasks = [{**p, "release": str(release), "variant": "plan", "cfg": vc} for p in checked]
    if cfg.infeasible_force_scale < 1.0:
        tasks.append({**checked[0], "release": str(release), "variant": f"forces_x{cfg.infeasible_force_scale:g}",
                      "force_scale": cfg.infeasible_force_scale, "cfg": vc})
    if cfg.com_drop > 0:
        tasks += [{**p, "release": str(release), "variant": f"com_lowered_{cfg.com_drop:g}m", "com_drop": cfg.com_drop,
                   "cfg": vc} for p in checked]
    if cfg.controller_check:  # one per slope, at the first point of that slope
        seen = set()
        for p in checked:
            if p["slope_deg"] in seen:
                continue
            seen.add(p["slope_deg"])
            tasks.append({**p, "release": str(release), "variant": "controller-check", "map": "",
                          "selected_on": "synthetic nominal trot (ours)", "cfg": vc})
        if cfg.infeasible_force_scale < 1.0:  # the must-fail copy of a reference that walks
            p = checked[0]
            tasks.append({**p, "release": str(release), "variant": f"controller-check_forces_x{cfg.infeasible_force_scale:g}",
                          "force_scale": cfg.infeasible_force_scale, "map": "",
                          "selected_on": "synthetic nominal trot (ours)", "cfg": vc})
    return tasks


def to_markdown(df, notes: str = "") -> str:
    def fmt(v, nd=3):
        if isinstance(v, (float, np.floating)):
            return "-" if np.isnan(v) else f"{v:.{nd}g}"
        return str(v)

    out = ["# ANYmal gait validation (PyBullet, placo whole-body torque control)", "",
           "One row per (v, T, slope) point: the gait the release's map selects, the warm-started periodic SRB TO, "
           "executed for `n_cycles` cycles from the plan's t = 0 state. `forces_x...`: the first point's plan (or the "
           "controller check) with its forces scaled (deliberately infeasible: must be a failure; detected by the force "
           "error against the halved plan, `force err`, since the QP tracks the motion with the forces it needs and "
           "need not fall). `controller-check` (ours): a synthetic trot "
           "with nominal footholds and 25 % swing phases, not a plan. `com_lowered_...` (ours, diagnostic): the plan with "
           "its CoM lowered along the normal, footholds/timing/forces unchanged. `selected_on` `flat_map fallback (ours)`: gait "
           "from the flat map, TO solved at the slope. Definitions in `pipeline/sim/anymal/episode.py`; lengths m, "
           "angles deg, times s. `reach`: the largest planned hip-to-foothold distance over the leg's "
           "straight-knee length (> 1: a foothold no posture reaches; `pipeline/sim/anymal/reach.py`).", "",
           "| point | v | T | slope | variant | gait | selected on | swing min | reach | success | fell | reason | "
           "CoM RMS | CoM max | ori RMS | force err | slip max | torque/limit | RTF |",
           "|" + "---|" * 19]
    for r in df.itertuples():
        out.append(f"| {r.point} | {fmt(r.v)} | {fmt(r.T)} | {fmt(r.slope_deg)} | {r.variant} | {r.gait_name} | "
                   f"{r.selected_on} | {fmt(r.swing_min)} | {fmt(r.reach_ratio_max)} {r.reach_leg or ''} | {r.success} | {r.fell} | {r.fall_reason or '-'} | "
                   f"{fmt(r.com_rms)} | {fmt(r.com_max)} | {fmt(r.orientation_rms_deg)} | {fmt(r.force_rms)} | {fmt(r.slip_max)} | "
                   f"{fmt(r.torque_ratio_max)} | {fmt(r.real_time_factor)} |")
    if notes:
        out += ["", notes]
    return "\n".join(out) + "\n"
