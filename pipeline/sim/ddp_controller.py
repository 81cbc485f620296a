"""Talos whole-body receding-horizon controller on crocoddyl's DDP (ours, by name:
`validate.gains.controller: ddp`; placo's DynamicsSolver stays the default).

Why: on large slopes the instantaneous QPs (placo's, momentum_qp) fall with the swing leg's hip
roll / yaw at their URDF limits and the trunk tilting while the CoM stays on the plan: a one-step
QP cannot foresee a limit the motion reaches 0.1-0.3 s later. The thesis proposes (ch. 8.3) a
whole-body MPC tracking the centroidal plan; this is one.

Every `resolve_every` s of simulation, from the measured state x = (q, v), one multiple-shooting
optimal control problem over `knots` intervals of `knot_dt` s (the look-ahead) is re-solved by
box-FDDP (crocoddyl), warm-started from the previous solution shifted by the elapsed knots:

  dynamics     contact forward dynamics per knot (DifferentialActionModelContactFwdDynamics):
               every foot the plan has in contact at the knot's time is a rigid 6-D contact
               (ContactModel6D) at its stance placement (where it landed, or the planned
               footstep for a future landing), Baumgarte-damped
  costs        CoM position towards the plan's c(t_k) (eq. 7-9); centroidal momentum towards
               (m c_dot(t_k), L(t_k)) (the plan's L, eq. 8's linear part); swing sole placement
               on the swing spline (pipeline/sim/plan.Swing); contact wrench inside the sole's
               CoP box and friction pyramid mu (quadratic barrier, the planner's mu); a stance
               foot's force towards the plan's force on it (feed-forward, weak); trunk level;
               state towards the initial posture; small torques
  limits       joint positions: quadratic barrier at the URDF limits less `limit_margin` (rad) on
               every knot, so a limit the swing would reach inside the horizon shapes the motion
               now; torques: the URDF effort limits as box-FDDP control bounds

Between re-solves the first knot's torque and its Riccati feedback are applied at the control rate:
tau = u_0 - feedback_scale K_0 (x (-) x_0), x_0 interpolated along the first interval.

The parts that need no crocoddyl (config check, the knot schedule of contacts and references)
are plain Python so they are tested without the optional `ddp` extra (pyproject.toml).
"""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from pipeline.sim.plan import SLOTS, Plan
from pipeline.sim.talos_controller import SOLES

SIDES = ("L", "R")


@dataclass
class DDPConfig:
    knots: int = 20  # look-ahead intervals (16: step 5 of the demo moderate-00003 plan was not reached)
    knot_dt: float = 0.025  # s per interval (20 x 0.025 = 0.5 s look-ahead)
    resolve_every: float = 0.025  # s of simulation between re-solves (a multiple of the control period)
    max_iter: int = 4  # FDDP iterations per re-solve (warm-started; 2 stalled at the second touchdown)
    init_iter: int = 50  # iterations of the first solve (at rest)
    com_weight: float = 1e5
    momentum_weight: float = 1e1  # on L (angular); the linear part is the CoM's
    swing_weight: float = 1e5
    swing_velocity_weight: float = 1e3  # the swing sole's velocity on the spline's (zero at touchdown)
    trunk_weight: float = 3e4
    state_weight: float = 1e1
    base_orientation_weight: float = 1e3  # relative, inside the state weight
    joint_weight: float = 0.1  # relative posture weight of the legs (the upper body is 10x)
    velocity_weight: float = 3.0  # relative; on moderate-00003 0.01-0.1 let the swing leg lag, 10 fell too
    control_weight: float = 1e-3
    wrench_weight: float = 1.0  # stronger (1e2-1e4) fell sooner on the demo moderate plan
    friction_weight: float = 0.0  # the friction pyramid alone (mu), beside the wrench cone's CoP box
    force_weight: float = 1e-2  # N^-2: a stance foot's force towards the plan's
    limit_weight: float = 1e5
    limit_margin: float = 0.03  # rad inside the URDF position limits
    baumgarte: float = 30.0  # 1/s, contact velocity damping
    terminal_weight: float = 10.0  # the terminal knot's com / state cost multiplier
    feedback_scale: float = 1.0  # Riccati gain applied between re-solves (0: feed-forward only)
    min_force: float = 0.0  # N, the wrench cone's lower bound on a stance foot's normal force
    # FDDP's regularisation at the start of every re-solve: from crocoddyl's 1e-9 the warm-started
    # MPC's line search took steps of 0.002 and stalled (measured at the first touchdown of the demo
    # moderate plan: the landing foot pulling at -45 N for 10 solves); from 1e-2 steps of 0.25-1
    reg_init: float = 1e-2
    cop_scale: float = 0.8  # the wrench cone's CoP box, a fraction of the box sole's half-sizes


def check_ddp(cfg: DDPConfig, prefix: str = "validate.ddp.") -> None:
    """Fails before any work, naming the field and its allowed range."""
    from pipeline.checks import ConfigError, check_range

    if not isinstance(cfg, DDPConfig):
        raise ConfigError(f"{prefix}: expected DDPConfig, got {type(cfg).__name__}")
    check_range(f"{prefix}knots", cfg.knots, lo=2, hi=200)
    if int(cfg.knots) != cfg.knots:
        raise ConfigError(f"{prefix}knots: got {cfg.knots!r}; allowed: an integer in [2, 200]")
    check_range(f"{prefix}knot_dt", cfg.knot_dt, lo=1e-3, hi=0.2)
    check_range(f"{prefix}resolve_every", cfg.resolve_every, lo=1e-3, hi=cfg.knots * cfg.knot_dt)
    check_range(f"{prefix}max_iter", cfg.max_iter, lo=1, hi=100)
    check_range(f"{prefix}init_iter", cfg.init_iter, lo=1, hi=1000)
    check_range(f"{prefix}limit_margin", cfg.limit_margin, lo=0.0, hi=0.5)
    check_range(f"{prefix}feedback_scale", cfg.feedback_scale, lo=0.0, hi=1.0)
    check_range(f"{prefix}reg_init", cfg.reg_init, lo=1e-9, hi=1e6)
    check_range(f"{prefix}min_force", cfg.min_force, lo=0.0, hi=1000.0)
    check_range(f"{prefix}cop_scale", cfg.cop_scale, lo=0.05, hi=1.0)
    for f in fields(cfg):
        if f.name.endswith("_weight") or f.name == "baumgarte":
            check_range(f"{prefix}{f.name}", getattr(cfg, f.name), lo=0.0)


def make_ddp_config(options: dict | None) -> DDPConfig:
    """DDPConfig from a dict; an unknown key fails naming it and the allowed ones."""
    from pipeline.checks import ConfigError

    options = dict(options or {})
    names = [f.name for f in fields(DDPConfig)]
    bad = [k for k in options if k not in names]
    if bad:
        raise ConfigError(f"validate.ddp.{bad[0]}: unknown option; allowed: {', '.join(names)}")
    cfg = DDPConfig(**options)
    check_ddp(cfg)
    return cfg


@dataclass
class Knot:
    """What the horizon's knot at time t asks for (no crocoddyl object)."""
    t: float
    contact: tuple  # (L, R) rigid contacts
    com: np.ndarray
    com_vel: np.ndarray
    L: np.ndarray
    swing: dict  # side -> (position, rotation, velocity, angular velocity (world)) of a swing sole
    stance: dict  # side -> (position, rotation) of a stance sole
    force: dict  # side -> planned world force on the foot (sum of its slots), zeros without plan forces


def knot_schedule(plan: Plan, t0: float, cfg: DDPConfig, stance: dict) -> list[Knot]:
    """knots + 1 Knots at t0 + k knot_dt. `stance`: side -> (p, R) of the sole now (held since its
    touchdown); a foot that lands inside the horizon stands at its swing's (fitted) footstep."""
    out = []
    current = {s: (np.asarray(stance[s][0], float), np.asarray(stance[s][1], float)) for s in SIDES}
    for k in range(cfg.knots + 1):
        t = t0 + k * cfg.knot_dt
        contact = plan.in_contact(t)
        c, v, _ = plan.com_ref(t)
        swing, st, force = {}, {}, {}
        for j, side in enumerate(SIDES):
            w = plan.swing_at(side, t)
            if w is not None and not contact[j]:
                p, v, R, om = w.motion(t)
                swing[side] = (p, R, v, om)
                # after this swing the foot stands at its footstep
                tgt = w.p1_target if w.p1_target is not None else w.p1
                current[side] = (np.asarray(tgt, float), np.asarray(w.R1, float))
            else:
                st[side] = current[side]
            if plan.forces is not None and t < plan.duration:
                force[side] = np.asarray(plan.forces[plan.interval(t), SLOTS[side]], float).sum(axis=0)
            else:
                force[side] = np.zeros(3)
        out.append(Knot(t, (side_in(st, "L"), side_in(st, "R")), np.asarray(c, float), np.asarray(v, float),
                        np.asarray(plan.L_ref(t), float), swing, st, force))
    return out


def side_in(d: dict, side: str) -> bool:
    return side in d


def limit_bounds(model, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """Bounds on the state's tangent vector (difference from the neutral configuration, then v)
    that keep every joint `margin` inside its URDF position limits; the base and velocities free."""
    nv = model.nv
    big = 1e3
    lb, ub = np.full(2 * nv, -big), np.full(2 * nv, big)
    lo, hi = np.asarray(model.lowerPositionLimit), np.asarray(model.upperPositionLimit)
    for j in range(2, model.njoints):  # 0 universe, 1 the free flyer
        iq, iv = model.joints[j].idx_q, model.joints[j].idx_v
        lb[iv], ub[iv] = lo[iq] + margin, hi[iq] - margin
        if lb[iv] > ub[iv]:
            lb[iv] = ub[iv] = 0.5 * (lo[iq] + hi[iq])
    return lb, ub


def require_crocoddyl():
    """crocoddyl, or a ConfigError naming the option and the extra that installs it."""
    from pipeline.checks import ConfigError

    try:
        import crocoddyl
    except ImportError as e:
        raise ConfigError("validate.gains.controller: 'ddp' needs crocoddyl, the optional extra `ddp` "
                          f"(pip install -e '.[pipeline,ddp]'): {e}") from e
    return crocoddyl


class DDPController:
    """Same interface as TalosController: torques(t, q, qd) -> nv vector (base rows zero),
    set_plan(plan), failures, contact_wrenches()."""

    def __init__(self, robot, plan: Plan, q0: np.ndarray, dt: float, gains=None, ddp: DDPConfig | None = None):
        import pinocchio as pin

        crocoddyl = require_crocoddyl()

        from pipeline.sim.talos_controller import ControllerGains

        self.cr, self.pin = crocoddyl, pin
        self.robot, self.g = robot, gains or ControllerGains()
        self.cfg = ddp or DDPConfig()
        check_ddp(self.cfg)
        cfg = self.cfg
        self.dt = dt
        ratio = cfg.resolve_every / dt
        if abs(ratio - round(ratio)) > 1e-6:
            from pipeline.checks import ConfigError
            raise ConfigError(f"validate.ddp.resolve_every ({cfg.resolve_every}) must be a multiple of the "
                              f"control period ({dt})")
        self.resolve_steps = max(1, int(round(ratio)))
        m = self.model = robot.model
        self.state = crocoddyl.StateMultibody(m)
        self.actuation = crocoddyl.ActuationModelFloatingBase(self.state)
        self.nu = self.actuation.nu
        self.fid = {s: m.getFrameId(n) for s, n in SOLES.items()}
        self.trunk_fid = m.getFrameId("torso_2_link")
        self.mass = float(sum(i.mass for i in m.inertias))
        self.q0 = np.asarray(q0, float).copy()
        self.x_post = np.concatenate([self.q0, np.zeros(m.nv)])
        self.tau_max = np.asarray(m.effortLimit, float)[6:]
        self.lb, self.ub = limit_bounds(m, cfg.limit_margin)
        # state weights: base position free (the CoM cost places it), base orientation, joints
        # (legs weak, upper body firm), velocities
        w = np.zeros(2 * m.nv)
        w[3:6] = cfg.base_orientation_weight
        for j in range(2, m.njoints):
            iv = m.joints[j].idx_v
            w[iv] = cfg.joint_weight if m.names[j].startswith("leg") else 10.0 * cfg.joint_weight
        w[m.nv:] = cfg.velocity_weight
        self.w_state = w
        self.failures = 0
        self.stance = {s: (np.asarray(plan.initial_feet[s][0], float), np.asarray(plan.initial_feet[s][1], float))
                       for s in SIDES}
        self._was_contact = {"L": True, "R": True}
        self._landing_R = {}
        self.set_plan(plan)
        self.models = [self._knot_model(terminal=False) for _ in range(cfg.knots)]
        self.terminal = self._knot_model(terminal=True)
        x0 = self.x_post.copy()
        self.problem = crocoddyl.ShootingProblem(x0, [a for a, _ in self.models], self.terminal[0])
        self.solver = crocoddyl.SolverBoxFDDP(self.problem)
        self.solver.th_stop = 1e-9
        self._update_problem(0.0, x0)
        xs = [x0.copy() for _ in range(cfg.knots + 1)]
        us = list(self.problem.quasiStatic(xs[:-1]))
        self.solver.solve(xs, us, cfg.init_iter, False)
        self._store(0.0)
        self.n_calls = 0
        self.solve_log = []  # (t, iterations, cost, stop) per re-solve

    def set_plan(self, plan: Plan) -> None:
        self.plan = plan

    # -- the problem, built once; references and contact sets change per re-solve ----------------
    def _knot_model(self, terminal: bool):
        cr, pin, st, nu, cfg = self.cr, self.pin, self.state, self.nu, self.cfg
        contacts = cr.ContactModelMultiple(st, nu)
        costs = cr.CostModelSum(st, nu)
        tw = cfg.terminal_weight if terminal else 1.0
        for side in SIDES:
            fid = self.fid[side]
            c = cr.ContactModel6D(st, fid, pin.SE3.Identity(), pin.ReferenceFrame.LOCAL, nu,
                                  np.array([0.0, cfg.baumgarte]))
            contacts.addContact(f"contact_{side}", c, True)
            # the box sole's CoP limits and the planner's friction pyramid (local sole frame)
            cone = cr.WrenchCone(np.eye(3), self.g.mu, cfg.cop_scale * np.array([self.g.sole_length / 2, self.g.sole_width / 2]),
                                 4, True, cfg.min_force, 1e4)
            act = cr.ActivationModelQuadraticBarrier(cr.ActivationBounds(cone.lb, cone.ub))
            costs.addCost(f"wrench_{side}", cr.CostModelResidual(st, act, cr.ResidualModelContactWrenchCone(
                st, fid, cone, nu)), cfg.wrench_weight)
            fc = cr.FrictionCone(np.eye(3), self.g.mu, 4, True, cfg.min_force, 1e4)
            act = cr.ActivationModelQuadraticBarrier(cr.ActivationBounds(fc.lb, fc.ub))
            costs.addCost(f"friction_{side}", cr.CostModelResidual(st, act, cr.ResidualModelContactFrictionCone(
                st, fid, fc, nu)), cfg.friction_weight)
            costs.addCost(f"force_{side}", cr.CostModelResidual(st, cr.ResidualModelContactForce(
                st, fid, pin.Force.Zero(), 6, nu)), cfg.force_weight)
            costs.addCost(f"swing_{side}", cr.CostModelResidual(st, cr.ResidualModelFramePlacement(
                st, fid, pin.SE3.Identity(), nu)), cfg.swing_weight * tw)
            costs.addCost(f"swing_vel_{side}", cr.CostModelResidual(st, cr.ResidualModelFrameVelocity(
                st, fid, pin.Motion.Zero(), pin.ReferenceFrame.LOCAL_WORLD_ALIGNED, nu)),
                cfg.swing_velocity_weight * tw)
        costs.addCost("com", cr.CostModelResidual(st, cr.ResidualModelCoMPosition(st, np.zeros(3), nu)),
                      cfg.com_weight * tw)
        act = cr.ActivationModelWeightedQuad(np.array([0.0, 0, 0, 1, 1, 1]))
        costs.addCost("momentum", cr.CostModelResidual(st, act, cr.ResidualModelCentroidalMomentum(
            st, np.zeros(6), nu)), cfg.momentum_weight)
        costs.addCost("trunk", cr.CostModelResidual(st, cr.ResidualModelFrameRotation(
            st, self.trunk_fid, np.eye(3), nu)), cfg.trunk_weight * tw)
        costs.addCost("state", cr.CostModelResidual(st, cr.ActivationModelWeightedQuad(self.w_state),
                                                    cr.ResidualModelState(st, self.x_post, nu)), cfg.state_weight * tw)
        x_neutral = np.concatenate([self.pin.neutral(self.model), np.zeros(self.model.nv)])
        act = cr.ActivationModelQuadraticBarrier(cr.ActivationBounds(self.lb, self.ub))
        costs.addCost("limits", cr.CostModelResidual(st, act, cr.ResidualModelState(st, x_neutral, nu)),
                      cfg.limit_weight)
        if not terminal:
            costs.addCost("control", cr.CostModelResidual(st, cr.ResidualModelControl(st, nu)), cfg.control_weight)
        dam = cr.DifferentialActionModelContactFwdDynamics(st, self.actuation, contacts, costs, 0.0, True)
        iam = cr.IntegratedActionModelEuler(dam, 0.0 if terminal else cfg.knot_dt)
        if not terminal:
            iam.u_lb, iam.u_ub = -self.tau_max, self.tau_max
        return iam, dam

    def _set_knot(self, dam, knot: Knot, x_now=None) -> None:
        pin = self.pin
        costs, contacts = dam.costs, dam.contacts
        for side in SIDES:
            on = side in knot.stance
            contacts.changeContactStatus(f"contact_{side}", on)
            costs.changeCostStatus(f"wrench_{side}", on)
            costs.changeCostStatus(f"force_{side}", on)
            costs.changeCostStatus(f"friction_{side}", on)
            costs.changeCostStatus(f"swing_{side}", side in knot.swing)
            costs.changeCostStatus(f"swing_vel_{side}", side in knot.swing)
            if on:
                p, R = knot.stance[side]
                contacts.contacts[f"contact_{side}"].contact.reference = pin.SE3(R, p)
                # the plan's world force on the foot in the sole frame (LOCAL contact)
                f = R.T @ knot.force[side]
                costs.costs[f"force_{side}"].cost.residual.reference = pin.Force(f, np.zeros(3))
            else:
                p, R, v, om = knot.swing[side]
                costs.costs[f"swing_{side}"].cost.residual.reference = pin.SE3(R, p)
                costs.costs[f"swing_vel_{side}"].cost.residual.reference = pin.Motion(v, om)
        costs.costs["com"].cost.residual.reference = knot.com
        costs.costs["momentum"].cost.residual.reference = np.concatenate([self.mass * knot.com_vel, knot.L])

    def _update_problem(self, t: float, x: np.ndarray) -> None:
        knots = knot_schedule(self.plan, t, self.cfg, self.stance)
        for (_, dam), kn in zip(self.models, knots[:-1]):
            self._set_knot(dam, kn)
        self._set_knot(self.terminal[1], knots[-1])
        self.problem.x0 = x
        self.knots = knots

    def _store(self, t: float) -> None:
        s = self.solver
        self.t_sol = t
        self.xs = [np.asarray(x).copy() for x in s.xs]
        self.us = [np.asarray(u).copy() for u in s.us]
        self.K0 = np.asarray(s.K[0]).copy()

    def _stance_update(self, t: float) -> None:
        """Hold a sole where it touched down (its contact placement until lift-off)."""
        contact = self.plan.in_contact(t)
        for j, side in enumerate(SIDES):
            w = self.plan.swing_at(side, t)
            swing = w is not None and not contact[j]
            if not swing and not self._was_contact[side]:
                T = self.robot.get_T_world_frame(SOLES[side])
                R = self._landing_R.get(side, self.stance[side][1])
                self.stance[side] = (np.asarray(T[:3, 3]).copy(), np.asarray(R).copy())
            if swing:
                self._landing_R[side] = np.asarray(w.R1, float)
            self._was_contact[side] = not swing

    def torques(self, t: float, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        self.robot.state.q = q
        self.robot.state.qd = qd
        self.robot.update_kinematics()
        x = np.concatenate([q, qd])
        if self.n_calls % self.resolve_steps == 0:
            self._stance_update(t)
            self._resolve(t, x)
        self.n_calls += 1
        # the first interval's torque with its Riccati feedback about the interpolated state
        s = min(max((t - self.t_sol) / self.cfg.knot_dt, 0.0), 1.0)
        st = self.state
        x_ref = st.integrate(self.xs[0], s * st.diff(self.xs[0], self.xs[1]))
        u = self.us[0] - self.cfg.feedback_scale * (self.K0 @ st.diff(x_ref, x))
        u = np.clip(u, -self.tau_max, self.tau_max)
        tau = np.zeros(self.model.nv)
        tau[6:] = u
        return tau

    def _resolve(self, t: float, x: np.ndarray) -> None:
        cfg = self.cfg
        shift = int(round((t - self.t_sol) / cfg.knot_dt))
        xs, us = list(self.xs), list(self.us)
        if shift > 0:  # warm start: the previous solution moved by the elapsed knots
            shift = min(shift, cfg.knots)
            xs = xs[shift:] + [xs[-1]] * shift
            us = us[shift:] + [us[-1]] * shift
        xs[0] = x
        self._update_problem(t, x)
        try:
            ok = self.solver.solve(xs, us, cfg.max_iter, False, cfg.reg_init)
        except Exception:  # a numerical failure: keep the previous solution (counted)
            self.failures += 1
            return
        if not np.all(np.isfinite(np.asarray(self.solver.us[0]))):
            self.failures += 1
            return
        self.solve_log.append((t, int(self.solver.iter), float(self.solver.cost), bool(ok)))
        self._store(t)

    def contact_wrenches(self) -> dict:
        """side -> the first knot's contact force (world) from the last solve."""
        out = {}
        dd = self.problem.runningDatas[0].differential
        for side in SIDES:
            c = dd.multibody.contacts.contacts[f"contact_{side}"]
            out[side] = np.asarray(self.stance[side][1] @ np.asarray(c.f.linear)) if side in self.knots[0].stance \
                else np.zeros(3)
        return out
