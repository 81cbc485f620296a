"""Receding-horizon planning loop (thesis ch. 7.1).

Cycle i plans steps i .. i+n-1 (n = 1 + prediction_steps) on the terrain's stepping patches,
starting from the terminal state of cycle i-1's execution horizon (the first step swings the left
foot); only the execution horizon (step i) is "executed": its landing becomes the new foot
position and its terminal state the next initial state. An episode ends after `max_cycles`, when
the terrain has no patch left for the horizon, or at the first failure (solver failure or a
solution that fails the independent verification).

Online flag (ch. 7.1): a cycle is online if its solve time is below its time budget, the duration
of the motion being executed while it is computed, i.e. the previous cycle's execution horizon.
The first cycle has no previous motion: its budget is NaN and its online flag is null.
"""
from __future__ import annotations

import hashlib
from dataclasses import asdict, dataclass, replace

import numpy as np

from pipeline.checks import ConfigError, check_range
from pipeline.formulations.centroidal import (METHODS, CycleProblem, FormulationConfig, HorizonShape,
                                              build_nlp, initial_guess, other, pack_parameters, unpack)
from pipeline.kinematics.polytopes import KinematicPolytopes
from pipeline.robots.talos import RobotModel
from pipeline.solvers.nlp import SolverConfig, solve
from pipeline.terrain.geometry import Terrain
from pipeline.verification.centroidal import verify_solution

N_PREVIEW = 4  # preview patches recorded per cycle (oracle input, REFERENCE.md ch. 6)


@dataclass
class RHPConfig:
    """Config group `rhp/`."""

    method: str = "baseline"
    prediction_steps: int = 1  # steps after the execution step (1 -> a 2-step NLP)
    max_cycles: int = 28
    initial_com: tuple = (0.0, 0.0, 0.75)
    initial_foot_y: float = 0.1  # feet at (0, +-y) on the initial patches
    retry_cold: bool = True  # a failed warm-started solve is retried from the cold guess once
    warm_start_source: str = "same_side"  # "shift": previous cycle shifted by one step; "same_side":
    #   the solve two cycles back (same swing foot, same NLP) translated by the stance displacement
    verify_steps: str = "all"  # "all" or "execution"

    def __post_init__(self):
        check_range("rhp.method", self.method, choices=METHODS)
        check_range("rhp.prediction_steps", self.prediction_steps, lo=0, hi=5)
        check_range("rhp.max_cycles", self.max_cycles, lo=1)
        check_range("rhp.verify_steps", self.verify_steps, choices=("all", "execution"))
        check_range("rhp.warm_start_source", self.warm_start_source, choices=("shift", "same_side"))
        if len(self.initial_com) != 3:
            raise ConfigError(f"rhp.initial_com: got {list(self.initial_com)}; give [x, y, z] (3 numbers, m)")
        for j, c in enumerate(self.initial_com):
            check_range(f"rhp.initial_com[{j}]", c, lo=-1e3, hi=1e3)


# --- per-process cache of built NLPs (built once per horizon shape) ----------------------------
_NLP_CACHE: dict = {}


def _poly_key(p: KinematicPolytopes) -> str:
    h = hashlib.sha1()
    for k, v in sorted(p.to_arrays().items()):
        h.update(k.encode())
        h.update(np.ascontiguousarray(v).tobytes())
    return h.hexdigest()


def get_nlp(shape: HorizonShape, fcfg: FormulationConfig, robot: RobotModel, polytopes: KinematicPolytopes):
    """The NLP of `shape`; both swing sides share one build (a view per side, see `for_swing`)."""
    key = (shape, repr(asdict(fcfg)), robot, _poly_key(polytopes))
    if key not in _NLP_CACHE:
        base_key = (replace(shape, first_swing="L"),) + key[1:]
        if base_key not in _NLP_CACHE:
            _NLP_CACHE[base_key] = build_nlp(base_key[0], fcfg, robot, polytopes)
        _NLP_CACHE[key] = _NLP_CACHE[base_key].for_swing(shape.first_swing)
    return _NLP_CACHE[key]


def clear_nlp_cache() -> None:
    _NLP_CACHE.clear()


@dataclass
class CycleOutcome:
    record: dict
    solution: object | None
    trajectory: dict | None
    passed: bool


def _vertices(p) -> list:
    return p.vertices.reshape(-1).tolist()


def run_episode(terrain: Terrain, rcfg: RHPConfig, fcfg: FormulationConfig, scfg: SolverConfig,
                robot: RobotModel, polytopes: KinematicPolytopes, on_cycle=None) -> tuple[list, dict, list]:
    """Roll out one episode. Returns (cycle rows, episode row, trajectory rows).

    on_cycle: optional callable(built, problem, parameters, solve_result, solution, landing patches,
    foot patches (side -> Patch)), called
    after every verified cycle (benchmarks re-solve the same NLP from it)."""
    n = 1 + rcfg.prediction_steps
    available = terrain.n_steps - n + 1  # cycles for which the horizon fits on the terrain
    n_cycles = max(0, min(rcfg.max_cycles, available))
    x = np.r_[np.asarray(rcfg.initial_com, float), np.zeros(6)]
    pl, pr = terrain.initial_left, terrain.initial_right
    foot_pos = {"L": np.array([0.0, rcfg.initial_foot_y, pl.height_at(0.0, rcfg.initial_foot_y)]),
                "R": np.array([0.0, -rcfg.initial_foot_y, pr.height_at(0.0, -rcfg.initial_foot_y)])}
    foot_patch = {"L": pl, "R": pr}
    x[2] += 0.5 * (foot_pos["L"][2] + foot_pos["R"][2])
    cycles, trajs = [], []
    previous, prev_built = None, None
    same_side = {}  # swing side -> (solution, feet before its execution step)
    budget = np.nan
    failure = ""
    for i in range(n_cycles):
        swing = "L" if i % 2 == 0 else "R"
        shape = HorizonShape(rcfg.method, rcfg.prediction_steps, fcfg.knots_per_phase, swing)
        built = get_nlp(shape, fcfg, robot, polytopes)
        landing = [terrain.step_patch(i + j) for j in range(n)]
        prob = CycleProblem.from_patches(x, foot_pos, foot_patch, landing, fcfg.goal)
        P = pack_parameters(built, prob)
        warm = scfg.warm_start and previous is not None
        duals = None
        if warm and rcfg.warm_start_source == "same_side" and swing in same_side:
            old, old_feet = same_side[swing]
            delta = foot_pos[other(swing)] - old_feet[other(swing)]
            x0 = initial_guess(built, prob, old, translate=delta)
            if scfg.warm_start_duals:
                duals = (old.lam_g, old.lam_x)
        else:
            x0 = initial_guess(built, prob, previous if warm else None)
            if warm and scfg.warm_start_duals:
                duals = built.shift_duals(prev_built, previous.lam_g, previous.lam_x)
        res = solve(built, scfg, P, x0, *(duals or (None, None)), warm=warm)
        total_time, total_iter, retried = res.wall_time, res.iterations, False
        if not res.success and warm and rcfg.retry_cold:
            res2 = solve(built, scfg, P, initial_guess(built, prob, None), warm=False)
            total_time += res2.wall_time
            total_iter += res2.iterations
            retried = True
            res = res2 if res2.success or res2.x is not None else res
        sol, rep = None, None
        if res.x is not None:
            sol = unpack(built, res.x, x, res.f, res.lam_g, res.lam_x, initial_feet=foot_pos, problem=prob)
            steps = None if rcfg.verify_steps == "all" else 1
            rep = verify_solution(sol, landing, foot_pos, foot_patch, robot, polytopes, fcfg,
                                  x_init=x, steps=steps)
        verified = bool(rep is not None and rep.passed)
        ok = bool(res.success and verified)
        stance = other(swing)
        preview = [terrain.patches[2 + i + k] if 2 + i + k < len(terrain.patches) else None
                   for k in range(N_PREVIEW)]
        row = {
            "terrain_id": terrain.terrain_id, "family": terrain.family, "split": terrain.split,
            "method": rcfg.method, "prediction_steps": rcfg.prediction_steps, "cycle": i,
            "swing_side": swing, "status": res.status, "solver_success": bool(res.success),
            "verified": verified, "success": ok,
            "verification": "no solution" if rep is None else rep.summary(),
            "max_dynamics_residual": np.nan if rep is None else float(max(
                rep.violations["dynamics_c"], rep.violations["dynamics_cdot"], rep.violations["dynamics_L"])),
            "iterations": int(total_iter), "solve_time": float(total_time), "warm_start": bool(warm),
            "retried_cold": retried, "time_budget": float(budget),
            "online": None if not np.isfinite(budget) else bool(ok and total_time < budget),
            "cost": float(res.f) if np.isfinite(res.f) else np.nan,
            "x_init": x.tolist(),
            "stance_foot": foot_pos[stance].tolist(), "swing_foot": foot_pos[swing].tolist(),
            "stance_patch_vertices": _vertices(foot_patch[stance]),
            "swing_patch_vertices": _vertices(foot_patch[swing]),
            "left_patch_vertices": _vertices(foot_patch["L"]),
            "right_patch_vertices": _vertices(foot_patch["R"]),
            "landing_patch_index": int(landing[0].index),
            "preview_patch_vertices": sum(((_vertices(p) if p is not None else [np.nan] * 12)
                                           for p in preview), []),
            "footstep": sol.footsteps[0].tolist() if ok else [np.nan] * 3,
            "phase_durations": sol.phase_durations[0].tolist() if ok else [np.nan] * 3,
            "x_terminal": sol.execution_terminal_state.tolist() if ok else [np.nan] * 9,
            "execution_duration": sol.execution_duration if ok else np.nan,
            "horizon_footsteps": sol.footsteps.reshape(-1).tolist() if ok else [],
            "horizon_phase_durations": sol.phase_durations.reshape(-1).tolist() if ok else [],
        }
        cycles.append(row)
        if not ok:
            failure = (f"solver: {res.status}" if not res.success else f"verification: {rep.summary()}")
            if res.error:
                failure += f" ({res.error[:200]})"
            break
        if on_cycle is not None:
            on_cycle(built, prob, P, res, sol, landing, foot_patch)
        # execution-horizon knots
        ex = sol.execution_states
        t = sol.time_grid()[: ex.shape[0]]
        Kx = ex.shape[0] - 1
        trajs.append({
            "terrain_id": terrain.terrain_id, "method": rcfg.method,
            "prediction_steps": rcfg.prediction_steps, "cycle": i, "swing_side": swing,
            "time": t.tolist(), "com": ex[:, :3].reshape(-1).tolist(),
            "com_vel": ex[:, 3:6].reshape(-1).tolist(), "L": ex[:, 6:9].reshape(-1).tolist(),
            "forces_patch": sol.forces_patch[:Kx].reshape(-1).tolist(),
            "active": sol.active[:Kx].reshape(-1).tolist(),
            "footstep": sol.footsteps[0].tolist(),
        })
        # execute: the swing foot lands, the state advances
        foot_pos = dict(foot_pos)
        foot_patch = dict(foot_patch)
        foot_pos[swing] = sol.footsteps[0].copy()
        foot_patch[swing] = landing[0]
        x = sol.execution_terminal_state
        budget = sol.execution_duration
        previous, prev_built = sol, built
        same_side[swing] = (sol, sol.initial_feet)
    n_ok = sum(r["success"] for r in cycles)
    online = [r["online"] for r in cycles if r["online"] is not None]
    episode = {
        "terrain_id": terrain.terrain_id, "family": terrain.family, "split": terrain.split,
        "method": rcfg.method, "prediction_steps": rcfg.prediction_steps,
        "cycles_planned": int(n_cycles), "cycles_run": len(cycles), "cycles_succeeded": int(n_ok),
        "success": bool(n_cycles > 0 and n_ok == n_cycles),
        "online_success": bool(n_cycles > 0 and n_ok == n_cycles and all(online)),
        "cycles_online": int(sum(online)), "failure_cycle": -1 if not failure else len(cycles) - 1,
        "failure_reason": failure,
        "total_solve_time": float(sum(r["solve_time"] for r in cycles)),
        "median_solve_time": float(np.median([r["solve_time"] for r in cycles])) if cycles else np.nan,
        "distance": float(x[0]),
    }
    return cycles, episode, trajs
