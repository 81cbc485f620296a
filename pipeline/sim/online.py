"""Closed-loop online planning in PyBullet (ours): the released `Planner` plans every cycle from
the *simulated* robot's state, and Talos executes it.

The offline rollouts plan each cycle from the previous plan's predicted end state (thesis ch. 4:
the RHP re-plans from its own prediction), and `validate` then plays the whole planned episode
open loop: tracking errors only accumulate. Here the loop is closed at every cycle boundary:

1. the planner plans cycle i from a `PlannerState` (the release's `Planner.plan_cycle`, the
   same code and warm starts the rollouts run);
2. the cycle's execution horizon is appended to the controller's plan (`plan_from_rows` over the
   cycles so far, `trajectory_record`'s self-describing rows) and simulated to its end;
3. the next state is the planner's prediction with the measured quantities named in `feedback`
   put in: CoM position and velocity (pinocchio, from PyBullet's state), centroidal angular
   momentum L about the CoM, and the soles where they stand (projected onto their patch's plane
   and clipped 1 mm inside its edges, so the planner's input checks accept them).

Latency: none. The simulation waits while the planner solves (0.05-0.5 s a cycle here); the
thesis instead solves the next cycle during the current one from the predicted state, which
`feedback=()` reproduces (every cycle from the prediction, like the rollouts, planned online).
A cycle the planner cannot solve from the measured state is, with `fallback_to_prediction`
(default), planned again from the prediction (the open-loop state; counted in
`cycles_from_prediction`); a cycle that fails both ends the plan there: the robot stands on its
last stance (settle_time) and the episode counts `plan_success` False.
"""
from __future__ import annotations

import numpy as np

from pipeline.sim.episode import Camera, EpisodeSim, SimConfig
from pipeline.sim.plan import fit_footstep, plan_from_rows
from pipeline.terrain.geometry import Terrain

FEEDBACK = ("com", "com_vel", "L", "feet")


def check_feedback(feedback) -> tuple:
    from pipeline.checks import ConfigError

    fb = tuple(str(f) for f in feedback)
    bad = [f for f in fb if f not in FEEDBACK]
    if bad or len(set(fb)) != len(fb):
        raise ConfigError(f"online feedback: got {list(fb)}; allowed: distinct names from {list(FEEDBACK)}")
    return fb


def measured_state(meas: dict, predicted, terrain, feedback=FEEDBACK):
    """The planner's next state: its prediction with the measured quantities of `feedback`."""
    from pipeline.planner.inputs import PlannerState

    x = np.asarray(predicted.x, float).copy()
    if "com" in feedback:
        x[0:3] = meas["com"]
    if "com_vel" in feedback:
        x[3:6] = meas["com_vel"]
    if "L" in feedback:
        x[6:9] = meas["L"]
    feet = {s: np.asarray(p, float).copy() for s, p in predicted.feet.items()}
    if "feet" in feedback:
        for s in feet:  # the sole on its patch's plane, 1 mm inside its edges
            feet[s] = fit_footstep(meas["soles"][s], terrain.patches[predicted.foot_patch[s]],
                                   half_sole=(0.0, 0.0), margin=1e-3)
    return PlannerState(x=x, feet=feet, foot_patch=dict(predicted.foot_patch), step=predicted.step)


ONLINE_GUIDED = ("lg", "lg-fallback", "lg-lookahead")  # the guided modes the closed loop runs


def method_args(method: str) -> dict:
    """simulate_online's (mode, method, prediction_steps) for a method name: `lg` / `lg-fallback` /
    `lg-lookahead` plan with the release's oracle, every other method as the baseline RHP with 1
    prediction step."""
    if method in ONLINE_GUIDED:
        return {"mode": method, "method": None, "prediction_steps": None}
    return {"mode": "baseline", "method": method, "prediction_steps": 1}


def n_cycles_available(planner, terrain, mode: str, prediction_steps: int) -> int:
    """Cycles the planner can plan on `terrain` from its start (as Planner.rhp counts them)."""
    from pipeline.rhp.cycle import N_PREVIEW

    return max(0, terrain.n_steps - (prediction_steps if mode == "baseline" else N_PREVIEW - 1))


def simulate_online(planner, terrain: Terrain, cfg: SimConfig, mode: str = "baseline", method: str | None = None,
                    prediction_steps: int | None = None, n_cycles: int | None = None, feedback=FEEDBACK,
                    fallback_to_prediction: bool = True, camera: Camera | None = None):
    """Plan and walk one terrain in closed loop. Returns (metrics, log arrays, frames, cycles):
    metrics as simulate_episode's plus the planning's (`cycles_planned`, `cycles_succeeded`,
    `plan_success`, `solve_time_median`, `state_jump_com` the largest |measured - predicted| CoM
    at a cycle start, m); cycles: one dict per planned cycle (CycleResult.summary() and the
    state it started from)."""
    from pipeline.rhp.records import trajectory_record

    feedback = check_feedback(feedback)
    pt = planner.check_terrain(terrain)  # the planner's own checks first (clear errors, no work done)
    mode, method, ps = planner.resolve_method(mode, method, prediction_steps)
    n = n_cycles_available(planner, pt, mode, ps)
    if n_cycles is not None:
        n = min(n, int(n_cycles))
    if n < 1:
        raise ValueError(f"simulate_online: terrain {terrain.terrain_id} has no cycle to plan in mode {mode!r}")
    label = method if mode == "baseline" else mode
    st = predicted = planner.initial_state(pt)
    rows, cycles, sim, plan = [], [], None, None
    n_pred = 0
    jumps, alive = [], True
    try:
        for i in range(n):
            r = planner.plan_cycle(st, pt, mode=mode, method=method, prediction_steps=ps)
            from_prediction = False
            if not r.success and fallback_to_prediction and st is not predicted:
                failed, st = r, predicted
                r = planner.plan_cycle(st, pt, mode=mode, method=method, prediction_steps=ps)
                r.solve_time += failed.solve_time
                from_prediction, n_pred = True, n_pred + 1
            cycles.append({**r.summary(), "from_prediction": from_prediction,
                           "x_init": np.asarray(st.x, float).round(6).tolist(),
                           "feet_init": {s: np.asarray(p, float).round(6).tolist() for s, p in st.feet.items()}})
            if not r.success:
                break
            rows.append(trajectory_record(r.solution, pt, i, st.feet, {s: pt.patches[st.foot_patch[s]] for s in st.feet},
                                          pt.patches[2 + i], planner.robot, label, r.prediction_steps))
            plan = plan_from_rows(rows, terrain, **cfg.plan_settings)
            if sim is None:
                sim = EpisodeSim(plan, terrain, cfg, camera)
            else:
                sim.set_plan(plan)
            alive = sim.run(plan.duration)
            if not alive or r.next_state is None:
                break
            meas = sim.measured()
            jumps.append(float(np.linalg.norm(meas["com"] - r.next_state.x[:3])))
            predicted = r.next_state
            st = measured_state(meas, predicted, pt, feedback) if feedback else predicted
        if sim is None:  # the first cycle failed: nothing to walk
            return ({"fell": False, "fall_reason": "", "fall_cause": "-", "joint_limit_fraction": 0.0,
                     "joint_limit_joint": "", "body_contact": False, "body_contact_detail": "",
                     "success": False, "plan_success": False, "cycles_planned": n, "cycles_succeeded": 0,
                     "cycles_from_prediction": n_pred, "steps_planned": 0, "steps_landed": 0,
                     "solve_time_median": float(cycles[0]["solve_time_s"]), "state_jump_com": 0.0}, {}, [], cycles)
        if alive:
            sim.run(plan.duration + cfg.settle_time)
    except BaseException:
        if sim is not None:
            sim.scene.disconnect()
        raise
    metrics, arrays, frames = sim.finish()
    ok = [c["success"] for c in cycles]
    metrics.update(cycles_planned=n, cycles_succeeded=int(sum(ok)), plan_success=bool(len(ok) == n and all(ok)),
                   cycles_from_prediction=n_pred,
                   solve_time_median=float(np.median([c["solve_time_s"] for c in cycles])),
                   state_jump_com=float(max(jumps)) if jumps else 0.0)
    metrics["success"] = bool(metrics["success"] and metrics["plan_success"])
    return metrics, arrays, frames, cycles


__all__ = ["FEEDBACK", "simulate_online", "measured_state", "check_feedback", "method_args"]
