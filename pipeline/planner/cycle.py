"""One RHP cycle as the online planner runs it (mirrors pipeline.rhp.loop.run_episode, which the
planner cannot import: pipeline.rhp pulls in the rollouts' parquet schemas).

Same steps as the offline loop, so the same inputs give the same plan: the horizon's NLP (built
once per shape and cached on the planner), the warm start from the solve two cycles back (same
swing foot, translated by the stance displacement) or the shifted previous cycle, a cold retry of
a failed warm solve, and the independent numpy verification (pipeline.verification).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field, replace

import numpy as np

from pipeline.formulations.centroidal import (CycleProblem, HorizonShape, LocalObjective, build_nlp,
                                              initial_guess, other, pack_parameters, unpack)
from pipeline.solvers.nlp import solve
from pipeline.verification.centroidal import verify_solution


def make_local_objective(x_terminal, footstep, switching_times, duration_slack: float) -> LocalObjective:
    """A LocalObjective from the oracle's world-frame targets. The switching times are the
    cumulative phase ends t1, t1+t2, t1+t2+t3 of the execution step; the formulation takes them
    as switching times or as phase durations, whichever its LocalObjective carries."""
    names = {f.name for f in dataclasses.fields(LocalObjective)}
    st = np.asarray(switching_times, float).reshape(3)
    kw = dict(x_terminal=np.asarray(x_terminal, float).reshape(9),
              footstep=np.asarray(footstep, float).reshape(3), duration_slack=float(duration_slack))
    if "switching_times" in names:
        return LocalObjective(switching_times=st, **kw)
    return LocalObjective(phase_durations=np.diff(np.r_[0.0, st]), **kw)


def switching_times_of(phase_durations) -> np.ndarray:
    return np.cumsum(np.asarray(phase_durations, float))


@dataclass
class CycleResult:
    """One planned cycle (world frame; SI units). `mode`: "lg" (locally guided, oracle),
    "fallback" (baseline RHP after a failed LG cycle) or "baseline" (no oracle asked)."""

    step: int
    swing_side: str
    mode: str
    method: str
    prediction_steps: int
    status: str
    success: bool  # solver success and verified
    verified: bool
    verification: str
    solve_time: float  # s, every solve of the cycle (warm, cold retry, fallback)
    iterations: int
    time: np.ndarray  # (K+1,) knot times of the execution step, s
    com: np.ndarray  # (K+1, 3) m
    com_vel: np.ndarray  # (K+1, 3) m/s
    angular_momentum: np.ndarray  # (K+1, 3) kg m^2/s
    forces: np.ndarray  # (K, 8, 3) contact forces per point (L0..L3, R0..R3), patch frame, N
    active: np.ndarray  # (K, 8) bool
    footstep: np.ndarray  # (3,) landing position of the swing foot, m
    phase_durations: np.ndarray  # (3,) s
    cost: float
    local_objective: dict | None = None  # the oracle's targets (LG / fallback cycles)
    lg_status: str = ""  # status of the failed LG solve of a fallback cycle
    fallback_used: bool = False
    warm_start: bool = False
    retried_cold: bool = False
    next_state: object = None  # PlannerState after executing this cycle (None if failed)
    solution: object = field(default=None, repr=False)  # CentroidalSolution

    @property
    def switching_times(self) -> np.ndarray:
        return switching_times_of(self.phase_durations)

    def summary(self) -> dict:
        return {"step": self.step, "swing": self.swing_side, "mode": self.mode, "status": self.status,
                "success": self.success, "verified": self.verified, "solve_time_s": round(self.solve_time, 4),
                "iterations": self.iterations, "footstep": np.round(self.footstep, 4).tolist(),
                "phase_durations": np.round(self.phase_durations, 4).tolist(),
                "fallback_used": self.fallback_used}


class NLPCache:
    """Built NLPs of one planner (one build per horizon shape; both swing sides share it)."""

    def __init__(self, fcfg, robot, polytopes):
        self.fcfg, self.robot, self.polytopes = fcfg, robot, polytopes
        self._built: dict = {}

    def get(self, shape: HorizonShape):
        if shape not in self._built:
            base = replace(shape, first_swing="L")
            if base not in self._built:
                self._built[base] = build_nlp(base, self.fcfg, self.robot, self.polytopes)
            self._built[shape] = self._built[base].for_swing(shape.first_swing)
        return self._built[shape]


@dataclass
class Memory:
    """Warm-start memory of one episode (as run_episode keeps it)."""

    terrain_key: tuple = ()
    last_step: int = -1
    previous: object = None
    prev_built: object = None
    same_side: dict = field(default_factory=dict)  # (shape kind, swing) -> (solution, feet)
    budget: float = np.nan


def solve_cycle(nlps: NLPCache, scfg, rcfg: dict, shape: HorizonShape, terrain, step: int, x, feet,
                foot_patch, memory: Memory, local_objective: LocalObjective | None = None) -> dict:
    """Solve + verify one horizon; returns a dict with the solution, report and bookkeeping."""
    fcfg, robot, polytopes = nlps.fcfg, nlps.robot, nlps.polytopes
    swing = shape.first_swing
    n = shape.n_steps
    built = nlps.get(shape)
    landing = [terrain.step_patch(step + j) for j in range(n)]
    prob = CycleProblem.from_patches(x, feet, foot_patch, landing, fcfg.goal, local_objective=local_objective)
    P = pack_parameters(built, prob)
    previous, prev_built = memory.previous, memory.prev_built
    warm = bool(scfg.warm_start and previous is not None)
    kind = (shape.method, shape.prediction_steps, shape.terminal)
    duals = None
    if warm and rcfg["warm_start_source"] == "same_side" and (kind, swing) in memory.same_side:
        old, old_feet = memory.same_side[(kind, swing)]
        delta = feet[other(swing)] - old_feet[other(swing)]
        x0 = initial_guess(built, prob, old, translate=delta)
        if scfg.warm_start_duals:
            duals = (old.lam_g, old.lam_x)
    else:
        x0 = initial_guess(built, prob, previous if warm else None)
        if warm and scfg.warm_start_duals and prev_built is not None:
            duals = built.shift_duals(prev_built, previous.lam_g, previous.lam_x)
    res = solve(built, scfg, P, x0, *(duals or (None, None)), warm=warm)
    total_time, total_iter, retried = res.wall_time, res.iterations, False
    if not res.success and warm and rcfg["retry_cold"]:
        res2 = solve(built, scfg, P, initial_guess(built, prob, None), warm=False)
        total_time += res2.wall_time
        total_iter += res2.iterations
        retried = True
        res = res2 if res2.success or res2.x is not None else res
    sol, rep = None, None
    if res.x is not None:
        sol = unpack(built, res.x, x, res.f, res.lam_g, res.lam_x, initial_feet=feet, problem=prob)
        steps = None if rcfg["verify_steps"] == "all" else 1
        rep = verify_solution(sol, landing, feet, foot_patch, robot, polytopes, fcfg, x_init=x, steps=steps,
                              local_objective=local_objective)
    verified = bool(rep is not None and rep.passed)
    return {"built": built, "kind": kind, "res": res, "sol": sol, "rep": rep, "verified": verified,
            "ok": bool(res.success and verified), "time": total_time, "iterations": total_iter,
            "retried": retried, "warm": warm, "landing": landing}
