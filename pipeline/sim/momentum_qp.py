"""Talos whole-body torque controller on our own inverse-dynamics QP with a centroidal momentum
task. Ours, by name:
`validate.gains.controller: momentum_qp`; the default stays placo's DynamicsSolver
(pipeline/sim/talos_controller.py).

Why: placo's DynamicsSolver takes no momentum task and no user-defined task from Python, and the
measured centroidal angular momentum L swings by 2-8 kg m^2/s against the plan's ~0 in the large
slope falls (talos_controller's notes). Here one QP per control step, built on pinocchio (the
model of placo's RobotWrapper, so the state and frames are the same) and solved by a dense
active-set QP (daqp):

variables  x = (qdd (nv), f (4 sole corners x 3, per foot; world frame))
subject to
  floating-base rows of  M qdd + h = S^T tau + sum_feet J_sole^T W f_foot   (Newton-Euler)
  stance sole:           J_sole qdd + dJ_sole qd = -kd_contact v_sole       (6 rows a stance foot)
  friction pyramid per corner in the landing patch's frame: f.n >= 0, |f.t_i| <= mu f.n
  swing foot corners:    f = 0
  torque limits:         |M_a qdd + h_a - J_a^T W f| <= tau_max (URDF)
minimise, each task a weighted least-squares residual of the accelerations:
  centroidal momentum    A_g qdd + dA_g qd = (m c_ddot*, L_dot*): c_ddot* = plan's c_ddot (eq. 8)
                         + kp e_c + kd e_v; L_dot* = plan's L_dot + kl (L_plan - L)
  swing soles            6-D acceleration towards the swing spline (pipeline/sim/plan.Swing)
  trunk, pelvis          angular acceleration towards level, facing +x
  posture                joint accelerations towards the initial posture (legs weak, upper body firm)
  per-foot force         sum of a foot's corner forces towards the plan's force on that foot
                         (the plan's forces as feed-forward, not only their sum as with placo)
  regularisation         small ||qdd||^2 and ||f||^2
tau is then read from the actuated rows of the dynamics. Joint limits: every joint but a stance
leg's is bounded so that it stops at its URDF limit (`_joint_limit_bounds`).

How it compares with placo on the same plans (L tracking, falls, speed): docs/history.md. placo
stays the default.
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

from pipeline.sim.plan import SLOTS, Plan
from pipeline.sim.rotations import skew
from pipeline.sim.talos_controller import SOLES

_log3 = pin.log3


class MomentumQPController:
    """Same interface as TalosController: torques(t, q, qd) -> nv vector (base rows zero),
    set_plan(plan), failures, contact_wrenches()."""

    def __init__(self, robot, plan: Plan, q0: np.ndarray, dt: float, gains=None):
        from pipeline.sim.scene import SOLE_CORNER_LINKS
        from pipeline.sim.talos_controller import ControllerGains

        self.robot, self.g = robot, gains or ControllerGains()
        self.model = robot.model
        self.data = self.model.createData()
        m = self.model
        self.nv = m.nv
        self.mass = float(sum(i.mass for i in m.inertias))
        self.fid = {s: m.getFrameId(n) for s, n in SOLES.items()}
        self.corner_fid = {s: [m.getFrameId(f"{SOLE_CORNER_LINKS[s][1]}_{k}") for k in range(4)] for s in SOLES}
        self.trunk_fid, self.pelvis_fid = m.getFrameId("torso_2_link"), m.getFrameId("base_link")
        self.tau_max = np.asarray(m.effortLimit, float)[6:]
        self.q0 = np.asarray(q0, float).copy()
        self.leg_v = np.zeros(self.nv - 6, bool)
        self.side_v = {s: np.zeros(self.nv - 6, bool) for s in SOLES}
        self.q_lo, self.q_hi = np.zeros(self.nv - 6), np.zeros(self.nv - 6)
        self.q_idx = np.zeros(self.nv - 6, int)
        for j in range(2, m.njoints):
            iv, iq = m.joints[j].idx_v - 6, m.joints[j].idx_q
            self.q_idx[iv] = iq
            self.q_lo[iv], self.q_hi[iv] = m.lowerPositionLimit[iq], m.upperPositionLimit[iq]
            if m.names[j].startswith("leg"):
                self.leg_v[iv] = True
                self.side_v["L" if m.names[j].startswith("leg_left") else "R"][iv] = True
        self.nf = 24
        self.n = self.nv + self.nf
        self.n_rows = 6 + 12 + (self.nv - 6) + 8 * 5
        self._sense = np.zeros(self.n + self.n_rows, dtype=np.intc)
        self.set_plan(plan)
        self.stance_R = {s: plan.initial_feet[s][1].copy() for s in SOLES}
        self._landing_R = dict(self.stance_R)
        self._was_contact = {"L": True, "R": True}
        self.failures = 0
        self._last_tau = None
        self._f = np.zeros(self.nf)

    def set_plan(self, plan: Plan) -> None:
        self.plan = plan
        self.plan_forces = plan.forces  # (N, 8, 3) world forces per interval and slot, or None

    def torques(self, t: float, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        m, d, g, plan = self.model, self.data, self.g, self.plan
        # the placo wrapper's kinematics too (the episode logs and measures through it)
        self.robot.state.q = q
        self.robot.state.qd = qd
        self.robot.update_kinematics()
        nv, n = self.nv, self.n
        pin.computeAllTerms(m, d, q, qd)  # M, nle, joint Jacobians, com, Jcom, Ag (ccrba)
        M = d.M.copy()
        M = np.triu(M) + np.triu(M, 1).T
        h = np.asarray(d.nle)
        pin.forwardKinematics(m, d, q, qd, np.zeros(nv))  # drift accelerations (qdd = 0)
        pin.updateFramePlacements(m, d)
        pin.computeCentroidalMomentumTimeVariation(m, d, q, qd, np.zeros(nv))
        Ag = np.asarray(d.Ag)
        hg, dhg = np.asarray(d.hg.vector), np.asarray(d.dhg.vector)  # (linear, angular)
        com = np.asarray(d.com[0]).copy()
        LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

        H = np.zeros((n, n))
        gv = np.zeros(n)

        def task(J, b, w, cols=slice(0, nv)):  # w ||J x[cols] - b||^2
            nonlocal gv
            H[cols, cols] += w * (J.T @ J)
            gv[cols] -= w * (J.T @ b)

        A = np.zeros((self.n_rows, n))
        lba = np.full(self.n_rows, -np.inf)
        uba = np.full(self.n_rows, np.inf)
        lbx = np.full(n, -np.inf)
        ubx = np.full(n, np.inf)

        contact = plan.in_contact(t)
        k = plan.interval(t)
        # contact-force map J_c^T: per foot J_sole^T W (W: 4 corner forces -> wrench at the sole origin)
        JcT = np.zeros((nv, self.nf))
        row_c = 6
        row_fr = 6 + 12 + (nv - 6)
        for j, side in enumerate(("L", "R")):
            fid = self.fid[side]
            J = pin.getFrameJacobian(m, d, fid, LWA)
            p_sole = d.oMf[fid].translation
            W = np.zeros((6, 12))
            for c, cf in enumerate(self.corner_fid[side]):
                W[:3, 3 * c:3 * c + 3] = np.eye(3)
                W[3:, 3 * c:3 * c + 3] = skew(d.oMf[cf].translation - p_sole)
            fs = slice(nv + 12 * j, nv + 12 * j + 12)
            JcT[:, fs.start - nv:fs.stop - nv] = J.T @ W
            w = plan.swing_at(side, t)
            swing = w is not None and not contact[j]
            if not swing:
                if not self._was_contact[side]:  # touchdown: the landing patch's frame for the cone
                    self.stance_R[side] = self._landing_R[side]
                vel = pin.getFrameVelocity(m, d, fid, LWA)
                v6 = np.concatenate([vel.linear, vel.angular])
                acc = pin.getFrameClassicalAcceleration(m, d, fid, LWA)
                a0 = np.concatenate([acc.linear, acc.angular])
                A[row_c:row_c + 6, :nv] = J
                lba[row_c:row_c + 6] = uba[row_c:row_c + 6] = -g.contact_kd * v6 - a0
                R = self.stance_R[side]
                nrm, t1, t2 = R[:, 2], R[:, 0], R[:, 1]
                for c in range(4):
                    cols = slice(fs.start + 3 * c, fs.start + 3 * c + 3)
                    r = row_fr + 20 * j + 5 * c
                    A[r, cols] = nrm
                    lba[r] = g.min_normal_force
                    for i, tv in enumerate((t1, t2)):
                        A[r + 1 + 2 * i, cols] = tv - g.mu * nrm  # t.f - mu n.f <= 0
                        A[r + 2 + 2 * i, cols] = -tv - g.mu * nrm
                        uba[r + 1 + 2 * i] = uba[r + 2 + 2 * i] = 0.0
                # the plan's force on this foot as a weak target for the sum of its corner forces
                if self.plan_forces is not None and t < plan.duration:
                    f_plan = self.plan_forces[k, SLOTS[side]].sum(axis=0)
                    task(np.tile(np.eye(3), 4), f_plan, g.plan_force_weight, fs)
            else:
                lbx[fs] = ubx[fs] = 0.0
                self._landing_R[side] = w.R1
                p, v, Rd, om = w.motion(t)
                eps = 1e-3
                _, v2, _, om2 = w.motion(t + eps)
                _, v1, _, om1 = w.motion(t - eps)
                a_ff = np.concatenate([(v2 - v1) / (2 * eps), (om2 - om1) / (2 * eps)])
                oMf = d.oMf[fid]
                vel = pin.getFrameVelocity(m, d, fid, LWA)
                acc = pin.getFrameClassicalAcceleration(m, d, fid, LWA)
                e = np.concatenate([p - oMf.translation, _log3(Rd @ oMf.rotation.T)])
                ev = np.concatenate([v - vel.linear, om - vel.angular])
                a0 = np.concatenate([acc.linear, acc.angular])
                b = a_ff + g.foot_kp * e + 2 * np.sqrt(g.foot_kp) * ev - a0
                task(J, b, g.swing_weight)
            self._was_contact[side] = not swing
            row_c += 6
        # eq. (Newton-Euler) floating-base rows: M_b qdd - (J_c^T)_b f = -h_b
        A[:6, :nv] = M[:6]
        A[:6, nv:] = -JcT[:6]
        lba[:6] = uba[:6] = -h[:6]
        # torque limits on the actuated rows
        ra = slice(18, 18 + nv - 6)
        A[ra, :nv] = M[6:]
        A[ra, nv:] = -JcT[6:]
        lba[ra] = -self.tau_max - h[6:]
        uba[ra] = self.tau_max - h[6:]
        # centroidal momentum task (eq. 8 for the linear part; the plan's L for the angular part)
        c_ref, v_ref, a_ref = plan.com_ref(t)
        vcom = hg[:3] / self.mass
        cdd = a_ref + g.com_kp * (c_ref - com) + 2 * np.sqrt(g.com_kp) * (v_ref - vcom)
        task(Ag[:3] / self.mass, cdd - dhg[:3] / self.mass, g.com_weight)
        L_ref = plan.L_ref(t)
        if t < plan.duration:
            Ldot_ref = (plan.L[k + 1] - plan.L[k]) / (plan.time[k + 1] - plan.time[k])
        else:
            Ldot_ref = np.zeros(3)
        task(Ag[3:], Ldot_ref + g.momentum_kp * (L_ref - hg[3:]) - dhg[3:], g.momentum_weight)
        # trunk and pelvis: level, facing +x
        for fid in (self.trunk_fid, self.pelvis_fid):
            J = pin.getFrameJacobian(m, d, fid, LWA)[3:]
            R = d.oMf[fid].rotation
            om = pin.getFrameVelocity(m, d, fid, LWA).angular
            acc = pin.getFrameClassicalAcceleration(m, d, fid, LWA).angular
            b = g.trunk_kp * _log3(R.T) - 2 * np.sqrt(g.trunk_kp) * om - acc  # R_des = I
            task(J, b, g.trunk_weight)
        # posture: joint accelerations towards the initial posture
        dq = pin.difference(m, q, self.q0)[6:]
        b = g.posture_kp * dq - 2 * np.sqrt(g.posture_kp) * qd[6:]
        w_post = np.where(self.leg_v, g.posture_weight, g.upper_body_weight)
        H[6:nv, 6:nv] += np.diag(w_post)
        gv[6:nv] -= w_post * b
        self._joint_limit_bounds(q, qd, lbx, ubx, contact)
        H[:nv, :nv] += g.qdd_reg * np.eye(nv)
        H[nv:, nv:] += g.force_reg * np.eye(self.nf)
        x = self._solve(H, gv, A, np.concatenate([lbx, lba]), np.concatenate([ubx, uba]))
        if x is None:
            self.failures += 1
            return self._last_tau if self._last_tau is not None else np.zeros(nv)
        qdd, f = x[:nv], x[nv:]
        tau = np.zeros(nv)
        tau[6:] = M[6:] @ qdd + h[6:] - JcT[6:] @ f
        self._f, self.last_solution = f, (qdd, f, tau)
        self._last_tau = tau
        return tau

    def _joint_limit_bounds(self, q, qd, lbx, ubx, contact) -> None:
        """qdd bounds that stop a joint at its URDF limit within `joint_limit_horizon` (constant
        acceleration: q + qd T + qdd T^2 / 2 inside [lo, hi]), for every joint but a stance leg's.
        Why: PyBullet stops a joint at its limit and a QP that does not know it asks the rest of the
        body for the motion: measured (placo, large-00035) the swing hip roll and knee at their limits
        while the trunk tilted to 46 deg with the CoM within 1 cm of the plan. A stance leg is left
        out: its contact fixes it, and bounding it conflicts with the contact rows (infeasible QP)."""
        T = self.g.joint_limit_horizon
        if T <= 0:
            return
        mask = np.ones(self.nv - 6, bool)
        for j, side in enumerate(("L", "R")):
            if contact[j] and self._was_contact[side]:
                mask &= ~self.side_v[side]
        qa, va = q[self.q_idx], qd[6:]
        lo = 2.0 * (self.q_lo - qa - va * T) / (T * T)
        hi = 2.0 * (self.q_hi - qa - va * T) / (T * T)
        lo = np.minimum(lo, hi)  # past a limit already: only the bound that brings it back
        sl = slice(6, self.nv)
        lbx[sl] = np.where(mask, lo, lbx[sl])
        ubx[sl] = np.where(mask, np.maximum(hi, lo), ubx[sl])

    def _solve(self, H, g, A, lo, hi):
        """daqp (dense dual active set): min 0.5 x'Hx + g'x, lo <= (x, A x) <= hi; None unless solved.
        Through casadi's `conic` the same solve cost 1.1 ms a step, 0.9 ms of it converting the
        dense matrices (measured, 79 QPs of a flat walk): daqp's own binding takes numpy, 0.17 ms."""
        import daqp

        big = 1e30
        lo = np.where(np.isfinite(lo), lo, -big)
        hi = np.where(np.isfinite(hi), hi, big)
        sense = self._sense
        sense[:] = 0
        sense[lo == hi] = 5  # equality, kept active (daqp's IMMUTABLE | ACTIVE)
        x, _, flag, _ = daqp.solve(H, g, A, hi, lo, sense)
        return np.asarray(x) if flag > 0 else None

    def contact_wrenches(self) -> dict:
        return {s: self._f[12 * j:12 * j + 12].reshape(4, 3).sum(axis=0) for j, s in enumerate(("L", "R"))}
