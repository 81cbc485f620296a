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

import time
from dataclasses import dataclass, field

import numpy as np

from pipeline.checks import ConfigError, check_range
from pipeline.formulations.centroidal import (METHODS, FormulationConfig, HorizonShape, other)
from pipeline.kinematics.polytopes import KinematicPolytopes
from pipeline.rhp.cycle import N_PREVIEW, plan_cycle
from pipeline.rhp.guided import FALLBACK_LINKS, GATE_LINKS, GUIDED_METHODS, plan_guided_cycle
from pipeline.rhp.rescue import RESOLVES, CycleStart, rescue
from pipeline.rhp.records import episode_record, large_slope_window, trajectory_record
from pipeline.robots.talos import RobotModel
from pipeline.solvers.nlp import SolverConfig
from pipeline.terrain.geometry import Terrain

# locally-guided RHP (thesis ch. 6.2.3): the execution horizon alone towards the oracle's local
# objective; "lg-fallback" (ours) re-plans a failed cycle through rhp.fallback_chain, "lg-gated"
# (ours) also plans the cycles the oracle's ensemble disagrees on by rhp.gate_chain (pipeline.rhp.guided)
RHP_METHODS = METHODS + GUIDED_METHODS
LG_GUESSES = ("shifted", "oracle")
# rhp settings only lg-fallback / lg-gated / lg-lookahead read: a stage that runs none of them
# leaves them out of its version id (Stage.unused_keys)
CHAIN_ONLY_KEYS = (("rhp", "fallback_budget"),)
# the rhp settings a release carries into the planner (publish writes them, Planner reads them)
RELEASED_KEYS = ("initial_com", "initial_foot_y", "retry_cold", "warm_start_source", "verify_steps", "lg_slack",
                 "fallback_chain", "lg_wide_slack", "gate_quantile", "gate_chain", "lg_guess", "lg_retry_cold",
                 "lg_max_iter", "start_projection", "start_projection_margin", "fallback_budget")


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
    #   the solve two cycles back (same swing foot, same NLP) translated by the stance displacement,
    #   the shifted previous cycle while none exists (cycle 1); "same_side_or_cold" (ours): cold there
    #   instead (a shifted guess started the first warm cycle from a worse point than cold, rhp-report's
    #   iterations by start)
    verify_steps: str = "all"  # "all" or "execution"
    lg_slack: dict = field(default_factory=lambda: {"moderate": 0.6, "large": 0.15, "flat": 0.6})
    #   eq. 26 slack epsilon per terrain family (thesis ch. 7.3: 0.6 moderate, ch. 7.4: 0.15 large)
    # lg-fallback (ours): the links tried in order after a failed LG cycle (pipeline.rhp.guided)
    fallback_chain: list = field(default_factory=lambda: list(FALLBACK_LINKS))
    lg_wide_slack: float = 0.6  # eq. 26 slack of the "lg-wide" link
    # ours (None: no clock, every link runs to its own caps): lg-fallback / lg-gated / lg-lookahead
    # plan each cycle within this fraction f of its time budget (the previous execution duration):
    # every solve is capped at what remains and the chain stops when nothing does (pipeline.rhp.budget)
    fallback_budget: float | None = None
    # lg-gated (ours): a cycle whose ensemble spread is above this quantile (per family) of the
    # spread on the oracle's validation rows is planned by gate_chain's links first (pipeline.rhp.guided);
    # chosen on fresh terrains of a validation seed (docs/history.md, 2026-12-24 afternoon)
    gate_quantile: dict = field(default_factory=lambda: {"moderate": 0.95, "large": 0.75, "flat": 0.95})
    gate_chain: list = field(default_factory=lambda: ["baseline-2", "baseline-1"])
    # ours: re-solves of a failed cycle from its own start state, in order, until one verifies
    # (pipeline.rhp.rescue: cold, perturbed, iterations_x3, more_prediction); [] = the thesis
    rescue: list = field(default_factory=list)
    # ours: the locally-guided NLP's initial guess. "shifted": the RHP's own warm start (as the
    # thesis's loop); "oracle": that guess moved to the oracle's footstep p*, phase durations (from
    # t~) and terminal state x* (pipeline.formulations.centroidal.warm_start.guide_towards)
    lg_guess: str = "shifted"
    lg_retry_cold: bool = True  # the guided NLP's own retry_cold (a failed warm LG solve re-solved cold)
    # ours: the iteration cap of the online LG solves (None: solver.max_iter, as the thesis's loop);
    # a failing LG solve otherwise runs to the cap before its fallback or re-plan starts
    lg_max_iter: int | None = None
    # ours, the planner's start states only (0 = off, the thesis): a start CoM that is not
    # start_projection_margin inside the stance feet's CoM polytopes (eq. 16) is moved to the nearest
    # point that is, if that is at most this far (m), before the cycle is planned
    # (pipeline.kinematics.project_com); from a CoM a few mm outside, every NLP is infeasible from
    # its first knot on
    start_projection: float = 0.0
    start_projection_margin: float = 0.003  # m

    def __post_init__(self):
        check_range("rhp.method", self.method, choices=RHP_METHODS)
        check_range("rhp.prediction_steps", self.prediction_steps, lo=0, hi=5)
        if self.method in GUIDED_METHODS and self.prediction_steps != 0:
            raise ConfigError(f"rhp.method {self.method}: plans the execution horizon only; "
                              f"prediction_steps must be 0, got {self.prediction_steps}")
        for fam, eps in dict(self.lg_slack).items():
            check_range(f"rhp.lg_slack.{fam}", eps, lo=0.0, hi=0.99)
        check_range("rhp.max_cycles", self.max_cycles, lo=1)
        for name in self.fallback_chain:
            check_range("rhp.fallback_chain", name, choices=FALLBACK_LINKS)
        check_range("rhp.lg_wide_slack", self.lg_wide_slack, lo=0.0, hi=0.99)
        if self.fallback_budget is not None:
            check_range("rhp.fallback_budget", self.fallback_budget, lo=0.01, hi=100.0)
        from pipeline.oracle.network import SPREAD_QUANTILES

        for fam, q in dict(self.gate_quantile).items():
            check_range(f"rhp.gate_quantile.{fam}", q, choices=SPREAD_QUANTILES)
        if not self.gate_chain:
            raise ConfigError(f"rhp.gate_chain: empty; give some of {list(GATE_LINKS)}")
        for name in self.gate_chain:
            check_range("rhp.gate_chain", name, choices=GATE_LINKS)
        for kind in self.rescue:
            check_range("rhp.rescue", kind, choices=RESOLVES)
        for name, items in (("fallback_chain", self.fallback_chain), ("rescue", self.rescue),
                            ("gate_chain", self.gate_chain)):
            if len(set(items)) != len(items):
                raise ConfigError(f"rhp.{name}: duplicates in {list(items)}")
        check_range("rhp.verify_steps", self.verify_steps, choices=("all", "execution"))
        check_range("rhp.warm_start_source", self.warm_start_source, choices=("shift", "same_side", "same_side_or_cold"))
        check_range("rhp.lg_guess", self.lg_guess, choices=LG_GUESSES)
        check_range("rhp.start_projection", self.start_projection, lo=0.0, hi=0.1)
        check_range("rhp.start_projection_margin", self.start_projection_margin, lo=0.0, hi=0.05)
        if self.lg_max_iter is not None:
            check_range("rhp.lg_max_iter", self.lg_max_iter, lo=1, hi=100000)
            if int(self.lg_max_iter) != self.lg_max_iter:
                raise ConfigError(f"rhp.lg_max_iter: got {self.lg_max_iter!r}; give a whole number of iterations or null")
        for key in ("retry_cold", "lg_retry_cold"):
            check_range(f"rhp.{key}", getattr(self, key), choices=(True, False))
        if len(self.initial_com) != 3:
            raise ConfigError(f"rhp.initial_com: got {list(self.initial_com)}; give [x, y, z] (3 numbers, m)")
        for j, c in enumerate(self.initial_com):
            check_range(f"rhp.initial_com[{j}]", c, lo=-1e3, hi=1e3)


@dataclass
class CycleOutcome:
    record: dict
    solution: object | None
    trajectory: dict | None
    passed: bool


def _vertices(p) -> list:
    return p.vertices.reshape(-1).tolist()


def run_episode(terrain: Terrain, rcfg: RHPConfig, fcfg: FormulationConfig, scfg: SolverConfig,
                robot: RobotModel, polytopes: KinematicPolytopes, on_cycle=None, oracle=None,
                initial_state: dict | None = None, stop_when=None, rti=None) -> tuple[list, dict, list]:
    """Roll out one episode. Returns (cycle rows, episode row, trajectory rows).

    on_cycle: optional callable(built, problem, parameters, solve_result, solution, landing patches,
    foot patches (side -> Patch)), called after every verified cycle (benchmarks re-solve the same
    NLP from it). oracle: for the locally-guided methods (`lg`, `lg-fallback`), an object whose
    `predict(inputs (85,))` returns the 14 outputs of pipeline.oracle.features, or a perfect oracle
    (pipeline.rhp.perfect_oracle: `local_objective(...)` from the ground truth). initial_state:
    start mid-terrain (DAgger recovery): dict(cycle, x, foot_pos, foot_patch_index). stop_when:
    optional callable(cycle row) -> bool; True after a successful cycle ends the episode there
    (a recovery that rejoined the ground truth), counted as a success. rti: ours, an optional
    pipeline.solvers.rti.RTIConfig for the LG solve of a guided cycle (None = the thesis); a cycle
    whose real-time iteration verified has its status (RTI_Done) in the row."""
    guided = rcfg.method in GUIDED_METHODS
    if guided and oracle is None:
        raise ValueError(f"rhp.method {rcfg.method}: needs an oracle (the train-oracle / augment artifact)")
    n = 1 + rcfg.prediction_steps
    # cycles for which the horizon (and, for the oracle, its 4-patch preview) fits on the terrain
    available = terrain.n_steps - max(n, N_PREVIEW if guided else n) + 1
    n_cycles = max(0, min(rcfg.max_cycles, available))
    pl, pr = terrain.initial_left, terrain.initial_right
    if initial_state is None:
        start = 0
        x = np.r_[np.asarray(rcfg.initial_com, float), np.zeros(6)]
        foot_pos = {"L": np.array([0.0, rcfg.initial_foot_y, pl.height_at(0.0, rcfg.initial_foot_y)]),
                    "R": np.array([0.0, -rcfg.initial_foot_y, pr.height_at(0.0, -rcfg.initial_foot_y)])}
        foot_patch = {"L": pl, "R": pr}
        x[2] += 0.5 * (foot_pos["L"][2] + foot_pos["R"][2])
    else:
        start = int(initial_state["cycle"])
        x = np.asarray(initial_state["x"], float).copy()
        foot_pos = {s: np.asarray(v, float).copy() for s, v in initial_state["foot_pos"].items()}
        foot_patch = {s: terrain.patches[int(k)] for s, k in initial_state["foot_patch_index"].items()}
    cycles, trajs = [], []
    previous, prev_built = None, None
    same_side = {}  # (swing side, shape) -> (solution, feet before its execution step)
    ahead: dict = {}  # lg-lookahead: the next cycle's LG solve, done in this one (pipeline.rhp.guided)
    budget = np.nan
    failure = ""
    window = large_slope_window(terrain.large_step, n, n_cycles)
    for i in range(start, n_cycles):
        swing = "L" if i % 2 == 0 else "R"
        oracle_time, fallback_link, lo, rescued_by, gated = 0.0, "", None, "", False
        if guided:
            g = plan_guided_cycle(rcfg.method, oracle, terrain, i, x, swing, foot_pos, foot_patch, rcfg, fcfg, scfg,
                                  robot, polytopes, same_side, previous, prev_built, rti=rti, ahead=ahead,
                                  time_budget=budget)
            att, lo, oracle_time, spent = g.attempt, g.local_objective, g.oracle_time, g.wall_time
            att.iterations = g.iterations
            fallback_link, gated = ("" if g.link == "lg" else g.link), g.gated
        else:
            t0 = time.perf_counter()
            shape = HorizonShape(rcfg.method, rcfg.prediction_steps, fcfg.knots_per_phase, swing)
            att = plan_cycle(shape, terrain, i, x, foot_pos, foot_patch, rcfg, fcfg, scfg, robot, polytopes,
                              same_side, previous, prev_built)
            if not att.ok and rcfg.rescue:
                start_state = CycleStart(terrain, i, x, foot_pos, foot_patch)
                label, rescued, _, extra_iter = rescue(shape, start_state, rcfg, fcfg, scfg, robot, polytopes,
                                                       rcfg.rescue)
                if rescued is not None:
                    rescued.iterations = att.iterations + extra_iter  # every solve of the cycle
                    att, rescued_by = rescued, label
                else:
                    att.iterations += extra_iter
            spent = time.perf_counter() - t0
        res, sol, rep, landing, ok = att.res, att.sol, att.rep, att.landing, att.ok
        stance = other(swing)
        preview = [terrain.patches[2 + i + k] if 2 + i + k < len(terrain.patches) else None
                   for k in range(N_PREVIEW)]
        row = {
            "terrain_id": terrain.terrain_id, "family": terrain.family, "split": terrain.split,
            "method": rcfg.method, "prediction_steps": rcfg.prediction_steps, "cycle": i,
            "swing_side": swing, "status": res.status, "solver_success": bool(res.success),
            "verified": bool(rep is not None and rep.passed), "success": ok,
            "verification": "no solution" if rep is None else rep.summary(),
            "max_dynamics_residual": np.nan if rep is None else float(max(
                rep.violations["dynamics_c"], rep.violations["dynamics_cdot"], rep.violations["dynamics_L"])),
            "true_cone_point": np.nan if rep is None else float(rep.cone["point"]),
            "true_cone_foot": np.nan if rep is None else float(rep.cone["foot"]),
            "in_window": None if window is None else bool(window[0] <= i <= window[1]),
            "iterations": int(att.iterations), "solve_time": float(spent), "oracle_time": float(oracle_time),
            "fallback_used": bool(fallback_link), "fallback_link": fallback_link, "rescued_by": rescued_by,
            "gated": bool(gated),
            "warm_start": bool(att.warm),
            "retried_cold": att.retried, "time_budget": float(budget),
            "online": None if not np.isfinite(budget) else bool(ok and spent < budget),
            "cost": float(res.f) if np.isfinite(res.f) else np.nan,
            "x_init": x.tolist(),
            "stance_foot": foot_pos[stance].tolist(), "swing_foot": foot_pos[swing].tolist(),
            "stance_patch_vertices": _vertices(foot_patch[stance]),
            "swing_patch_vertices": _vertices(foot_patch[swing]),
            "left_patch_vertices": _vertices(foot_patch["L"]),
            "right_patch_vertices": _vertices(foot_patch["R"]),
            "left_patch_index": int(foot_patch["L"].index), "right_patch_index": int(foot_patch["R"].index),
            "landing_patch_index": int(landing[0].index),
            "preview_patch_vertices": sum(((_vertices(p) if p is not None else [np.nan] * 12)
                                           for p in preview), []),
            "local_objective": ([] if lo is None else
                                np.r_[lo.x_terminal, lo.footstep, lo.switching_times].tolist()),
            "footstep": sol.footsteps[0].tolist() if ok else [np.nan] * 3,
            "phase_durations": sol.phase_durations[0].tolist() if ok else [np.nan] * 3,
            "x_terminal": sol.execution_terminal_state.tolist() if ok else [np.nan] * 9,
            "execution_duration": sol.execution_duration if ok else np.nan,
            "horizon_footsteps": sol.footsteps.reshape(-1).tolist() if ok else [],
            "horizon_phase_durations": sol.phase_durations.reshape(-1).tolist() if ok else [],
        }
        cycles.append(row)
        if not ok:
            failure = att.failure()
            break
        if on_cycle is not None:
            on_cycle(att.built, att.prob, att.P, res, sol, landing, foot_patch)
        trajs.append(trajectory_record(sol, terrain, i, foot_pos, foot_patch, landing[0], robot,
                                       rcfg.method, rcfg.prediction_steps))
        # execute: the swing foot lands, the state advances
        same_side[(swing, att.built.shape.method, att.built.shape.prediction_steps, att.built.shape.terminal)] = \
            (sol, sol.initial_feet)
        foot_pos = dict(foot_pos)
        foot_patch = dict(foot_patch)
        foot_pos[swing] = sol.footsteps[0].copy()
        foot_patch[swing] = landing[0]
        x = sol.execution_terminal_state
        budget = sol.execution_duration
        previous, prev_built = sol, att.built
        if stop_when is not None and stop_when(row):
            n_cycles = i + 1
            break
    episode = episode_record(terrain, rcfg.method, rcfg.prediction_steps, cycles, n_cycles - start, failure, x[0])
    return cycles, episode, trajs
