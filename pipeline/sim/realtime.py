"""Real-time closed loop (ours, `validate.realtime`): Talos walks on the simulator's clock while the
released planner plans the next cycle in its own process.

pipeline.sim.online closes the loop without latency (the simulation waits for the planner). Here,
as on the robot and as the thesis's online criterion (ch. 7: a cycle is online if it solves within
the duration of the motion being executed):

1. cycle 0 is planned before the clock starts (the robot stands still until then);
2. at the start of cycle i the planner process is sent the state it plans cycle i+1 from: the
   measured state at the start of cycle i plus the plan (`predicted_start`: cycle i's predicted
   end state shifted by the measured-minus-planned CoM and CoM velocity at its start, not L
   (REALTIME_FEEDBACK); the stance foot where it stands; the swing foot at the footstep the
   controller is sent, the planned one fitted inside its patch as the simulator fits it);
3. cycle i is walked meanwhile, paced to the wall clock (`realtime_factor` simulated seconds per
   wall second; the simulation sleeps when ahead and reports how far it lagged);
4. when cycle i ends the plan for i+1 is used if it is there and was finished within the budget
   (cycle i's duration / realtime_factor after the request, and at most `budget_s` with a cap, the
   authors' 0.8 s); else the cycle is *late*: the robot walks the prediction step of cycle i's
   plan (`shifted_solution`: its first prediction step, full centroidal model only) and cycle
   i+2 is requested from that prediction; without one the plan ends there, the robot stands on
   its last stance (settle_time) and the episode fails (plan_success False).

The lateness rule compares the worker's finishing time with the request's deadline (both wall
clock), and a plan not received when the simulated cycle ends is late whatever its time: a test
withholds a plan to construct a late cycle, independent of the machine's speed.
"""
from __future__ import annotations

import dataclasses
import multiprocessing as mp
import time

import numpy as np

from pipeline.sim.episode import Camera, EpisodeSim, SimConfig
from pipeline.sim.online import check_feedback, method_args
from pipeline.sim.plan import fit_footstep, plan_from_rows
from pipeline.terrain.geometry import Terrain

PACE_CHUNK = 0.02  # s simulated between wall-clock checks
# The measured quantities whose offset at cycle i's start is carried to cycle i+1's start. Not L:
# the whole-body angular momentum's roll part flips sign with the stance side every step (the swing
# leg's), so cycle i's offset has the wrong sign one cycle later and carrying it doubles the error.
REALTIME_FEEDBACK = ("com", "com_vel", "feet")


def shifted_solution(sol):
    """The solution's first prediction step as an execution step (CentroidalSolution with step 0
    dropped), or None when that step is not the full centroidal model (its L / forces are not
    modelled: nothing a whole-body controller can walk)."""
    if sol is None or sol.n_steps < 2 or sol.step_models[1] != "centroidal":
        return None
    K = 3 * sol.knots_per_phase
    states = sol.states[K:]
    if not np.all(np.isfinite(states[: K + 1])):
        return None
    feet = dict(sol.initial_feet or {})
    feet[sol.swing_sides[0]] = sol.footsteps[0].copy()
    return dataclasses.replace(sol, swing_sides=list(sol.swing_sides[1:]), step_models=list(sol.step_models[1:]),
                               phase_durations=sol.phase_durations[1:], footsteps=sol.footsteps[1:], states=states,
                               forces_patch=sol.forces_patch[K:], active=sol.active[K:], point_feet=sol.point_feet[K:],
                               psi=list(sol.psi[K:]), initial_feet=feet,
                               contact_rotations=None if sol.contact_rotations is None else sol.contact_rotations[K:],
                               relaxed_L=None if sol.relaxed_L is None else list(sol.relaxed_L[K:]))


def _state_dict(st) -> dict | None:
    if st is None:
        return None
    return {"x": np.asarray(st.x, float).copy(), "feet": {s: np.asarray(p, float).copy() for s, p in st.feet.items()},
            "foot_patch": dict(st.foot_patch), "step": int(st.step)}


def _state(d: dict):
    from pipeline.planner.inputs import PlannerState

    return PlannerState(x=np.asarray(d["x"], float), feet={s: np.asarray(p, float) for s, p in d["feet"].items()},
                        foot_patch=dict(d["foot_patch"]), step=int(d["step"]))


def plan_payload(planner, pt, st, args: dict, label: str) -> dict:
    """One cycle planned from state `st` as plain values: the executed row (trajectory_record),
    the next state, and the first prediction step's row and end state (None without one)."""
    from pipeline.rhp.records import trajectory_record

    r = planner.plan_cycle(st, pt, **args)
    out = {"cycle": int(st.step), "success": bool(r.success), "summary": r.summary(), "solve_time": float(r.solve_time),
           "x_init": np.asarray(st.x, float).tolist(), "row": None, "next_state": None, "pred_row": None,
           "pred_state": None}
    if not r.success:
        return out
    out["x_init"] = np.r_[r.com[0], r.com_vel[0], r.L[0]].tolist()  # the plan's own start (rhp.start_projection)
    i = st.step
    patch = {s: pt.patches[st.foot_patch[s]] for s in st.feet}
    out["row"] = trajectory_record(r.solution, pt, i, st.feet, patch, pt.patches[2 + i], planner.robot, label,
                                   r.prediction_steps)
    out["next_state"] = _state_dict(r.next_state)
    sh = shifted_solution(r.solution)
    if sh is not None and r.next_state is not None and 3 + i < len(pt.patches):
        nxt = r.next_state
        patch1 = {s: pt.patches[nxt.foot_patch[s]] for s in nxt.feet}
        out["pred_row"] = trajectory_record(sh, pt, i + 1, nxt.feet, patch1, pt.patches[3 + i], planner.robot, label,
                                            r.prediction_steps)
        feet = {s: np.asarray(p, float).copy() for s, p in nxt.feet.items()}
        fp = dict(nxt.foot_patch)
        feet[sh.swing_sides[0]], fp[sh.swing_sides[0]] = sh.footsteps[0].copy(), 3 + i
        out["pred_state"] = {"x": sh.execution_terminal_state, "feet": feet, "foot_patch": fp, "step": i + 2}
    return out


def _worker(release: str, conn, mode_args: dict, label: str, rhp: tuple = ()) -> None:
    """The planner process: loads the release, answers each request {state, terrain rows or None}
    with plan_payload plus its finishing time (wall clock)."""
    from pipeline.sim import cached_planner
    from pipeline.terrain import terrain_from_rows

    planner = cached_planner(release, rhp)
    pt = None
    conn.send({"ready": True})
    while True:
        req = conn.recv()
        if req is None:
            return
        try:
            if req.get("terrain") is not None:
                pt = planner.check_terrain(terrain_from_rows(req["terrain"]))
            out = plan_payload(planner, pt, _state(req["state"]), mode_args, label)
        except Exception as e:  # a planner input error is a failed cycle, reported
            out = {"cycle": int(req["state"]["step"]), "success": False, "error": f"{type(e).__name__}: {e}",
                   "summary": {}, "solve_time": float("nan"), "row": None, "next_state": None, "pred_row": None,
                   "pred_state": None}
        out["t_done"] = time.time()
        out["request_id"] = req["request_id"]
        conn.send(out)


class ProcessPlanner:
    """The release's planner in its own process. submit() sends a request, poll() returns a
    finished payload or None. Forked (Linux), before the episode's PyBullet client exists: a spawned
    child of a joblib (loky) worker cannot start (it inherits the start method 'loky')."""

    def __init__(self, release: str, mode_args: dict, label: str, rhp: tuple = ()):
        ctx = mp.get_context("fork")
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_worker, args=(str(release), child, mode_args, label, tuple(rhp)), daemon=True)
        self.proc.start()
        while not self.conn.poll(1.0):  # the release loaded (seconds): before the clock starts
            if not self.proc.is_alive():
                raise RuntimeError(f"realtime planner process for {release} exited ({self.proc.exitcode}) before it "
                                   "was ready")
        if not self.conn.recv().get("ready"):
            raise RuntimeError("realtime planner process: unexpected first message")
        self._n = 0

    def submit(self, state: dict, terrain_rows=None) -> int:
        self._n += 1
        self.conn.send({"request_id": self._n, "state": state, "terrain": terrain_rows})
        return self._n

    def poll(self):
        return self.conn.recv() if self.conn.poll() else None

    def wait(self):
        while not self.conn.poll(1.0):
            if not self.proc.is_alive():
                raise RuntimeError(f"realtime planner process exited ({self.proc.exitcode})")
        return self.conn.recv()

    def close(self):
        try:
            self.conn.send(None)
        except (BrokenPipeError, OSError):
            pass
        self.proc.join(timeout=10)
        if self.proc.is_alive():
            self.proc.terminate()
            self.proc.join(timeout=5)


def predicted_start(meas: dict, planned_start: np.ndarray, nxt: dict, terrain, feedback=REALTIME_FEEDBACK,
                    landing_margin=-1.0) -> dict:
    """The state cycle i+1 is planned from at the start of cycle i: cycle i's predicted end state
    `nxt` plus the measured-minus-planned offset of the `feedback` quantities at cycle i's start;
    the stance foot (still for the whole cycle) where the sole stands, on its patch's plane 1 mm
    inside its edges; the swing foot where the controller is sent: its planned footstep with the
    simulator's landing fit (plan.fit_footstep, `landing_margin` as SimConfig.landing_margins),
    so the plan starts from the footstep that is walked, as the waiting loop's measured one does."""
    x = np.asarray(nxt["x"], float).copy()
    x0 = np.asarray(planned_start, float)
    for name, sl in (("com", slice(0, 3)), ("com_vel", slice(3, 6)), ("L", slice(6, 9))):
        if name in feedback:
            x[sl] += np.asarray(meas[name], float) - x0[sl]
    feet = {s: np.asarray(p, float).copy() for s, p in nxt["feet"].items()}
    swing = "L" if (int(nxt["step"]) - 1) % 2 == 0 else "R"  # the foot that swings in cycle i
    stance = "R" if swing == "L" else "L"
    patch = terrain.patches[nxt["foot_patch"][swing]]
    feet[swing] = fit_footstep(fit_footstep(feet[swing], patch, margin=landing_margin), patch,
                               half_sole=(0.0, 0.0), margin=1e-3)
    if "feet" in feedback:
        feet[stance] = fit_footstep(meas["soles"][stance], terrain.patches[nxt["foot_patch"][stance]],
                                    half_sole=(0.0, 0.0), margin=1e-3)
    return {"x": x, "feet": feet, "foot_patch": dict(nxt["foot_patch"]), "step": int(nxt["step"])}


@dataclasses.dataclass
class CycleRecord:
    cycle: int
    source: str  # "plan" (in time), "prediction" (late: the previous plan's prediction walked), "none" (late, failed)
    in_time: bool
    failed: bool = False  # the plan arrived but the planner found no solution
    solve_time: float = float("nan")
    wait: float = float("nan")  # s the plan was ready before (+) / after (-) its deadline, wall clock
    request_k: int = -1  # simulator step at which it was requested (the terrain it saw: that step's)


def paced_run(sim: EpisodeSim, t_end: float, clock: dict) -> bool:
    """sim.run to t_end in PACE_CHUNK pieces, sleeping while the simulation is ahead of the wall
    clock (clock: wall0, factor; lag_max updated: how far behind real time it fell, s)."""
    while sim.t < t_end - 1e-12:
        if not sim.run(min(t_end, sim.t + PACE_CHUNK)):
            return False
        ahead = clock["wall0"] + sim.t / clock["factor"] - time.time()
        if ahead > 0:
            time.sleep(ahead)
        else:
            clock["lag_max"] = max(clock["lag_max"], -ahead)
    return True


def simulate_realtime(client, terrain: Terrain, cfg: SimConfig, label: str, n_cycles: int,
                      realtime_factor: float = 1.0, budget_s: float | None = None, feedback=REALTIME_FEEDBACK,
                      camera: Camera | None = None, terrain_change=None):
    """Walk `terrain` with plans from `client` (ProcessPlanner, or anything with submit / poll /
    wait) in real time. Returns (metrics, log arrays, frames, cycle records). metrics: the
    episode's plus cycles_in_time, cycles_late, cycles_on_prediction, plan_success, the largest
    simulation lag behind the wall clock. `terrain_change` (pipeline.sim.terrain_change) re-tilts a
    patch mid-episode: the scene at once, the planner from its next request."""
    from pipeline.terrain.sampling import terrain_rows

    feedback = check_feedback(feedback)
    records: list[CycleRecord] = []
    rows = []
    t0 = time.time()
    rid0 = client.submit(_initial_state(terrain, client), terrain_rows(terrain))
    first = client.wait()  # cycle 0: planned before the clock starts
    while first.get("request_id") != rid0:  # a reused client: the previous episode's late plans are dropped
        first = client.wait()
    records.append(CycleRecord(0, "plan" if first["success"] else "none", bool(first["success"]),
                               not first["success"], first["solve_time"], 0.0))
    if not first["success"]:
        return ({"fell": False, "fall_reason": "", "fall_cause": "-", "joint_limit_fraction": 0.0,
                 "joint_limit_joint": "", "body_contact": False, "body_contact_detail": "", "success": False,
                 "plan_success": False, "cycles_in_time": 0, "cycles_late": 0, "cycles_failed": 1,
                 "cycles_on_prediction": 0, "cycles_planned": n_cycles, "steps_planned": 0, "steps_landed": 0,
                 "realtime_lag_max": 0.0, "real_time_factor": float("nan"), "realtime_factor_target": float(realtime_factor),
                 "solve_time_median": float(first["solve_time"]), "first_plan_wall": time.time() - t0}, {}, [], records)
    rows.append(first["row"])
    plan = plan_from_rows(rows, terrain, **cfg.plan_settings)
    sim = EpisodeSim(plan, terrain, cfg, camera)
    current = {"next_state": first["next_state"], "pred_row": first["pred_row"], "pred_state": first["pred_state"],
               "x_init": first["x_init"]}
    clock = {"wall0": time.time(), "factor": float(realtime_factor), "lag_max": 0.0}
    alive, plan_ok, pending, sent_terrain = True, True, None, terrain
    try:
        for i in range(n_cycles):
            t_end = plan.duration
            if i + 1 < n_cycles and current["next_state"] is not None:
                meas = sim.measured()
                if terrain_change is not None:
                    terrain_change.maybe_apply(sim, cycle=i)
                new_terrain = None
                if sim.scene.terrain is not sent_terrain:  # changed: the planner sees it from this request
                    sent_terrain = sim.scene.terrain
                    new_terrain = terrain_rows(sent_terrain)
                st = predicted_start(meas, current["x_init"], current["next_state"], sim.scene.terrain, feedback,
                                     cfg.landing_margins)
                wall = time.time()
                pending = {"id": client.submit(st, new_terrain), "cycle": i + 1, "k": int(sim.k),
                           "deadline": wall + max(0.0, t_end - sim.t) / realtime_factor
                           if budget_s is None else wall + min(budget_s, max(0.0, t_end - sim.t) / realtime_factor)}
            else:
                pending = None
            alive = paced_run(sim, t_end, clock)
            if not alive or pending is None:
                break
            got = _collect(client, pending["id"])
            if got is not None and got["success"] and got["t_done"] <= pending["deadline"]:
                records.append(CycleRecord(i + 1, "plan", True, False, got["solve_time"],
                                           pending["deadline"] - got["t_done"], pending["k"]))
                rows.append(got["row"])
                current = {k: got[k] for k in ("next_state", "pred_row", "pred_state", "x_init")}
            elif current["pred_row"] is not None:
                records.append(CycleRecord(i + 1, "prediction", False, got is not None and not got["success"],
                                           got["solve_time"] if got else float("nan"),
                                           pending["deadline"] - got["t_done"] if got else float("nan"), pending["k"]))
                rows.append(current["pred_row"])
                # the prediction walked: cycle i+2 from the prediction's end (no further prediction)
                x_init = np.asarray(current["next_state"]["x"], float).tolist()
                current = {"next_state": current["pred_state"], "pred_row": None, "pred_state": None, "x_init": x_init}
            else:
                records.append(CycleRecord(i + 1, "none", False, got is not None and not got["success"],
                                           got["solve_time"] if got else float("nan"),
                                           pending["deadline"] - got["t_done"] if got else float("nan"), pending["k"]))
                plan_ok = False
                break
            plan = plan_from_rows(rows, sim.scene.terrain, **cfg.plan_settings)
            sim.set_plan(plan)
        if alive:
            paced_run(sim, plan.duration + cfg.settle_time, clock)
    except BaseException:
        sim.scene.disconnect()
        raise
    metrics, arrays, frames = sim.finish()
    n_rec = len(records)
    metrics.update(cycles_planned=n_cycles, cycles_in_time=int(sum(r.in_time for r in records)),
                   cycles_late=int(sum(not r.in_time and not r.failed for r in records)),
                   cycles_failed=int(sum(r.failed for r in records)),
                   cycles_on_prediction=int(sum(r.source == "prediction" for r in records)),
                   plan_success=bool(plan_ok and n_rec == n_cycles and records[0].in_time),
                   realtime_lag_max=float(clock["lag_max"]), realtime_factor_target=float(realtime_factor),
                   solve_time_median=float(np.nanmedian([r.solve_time for r in records])))
    metrics["success"] = bool(metrics["success"] and metrics["plan_success"])
    return metrics, arrays, frames, records


def _collect(client, request_id: int):
    """The payload of `request_id` if it has arrived (older, stale payloads are dropped)."""
    while True:
        got = client.poll()
        if got is None:
            return None
        if got.get("request_id") == request_id:
            return got


def _initial_state(terrain, client) -> dict:
    """The RHP's start (Planner.initial_state) from the client's planner settings."""
    y = float(client.initial_foot_y)
    pl, pr = terrain.initial_left, terrain.initial_right
    feet = {"L": np.array([0.0, y, pl.height_at(0.0, y)]), "R": np.array([0.0, -y, pr.height_at(0.0, -y)])}
    x = np.r_[np.asarray(client.initial_com, float), np.zeros(6)]
    x[2] += 0.5 * (feet["L"][2] + feet["R"][2])
    return {"x": x, "feet": feet, "foot_patch": {"L": 0, "R": 1}, "step": 0}


def realtime_client(release: str, method: str, rhp: tuple = ()):
    """A ProcessPlanner for validate's method name (online.method_args), with the release's
    initial state settings; `rhp`: released RHP settings replaced (cached_planner)."""
    from pipeline.sim import cached_planner

    args = method_args(method)
    p = cached_planner(release, tuple(rhp))
    mode, m, ps = p.resolve_method(args["mode"], args["method"], args["prediction_steps"])
    c = ProcessPlanner(release, {"mode": mode, "method": m, "prediction_steps": ps},
                       method if mode == "baseline" else mode, tuple(rhp))
    c.initial_foot_y, c.initial_com = p.rhp_cfg["initial_foot_y"], p.rhp_cfg["initial_com"]
    c.mode, c.prediction_steps = mode, ps
    return c


__all__ = ["simulate_realtime", "ProcessPlanner", "realtime_client", "plan_payload", "shifted_solution",
           "predicted_start", "CycleRecord"]
