"""Simulate one planned episode: Talos in PyBullet, torque-controlled by placo.

`simulate_episode(plan, terrain, cfg)` builds the scene, puts Talos in the plan's initial posture
(IK, at rest), runs the controller at `control_rate_hz` with PyBullet stepping at `sim_rate_hz`
through the plan and `settle_time` after it, stops at a fall, and returns (metrics, log, frames).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from pipeline.checks import ConfigError, check_range
from pipeline.sim.metrics import Thresholds, body_contact_detail, episode_metrics, fall_reason, friction_ratio
from pipeline.sim.plan import Plan
from pipeline.sim.scene import build_scene, load_robot, talos_urdf
from pipeline.sim.state import build_joint_map, read_state, write_state
from pipeline.sim.talos_controller import (SOLES, ControllerGains, TalosController, check_gains, initial_posture,
                                           load_placo_talos)
from pipeline.terrain.geometry import Terrain


JOINT_LIMIT_TOL = 0.01  # rad: a joint this close to its URDF limit is "at its limit" (PyBullet stops it there)


def make_controller(robot, plan: Plan, q0: np.ndarray, dt: float, gains: ControllerGains | None = None):
    """The controller `gains.controller` names: placo's (TalosController) or ours (MomentumQPController)."""
    g = gains or ControllerGains()
    check_gains(g)
    if g.controller == "momentum_qp":
        from pipeline.sim.momentum_qp import MomentumQPController

        return MomentumQPController(robot, plan, q0, dt, g)
    if g.controller == "ddp":  # ours: receding-horizon whole-body DDP (pipeline/sim/ddp_controller.py)
        from pipeline.sim.ddp_controller import DDPController

        return DDPController(robot, plan, q0, dt, g)
    return TalosController(robot, plan, q0, dt, g)



def check_rates(sim_rate_hz: float, control_rate_hz: float, prefix: str = "") -> None:
    """Simulator and controller rates in range, the simulator's an integer multiple of the
    controller's (torques are held for sim/control steps)."""
    check_range(f"{prefix}sim_rate_hz", sim_rate_hz, lo=100.0, hi=10000.0)
    check_range(f"{prefix}control_rate_hz", control_rate_hz, lo=50.0, hi=sim_rate_hz)
    ratio = sim_rate_hz / control_rate_hz
    if abs(ratio - round(ratio)) > 1e-9:
        raise ConfigError(f"{prefix}sim_rate_hz ({sim_rate_hz}) must be a multiple of "
                          f"{prefix}control_rate_hz ({control_rate_hz})")


@dataclass
class SimConfig:
    sim_rate_hz: float = 1000.0  # PyBullet step
    control_rate_hz: float = 1000.0  # placo QP; torques held between solves
    settle_time: float = 1.0  # s simulated after the plan's last knot (standing still)
    swing_height: float = 0.08  # m, swing-foot bump (thesis: swing generated after planning)
    swing_outward: float = 0.0  # m, ours: the swing sole's bow away from the other foot's column at mid-swing (plan.Swing); 0: off
    landing_margin: float = 0.01  # m, the sole box fitted this far inside the landing patch's front/back edges (plan.fit_footstep); < 0: off
    landing_margin_lateral: float = 0.03  # m, the same for its side edges (the seam between left and right patches; plan.fit_footstep says why 3 cm)
    log_rate_hz: float = 100.0
    gui: bool = False
    thresholds: Thresholds = field(default_factory=Thresholds)
    gains: ControllerGains = field(default_factory=ControllerGains)

    def __post_init__(self):
        if isinstance(self.thresholds, dict):
            self.thresholds = Thresholds(**self.thresholds)
        if isinstance(self.gains, dict):
            self.gains = ControllerGains(**self.gains)
        check_gains(self.gains)  # an unknown controller fails here, not once the scene is built
        check_rates(self.sim_rate_hz, self.control_rate_hz)
        check_range("settle_time", self.settle_time, lo=0.0)
        check_range("landing_margin", self.landing_margin, lo=-1.0, hi=0.1)
        check_range("landing_margin_lateral", self.landing_margin_lateral, lo=-1.0, hi=0.2)
        check_range("swing_outward", self.swing_outward, lo=0.0, hi=0.1)
        check_range("log_rate_hz", self.log_rate_hz, lo=1.0, hi=self.sim_rate_hz)  # was unreachable code

    @property
    def landing_margins(self) -> tuple[float, float]:
        return (self.landing_margin, self.landing_margin_lateral)

    @property
    def plan_settings(self) -> dict:
        """The swing and landing settings plan.plan_from_rows takes from this config."""
        return {"swing_height": self.swing_height, "landing_margin": self.landing_margins,
                "swing_outward": self.swing_outward}


@dataclass
class Camera:
    width: int = 320
    height: int = 240
    fps: float = 10.0
    distance: float = 2.6
    yaw: float = 50.0
    pitch: float = -20.0


def snapshot_indices(n: int, k: int = 4, period: float | None = None) -> list[int]:
    """k frame indices spread over n frames. With `period` (frames per gait cycle) each pick is
    moved (by less than a period) to phase j/k of the cycle, so that a periodic gait does not show
    one pose k times (evenly spaced picks of a 3-cycle, 9-frames-a-cycle episode were 0/9/18/27)."""
    if n <= 0:
        return []
    base = np.linspace(0, n - 1, k).round().astype(int)
    if period is None or not np.isfinite(period) or period < k:
        return sorted(set(int(i) for i in base))
    out = []
    for j, b in enumerate(base):
        cand = np.arange(max(0, int(b - period)), min(n, int(b + period) + 1))
        d = np.abs(((cand / period - j / k) + 0.5) % 1.0 - 0.5)  # circular phase distance to j/k
        score = d + 1e-6 * np.abs(cand - b)  # ties: the index nearest the even spacing
        out.append(int(cand[int(np.argmin(score))]))
    return out


def label(img: np.ndarray, text: str, size: int = 12) -> np.ndarray:
    """The image with a white strip above it holding `text` (black; one line per newline)."""
    from PIL import Image, ImageDraw, ImageFont

    h = (size + 4) * (text.count("\n") + 1) + 2
    im = Image.new("RGB", (img.shape[1], img.shape[0] + h), (255, 255, 255))
    im.paste(Image.fromarray(np.ascontiguousarray(img)), (0, h))
    try:
        font = ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1: a fixed bitmap font
        font = ImageFont.load_default()
    ImageDraw.Draw(im).text((4, 2), text, fill=(0, 0, 0), font=font, spacing=4)
    return np.asarray(im)


def write_pictures(frames: list, out_dir, png: str | None, gif: str | None, fps: float, title: str = "",
                   frame_labels: list[str] | None = None, period_frames: float | None = None) -> list[str]:
    """An episode's frames as 4 snapshots side by side (`png`, picked by snapshot_indices at
    distinct gait phases, each labelled, the strip titled) and / or the whole episode (`gif`, each
    frame labelled) in `out_dir`; returns the names written."""
    import imageio.v2 as imageio
    from pathlib import Path

    out, names = Path(out_dir), []
    labels = frame_labels if frame_labels is not None and len(frame_labels) == len(frames) else [""] * len(frames)
    if png and frames:
        picks = [label(frames[i], labels[i]) for i in snapshot_indices(len(frames), 4, period_frames)]
        strip = np.concatenate(picks, axis=1)
        imageio.imwrite(out / png, label(strip, title, size=14) if title else strip)
        names.append(png)
    if gif and frames:
        imageio.mimsave(out / gif, [label(f, f"{title}\n{l}" if title else l) for f, l in zip(frames, labels)],
                        duration=1000.0 / fps, loop=0)
        names.append(gif)
    return names


def render(pb, cid: int, target, cam: Camera) -> np.ndarray:
    view = pb.computeViewMatrixFromYawPitchRoll(list(target), cam.distance, cam.yaw, cam.pitch, 0, 2,
                                                physicsClientId=cid)
    proj = pb.computeProjectionMatrixFOV(50, cam.width / cam.height, 0.05, 20.0, physicsClientId=cid)
    img = pb.getCameraImage(cam.width, cam.height, view, proj, renderer=pb.ER_TINY_RENDERER,
                            physicsClientId=cid)
    return np.asarray(img[2], np.uint8).reshape(cam.height, cam.width, 4)[:, :, :3]


def _tilt_deg(R: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(R[2, 2], -1.0, 1.0))))


class EpisodeSim:
    """One episode in PyBullet, advanced in pieces: `run(t_end)` simulates up to t_end (or a
    fall), `set_plan(plan)` swaps in an extended plan (closed-loop replanning, pipeline.sim.online)
    and `measured()` reads the state the planner starts its next cycle from; `finish()` returns
    (metrics, log arrays, frames) and closes the scene. simulate_episode runs a plan in one piece.

    The initial posture is the first plan's (IK, at rest); a plan given to set_plan must keep the
    earlier knots (only its later cycles are new)."""

    def __init__(self, plan: Plan, terrain: Terrain, cfg: SimConfig, camera: Camera | None = None):
        import pybullet as pb

        self.pb, self.plan, self.cfg, self.camera = pb, plan, cfg, camera
        self.th = cfg.thresholds
        self.dt = 1.0 / cfg.sim_rate_hz
        self.decim = int(round(cfg.sim_rate_hz / cfg.control_rate_hz))
        self.log_every = max(1, int(round(cfg.sim_rate_hz / cfg.log_rate_hz)))
        self.scene = build_scene(terrain, gui=cfg.gui, dt=self.dt, mu=self.th.mu)
        cid = self.cid = self.scene.client
        try:
            robot = self.robot = load_placo_talos(cfg.gains)
            q0 = initial_posture(robot, plan)
            rid = self.rid = load_robot(self.scene, talos_urdf())
            self.jm = build_joint_map(pb, cid, rid, robot)
            self.nq, self.nv = len(robot.state.q), len(robot.state.qd)
            q0 = q0.copy()
            q0[2] += 0.004  # the box soles are 3 mm below the sole frame: start just above the patches
            write_state(pb, cid, rid, self.jm, q0)
            self.ctrl = make_controller(robot, plan, q0, self.dt * self.decim, cfg.gains)
            self.limits = np.array([pb.getJointInfo(rid, int(j), physicsClientId=cid)[10] for j in self.jm.bullet])
            self._inv_limits, self._neg_limits = 1.0 / np.maximum(self.limits, 1e-9), -self.limits
            self.foot_links, self.link_names = {}, {-1: "base_link"}
            for j in range(pb.getNumJoints(rid, physicsClientId=cid)):
                name = pb.getJointInfo(rid, j, physicsClientId=cid)[12].decode()
                self.link_names[j] = name
                if name in ("leg_left_6_link", "leg_right_6_link", *SOLES.values()):
                    self.foot_links[j] = "L" if "left" in name else "R"
        except BaseException:
            self.scene.disconnect()
            raise
        self.patch_set = set(self.scene.patch_ids)
        # leg joints at their URDF limits (metrics.limit_summary): names, q indices, limits
        self.leg_joints = [n for n in robot.joint_names() if n.startswith("leg_")]
        idx = [robot.get_joint_offset(n) for n in self.leg_joints]
        self._leg_q = np.array(idx)
        self._leg_lo = np.asarray(robot.model.lowerPositionLimit)[idx] + JOINT_LIMIT_TOL
        self._leg_hi = np.asarray(robot.model.upperPositionLimit)[idx] - JOINT_LIMIT_TOL
        self._leg_bits = 1 << np.arange(len(idx))
        self.log = {k: [] for k in ("t", "com", "com_ref", "L", "L_ref", "base_height", "tilt", "sole_L", "sole_R",
                                    "at_limit")}
        self.landing_error, self.ratios = [], []
        self.slip_max, self.torque_ratio, self.torque_joint = 0.0, 0.0, ""
        self.contact_start = {"L": None, "R": None}
        self.next_landing = 0
        self.fell, self.fall_t, self.reason = False, np.nan, ""
        self.first_body, self.first_body_t = "", np.nan  # first non-foot link on the terrain (metrics docstring)
        self.last_body_t = np.nan  # the latest sample with one (metrics.fall_cause)
        self.frames, self.frame_info = [], []  # frame_info: (t, planned touchdowns passed) per frame
        self.frame_every = None if camera is None else max(1, int(round(cfg.sim_rate_hz / camera.fps)))
        self.k = 0  # simulator steps done
        self.held = np.zeros(len(self.jm.names)).tolist()
        self.wall, self.render_wall = 0.0, 0.0
        self._swings = sorted(plan.swings, key=lambda w: w.t1)

    @property
    def t(self) -> float:
        return self.k * self.dt

    def set_plan(self, plan: Plan) -> None:
        self.plan = plan
        self.ctrl.set_plan(plan)
        self._swings = sorted(plan.swings, key=lambda w: w.t1)

    def measured(self) -> dict:
        """The state at the last control step (world): CoM position, velocity (J_com qd), centroidal
        angular momentum (about the CoM, pinocchio's centroidal map) and sole positions."""
        r = self.robot
        h = np.asarray(r.centroidal_map()) @ r.state.qd
        return {"t": self.t, "com": np.asarray(r.com_world(), float).copy(),
                "com_vel": np.asarray(r.com_jacobian() @ r.state.qd, float).ravel(),
                "L": h[3:6].copy(), "soles": {s: r.get_T_world_frame(n)[:3, 3].copy() for s, n in SOLES.items()}}

    def run(self, t_end: float) -> bool:
        """Simulate until t_end (or a fall); returns False once the robot has fallen."""
        pb, cid, rid, jm, robot = self.pb, self.cid, self.rid, self.jm, self.robot
        wall0, render0 = time.perf_counter(), self.render_wall
        n_end = int(np.ceil(t_end / self.dt))
        while self.k < n_end and not self.fell:
            k, t = self.k, self.k * self.dt
            if k % self.decim == 0:
                q, qd = read_state(pb, cid, rid, jm, self.nq, self.nv)
                full = self.ctrl.torques(t, q, qd)
                tau = np.asarray(full)[jm.v_idx]
                r = np.abs(tau) * self._inv_limits
                i = int(r.argmax())
                if r[i] > self.torque_ratio:
                    self.torque_ratio, self.torque_joint = float(r[i]), jm.names[i]
                self.held = np.minimum(np.maximum(tau, self._neg_limits), self.limits).tolist()
            # every simulator step: PyBullet applies a TORQUE_CONTROL command for one step only, so
            # below 1 kHz control the torque is held by re-sending it (zero-order hold)
            pb.setJointMotorControlArray(rid, jm.bullet_list, pb.TORQUE_CONTROL, forces=self.held, physicsClientId=cid)
            pb.stepSimulation(physicsClientId=cid)
            self.k += 1
            if k % self.log_every == 0 or self.k == n_end:
                self._log_step(t)
            if self.frame_every is not None and not self.fell and k % self.frame_every == 0:
                r0 = time.perf_counter()
                self.frames.append(render(pb, cid, robot.com_world(), self.camera))
                self.frame_info.append((t, self.next_landing))
                self.render_wall += time.perf_counter() - r0
        # simulation and control only: rendering apart
        self.wall += time.perf_counter() - wall0 - (self.render_wall - render0)
        return not self.fell

    def _log_step(self, t: float) -> None:
        pb, cid, rid, robot, plan, th, log = self.pb, self.cid, self.rid, self.robot, self.plan, self.th, self.log
        # robot.* holds the state read at the last control step (<= 1 control period old)
        soles = {s: robot.get_T_world_frame(n)[:3, 3].copy() for s, n in SOLES.items()}
        Rt = robot.get_T_world_frame("torso_2_link")[:3, :3]
        base = robot.get_T_world_frame("base_link")[:3, 3]
        bh = float(base[2] - min(soles["L"][2], soles["R"][2]))
        tilt = _tilt_deg(Rt)
        cref, _, _ = plan.com_ref(t)
        h = np.asarray(robot.centroidal_map()) @ robot.state.qd
        log["t"].append(t)
        log["com"].append(robot.com_world().copy())
        log["com_ref"].append(cref)
        log["L"].append(h[3:6])
        log["L_ref"].append(plan.L_ref(t))
        log["base_height"].append(bh)
        log["tilt"].append(tilt)
        log["sole_L"].append(soles["L"])
        log["sole_R"].append(soles["R"])
        ql = robot.state.q[self._leg_q]
        log["at_limit"].append(int(self._leg_bits[(ql < self._leg_lo) | (ql > self._leg_hi)].sum()))
        body = False
        per_foot = {"L": [], "R": []}
        contact = plan.in_contact(t)
        for c in pb.getContactPoints(bodyA=rid, physicsClientId=cid):
            if c[2] not in self.patch_set:
                continue
            side = self.foot_links.get(c[3])
            if side is None:
                body = body_contact_detail(self.link_names.get(c[3], str(c[3])), self.scene.patch_ids.index(c[2]),
                                           c[5], contact)
            else:
                per_foot[side].append(c)
        for j, side in enumerate(("L", "R")):
            if per_foot[side]:
                fn, ratio = friction_ratio(per_foot[side])
                if fn > 20.0:  # ignore grazing contacts
                    self.ratios.append(ratio)
            if contact[j]:
                if self.contact_start[side] is None:
                    self.contact_start[side] = (t, None)
                t_td, p_ref = self.contact_start[side]
                if t - t_td >= 0.05:
                    if p_ref is None:
                        self.contact_start[side] = (t_td, soles[side].copy())
                    else:
                        self.slip_max = max(self.slip_max, float(np.linalg.norm((soles[side] - p_ref)[:2])))
            else:
                self.contact_start[side] = None
        while self.next_landing < len(self._swings) and t >= self._swings[self.next_landing].t1:
            w = self._swings[self.next_landing]
            self.landing_error.append(float(np.linalg.norm(soles[w.side] - w.p1)))
            self.next_landing += 1
        if body:
            self.last_body_t = t
            if not self.first_body:
                self.first_body, self.first_body_t = body, t
        reason = fall_reason(bh, tilt, th)
        if reason and self.first_body:
            reason += f" (after {self.first_body} at t {self.first_body_t:.2f} s)"
        if reason:
            self.fell, self.fall_t, self.reason = True, t, reason

    def finish(self):
        """(metrics dict, log dict of arrays, frames); closes the scene."""
        try:
            log = dict(self.log)
            log.update(fell=self.fell, fall_time=self.fall_t, fall_reason=self.reason, body_contact=self.first_body,
                       body_contact_time=self.first_body_t, last_body_contact_time=self.last_body_t,
                       landing_error=self.landing_error,
                       friction_ratio=self.ratios, slip_max=self.slip_max, torque_ratio_max=self.torque_ratio,
                       torque_ratio_joint=self.torque_joint, qp_failures=self.ctrl.failures,
                       leg_joints=self.leg_joints)
            metrics = episode_metrics(log, self.plan, self.th)
            metrics["wall_time"] = self.wall
            metrics["real_time_factor"] = float(self.k * self.dt / self.wall) if self.wall > 0 else np.nan
            metrics["control_rate_hz"] = self.cfg.control_rate_hz
            arrays = {k: np.asarray(v) for k, v in log.items() if isinstance(v, list) and k != "leg_joints"}
            arrays["frame_t"] = np.array([f[0] for f in self.frame_info], float)
            arrays["frame_step"] = np.array([f[1] for f in self.frame_info], int)
            return metrics, arrays, self.frames
        finally:
            self.scene.disconnect()


def simulate_episode(plan: Plan, terrain: Terrain, cfg: SimConfig, camera: Camera | None = None):
    """Returns (metrics dict, log dict of arrays, list of RGB frames (empty without camera))."""
    sim = EpisodeSim(plan, terrain, cfg, camera)
    try:
        sim.run(plan.duration + cfg.settle_time)
    except BaseException:
        sim.scene.disconnect()
        raise
    return sim.finish()


def snapshot(plan: Plan, terrain: Terrain, cfg: SimConfig, camera: Camera | None = None) -> np.ndarray:
    """One RGB image of the scene with Talos in the plan's initial posture (DIRECT mode works)."""
    import pybullet as pb

    camera = camera or Camera(width=480, height=320)
    scene = build_scene(terrain, gui=False, dt=1.0 / cfg.sim_rate_hz)
    try:
        robot = load_placo_talos()
        q0 = initial_posture(robot, plan)
        rid = load_robot(scene, talos_urdf())
        write_state(pb, scene.client, rid, build_joint_map(pb, scene.client, rid, robot), q0)
        return render(pb, scene.client, robot.com_world(), camera)
    finally:
        scene.disconnect()


def frame_labels(arrays: dict, n_steps: int) -> list[str]:
    """'t 2.3 s, step 3/8' per rendered frame of an episode (finish()'s frame_t / frame_step)."""
    return [f"t {t:.1f} s, step {int(k)}/{n_steps}" for t, k in zip(arrays.get("frame_t", []), arrays.get("frame_step", []))]


def stride_frames(plan: Plan, fps: float) -> float | None:
    """Frames per gait cycle (two steps) of a Talos plan: the snapshots' period."""
    return 2.0 * plan.duration / len(plan.swings) * fps if plan.swings else None


__all__ = ["SimConfig", "Camera", "EpisodeSim", "simulate_episode", "snapshot", "write_pictures", "snapshot_indices"]
