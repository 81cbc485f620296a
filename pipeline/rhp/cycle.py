"""One RHP cycle: its NLP (built once per horizon shape and cached per process), the warm start,
the solve with its cold retry, and the independent verification of the plan (thesis ch. 4, 7.1);
and the oracle's local objective of a locally-guided cycle (eq. 22-26)."""
from __future__ import annotations

import hashlib
import time
from dataclasses import asdict, dataclass, replace

import numpy as np

from pipeline.formulations.centroidal import (CycleProblem, FormulationConfig, HorizonShape, LocalObjective,
                                              build_nlp, guide_towards, initial_guess, other, pack_parameters,
                                              unpack)
from pipeline.kinematics.polytopes import KinematicPolytopes, tilted_polytopes
from pipeline.rhp.budget import BUDGET_SPENT, solver_within, time_left
from pipeline.robots.talos import RobotModel
from pipeline.solvers import rti as rti_solver
from pipeline.solvers.nlp import solve
from pipeline.solvers.result import SolveResult
from pipeline.verification.centroidal import verify_solution

N_PREVIEW = 4  # patches from the landing patch on that the oracle sees (thesis ch. 6.1, eq. 23)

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
    fcfg = fcfg.for_method(shape.method)
    key = (shape, repr(asdict(fcfg)), robot, _poly_key(polytopes))
    if key not in _NLP_CACHE:
        base_key = (replace(shape, first_swing="L"),) + key[1:]
        if base_key not in _NLP_CACHE:
            _NLP_CACHE[base_key] = build_nlp(base_key[0], fcfg, robot, polytopes)
        _NLP_CACHE[key] = _NLP_CACHE[base_key].for_swing(shape.first_swing)
    return _NLP_CACHE[key]


def clear_nlp_cache() -> None:
    _NLP_CACHE.clear()


# The locally-guided 1-step NLP starts close to its optimum: a small barrier and bound push and
# IPOPT's gradient-based scaling (measured at N_k 8 on the bench terrains: 13.5 warm iterations
# against 16.5 unscaled, 12 vs 17.5 with the RHP's warm barrier)
GUIDED_SOLVER = {"warm_mu_init": 1e-5, "warm_bound_push": 1e-6, "nlp_scaling_method": "gradient-based"}


def guided_solver(scfg, rcfg):
    """The solver settings of an online LG solve: GUIDED_SOLVER, and `rhp.lg_max_iter` (ours) as
    its iteration cap when set (a converging LG solve takes tens of iterations; a failing one runs
    to the cap before the fallback can start)."""
    cap = rcfg.lg_max_iter
    return replace(scfg, **GUIDED_SOLVER, **({} if cap is None else {"max_iter": int(cap)}))


@dataclass
class CycleAttempt:
    """One planned cycle: the solve (with its cold retry), the plan and its verification."""

    built: object
    prob: CycleProblem
    P: np.ndarray
    landing: list
    res: object
    sol: object
    rep: object
    time: float
    iterations: int
    warm: bool
    retried: bool
    rti_used: bool = False  # ours (lg-rti): the warm-started real-time iteration ran first
    rti_accepted: bool = False  # ... and its plan verified, so no IPOPT solve ran

    @property
    def ok(self) -> bool:
        return bool(self.res.success and self.rep is not None and self.rep.passed)

    def failure(self) -> str:
        if self.res.status == NO_LOCAL_OBJECTIVE:
            return f"oracle: {self.res.error}"
        if not self.res.success:
            return f"solver: {self.res.status}" + (f" ({self.res.error[:200]})" if self.res.error else "")
        return f"verification: {self.rep.summary() if self.rep is not None else 'no solution'}"


NO_LOCAL_OBJECTIVE = "no local objective"


class NoLocalObjective(RuntimeError):
    """An oracle that has no target for this cycle (a perfect oracle whose expert solve failed,
    with no earlier target to reuse): the guided cycle fails without a solve."""


def no_target_attempt(terrain, i: int, reason: str) -> CycleAttempt:
    """The failed CycleAttempt of a guided cycle whose oracle had no local objective: nothing was
    built or solved (status NO_LOCAL_OBJECTIVE, no plan, no verification)."""
    res = SolveResult(NO_LOCAL_OBJECTIVE, False, 0, 0.0, None, float("nan"), None, None, False, reason)
    return CycleAttempt(None, None, None, [terrain.step_patch(i)], res, None, None, 0.0, 0, False, False)


def budget_spent_attempt(terrain, i: int) -> CycleAttempt:
    """The failed CycleAttempt of a solve the cycle's budget left no time for (rhp.fallback_budget,
    pipeline.rhp.budget): nothing was solved (status BUDGET_SPENT)."""
    res = SolveResult(BUDGET_SPENT, False, 0, 0.0, None, float("nan"), None, None, False,
                      "rhp.fallback_budget: no time left in the cycle's budget")
    return CycleAttempt(None, None, None, [terrain.step_patch(i)], res, None, None, 0.0, 0, False, False)


@dataclass
class PreparedCycle:
    """One cycle's NLP of a horizon shape, its parameters and the patches it lands on: what every
    solve of that cycle (the warm one, the cold retry, a rescue) shares."""

    shape: HorizonShape
    built: object
    prob: CycleProblem
    P: np.ndarray
    landing: list
    fcfg: FormulationConfig  # for_method applied once
    polytopes: KinematicPolytopes  # as the NLP sees them (tilted per stance patch if configured)


def stance_polytopes(fcfg, polytopes, foot_patch) -> KinematicPolytopes:
    """The polytopes (eq. 15-16) a cycle from these stance patches is planned with: each foot's
    tilted for the patch it stands on when formulation.tilt_polytopes is on (ours), else as given."""
    if not fcfg.tilt_polytopes:
        return polytopes
    return tilted_polytopes(polytopes, {s: foot_patch[s].rotation for s in ("L", "R")}, fcfg.tilt_polytope_samples)


def prepare_cycle(shape, terrain, i, x, foot_pos, foot_patch, fcfg, robot, polytopes,
                  local_objective=None) -> PreparedCycle:
    """Build (cached) the NLP of `shape` and pack cycle i's parameters."""
    built = get_nlp(shape, fcfg, robot, polytopes)  # applies for_method itself
    fcfg = fcfg.for_method(shape.method)  # baseline-wb's own margin, band and mu (ours)
    landing = [terrain.step_patch(i + j) for j in range(shape.n_steps)]
    prob = CycleProblem.from_patches(x, foot_pos, foot_patch, landing, fcfg.goal, local_objective=local_objective,
                                    lateral_patch_margin=fcfg.lateral_patch_margin,
                                    edge_margins=fcfg.edge_margins(terrain, landing))
    polytopes = stance_polytopes(fcfg, polytopes, foot_patch)
    P = pack_parameters(built, prob, polytopes)
    return PreparedCycle(shape, built, prob, P, landing, fcfg, polytopes)


def unpack_and_verify(pc: PreparedCycle, res, x, foot_pos, foot_patch, rcfg, robot, local_objective=None):
    """(solution, verification report) of a solve's last iterate; (None, None) without one."""
    if res.x is None:
        return None, None
    # the plan's first knot is the x_init the NLP was given (its parameter), checked against
    # the state the previous cycle executed (continuity)
    sol = unpack(pc.built, res.x, pc.built.parameter(pc.P, "x_init"), res.f, res.lam_g, res.lam_x,
                 initial_feet=foot_pos, problem=pc.prob)
    steps = None if rcfg.verify_steps == "all" else 1
    rep = verify_solution(sol, pc.landing, foot_pos, foot_patch, robot, pc.polytopes, pc.fcfg,
                          x_init=x, steps=steps, local_objective=local_objective)
    return sol, rep


def plan_cycle(shape, terrain, i, x, foot_pos, foot_patch, rcfg, fcfg, scfg, robot, polytopes,
                same_side: dict, previous, prev_built, local_objective=None, rti=None,
                deadline: float | None = None) -> CycleAttempt:
    """Build (cached), warm-start, solve, unpack and verify one cycle's NLP of `shape`. `rti` (ours,
    an enabled pipeline.solvers.rti.RTIConfig; None = the thesis): on a warm-started cycle, its SQP
    steps run first and their plan is kept if it verifies; else the full solve below runs from the
    same warm start, and the attempt's time and iterations count both. A locally-guided cycle
    (`local_objective`) starts from `rhp.lg_guess`'s guess and retries cold per `rhp.lg_retry_cold`.
    `deadline` (ours, pipeline.rhp.budget; None: none): each IPOPT solve is capped at the time left
    until it, and one with none left is not started (the real-time iteration is not capped)."""
    if not time_left(deadline):
        return budget_spent_attempt(terrain, i)
    pc = prepare_cycle(shape, terrain, i, x, foot_pos, foot_patch, fcfg, robot, polytopes, local_objective)
    built, prob, P = pc.built, pc.prob, pc.P
    swing = shape.first_swing
    key = (swing, shape.method, shape.prediction_steps, shape.terminal)
    warm = scfg.warm_start and previous is not None
    duals = None
    if warm and rcfg.warm_start_source != "shift" and key in same_side:
        old, old_feet = same_side[key]
        delta = foot_pos[other(swing)] - old_feet[other(swing)]
        x0 = initial_guess(built, prob, old, translate=delta)
        if scfg.warm_start_duals:
            duals = (old.lam_g, old.lam_x)
    else:
        same_shape = prev_built is not None and prev_built.shape.n_steps == shape.n_steps
        # same_side_or_cold: no solve with this swing foot yet, so the cold guess instead of the shift
        warm = warm and same_shape and rcfg.warm_start_source != "same_side_or_cold"
        x0 = initial_guess(built, prob, previous if warm else None)
        if warm and scfg.warm_start_duals:
            duals = built.shift_duals(prev_built, previous.lam_g, previous.lam_x)
    guided = local_objective is not None

    def start(guess):  # rhp.lg_guess (ours): a guided cycle's guess moved to the oracle's targets
        return guide_towards(built, prob, guess) if guided and rcfg.lg_guess == "oracle" else guess

    x0 = start(x0)
    rti_time, rti_iter, rti_used = 0.0, 0, bool(rti is not None and rti.enabled and warm)
    if rti_used:
        r = rti_solver.solve_rti(built, rti, P, x0, *(duals or (None, None)))
        rti_time, rti_iter = r.wall_time, r.iterations
        if r.success:
            sol, rep = unpack_and_verify(pc, r, x, foot_pos, foot_patch, rcfg, robot, local_objective)
            if rep is not None and rep.passed:
                return CycleAttempt(built, prob, P, pc.landing, r, sol, rep, rti_time, rti_iter, warm, False,
                                    rti_used=True, rti_accepted=True)
    capped = solver_within(scfg, deadline)
    if capped is None:  # building the NLP and its guess took what was left
        return budget_spent_attempt(terrain, i)
    res = solve(built, capped, P, x0, *(duals or (None, None)), warm=warm)
    total_time, total_iter, retried = rti_time + res.wall_time, rti_iter + res.iterations, False
    retry = not res.success and warm and (rcfg.lg_retry_cold if guided else rcfg.retry_cold)
    capped = solver_within(scfg, deadline) if retry else None
    if capped is not None:
        res2 = solve(built, capped, P, start(initial_guess(built, prob, None)), warm=False)
        total_time += res2.wall_time
        total_iter += res2.iterations
        retried = True
        res = res2 if res2.success or res2.x is not None else res
    sol, rep = unpack_and_verify(pc, res, x, foot_pos, foot_patch, rcfg, robot, local_objective)
    return CycleAttempt(built, prob, P, pc.landing, res, sol, rep, total_time, total_iter, warm, retried,
                        rti_used=rti_used)


def predict_local_objective(oracle, terrain, i, x, swing, foot_pos, foot_patch, rcfg,
                            with_spread: bool = False) -> tuple:
    """The oracle's local objective for cycle i (eq. 22-23, contact-frame features), and the
    time it took (features + forward pass + back to the world frame); with `with_spread`, a third
    item: the ensemble's spread on these inputs (pipeline.oracle.network.EnsembleSpread)."""
    from pipeline.oracle.features import local_objective_from_outputs, oracle_inputs

    t0 = time.perf_counter()
    eps = float(rcfg.lg_slack.get(terrain.family, rcfg.lg_slack.get("moderate", 0.6)))
    if hasattr(oracle, "local_objective"):  # a perfect oracle (pipeline.rhp.perfect_oracle)
        lo = oracle.local_objective(terrain, i, x, swing, foot_pos, foot_patch)
        slack = eps if oracle.duration_slack is None else float(oracle.duration_slack)
        return replace(lo, duration_slack=slack), time.perf_counter() - t0
    stance = other(swing)
    preview = np.concatenate([terrain.patches[2 + i + k].vertices.reshape(-1) for k in range(N_PREVIEW)])
    X = oracle_inputs(x, swing, foot_pos[swing], foot_pos[stance], foot_patch[stance].vertices,
                      foot_patch["L"].vertices, foot_patch["R"].vertices, preview)
    if with_spread:
        y, spread = oracle.predict_with_spread(X)
    else:
        y = oracle.predict(X)
    y = np.asarray(y).reshape(-1)
    lo = local_objective_from_outputs(y, foot_pos[stance], foot_patch[stance].vertices,
                                      terrain.step_patch(i).vertices)
    out = (LocalObjective(lo["x_terminal"], lo["footstep"], lo["switching_times"], eps), time.perf_counter() - t0)
    return out + (float(spread),) if with_spread else out
