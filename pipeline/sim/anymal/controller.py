"""ANYmal whole-body torque controller on placo's DynamicsSolver.

One QP per control step (inverse dynamics, contact forces as variables, URDF torque limits 80 Nm):
- CoM task: the SRB plan's CoM position and velocity (the single rigid body's position is the
  whole robot's CoM), with the plan's forces as feed-forward through their sum:
  c_ddot_ff = sum_l f_l / m + g (eq. 32a). placo's point contacts take no desired force, so the
  per-foot distribution is the QP's (the plan's moments enter through the base orientation task).
- Base orientation task (`base`): the plan's R(Theta) (ZYX), its angular velocity and the
  finite-difference angular acceleration of the plan as feed-forward (eq. 32b's result).
- Feet: one position task per `*_FOOT` frame; a stance foot has a unilateral point contact
  (friction pyramid mu_qp, surface = the slope) and a hard task holding it where it touched down;
  a swing foot a soft task on the swing spline (pipeline.sim.anymal.plan).
- Posture: all 12 joints towards the initial posture, low weight (regularisation).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.sim.anymal.plan import LEGS, GaitPlan
from pipeline.sim.scene import anymal_urdf

FEET = tuple(f"{l}_FOOT" for l in LEGS)
STANDING = {"HAA": {"LF": -0.1, "RF": 0.1, "LH": -0.1, "RH": 0.1}, "HFE": {"LF": 0.7, "RF": 0.7, "LH": -0.7, "RH": -0.7},
            "KFE": {"LF": -1.0, "RF": -1.0, "LH": 1.0, "RH": 1.0}}


@dataclass
class AnymalGains:
    com_kp: float = 400.0
    com_weight: float = 10.0
    base_kp: float = 400.0
    base_weight: float = 10.0
    swing_kp: float = 900.0
    swing_weight: float = 100.0
    stance_kp: float = 400.0
    # stance feet: a soft task of this weight (a hard one made the QP infeasible whenever the
    # plan's foothold is out of the leg's reach or the torque limits bind)
    stance_weight: float = 1000.0
    posture_kp: float = 25.0
    posture_weight: float = 1e-3
    torque_cost: float = 1e-5
    # placo bounds |f_t1|, |f_t2| <= mu f_n separately (a pyramid): mu / sqrt(2) keeps the
    # resultant inside the simulator's friction cone of the gait model's mu (0.6)
    mu: float = 0.6 / 2 ** 0.5

    def __post_init__(self):
        from pipeline.checks import check_range

        for k in ("com_kp", "base_kp", "swing_kp", "stance_kp", "posture_kp"):
            check_range(f"validate_gait.gains.{k}", getattr(self, k), lo=0.0, hi=1e5)
        for k in ("com_weight", "base_weight", "swing_weight", "stance_weight", "posture_weight"):
            check_range(f"validate_gait.gains.{k}", getattr(self, k), lo=0.0, hi=1e6)
        check_range("validate_gait.gains.mu", self.mu, lo=0.01, hi=2.0)
        check_range("validate_gait.gains.torque_cost", self.torque_cost, lo=0.0, hi=1.0)


def load_placo_anymal():
    import placo

    return placo.RobotWrapper(anymal_urdf(), placo.Flags.ignore_collisions)


def _set_standing(robot):
    for jn, legs in STANDING.items():
        for leg, val in legs.items():
            robot.set_joint(f"{leg}_{jn}", val)


def initial_state(robot, plan: GaitPlan, iterations: int = 200) -> tuple[np.ndarray, np.ndarray]:
    """(q, qd) at the plan's t = 0: IK to the plan's CoM, base orientation and feet (placo's
    kinematics solver from the standing posture), then the plan's base velocity with joint
    velocities that give each foot its reference velocity (stance feet still)."""
    import pinocchio as pin
    import placo

    robot.reset()
    _set_standing(robot)
    T0 = np.eye(4)
    T0[:3, 3] = plan.base_ref(0.0)[0]
    robot.set_T_world_frame("base", T0)
    robot.update_kinematics()
    ks = placo.KinematicsSolver(robot)
    ks.enable_joint_limits(True)
    R0, w0, _ = plan.orientation_ref(0.0)
    ks.add_com_task(plan.base_ref(0.0)[0]).configure("com", "soft", 10.0)
    ks.add_orientation_task("base", R0).configure("base", "soft", 10.0)
    for leg, name in enumerate(FEET):
        # soft: a foothold out of the leg's reach (plan_reach) must not make the IK diverge
        ks.add_position_task(name, plan.foot_ref(leg, 0.0)[0]).configure(name, "soft", 100.0)
    post = ks.add_joints_task()
    post.set_joints({f"{leg}_{jn}": v for jn, legs in STANDING.items() for leg, v in legs.items()})
    post.configure("posture", "soft", 1e-3)
    for _ in range(iterations):
        ks.solve(True)
        robot.update_kinematics()
    q = robot.state.q.copy()
    # velocities: base twist from the plan (CoM velocity ~ base velocity at t = 0), legs by J^-1
    model, data = robot.model, robot.model.createData()
    _, vc, _ = plan.base_ref(0.0)
    qd = np.zeros(model.nv)
    Rb = pin.Quaternion(q[6], q[3], q[4], q[5]).toRotationMatrix()  # placo q: x y z qx qy qz qw
    qd[:3], qd[3:6] = Rb.T @ vc, Rb.T @ w0
    pin.forwardKinematics(model, data, q, qd)
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    for leg, name in enumerate(FEET):
        fid = model.getFrameId(name)
        J = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
        cols = [model.joints[model.getJointId(f"{LEGS[leg]}_{jn}")].idx_v for jn in ("HAA", "HFE", "KFE")]
        want = plan.foot_ref(leg, 0.0)[1] - J[:, :6] @ qd[:6]
        Jl = J[:, cols]  # damped least squares: a stretched leg is near its singularity
        qd[cols] = np.linalg.solve(Jl.T @ Jl + 1e-3 * np.eye(3), Jl.T @ want)
    return q, qd


class AnymalController:
    def __init__(self, robot, plan: GaitPlan, q0: np.ndarray, dt: float, gains: AnymalGains | None = None):
        import placo

        self.robot, self.plan, self.g = robot, plan, gains or AnymalGains()
        g = self.g
        s = placo.DynamicsSolver(robot)
        s.dt = dt
        s.torque_cost = g.torque_cost
        self.solver = s
        self.com = s.add_com_task(plan.base_ref(0.0)[0])
        self.com.configure("com", "soft", g.com_weight)
        self.com.kp, self.com.kd = g.com_kp, 2 * np.sqrt(g.com_kp)
        self.base = s.add_orientation_task("base", plan.orientation_ref(0.0)[0])
        self.base.configure("base", "soft", g.base_weight)
        self.base.kp, self.base.kd = g.base_kp, 2 * np.sqrt(g.base_kp)
        # the slope: contact surface frame with z = the terrain normal
        n, t = plan.normal, plan.tangent
        R_surf = np.column_stack([t, np.cross(n, t), n])
        self.feet, self.contacts, self.hold, self._was = [], [], [], []
        for leg, name in enumerate(FEET):
            p, _ = plan.foot_ref(leg, 0.0)
            task = s.add_position_task(name, p)
            task.configure(name, "soft", g.stance_weight)
            task.kp, task.kd = g.stance_kp, 2 * np.sqrt(g.stance_kp)
            c = s.add_unilateral_point_contact(task)
            c.mu = g.mu
            c.R_world_surface = R_surf
            self.feet.append(task)
            self.contacts.append(c)
            self.hold.append(p.copy())
            self._was.append(True)
        self.posture = s.add_joints_task()
        self.posture.set_joints({n_: float(q0[robot.get_joint_offset(n_)]) for n_ in robot.joint_names()})
        self.posture.configure("posture", "soft", g.posture_weight)
        self.posture.kp, self.posture.kd = g.posture_kp, 2 * np.sqrt(g.posture_kp)
        s.enable_torque_limits(True)
        self.failures = 0
        self._last_tau = None

    def set_targets(self, t: float) -> None:
        c, v, a = self.plan.base_ref(t)
        self.com.target_world, self.com.dtarget_world, self.com.ddtarget_world = c, v, a
        R, w, wd = self.plan.orientation_ref(t)
        self.base.R_world_frame, self.base.omega_world, self.base.domega_world = R, w, wd
        contact = self.plan.in_contact(t)
        for leg, name in enumerate(FEET):
            task, ct = self.feet[leg], self.contacts[leg]
            if not contact[leg]:
                p, pv, pa = self.plan.foot_ref(leg, t, acc=True)
                if self._was[leg]:  # lift-off: soft, so the torque limits never make the QP infeasible
                    task.configure(name, "soft", self.g.swing_weight)
                    task.kp, task.kd = self.g.swing_kp, 2 * np.sqrt(self.g.swing_kp)
                task.target_world, task.dtarget_world, task.ddtarget_world = p, pv, pa
                ct.active = False
            else:
                if not self._was[leg]:  # touchdown: hold the foot where it landed, projected on
                    # the ground (a late swing lands in the air; a target away from the landing
                    # point makes the QP expect ground forces pulling the foot there)
                    task.configure(name, "soft", self.g.stance_weight)
                    task.kp, task.kd = self.g.stance_kp, 2 * np.sqrt(self.g.stance_kp)
                    p = self.robot.get_T_world_frame(name)[:3, 3]
                    n = self.plan.normal
                    self.hold[leg] = p - (n @ p) * n + self.plan.lift
                task.target_world, task.dtarget_world, task.ddtarget_world = self.hold[leg], np.zeros(3), np.zeros(3)
                ct.active = True
            self._was[leg] = bool(contact[leg])

    def torques(self, t: float, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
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
