"""Per-cycle and per-episode records of an RHP rollout, and the large-slope episode window.

Every record is a plain dict of numbers in SI units and the world frame unless named otherwise,
so a published table can be checked without the code (see the README's schema tables).
"""
from __future__ import annotations

import numpy as np

from pipeline.formulations.centroidal import CONTACT_SLOTS, SIDES, other


def large_slope_window(large_step: int | None, horizon_steps: int, n_cycles: int) -> tuple[int, int] | None:
    """Cycles [start, end] of a large-slope episode (thesis ch. 7.4): from the cycle whose planning
    horizon (`horizon_steps` = 1 + prediction steps) first contains the large slope's step to the
    cycle whose execution horizon takes the foot off it again (the same foot swings two cycles
    after it landed). None without a large slope. May end past `n_cycles` (window not reachable:
    the rollouts stage refuses such terrains before work)."""
    if large_step is None:
        return None
    return max(0, large_step - (horizon_steps - 1)), large_step + 2


def execution_contacts(sol, foot_pos: dict, foot_patch: dict, landing_patch, robot) -> dict:
    """World-frame contact data of the execution horizon's K intervals, slots L0..L3, R0..R3
    (`robot.contact_offsets` order): contact point positions [m], world forces [N] (R f_hat with
    the patch rotation R), patch index and unit normal. Inactive slots: NaN position / normal,
    zero force, patch index -1."""
    K = 3 * sol.knots_per_phase
    pts = np.full((K, CONTACT_SLOTS, 3), np.nan)
    fw = np.zeros((K, CONTACT_SLOTS, 3))
    pidx = np.full((K, CONTACT_SLOTS), -1, dtype=np.int32)
    nrm = np.full((K, CONTACT_SLOTS, 3), np.nan)
    swing = sol.swing_sides[0]
    for i in range(K):
        q = i // sol.knots_per_phase
        contacts = [other(swing)] if q == 1 else list(SIDES)
        for s in contacts:
            if s == swing and q == 2:
                p, patch = sol.footsteps[0], landing_patch
            else:
                p, patch = np.asarray(foot_pos[s], float), foot_patch[s]
            R = patch.rotation
            base = 4 * SIDES.index(s)
            n_pts = 1 if sol.point_feet[i] else 4
            offs = np.zeros((1, 3)) if n_pts == 1 else robot.contact_offsets
            pts[i, base:base + n_pts] = p + offs @ R.T
            fw[i, base:base + n_pts] = sol.forces_patch[i, base:base + n_pts] @ R.T
            pidx[i, base:base + n_pts] = patch.index
            nrm[i, base:base + n_pts] = R[:, 2]
    return {"contact_points": pts, "forces_world": fw, "contact_patch_index": pidx, "contact_normals": nrm}


def trajectory_record(sol, terrain, cycle: int, foot_pos: dict, foot_patch: dict, landing_patch, robot,
                      method: str, prediction_steps: int) -> dict:
    """One row of `trajectories.parquet`: the executed (execution-horizon) knots of one cycle."""
    ex = sol.execution_states
    Kx = ex.shape[0] - 1
    swing = sol.swing_sides[0]
    con = execution_contacts(sol, foot_pos, foot_patch, landing_patch, robot)
    return {
        "terrain_id": terrain.terrain_id, "family": terrain.family, "method": method,
        "prediction_steps": prediction_steps, "cycle": cycle, "swing_side": swing,
        "knots_per_phase": int(sol.knots_per_phase), "phase_durations": sol.phase_durations[0].tolist(),
        "mass": float(robot.mass), "gravity": float(robot.gravity),
        "time": sol.time_grid()[:Kx + 1].tolist(), "com": ex[:, :3].reshape(-1).tolist(),
        "com_vel": ex[:, 3:6].reshape(-1).tolist(), "L": ex[:, 6:9].reshape(-1).tolist(),
        "forces_patch": sol.forces_patch[:Kx].reshape(-1).tolist(),
        "active": sol.active[:Kx].reshape(-1).tolist(),
        "contact_points": con["contact_points"].reshape(-1).tolist(),
        "forces_world": con["forces_world"].reshape(-1).tolist(),
        "contact_patch_index": con["contact_patch_index"].reshape(-1).tolist(),
        "contact_normals": con["contact_normals"].reshape(-1).tolist(),
        "swing_foot_start": np.asarray(foot_pos[swing], float).tolist(),
        "stance_foot": np.asarray(foot_pos[other(swing)], float).tolist(),
        "footstep": sol.footsteps[0].tolist(),
    }


def episode_record(terrain, method: str, prediction_steps: int, cycles: list, n_cycles: int,
                   failure: str, distance: float) -> dict:
    """One row of `episodes.parquet`. A large-slope episode is also scored over its window
    (thesis ch. 7.4): the cycles before it are the approach, and an episode that fails there
    never reached the large slope (window_reached False, window_success null)."""
    n_ok = sum(r["success"] for r in cycles)
    online = [r["online"] for r in cycles if r["online"] is not None]
    row = {
        "terrain_id": terrain.terrain_id, "family": terrain.family, "split": terrain.split,
        "method": method, "prediction_steps": prediction_steps,
        "cycles_planned": int(n_cycles), "cycles_run": len(cycles), "cycles_succeeded": int(n_ok),
        "success": bool(n_cycles > 0 and n_ok == n_cycles),
        "online_success": bool(n_cycles > 0 and n_ok == n_cycles and all(online)),
        "cycles_online": int(sum(online)), "failure_cycle": -1 if not failure else len(cycles) - 1,
        "failure_reason": failure,
        "total_solve_time": float(sum(r["solve_time"] for r in cycles)),
        "median_solve_time": float(np.median([r["solve_time"] for r in cycles])) if cycles else np.nan,
        "distance": float(distance),
        "large_step": -1, "window_start": -1, "window_end": -1,
        "window_reached": None, "window_success": None, "window_online_success": None,
    }
    win = large_slope_window(terrain.large_step, 1 + prediction_steps, n_cycles)
    if win is not None:
        a, b = win
        inside = [r for r in cycles if a <= r["cycle"] <= b]
        reached = all(r["success"] for r in cycles if r["cycle"] < a) and len(cycles) > a
        done = len(inside) == b - a + 1 and all(r["success"] for r in inside)
        timed = [r["online"] for r in inside if r["online"] is not None]
        row.update(large_step=int(terrain.large_step), window_start=int(a), window_end=int(b),
                   window_reached=bool(reached), window_success=bool(done) if reached else None,
                   window_online_success=bool(done and all(timed)) if reached else None)
    return row
