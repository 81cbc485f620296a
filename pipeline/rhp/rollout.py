"""Shard worker: one RHP episode per task, with the output-table schemas.

`rollout_episode_task(task, seed)` is a module-level function (picklable) for the stage runner's
shard helper. `task` holds plain values only:
    terrain_id, family, split           str
    patches                             list of PATCH_SCHEMA rows of that terrain
    method, prediction_steps            str, int (see RHPConfig)
    rhp, formulation, solver            dicts of RHPConfig / FormulationConfig / SolverConfig fields
                                        (optional; defaults otherwise; `method` and
                                        `prediction_steps` override rhp's)
    polytopes                           dict of arrays (KinematicPolytopes.to_arrays(), lists ok)
                                        or None for `default_polytopes()`
    robot                               dict of RobotModel fields, or None for talos_robot_model()
    root_seed, terrains_version         int, str: provenance written into every row (optional)
    oracle                              lg methods: path of the oracle's .safetensors (loaded once
                                        per process, layout hash checked)
    initial_state, rejoin               DAgger recovery: start state (see run_episode) and the
                                        reference it stops at (pipeline.oracle.rejoin.rejoined)
It returns {"cycles": [...], "episodes": [one row], "trajectories": [...]} matching CYCLE_SCHEMA,
EPISODE_SCHEMA and TRAJECTORY_SCHEMA. The NLPs are cached per process (pipeline.rhp.loop), so a
worker that runs several episodes builds each horizon shape once. The seed is unused (the planner
is deterministic) but accepted for the runner's signature.
"""
from __future__ import annotations

import numpy as np
import pyarrow as pa

from pipeline.formulations.centroidal import FormulationConfig
from pipeline.kinematics.polytopes import KinematicPolytopes, default_polytopes
from pipeline.rhp.loop import RHPConfig, run_episode
from pipeline.robots.talos import RobotModel, talos_robot_model
from pipeline.solvers.nlp import SolverConfig
from pipeline.terrain import terrain_from_rows

F64 = pa.float64()
LF = pa.list_(pa.float64())

PROVENANCE = [("root_seed", pa.int64()), ("terrains_version", pa.string())]  # config seed, terrains artifact version

CYCLE_SCHEMA = pa.schema(PROVENANCE + [
    ("terrain_id", pa.string()), ("family", pa.string()), ("split", pa.string()),
    ("method", pa.string()), ("prediction_steps", pa.int32()), ("cycle", pa.int32()),
    ("swing_side", pa.string()), ("status", pa.string()), ("solver_success", pa.bool_()),
    ("verified", pa.bool_()), ("success", pa.bool_()), ("verification", pa.string()),
    ("max_dynamics_residual", F64),
    ("true_cone_point", F64), ("true_cone_foot", F64),  # N: max |f_t| - mu f_n, execution horizon
    ("in_window", pa.bool_()),  # cycle inside the large-slope window (null: no large slope)
    ("iterations", pa.int32()), ("solve_time", F64),  # s: oracle + solves (+ fallback) of the cycle
    ("oracle_time", F64), ("fallback_used", pa.bool_()),  # lg methods: forward pass [s]; lg-fallback re-planned
    ("fallback_link", pa.string()),  # lg-fallback: the link of rhp.fallback_chain that planned the cycle ("": lg;
    #   lg-lookahead's "lookahead:<link>": rhp.gate_chain's link, the next cycle's LG solve having failed;
    #   status Budget_Spent: the link rhp.fallback_budget left no time for, not solved)
    ("rescued_by", pa.string()),  # rhp.rescue: the re-solve that verified a failed cycle ("": none needed)
    ("gated", pa.bool_()),  # lg-gated: the oracle's ensemble disagreed, so rhp.gate_chain planned first
    ("warm_start", pa.bool_()), ("retried_cold", pa.bool_()), ("time_budget", F64),
    ("online", pa.bool_()), ("cost", F64),
    ("x_init", pa.list_(F64, 9)), ("stance_foot", pa.list_(F64, 3)), ("swing_foot", pa.list_(F64, 3)),
    ("stance_patch_vertices", pa.list_(F64, 12)), ("swing_patch_vertices", pa.list_(F64, 12)),
    ("left_patch_vertices", pa.list_(F64, 12)), ("right_patch_vertices", pa.list_(F64, 12)),
    ("left_patch_index", pa.int32()), ("right_patch_index", pa.int32()),  # patches under the feet
    ("landing_patch_index", pa.int32()), ("preview_patch_vertices", pa.list_(F64, 48)),
    ("local_objective", LF),  # lg: the oracle's x* (9), p* (3), t~ (3), world frame; [] otherwise
    ("footstep", pa.list_(F64, 3)), ("phase_durations", pa.list_(F64, 3)),
    ("x_terminal", pa.list_(F64, 9)), ("execution_duration", F64),
    ("horizon_footsteps", LF), ("horizon_phase_durations", LF),
])

EPISODE_SCHEMA = pa.schema(PROVENANCE + [
    ("terrain_id", pa.string()), ("family", pa.string()), ("split", pa.string()),
    ("method", pa.string()), ("prediction_steps", pa.int32()), ("cycles_planned", pa.int32()),
    ("cycles_run", pa.int32()), ("cycles_succeeded", pa.int32()), ("success", pa.bool_()),
    ("online_success", pa.bool_()), ("cycles_online", pa.int32()), ("failure_cycle", pa.int32()),
    ("failure_reason", pa.string()), ("total_solve_time", F64), ("median_solve_time", F64),
    ("distance", F64),
    ("large_step", pa.int32()), ("window_start", pa.int32()), ("window_end", pa.int32()),  # -1: none
    ("window_reached", pa.bool_()), ("window_success", pa.bool_()), ("window_online_success", pa.bool_()),
])

# One row per executed cycle: the execution horizon's K = 3 N_k Euler intervals (K + 1 knots).
# World frame, SI units; (n, 3) arrays flattened row-major; contact slots L0..L3, R0..R3 are the
# foot rectangle's corners (RobotModel.contact_offsets order), a point foot uses slot 0 of a foot.
TRAJECTORY_SCHEMA = pa.schema(PROVENANCE + [
    ("terrain_id", pa.string()), ("family", pa.string()), ("method", pa.string()),
    ("prediction_steps", pa.int32()), ("cycle", pa.int32()), ("swing_side", pa.string()),
    ("knots_per_phase", pa.int32()), ("phase_durations", pa.list_(F64, 3)),  # s: DS, SS, DS
    ("mass", F64), ("gravity", F64),  # kg, m/s^2 of the model that was planned with
    ("time", LF),  # (K+1,) s from the start of the cycle
    ("com", LF), ("com_vel", LF), ("L", LF),  # (K+1, 3): m, m/s, kg m^2/s (about the CoM)
    ("forces_patch", LF),  # (K, 8, 3) N in each contact patch's frame [t_x t_y n] (Patch.rotation)
    ("active", pa.list_(pa.bool_())),  # (K, 8)
    ("contact_points", LF),  # (K, 8, 3) m, world; NaN where inactive
    ("forces_world", LF),  # (K, 8, 3) N, world; 0 where inactive
    ("contact_patch_index", pa.list_(pa.int32())),  # (K, 8) patch_index of terrains' patches.parquet; -1 inactive
    ("contact_normals", LF),  # (K, 8, 3) unit patch normal, world; NaN where inactive
    ("swing_foot_start", pa.list_(F64, 3)), ("stance_foot", pa.list_(F64, 3)),  # foot centres, m
    ("footstep", pa.list_(F64, 3)),  # landing foot centre, m
])

SCHEMAS = {"cycles": CYCLE_SCHEMA, "episodes": EPISODE_SCHEMA, "trajectories": TRAJECTORY_SCHEMA}


def polytopes_from(v) -> KinematicPolytopes:
    if v is None:
        return default_polytopes()
    if isinstance(v, KinematicPolytopes):
        return v
    if isinstance(v, list):
        return KinematicPolytopes.from_rows(v)
    return KinematicPolytopes.from_arrays({k: np.asarray(a, float) for k, a in v.items()})


def shared_task_params(ctx) -> dict:
    """The parameters every episode task of a stage shares (see the module docstring): the rhp,
    formulation and solver sections, the kinematics artifact's polytopes and robot, provenance."""
    from pipeline.config import to_container

    kin = ctx.inputs["kinematics"]
    poly = KinematicPolytopes.from_rows(kin.read_table("polytopes").to_dict("records"))
    return {"rhp": to_container(ctx.config["rhp"]), "formulation": to_container(ctx.config["formulation"]),
            "solver": to_container(ctx.config["solver"]),
            "polytopes": {k: v.tolist() for k, v in poly.to_arrays().items()},
            "robot": kin.read_json("robot.json"),
            "root_seed": ctx.root_seed, "terrains_version": ctx.inputs["terrains"].version}


_ORACLES: dict = {}


def _oracle(path):
    if path is None:
        return None
    if path not in _ORACLES:
        from pipeline.oracle.network import OracleNetwork
        _ORACLES[path] = OracleNetwork.load(path)
    return _ORACLES[path]


def _perfect_oracle(spec: dict, rcfg, fcfg, scfg, robot, poly):
    """pipeline.rhp.perfect_oracle from a task's plain values: kind, ground_truth_rows (cycle rows
    of this terrain), prediction_steps and rescue of the expert, duration_slack (None: rhp.lg_slack),
    target_noise (see PerfectOracle)."""
    from dataclasses import replace

    from pipeline.rhp.perfect_oracle import PerfectOracle

    expert_rcfg = replace(rcfg, method="baseline", prediction_steps=int(spec.get("prediction_steps", 3)),
                          rescue=list(spec.get("rescue", [])))
    return PerfectOracle(spec["kind"], ground_truth_rows=spec.get("ground_truth_rows", ()), rcfg=expert_rcfg,
                         fcfg=fcfg, scfg=scfg, robot=robot, polytopes=poly,
                         prediction_steps=int(spec.get("prediction_steps", 3)),
                         duration_slack=spec.get("duration_slack"), target_noise=spec.get("target_noise"))


def rollout_episode_task(task: dict, seed=None) -> dict[str, list[dict]]:
    """Stage worker: roll out one episode (see module docstring)."""
    terrain = terrain_from_rows(task["patches"])
    rdict = dict(task.get("rhp") or {})
    if "method" in task:
        rdict["method"] = task["method"]
    if "prediction_steps" in task:
        rdict["prediction_steps"] = int(task["prediction_steps"])
    rcfg = RHPConfig(**rdict)
    fcfg = FormulationConfig(**(task.get("formulation") or {}))
    scfg = SolverConfig(**(task.get("solver") or {}))
    robot = RobotModel(**task["robot"]) if task.get("robot") else talos_robot_model()
    poly = polytopes_from(task.get("polytopes"))
    stop_when = None
    if task.get("rejoin"):
        from pipeline.oracle.rejoin import rejoined
        ref = task["rejoin"]
        stop_when = lambda row: rejoined(row, ref)  # noqa: E731
    oracle = _oracle(task.get("oracle"))
    if task.get("perfect_oracle"):
        oracle = _perfect_oracle(task["perfect_oracle"], rcfg, fcfg, scfg, robot, poly)
    cycles, episode, trajs = run_episode(terrain, rcfg, fcfg, scfg, robot, poly, oracle=oracle,
                                         initial_state=task.get("initial_state"), stop_when=stop_when)
    prov = {"root_seed": task.get("root_seed"), "terrains_version": task.get("terrains_version")}
    for row in cycles + [episode] + trajs:
        row.update(prov)
    return {"cycles": cycles, "episodes": [episode], "trajectories": trajs}


def rollout_with_variant(task: dict, seed=None) -> dict[str, list[dict]]:
    """rollout_episode_task with every row tagged by the task's `variant` (the stages that roll out
    several versions of one method on the same terrains: rhp-diagnosis, learning-curve)."""
    out = rollout_episode_task(task, seed)
    for rows in out.values():
        for r in rows:
            r["variant"] = task["variant"]
    return out
