"""Talos whole-body torque controller on placo's DynamicsSolver.

Every control step placo solves one QP (inverse dynamics with contact forces as variables) for
joint torques, given the simulator's state:
- CoM task: the plan's CoM position and velocity, with the plan's CoM acceleration as
  feed-forward (`ddtarget_world`). placo's planar contacts take no desired wrench, so the plan's
  contact forces enter only through their sum: c_ddot_ff = sum f / m - g (eq. 8).
- Feet: one frame task per sole (`left_sole_link`, `right_sole_link`), hard while the plan's phase
  schedule has the foot in contact, soft on the swing spline (position and angular-velocity
  feed-forward) otherwise. Contact model `corners` (default): four unilateral point contacts at the
  corners of the 0.21 x 0.13 m box sole of `talos_reduced_box.urdf` (inset `corner_inset`), each
  with a friction pyramid |f_x|, |f_y| <= `mu` f_n (0.3, the planner's, docs/thesis-reference.md) in the landing
  patch's frame; together they bound the CoP, the tangential force and the yaw moment, like the
  planner's 4 contact points per foot.
  `planar` (placo's Contact6D) bounds the CoP and friction but not the yaw moment: with it the
  stance sole twisted under yaw moments of 30-190 N m (measured, moderate terrains) and slid.
- Trunk (`torso_2_link`) and pelvis (`base_link`) orientation tasks: level, facing +x.
- Posture task on every joint towards the initial (IK) posture, low weight.
- URDF torque limits (`enable_torque_limits`), joint limits.
- Angular momentum: placo's dynamics solver has no momentum task (and no user-defined task from
  Python: `placo.DynamicsTask` cannot be instantiated), so the QP does not track it; its error
  against the plan's L is measured (metrics) and reported. The online closed loop
  (pipeline/sim/online.py) hands the measured L to the planner's next cycle instead. Our own QP
  with a centroidal momentum task is `gains.controller: momentum_qp` (pipeline/sim/momentum_qp.py):
  it tracks L 2.5-3x better, the large-slope falls stay the same, and it walks fewer moderate plans.

What was tried against the falls (gains, contact models, planner variants) and what it measured:
docs/history.md ("controller and planner-side variants, 1 kHz").
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.sim.plan import Plan
from pipeline.sim.scene import SOLE_CORNER_LINKS, talos_placo_urdf, talos_urdf

SOLES = {"L": "left_sole_link", "R": "right_sole_link"}
# arms held off their joint limits (shoulder roll arm_*_2 and elbow arm_*_4 have a limit at 0, the
# URDF's zero posture): PyBullet stops a joint at its limit, the QP does not know it, and the
# posture task's torques then go into the limit instead of the arm (measured, demo plans: arm
# joints saturating their torque at the trunk-tilt falls)
ARM_POSTURE = {"arm_left_2_joint": 0.25, "arm_right_2_joint": -0.25, "arm_left_4_joint": -0.5,
               "arm_right_4_joint": -0.5}


@dataclass
class ControllerGains:
    com_kp: float = 200.0
    com_weight: float = 1000.0
    foot_kp: float = 300.0
    foot_weight: float = 100.0
    trunk_kp: float = 100.0
    trunk_weight: float = 1.0
    posture_kp: float = 50.0
    posture_weight: float = 1e-2
    upper_body_weight: float = 1.0
    swing_weight: float = 100.0
    torque_cost: float = 1e-6
    weight_moments: float = 1e-3
    weight_tangentials: float = 0.0
    sole_length: float = 0.21  # the box sole; smaller values keep the QP's CoP off the edges
    sole_width: float = 0.13
    # placo bounds |f_x|, |f_y| <= mu f_z separately (a pyramid), like the planner (docs/thesis-reference.md:
    # linearised pyramid, mu 0.3): with the same pyramid the plan's forces are feasible for the QP.
    # The inscribed 0.3 / sqrt(2) = 0.212 (resultant inside mu 0.3 in every direction) rejects plan
    # forces along a patch axis: measured, demo plans, CoM lagging 20-30 cm behind the plan in
    # single support on slopes (baseline large-00007, -00015) and falls by trunk tilt
    mu: float = 0.3
    joint_limits: bool = False  # placo's acceleration-level joint limits made the QP infeasible near straight knees
    # "planar": one placo Contact6D per sole (CoP bounded, yaw moment NOT bounded);
    # "corners": four unilateral point contacts at the sole's corners, each with its friction
    # pyramid in the patch frame: CoP, yaw moment and tangential force bounded together
    contact_model: str = "corners"
    corner_inset: float = 0.01  # m, corners moved inwards so the QP's CoP keeps a margin from the edges
    swing_feedforward: bool = True  # swing sole: target velocity and angular velocity of the spline
    # "placo": placo's DynamicsSolver (this module, the default); "momentum_qp" (ours): our own
    # inverse-dynamics QP on pinocchio with a centroidal momentum task (pipeline/sim/momentum_qp.py)
    controller: str = "placo"
    # momentum_qp only
    momentum_kp: float = 10.0  # 1/s, L_dot* = L_dot_plan + momentum_kp (L_plan - L)
    momentum_weight: float = 1.0
    contact_kd: float = 50.0  # 1/s, a stance sole's acceleration damps its velocity
    min_normal_force: float = 0.0  # N per sole corner
    plan_force_weight: float = 1e-3  # a foot's summed corner forces towards the plan's force on it
    qdd_reg: float = 1e-6
    joint_limit_horizon: float = 0.1  # s, joints but a stance leg's kept inside their limits (<= 0: off)
    force_reg: float = 1e-6


def _T(p, R=np.eye(3)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def load_placo_talos(gains: ControllerGains | None = None):
    """placo's model of Talos; with the corner contact model, the URDF with sole-corner frames."""
    import placo

    g = gains or ControllerGains()
    if g.contact_model == "corners":
        urdf = talos_placo_urdf(g.sole_length - 2 * g.corner_inset, g.sole_width - 2 * g.corner_inset)
    else:
        urdf = talos_urdf()
    return placo.RobotWrapper(urdf, placo.Flags.ignore_collisions)


def initial_posture(robot, plan: Plan, iterations: int = 150) -> np.ndarray:
    """q (pinocchio order) with both soles on their initial patches and the CoM at the plan's
    first knot, trunk level: placo's kinematics solver from a bent-knee guess."""
    import placo

    robot.reset()
    for side in ("left", "right"):
        robot.set_joint(f"leg_{side}_3_joint", -0.4)
        robot.set_joint(f"leg_{side}_4_joint", 0.8)
        robot.set_joint(f"leg_{side}_5_joint", -0.4)
    for n, v in ARM_POSTURE.items():
        robot.set_joint(n, v)
    robot.update_kinematics()
    ks = placo.KinematicsSolver(robot)
    ks.enable_joint_limits(True)
    for side, name in SOLES.items():
        p, R = plan.initial_feet[side]
        ks.add_frame_task(name, _T(p, R)).configure(name, "soft", 10.0, 10.0)
    ks.add_com_task(plan.com[0]).configure("com", "soft", 10.0)
    ks.add_orientation_task("torso_2_link", np.eye(3)).configure("trunk", "soft", 1.0)
    ks.add_orientation_task("base_link", np.eye(3)).configure("pelvis", "soft", 1.0)
    post = ks.add_joints_task()
    post.set_joints({n: ARM_POSTURE.get(n, 0.0) for n in robot.joint_names() if not n.startswith("leg")})
    post.configure("posture", "soft", 1e-2)
    for _ in range(iterations):
        ks.solve(True)
        robot.update_kinematics()
    return robot.state.q.copy()


def check_gains(g: ControllerGains) -> None:
    from pipeline.checks import ConfigError

    if g.contact_model not in ("planar", "corners"):
        raise ConfigError(f"validate.gains.contact_model: got {g.contact_model!r}; allowed: 'planar', 'corners'")
    if g.controller not in ("placo", "momentum_qp", "ddp"):
        raise ConfigError(f"validate.gains.controller: got {g.controller!r}; allowed: 'placo', 'momentum_qp', 'ddp'")
    if g.controller == "momentum_qp" and g.contact_model != "corners":
        raise ConfigError("validate.gains.contact_model: 'momentum_qp' needs 'corners' (its forces are the sole corners')")


class TalosController:
    def __init__(self, robot, plan: Plan, q0: np.ndarray, dt: float, gains: ControllerGains | None = None):
        import placo

        self.robot, self.plan, self.g = robot, plan, gains or ControllerGains()
        g = self.g
        check_gains(g)
        s = placo.DynamicsSolver(robot)
        s.dt = dt
        s.torque_cost = g.torque_cost
        self.solver = s
        self.com_task = s.add_com_task(plan.com[0])
        self.com_task.configure("com", "soft", g.com_weight)
        self.com_task.kp = g.com_kp
        self.com_task.kd = 2 * np.sqrt(g.com_kp)
        self.trunk = s.add_orientation_task("torso_2_link", np.eye(3))
        self.trunk.configure("trunk", "soft", g.trunk_weight)
        self.pelvis = s.add_orientation_task("base_link", np.eye(3))
        self.pelvis.configure("pelvis", "soft", g.trunk_weight)
        for t in (self.trunk, self.pelvis):
            t.kp, t.kd = g.trunk_kp, 2 * np.sqrt(g.trunk_kp)
        self.feet, self.contacts, self.stance = {}, {}, {}
        for side, name in SOLES.items():
            p, R = plan.initial_feet[side]
            ft = s.add_frame_task(name, _T(p, R))
            # hard: with its contact active the QP must keep the sole still (else the model lets a
            # loaded sole accelerate and the simulated foot slides); in swing it follows the spline
            ft.configure(name, "hard", 1.0, 1.0)
            ft.position().kp = ft.orientation().kp = g.foot_kp
            ft.position().kd = ft.orientation().kd = 2 * np.sqrt(g.foot_kp)
            if g.contact_model == "planar":
                c = s.add_planar_contact(ft)
                c.length, c.width, c.mu = g.sole_length, g.sole_width, g.mu
                c.weight_moments = g.weight_moments
                c.weight_tangentials = g.weight_tangentials
                cs = [c]
            else:
                cs = []
                for k in range(4):
                    frame = f"{SOLE_CORNER_LINKS[side][1]}_{k}"
                    pt = s.add_position_task(frame, robot.get_T_world_frame(frame)[:3, 3])
                    # the sole's frame task fixes the corner; this task only supplies the contact's
                    # Jacobian (placo's point contact needs a position task), so its weight is ~0
                    pt.configure(frame, "soft", 1e-9)
                    c = s.add_unilateral_point_contact(pt)
                    c.mu = g.mu
                    c.R_world_surface = R
                    c.weight_tangentials = g.weight_tangentials
                    cs.append((pt, c))
            self.feet[side], self.contacts[side] = ft, cs
            self.stance[side] = (p.copy(), R.copy())
        # two posture tasks: the upper body (arms, torso, head, grippers) held firmly so the QP does
        # not move the CoM by swinging the arms (it would create angular momentum the plan lacks);
        # the legs only regularised
        self.postures = []
        for which, weight in (("legs", g.posture_weight), ("upper", g.upper_body_weight)):
            names = [n for n in robot.joint_names() if n.startswith("leg") == (which == "legs")]
            task = s.add_joints_task()
            task.set_joints({n: float(q0[robot.get_joint_offset(n)]) for n in names})
            task.configure(f"posture_{which}", "soft", weight)
            task.kp, task.kd = g.posture_kp, 2 * np.sqrt(g.posture_kp)
            self.postures.append(task)
        s.enable_torque_limits(True)
        s.enable_joint_limits(g.joint_limits)
        self.set_plan(plan)
        self._was_contact = {"L": True, "R": True}
        self._stance_targets_set = {"L": False, "R": False}
        self.failures = 0  # QP failures (previous torques kept)
        self._last_tau = None

    def set_plan(self, plan: Plan) -> None:
        """A plan extended by later cycles (closed-loop replanning): the same earlier knots."""
        self.plan = plan

    def _set_contact(self, side: str, active: bool, R_surface: np.ndarray | None = None) -> None:
        for c in self.contacts[side]:
            if isinstance(c, tuple):  # corner model: (position task, point contact)
                pt, pc = c
                pc.active = active
                if active:
                    pt.target_world = self.robot.get_T_world_frame(self._corner(side, c))[:3, 3]
                    if R_surface is not None:
                        pc.R_world_surface = R_surface
            else:
                c.active = active

    def _corner(self, side: str, c) -> str:
        return f"{SOLE_CORNER_LINKS[side][1]}_{self.contacts[side].index(c)}"

    def set_targets(self, t: float) -> None:
        c, v, a = self.plan.com_ref(t)
        self.com_task.target_world = c
        self.com_task.dtarget_world = v
        self.com_task.ddtarget_world = a
        contact = self.plan.in_contact(t)
        for j, side in enumerate(("L", "R")):
            ft = self.feet[side]
            w = self.plan.swing_at(side, t)
            if w is not None and not contact[j]:
                p, v, R, omega = w.motion(t)
                ft.position().target_world = p
                ft.orientation().R_world_frame = R
                ft.position().dtarget_world = v
                if self.g.swing_feedforward:
                    ft.orientation().omega_world = omega
                if self._was_contact[side]:  # lift-off: soft, so torque limits never make the QP infeasible
                    ft.configure(SOLES[side], "soft", self.g.swing_weight, self.g.swing_weight)
                    self._set_contact(side, False)
                self._was_contact[side] = False
                self.stance[side] = (w.p1, w.R1)  # where it will stand after landing (never mutated)
            else:
                if not self._was_contact[side]:  # touchdown: hold the sole where it landed
                    ft.configure(SOLES[side], "hard", 1.0, 1.0)
                    T = self.robot.get_T_world_frame(SOLES[side])
                    self.stance[side] = (T[:3, 3].copy(), self.stance[side][1])
                    self._set_contact(side, True, self.stance[side][1])
                    self._stance_targets_set[side] = False
                if not self._stance_targets_set[side]:  # a stance sole's targets only change at touchdown
                    p, R = self.stance[side]
                    ft.position().target_world = p
                    ft.position().dtarget_world = np.zeros(3)
                    ft.orientation().R_world_frame = R
                    ft.orientation().omega_world = np.zeros(3)
                    self._stance_targets_set[side] = True
                self._was_contact[side] = True

    def torques(self, t: float, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Joint torques (placo's nv vector; the first 6 entries are the unactuated base)."""
        self.robot.state.q = q
        self.robot.state.qd = qd
        self.robot.update_kinematics()
        self.set_targets(t)
        res = self.solver.solve(False)
        if not res.success or len(res.tau) == 0:
            self.failures += 1
            return self._last_tau if self._last_tau is not None else np.zeros(len(qd))
        self._last_tau = np.asarray(res.tau)
        return self._last_tau

    def contact_wrenches(self) -> dict:
        """side -> the QP's contact force (world, summed over the corners) or 6-D wrench (planar)."""
        out = {}
        for side, cs in self.contacts.items():
            if isinstance(cs[0], tuple):
                out[side] = sum(np.asarray(pc.wrench).ravel() for _, pc in cs if pc.active) if cs[0][1].active \
                    else np.zeros(3)
            else:
                out[side] = np.asarray(cs[0].wrench)
        return out
