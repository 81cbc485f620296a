"""Solving a built gait problem for one task (v, T, gamma) and the result it returns."""
from __future__ import annotations

import contextlib
import os
import sys
import time
from dataclasses import dataclass

import numpy as np

from pipeline.formulations.gait.problem import GaitProblem

QUIET_BONMIN = True  # Bonmin prints NLP0014I lines whatever its log levels: silence fd 1 meanwhile
SUCCESS_STATUSES = {"Solve_Succeeded", "Solved_To_Acceptable_Level", "SUCCESS", "success"}


@dataclass
class GaitSolveResult:
    status: str
    success: bool
    cost: float  # the reported (thesis-scaled) objective
    gait_pattern: np.ndarray | None
    phase_durations: np.ndarray | None
    x: np.ndarray
    trajectory: dict
    wall_time: float
    iterations: int
    lam_g: np.ndarray | None = None
    lam_x: np.ndarray | None = None


@contextlib.contextmanager
def _quiet_fd(active: bool):
    if not active:
        yield
        return
    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


def _status_ok(stats: dict, solver_kind: str) -> tuple[str, bool]:
    st = str(stats.get("return_status", "unknown"))
    ok = bool(stats.get("success", False))
    if solver_kind == "bonmin":
        ok = ok or st in ("SUCCESS", "success")
    return st, ok or st in SUCCESS_STATUSES


def _solve_bounds(prob: GaitProblem, gait_pattern, slope_rad: float):
    """lbx, ubx, lbg, ubg of the solve: fixed mode imposes the pattern; a GaitNLP checks it."""
    if prob.mode == "fixed":
        if gait_pattern is None:
            raise ValueError("fixed-gait TO needs gait_pattern")
        return prob.bounds_for_gait(gait_pattern, slope_rad)
    # the MINLP, or a GaitNLP built for its one pattern
    if prob.mode == "gait" and gait_pattern is not None and not np.array_equal(
            np.asarray(gait_pattern, int).reshape(prob.gait_pattern.shape), prob.gait_pattern):
        raise ValueError("this GaitNLP was built for another gait pattern")
    return prob.lbx, prob.ubx, prob.lbg, prob.ubg


def solve(prob: GaitProblem, v: float, T: float, slope_rad: float, x0: np.ndarray,
          gait_pattern=None, lam_g0=None, lam_x0=None) -> GaitSolveResult:
    """Solve the MINLP (Bonmin) or the fixed-gait NLP (IPOPT) for task (v, T, gamma)."""
    p = prob.params(v, T, slope_rad)
    lbx, ubx, lbg, ubg = _solve_bounds(prob, gait_pattern, slope_rad)
    x0 = np.clip(np.asarray(x0, float), lbx, ubx)
    kw = dict(x0=x0, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    if lam_g0 is not None:
        kw["lam_g0"] = lam_g0
    if lam_x0 is not None:
        kw["lam_x0"] = lam_x0
    t0 = time.perf_counter()
    try:
        with _quiet_fd(prob.mode == "minlp" and QUIET_BONMIN):
            sol = prob.solver(**kw)
        err = None
    except RuntimeError as e:  # bonmin raises on some infeasible trees
        sol, err = None, str(e)
    wall = time.perf_counter() - t0
    kind = "bonmin" if prob.mode == "minlp" else "ipopt"  # "fixed" / "gait": IPOPT
    if sol is None:  # (no stats: the solver may have stopped before setting up)
        return GaitSolveResult(status=f"error: {err[-300:]}", success=False, cost=np.inf,
                               gait_pattern=None, phase_durations=None, x=x0, trajectory={},
                               wall_time=wall, iterations=0)
    stats = prob.solver.stats()
    status, ok = _status_ok(stats, kind)
    x = np.asarray(sol["x"]).ravel()
    traj = prob.trajectory(x, p)
    if prob.mode == "fixed":
        traj["gait_pattern"] = np.asarray(gait_pattern, int).reshape(prob.model.n_legs,
                                                                     prob.cfg.n_phases)
    cost = float(prob.cost_fn(x, p)[0])
    iters = int(stats.get("iter_count", 0) or 0)
    durations = traj["phase_fractions"] * T
    traj["phase_durations"] = durations
    traj["t"] = np.concatenate([[0.0], np.cumsum(np.repeat(durations / prob.cfg.knots_per_phase,
                                                           prob.cfg.knots_per_phase))])
    return GaitSolveResult(status=status, success=ok, cost=cost,
                           gait_pattern=traj["gait_pattern"], phase_durations=durations, x=x,
                           trajectory=traj, wall_time=wall, iterations=iters,
                           lam_g=np.asarray(sol["lam_g"]).ravel(),
                           lam_x=np.asarray(sol["lam_x"]).ravel())
