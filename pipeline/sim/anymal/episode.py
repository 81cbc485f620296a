"""Simulate one ANYmal gait plan in PyBullet (DIRECT), torque-controlled by placo.

Scene: one static box whose top face is the slope plane n . p = 0 (flat: the ground), friction
`mu` (the gait model's 0.6) x the robot links' 1.0 (PyBullet multiplies them; load_robot sets
the links' 1.0). The robot starts in the plan's t = 0 state (posture by IK, velocities from the
plan), so the periodic gait is entered in motion; the episode runs `n_cycles` gait cycles.

Metrics (world frame, m / deg; `fell` stops the episode):
- fell: (a) the base origin less than `fall_base_height` above the slope (along n; nominal
  ~0.5 m), or (b) the base z axis tilted more than `fall_tilt_deg` from the slope normal, or
  (c) a link other than the four feet touching the ground.
- base (CoM) tracking: |c_sim - c_plan| RMS and max (the SRB position is the robot's CoM);
  base orientation error: angle of R_plan^T R_sim, RMS and max (deg).
- foot slip: largest tangential travel of a foot during one contact period (from 50 ms after
  touchdown to lift-off).
- torque: peak |tau| / URDF limit over the joints (the QP's torques, before the simulator's clip).
- contact force error: |sum of the simulator's ground contact forces - sum_l f_l of the plan| / (m g),
  averaged over `force_window` (0.1 s), RMS over the samples: the plan's forces are what the robot must push with to follow its motion
  (eq. 32a), so a dynamically inconsistent plan (forces x0.5) shows here even when positions track.
- success: not fell, CoM RMS <= `com_rms_max`, orientation RMS <= `orientation_rms_max_deg`,
  force error RMS <= `force_rms_max`.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from pipeline.checks import check_range
from pipeline.sim.anymal.controller import FEET, AnymalController, AnymalGains, initial_state, load_placo_anymal
from pipeline.sim.anymal.plan import GaitPlan
from pipeline.sim.episode import Camera, check_rates, render
from pipeline.sim.scene import Scene, anymal_urdf, connect, load_robot, quat_from_matrix
from pipeline.sim.state import build_joint_map, read_state, write_state


@dataclass
class AnymalThresholds:
    fall_base_height: float = 0.25  # m, base origin above the slope (nominal ~0.5)
    fall_tilt_deg: float = 45.0
    com_rms_max: float = 0.05  # m
    orientation_rms_max_deg: float = 10.0
    force_rms_max: float = 0.25  # x m g
    force_window: float = 0.1  # s, moving average of the force error

    def __post_init__(self):
        check_range("validate_gait.thresholds.fall_base_height", self.fall_base_height, lo=0.0, hi=1.0)
        check_range("validate_gait.thresholds.fall_tilt_deg", self.fall_tilt_deg, lo=1.0, hi=90.0)
        check_range("validate_gait.thresholds.com_rms_max", self.com_rms_max, lo=1e-4, hi=1.0)
        check_range("validate_gait.thresholds.orientation_rms_max_deg", self.orientation_rms_max_deg, lo=0.1, hi=90.0)
        check_range("validate_gait.thresholds.force_rms_max", self.force_rms_max, lo=1e-3, hi=10.0)
        check_range("validate_gait.thresholds.force_window", self.force_window, lo=0.0, hi=1.0)


@dataclass
class AnymalSimConfig:
    sim_rate_hz: float = 1000.0
    control_rate_hz: float = 1000.0
    mu: float = 0.6  # ground friction (the gait model's, robot.mu)
    log_rate_hz: float = 200.0
    thresholds: AnymalThresholds = field(default_factory=AnymalThresholds)
    gains: AnymalGains = field(default_factory=AnymalGains)

    def __post_init__(self):
        if isinstance(self.thresholds, dict):
            self.thresholds = AnymalThresholds(**self.thresholds)
        if isinstance(self.gains, dict):
            self.gains = AnymalGains(**self.gains)
        check_rates(self.sim_rate_hz, self.control_rate_hz, prefix="validate_gait.")
        check_range("validate_gait.mu", self.mu, lo=0.01, hi=2.0)
        check_range("validate_gait.log_rate_hz", self.log_rate_hz, lo=1.0, hi=self.sim_rate_hz)


def add_slope(cid: int, slope_rad: float, mu: float, length: float = 12.0, width: float = 4.0,
              thickness: float = 0.2) -> int:
    """A static box whose top face is the plane n . p = 0 through the origin (x from -4 m)."""
    import pybullet as pb

    c, s = np.cos(slope_rad), np.sin(slope_rad)
    R = np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])  # Ry(-gamma): x -> t, z -> n
    t, n = R[:, 0], R[:, 2]
    centre = (length / 2 - 4.0) * t - thickness / 2 * n
    half = [length / 2, width / 2, thickness / 2]
    col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=cid)
    vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=half, rgbaColor=[0.75, 0.72, 0.62, 1], physicsClientId=cid)
    bid = pb.createMultiBody(0, col, vis, centre.tolist(), quat_from_matrix(R), physicsClientId=cid)
    pb.changeDynamics(bid, -1, lateralFriction=mu, physicsClientId=cid)
    return bid


def _angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    c = (np.trace(Ra.T @ Rb) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def simulate_gait(plan: GaitPlan, cfg: AnymalSimConfig | None = None, camera: Camera | None = None):
    """Returns (metrics dict, log dict of arrays, list of RGB frames (empty without camera))."""
    import pybullet as pb

    cfg = cfg or AnymalSimConfig()
    th = cfg.thresholds
    dt = 1.0 / cfg.sim_rate_hz
    decim = int(round(cfg.sim_rate_hz / cfg.control_rate_hz))
    log_every = max(1, int(round(cfg.sim_rate_hz / cfg.log_rate_hz)))
    cid = connect(False, dt)
    try:
        ground = add_slope(cid, plan.slope_rad, cfg.mu)
        scene = Scene(client=cid, terrain=None, patch_ids=[ground])
        robot = load_placo_anymal()
        q0, qd0 = initial_state(robot, plan)
        rid = load_robot(scene, anymal_urdf())
        jm = build_joint_map(pb, cid, rid, robot)
        nq, nv = len(robot.state.q), len(robot.state.qd)
        write_state(pb, cid, rid, jm, q0, qd0)
        ctrl = AnymalController(robot, plan, q0, dt * decim, cfg.gains)
        limits = np.array([pb.getJointInfo(rid, int(j), physicsClientId=cid)[10] for j in jm.bullet])
        foot_links = {}
        for j in range(pb.getNumJoints(rid, physicsClientId=cid)):
            name = pb.getJointInfo(rid, j, physicsClientId=cid)[12].decode()
            leg = name.split("_")[0]
            if name in FEET or name == f"{leg}_ADAPTER":  # the adapter is the shank end holding the foot
                foot_links[j] = FEET.index(f"{leg}_FOOT")
        n = plan.normal
        log = {k: [] for k in ("t", "com", "com_ref", "ori_err_deg", "base_height", "tilt_deg", "feet", "force_err")}
        mg = plan.mass * 9.80665
        slip_max, torque_ratio, torque_joint = 0.0, 0.0, ""
        touch = [None] * 4
        fell, fall_t, reason = False, np.nan, ""
        frames, frame_t = [], []
        frame_every = None if camera is None else max(1, int(round(cfg.sim_rate_hz / camera.fps)))
        n_steps = int(round(plan.duration / dt))
        wall0, render_wall = time.perf_counter(), 0.0
        k = 0
        for k in range(n_steps):
            t = k * dt
            if k % decim == 0:
                q, qd = read_state(pb, cid, rid, jm, nq, nv)
                tau = np.asarray(ctrl.torques(t, q, qd))[jm.v_idx]
                r = np.abs(tau) / np.maximum(limits, 1e-9)
                i = int(np.argmax(r))
                if r[i] > torque_ratio:
                    torque_ratio, torque_joint = float(r[i]), jm.names[i]
                held = np.clip(tau, -limits, limits).tolist()
            # every simulator step: PyBullet applies a TORQUE_CONTROL command for one step only, so
            # below sim-rate control the torque is held by re-sending it (zero-order hold)
            pb.setJointMotorControlArray(rid, jm.bullet.tolist(), pb.TORQUE_CONTROL, forces=held, physicsClientId=cid)
            pb.stepSimulation(physicsClientId=cid)
            if k % log_every == 0 or k == n_steps - 1:
                # robot.* holds the state read at the last control step (<= 1 control period old)
                Tb = robot.get_T_world_frame("base")
                feet = np.array([robot.get_T_world_frame(f)[:3, 3] for f in FEET])
                cref, _, _ = plan.base_ref(t)
                Rref, _, _ = plan.orientation_ref(t)
                bh = float(n @ Tb[:3, 3])
                tilt = float(np.degrees(np.arccos(np.clip(Tb[:3, 2] @ n, -1.0, 1.0))))
                log["t"].append(t)
                log["com"].append(robot.com_world().copy())
                log["com_ref"].append(cref)
                log["ori_err_deg"].append(_angle_deg(Rref, Tb[:3, :3]))
                log["base_height"].append(bh)
                log["tilt_deg"].append(tilt)
                log["feet"].append(feet)
                pts = pb.getContactPoints(bodyA=rid, bodyB=ground, physicsClientId=cid)
                others = sorted({c[3] for c in pts if c[3] not in foot_links})
                # force on the robot: normal on B (ground -> robot) and the two friction directions
                F = sum((c[9] * np.asarray(c[7]) + c[10] * np.asarray(c[11]) + c[12] * np.asarray(c[13]) for c in pts),
                        np.zeros(3))
                log["force_err"].append((F - plan.force_sum(t)) / mg)
                body = bool(others)
                contact = plan.in_contact(t)
                for leg in range(4):
                    if contact[leg]:
                        if touch[leg] is None:
                            touch[leg] = (t, None)
                        t_td, p_ref = touch[leg]
                        if t - t_td >= 0.05:
                            if p_ref is None:
                                touch[leg] = (t_td, feet[leg].copy())
                            else:
                                d = feet[leg] - p_ref
                                slip_max = max(slip_max, float(np.linalg.norm(d - (d @ n) * n)))
                    else:
                        touch[leg] = None
                if bh < th.fall_base_height:
                    reason = f"base {bh:.2f} m above the ground (< {th.fall_base_height})"
                elif tilt > th.fall_tilt_deg:
                    reason = f"base tilt {tilt:.0f} deg from the ground normal (> {th.fall_tilt_deg})"
                elif body:
                    names = [pb.getJointInfo(rid, j, physicsClientId=cid)[12].decode() if j >= 0 else "base"
                             for j in others]
                    reason = f"a link other than the feet touched the ground ({', '.join(names)})"
                if reason:
                    fell, fall_t = True, t
                    break
            if frame_every is not None and k % frame_every == 0:
                r0 = time.perf_counter()
                frames.append(render(pb, cid, robot.com_world(), camera))
                frame_t.append(t)
                render_wall += time.perf_counter() - r0
        wall = time.perf_counter() - wall0 - render_wall  # simulation and control only: rendering apart
        err = np.linalg.norm(np.asarray(log["com"]) - np.asarray(log["com_ref"]), axis=1)
        ori = np.asarray(log["ori_err_deg"])
        com_rms = float(np.sqrt(np.mean(err ** 2)))
        ori_rms = float(np.sqrt(np.mean(ori ** 2)))
        # averaged over `force_window` s first: impacts and the soft contact make single samples noisy
        ferr = np.asarray(log["force_err"]).reshape(-1, 3)
        w = max(1, int(round(th.force_window * cfg.log_rate_hz)))
        if len(ferr) >= w:
            kern = np.ones(w) / w
            ferr = np.column_stack([np.convolve(ferr[:, i], kern, mode="valid") for i in range(3)])
        force_rms = float(np.sqrt(np.mean(np.sum(ferr ** 2, axis=1))))
        sim_t = (k + 1) * dt
        metrics = {
            "success": bool(not fell and com_rms <= th.com_rms_max and ori_rms <= th.orientation_rms_max_deg
                            and force_rms <= th.force_rms_max),
            "force_rms": force_rms,
            "fell": fell, "fall_time": float(fall_t), "fall_reason": reason,
            "sim_time": float(sim_t), "plan_duration": float(plan.duration), "n_cycles": int(plan.n_cycles),
            "com_rms": com_rms, "com_max": float(err.max()),
            "com_rms_x": float(np.sqrt(np.mean((np.asarray(log["com"]) - np.asarray(log["com_ref"]))[:, 0] ** 2))),
            "com_rms_z": float(np.sqrt(np.mean((np.asarray(log["com"]) - np.asarray(log["com_ref"]))[:, 2] ** 2))),
            "orientation_rms_deg": ori_rms, "orientation_max_deg": float(ori.max()),
            "slip_max": slip_max, "torque_ratio_max": torque_ratio, "torque_ratio_joint": torque_joint,
            "qp_failures": int(ctrl.failures), "wall_time": float(wall),
            "real_time_factor": float(sim_t / wall) if wall > 0 else float("nan"),
            "control_rate_hz": float(cfg.control_rate_hz), "force_scale": float(plan.force_scale),
        }
        arrays = {k_: np.asarray(v) for k_, v in log.items()}
        arrays["frame_t"] = np.asarray(frame_t, float)
        return metrics, arrays, frames
    finally:
        pb.disconnect(cid)
