"""Talos whole-body torque controller on placo's DynamicsSolver (issue 13, item 2).

Every control step placo solves one QP (inverse dynamics with contact forces as variables) for
joint torques, given the simulator's state:
- CoM task: the plan's CoM position and velocity, with the plan's CoM acceleration as
  feed-forward (`ddtarget_world`). placo's planar contacts take no desired wrench, so the plan's
  contact forces enter only through their sum: c_ddot_ff = sum f / m - g (eq. 8).
- Feet: one frame task per sole (`left_sole_link`, `right_sole_link`), hard while the plan's phase
  schedule has the foot in contact, soft on the swing spline (position and angular-velocity
  feed-forward) otherwise. Contact model `corners` (default): four unilateral point contacts at the
  corners of the 0.21 x 0.13 m box sole of `talos_reduced_box.urdf` (inset `corner_inset`), each
  with a friction pyramid |f_x|, |f_y| <= `mu` f_n (0.3, the planner's, REFERENCE.md) in the landing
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

Tried and dropped (demo plans, 1 kHz; baseline moderate-00003, large-00007, large-00015, the
falls without a leg-terrain contact; mu 0.212 unless noted): trunk_weight 10 or 100, torque_cost
1e-4, posture_weight 1, upper_body_weight 10, swing_weight 1000, corner_inset 0 (mu 0.3): the
same falls, same steps or fewer; joint_limits True: all three fall earlier (2-3 of 10 steps); a
soft joint-limit posture task (joints within 0.05 rad of a limit pulled back, weight 10 / 100):
earlier falls; swing apex above the terrain under the swept sole (+4 / +8 cm around it): no
change (the shin contacts happen at landing, next to the higher patch across the seam); the sole
rising for 20 % of the swing before moving (mu 0.3): no change in falls; landing_margin_lateral
0.03 (mu 0.3): 3 of 4 shin contacts gone, but moderate-00016/-00020 fall earlier (3/10 steps).
A pelvis orientation weight of 0.01 (trunk 1, mu 0.3; the hip free to roll towards the swing
side): fewer steps (moderate-00003 5 vs 7 of 10, -00021 5 vs 6).
What is left (measured): the swing leg reaches its joint limits on long or wide steps (knee
straight, hip roll at -0.52 rad, moderate-00003), which PyBullet enforces and the QP does not
know, and the shin (`leg_*_4_link`) touches the neighbouring patch at landing.
Planner-side, tried on the same 5 moderate + 5 large demo terrains (baseline PS1 re-solved, 1 kHz;
published plans: 4/5 and 4/5 fall): kinematic polytopes sampled 0.2 rad inside the joint limits
(2/5, 4/5 fall), 0.35 rad (most episodes infeasible for the planner), feet <= 0.35 m apart
laterally (2/5), CoM polytopes shrunk 4 cm (5/5, 4/5), REFERENCE's CoM height band 0.6-0.8 m
(`formulation.bound_com_height`: 3/5, 4/5; stance knee no longer straight). The one that removes
the swing sole scraping the seam (a foot landing 1 cm from a neighbouring patch up to 10 cm
higher, e.g. moderate-00003 at t 10.9 s): `formulation.lateral_patch_margin` 0.05 (ours, 2/5 and
4/5 fall; with the height band 2/5, 3/5); 0.08: no better. `make bench-sim` measures it on more
episodes with `--replan` (README): with the band narrowed to 0.7-0.85 m (a 0.6 m CoM puts the
stance knee at its 300 N m limit in single support, large-00025) moderate 6/7 walk; large stays
1-2/8 (also with the planner's contact rectangle shrunk to 0.17 x 0.10 m, inside the QP's sole
corners). Large falls without a leg contact: the swing toe starts next to the next patch's raised
edge (up to 11 cm higher, large-00007) and the CoM falls behind from lift-off. A terrain-aware
swing (apex over the highest terrain under the swept sole, 30 % of the swing rising before the
sole moves): 0/8 large walk vs 1/8 (the faster horizontal swing), dropped.
Since then the band and the 5 cm side margin are the named planner variant `baseline-wb` (ours),
rolled out beside the baseline (make all at b773261, all 7 moderate / 11 large test episodes,
1 kHz): baseline 3/7 and 2/11 walk, baseline-wb 6/7 and 2/11. Most falls follow a shin contact
at the seam (y ~ 0: the rows' 1 m patches meet there, and a tilt raises a patch's seam edge up
to 16 cm). A larger margin on the seam edge alone (feet >= 0.12 / 0.2 m from it; the outer edge
kept at 0.05): moderate 5/7 and 1/7, large 1/11 and 0/11, the shin contacts gone but the wider
stance tips the trunk: dropped. The one baseline-wb moderate fall (-00021) comes 0.06 s after the
plan's last knot with all 10 steps landed, the trunk already tilting (the plan ends with the CoM
rising at 0.38 m/s); a CoM reference braking to rest after the last knot (tau 0.25 s) instead of
stopping at once: the same fall. Large-slope falls without a leg contact come while standing on,
or stepping off, the large patch (17-25 deg, steeper than the friction angle of mu 0.3, 16.7 deg).
Planned with 0.9 mu (0.27; 0.8: 0.24) on the same terrain (mu 0.3), a friction reserve for the
QP and the simulated contacts: moderate 7/7 (7/7) walk, large 2/11 (1/11) past the large slope,
but 6 (7) of the 11 large plans end before it (the RHP fails); these were re-solved with
mu=0.27 given, which is baseline-wb. (The rollouts of 02b277f applied the 0.9 twice, mu 0.243:
moderate 7/7, large 1/11, like the 0.8 row; fixed in plan_cycle.)
Session 8, the 10 large baseline-wb test episodes of a 40 + 40 demo store (1 kHz; 5/10 no fall, 2/10
past the large slope, 4 of the 10 plans ending at or before it): the scene's friction raised to
0.8 (planner 0.27, QP 0.3): the same falls, 2/10 past, so the falls are not slips; QP mu 0.27 (the
plan's): 1/10; an early-touchdown switch (a swing sole loaded > 50 N on its landing patch after
half its swing becomes a stance foot): 1/10; the CoM task's error saturated at 2 cm / 0.15 m/s
(gentler recovery): 2/10, dropped. In large-00025 (large step 3, fall at 8.34 s) the right sole
meets the 21 deg patch 0.14 s before its planned touchdown (649 N), its normal force collapses
from ~900 to 250 N late in the following single support while the CoM falls 8 cm behind and 6 cm
low, and at the next touchdown the two soles carry 1770 N with +-200 N of lateral internal force
that flips sign within 40 ms; both soles leave the ground 0.2 s later. The measured centroidal
angular momentum swings by 2-8 kg m^2/s against the plan's ~0: the QP has no momentum task.
Session 9: that is not what makes them fall. Our momentum QP (momentum_qp) cuts the L RMS from 4.6 to
1.7 kg m^2/s on the same 10 large episodes, and the same 5 fall at the same steps. In those falls the
CoM stays within 1 cm of the plan while the trunk tilts (large-00035: tilt 10 -> 46 deg, CoM error
< 1 cm), with swing-leg joints at their URDF limits: in the last second before the fall a leg joint
sits within 0.01 rad of a limit 100 % of the time in large-00031 / -00035 (hip roll leg_*_2, hip yaw
leg_*_1), 14-27 % in the other three, against 3-23 % over the whole of the non-falling episodes.
The polytopes (pipeline/kinematics) are sampled with the sole flat under an upright base, and the
TO applies them in the stance patch's frame: on a 17-26 deg patch a level trunk needs that tilt in
the ankle and hip roll / pitch, whose limits the flat samples never meet. Checked with samples at
each stance patch's tilt (`sample_standing_configurations(sole_rotation=R)`): the plan's CoM leaves
that polytope by > 1 cm in 3 of the 5 falls (large-00035 by 12.5 cm before its fall) and in 1 of
the 5 others (docs/benchmarks.md). Planned with them (`formulation.tilt_polytopes`, ours; re-solved,
the same 10 terrains): no fall 5/10, past the large slope 1/10 (2/10 published): no gain either. With trunk_weight 1000
(momentum_qp) the trunk stays level but the pelvis sinks instead: 6/10 large episodes fall (5 before).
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
    # placo bounds |f_x|, |f_y| <= mu f_z separately (a pyramid), like the planner (REFERENCE.md:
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
    if g.controller not in ("placo", "momentum_qp"):
        raise ConfigError(f"validate.gains.controller: got {g.controller!r}; allowed: 'placo', 'momentum_qp'")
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


def make_controller(robot, plan: Plan, q0: np.ndarray, dt: float, gains: ControllerGains | None = None):
    """The controller `gains.controller` names: placo's (TalosController) or ours (MomentumQPController)."""
    g = gains or ControllerGains()
    check_gains(g)
    if g.controller == "momentum_qp":
        from pipeline.sim.momentum_qp import MomentumQPController

        return MomentumQPController(robot, plan, q0, dt, g)
    return TalosController(robot, plan, q0, dt, g)
