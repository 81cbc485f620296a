"""Failure anatomy of RHP rollouts: why a cycle failed, and whether any solve could have planned it.

For one failed cycle row (cycles.parquet of rollouts / ground-truth / lg-rollouts), from the row
alone (start state, feet, patches under them, the oracle's local objective): the solver status and
iterations, the verifier's check with the largest violation (relative to its tolerance) at the
last iterate, and the re-solves of pipeline.rhp.rescue (cold, 3 perturbed, 3x iterations, one
more prediction step). Cause: "solver" if some re-solve verifies (a plan exists and a solve finds
it), else "not found" (none of them finds one: a formulation or reachability limit, or a harder
solver failure).
"""
from __future__ import annotations

import numpy as np
import pyarrow as pa

from pipeline.formulations.centroidal import FormulationConfig, HorizonShape, LocalObjective
from pipeline.rhp.loop import GUIDED_METHODS, RHPConfig
from pipeline.rhp.rescue import RESOLVES, CycleStart, rescue_attempts
from pipeline.rhp.rollout import polytopes_from
from pipeline.robots.talos import RobotModel, talos_robot_model
from pipeline.solvers.nlp import SolverConfig
from pipeline.terrain import terrain_from_rows
from pipeline.verification.centroidal import DEFAULT_TOLERANCES

CAUSES = ("solver", "not found")
RESOLVE_LABELS = ("cold", "perturbed_0", "perturbed_1", "perturbed_2", "iterations_x3", "more_prediction")

ANATOMY_SCHEMA = pa.schema([
    ("terrain_id", pa.string()), ("family", pa.string()), ("split", pa.string()),
    ("source", pa.string()),  # the stage whose cycle failed: ground-truth, rollouts, lg-rollouts
    ("method", pa.string()), ("prediction_steps", pa.int32()), ("cycle", pa.int32()),
    ("in_window", pa.bool_()),  # inside the large-slope window (null: moderate)
    ("status", pa.string()), ("iterations", pa.int32()),  # of the failed cycle as rolled out
    ("largest_violation", pa.string()),  # verifier check with the largest violation / tolerance
    ("largest_violation_value", pa.float64()),  # that violation, in the check's units
    ("verification", pa.string()),  # the failed cycle's verifier summary
] + [(f"{k}_verified", pa.bool_()) for k in RESOLVE_LABELS]
  + [(f"{k}_status", pa.string()) for k in RESOLVE_LABELS]
  + [(f"{k}_iterations", pa.int32()) for k in RESOLVE_LABELS] + [
    ("rescued_by", pa.string()),  # the first re-solve (in RESOLVE_LABELS order) that verified; "" none
    ("cause", pa.string()),  # CAUSES
])


def largest_violation(summary: str) -> tuple[str, float]:
    """(check, value) of a verifier summary "k=v; k=v" with the largest v / tolerance."""
    best, best_ratio, best_v = "", -np.inf, np.nan
    for part in str(summary).split(";"):
        if "=" not in part:
            continue
        k, v = part.strip().split("=", 1)
        try:
            val = float(v)
        except ValueError:
            continue
        ratio = val / DEFAULT_TOLERANCES.get(k, 1e-6)
        if ratio > best_ratio:
            best, best_ratio, best_v = k, ratio, val
    if not best:
        return ("none (last iterate verified)" if str(summary) == "ok" else "no iterate"), np.nan
    return best, best_v


def cycle_start(row: dict, terrain, lg_slack: dict) -> CycleStart:
    """The start state of a cycle row (world frame) and, for LG methods, its local objective."""
    swing = row["swing_side"]
    stance = "R" if swing == "L" else "L"
    foot_pos = {swing: np.asarray(row["swing_foot"], float), stance: np.asarray(row["stance_foot"], float)}
    foot_patch = {"L": terrain.patches[int(row["left_patch_index"])],
                  "R": terrain.patches[int(row["right_patch_index"])]}
    lo = None
    if row["method"] in GUIDED_METHODS and len(row["local_objective"]) == 15:
        v = np.asarray(row["local_objective"], float)
        eps = float(lg_slack.get(terrain.family, lg_slack.get("moderate", 0.6)))
        lo = LocalObjective(v[:9], v[9:12], v[12:15], eps)
    return CycleStart(terrain, int(row["cycle"]), np.asarray(row["x_init"], float), foot_pos, foot_patch, lo)


def failed_cycle_shape(row: dict, knots_per_phase: int) -> HorizonShape:
    swing = row["swing_side"]
    if row["method"] in GUIDED_METHODS:  # the locally-guided NLP (eq. 25-26) is what failed first
        return HorizonShape("baseline", 0, knots_per_phase, swing, terminal="local_objective")
    return HorizonShape(row["method"], int(row["prediction_steps"]), knots_per_phase, swing)


def anatomy_task(task: dict, seed=None) -> dict[str, list[dict]]:
    """Stage worker: the anatomy of one failed cycle. task: row (the cycle row), patches (that
    terrain's patch rows), source, rhp / formulation / solver dicts, polytopes, robot."""
    row = task["row"]
    terrain = terrain_from_rows(task["patches"])
    rcfg = RHPConfig(**{k: v for k, v in (task.get("rhp") or {}).items() if k not in ("method", "prediction_steps")})
    fcfg = FormulationConfig(**(task.get("formulation") or {}))
    scfg = SolverConfig(**(task.get("solver") or {}))
    robot = RobotModel(**task["robot"]) if task.get("robot") else talos_robot_model()
    poly = polytopes_from(task.get("polytopes"))
    start = cycle_start(row, terrain, rcfg.lg_slack)
    shape = failed_cycle_shape(row, fcfg.knots_per_phase)
    check, value = largest_violation(row["verification"])
    out = {"terrain_id": row["terrain_id"], "family": row["family"], "split": row["split"], "source": task["source"],
           "method": row["method"], "prediction_steps": int(row["prediction_steps"]), "cycle": int(row["cycle"]),
           "in_window": row.get("in_window"), "status": row["status"], "iterations": int(row["iterations"]),
           "largest_violation": check, "largest_violation_value": value, "verification": row["verification"]}
    rescued = ""
    for k in RESOLVE_LABELS:
        out[f"{k}_verified"], out[f"{k}_status"], out[f"{k}_iterations"] = False, "not applicable", 0
    for label, att in rescue_attempts(shape, start, rcfg, fcfg, scfg, robot, poly, RESOLVES):
        out[f"{label}_verified"] = bool(att.ok)
        out[f"{label}_status"] = att.res.status if att.ok or not att.res.success else "unverified"
        out[f"{label}_iterations"] = int(att.iterations)
        if att.ok and not rescued:
            rescued = label
    out["rescued_by"] = rescued
    out["cause"] = "solver" if rescued else "not found"
    return {"anatomy": [out]}
