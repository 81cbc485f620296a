"""Gait-pattern MINLP and fixed-gait TO for single-rigid-body legged models (thesis ch. 9.3.2).

One transcription serves both problems:
  * mode "minlp": the gait pattern Lambda (n_legs x N_ph binaries, eq. 28) is a decision variable;
    the contact complementarity (eq. 35c-d) is written with big-M rows; solved with Bonmin (B-BB).
  * mode "fixed": Lambda is given; the same constraints are imposed through variable / row bounds
    that depend on Lambda, so one IPOPT solver serves every gait pattern (exhaustive search and
    the warm-started TO of ch. 9.4.3) without rebuilding.

Transcription (ch. 9.3.2, "Transcription to a MINLP"): N_ph phases with the same number of knots,
variable time step h_q = T * s_q / N_k with phase fractions s_q >= s_min (30c), explicit Euler.
Knot k in [0, N) belongs to phase q = k // N_k; knot N is the end of the cycle (periodic, eq. 31).

Task parameters (v, T, gamma) are NLP parameters: restarts and tasks re-solve the cached solver.
Terrain: a slope of angle gamma about the lateral axis; tangent t = (cos g, [0,] sin g), normal
n = (-sin g, [0,] cos g); clearance sigma(p) = n . p (the slope passes through the origin).
Conventions: 2-D pitch theta is counter-clockwise in the x-z plane (aligned with the slope at
theta = gamma); 3-D uses ZYX Euler angles (roll, pitch, yaw), R = Rz Ry Rx, aligned at pitch = -gamma.
"""
from __future__ import annotations

import contextlib
import os
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from pipeline.checks import ConfigError, check_range
from pipeline.robots.half_cheetah import SingleRigidBodyModel

OBJECTIVES = ("J1", "J2", "J3")
MODES = ("minlp", "fixed")


@dataclass
class GaitFormulationConfig:
    """Config section `gait.formulation` (thesis ch. 9.4.2: 4 phases, 10 knots, >= 10 % of T)."""

    n_phases: int = 4
    knots_per_phase: int = 10
    min_phase_fraction: float = 0.1
    periodic_velocity: bool = True  # extends eq. 31 with c_dot_T = c_dot_0, Theta_dot_T = Theta_dot_0
    force_regularization: float = 1e-3  # relative weight of J1 added to J2/J3 (0: thesis costs)
    j2_scale: float = 1e6  # eq. 37: the thesis scales all J2 terms by 1e6 (reported cost)
    j3_w1: float = 1e-2  # eq. 38
    j3_w2: float = 1e6
    prune: bool = True  # MINLP only: linear cuts removing cyclic/mirror duplicates & infeasible patterns

    def __post_init__(self):
        check_range("gait.formulation.n_phases", self.n_phases, lo=2, hi=8)
        check_range("gait.formulation.knots_per_phase", self.knots_per_phase, lo=2, hi=50)
        check_range("gait.formulation.min_phase_fraction", self.min_phase_fraction, lo=0.0,
                    hi=1.0 / self.n_phases)
        check_range("gait.formulation.force_regularization", self.force_regularization, lo=0.0)
        check_range("gait.formulation.j2_scale", self.j2_scale, lo=1e-12)
        check_range("gait.formulation.j3_w1", self.j3_w1, lo=1e-12)


# --------------------------------------------------------------------------------------------
# rigid-body kinematics helpers (CasADi and numpy share the formulas through `xp`)


def rotation(theta, dim, xp=ca):
    """Base-to-world rotation R(Theta)."""
    if dim == 2:
        c, s = xp.cos(theta[0]), xp.sin(theta[0])
        return _mat(xp, [[c, -s], [s, c]])
    phi, th, psi = theta[0], theta[1], theta[2]
    cf, sf, ct, st, cp, sp = xp.cos(phi), xp.sin(phi), xp.cos(th), xp.sin(th), xp.cos(psi), xp.sin(psi)
    return _mat(xp, [[cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf],
                     [sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf],
                     [-st, ct * sf, ct * cf]])


def body_rate(theta, theta_dot, dim, xp=ca):
    """Body angular velocity omega = E(Theta) Theta_dot (ZYX Euler); 2-D: theta_dot."""
    if dim == 2:
        return theta_dot
    phi, th = theta[0], theta[1]
    a, b, c = theta_dot[0], theta_dot[1], theta_dot[2]
    return _vec(xp, [a - xp.sin(th) * c,
                     xp.cos(phi) * b + xp.sin(phi) * xp.cos(th) * c,
                     -xp.sin(phi) * b + xp.cos(phi) * xp.cos(th) * c])


def cross(a, b, dim, xp=ca):
    if dim == 2:  # scalar (y-axis moment, counter-clockwise in x-z)
        return _vec(xp, [a[0] * b[1] - a[1] * b[0]])
    return _vec(xp, [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def terrain_frame(gamma, dim, xp=ca):
    """Tangent(s) and normal of the slope (eq. 33, 35b)."""
    c, s = xp.cos(gamma), xp.sin(gamma)
    if dim == 2:
        return [_vec(xp, [c, s])], _vec(xp, [-s, c])
    return [_vec(xp, [c, 0.0, s]), _vec(xp, [0.0, 1.0, 0.0])], _vec(xp, [-s, 0.0, c])


def aligned_pitch(gamma, dim):
    """Orientation Theta aligned with the slope (the reference of J2's (theta - gamma))."""
    return [gamma] if dim == 2 else [0.0, -gamma, 0.0]


def _mat(xp, rows):
    if xp is ca:
        return ca.vertcat(*[ca.horzcat(*r) for r in rows])
    return np.array(rows, dtype=float)


def _vec(xp, items):
    if xp is ca:
        return ca.vertcat(*items)
    return np.array(items, dtype=float)


# --------------------------------------------------------------------------------------------


@dataclass
class GaitProblem:
    """A built (cached) gait NLP/MINLP: CasADi solver, variable layout and bounds."""

    model: SingleRigidBodyModel
    objective: str
    mode: str
    cfg: GaitFormulationConfig
    solver: object
    layout: dict  # name -> (offset, shape)
    n_x: int
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    row_groups: dict  # group -> list of g row indices (fixed mode: rows with gait-dependent bounds)
    discrete: list
    cost_fn: object  # x, p -> (reported cost, internal cost)
    pattern_cut_rows: int = 0
    solver_opts: dict = field(default_factory=dict)

    @property
    def n_knots(self) -> int:
        return self.cfg.n_phases * self.cfg.knots_per_phase

    # ---- layout helpers
    def get(self, x: np.ndarray, name: str) -> np.ndarray:
        off, shape = self.layout[name]
        n = int(np.prod(shape))
        return np.asarray(x[off:off + n]).reshape(shape)

    def put(self, x: np.ndarray, name: str, value) -> None:
        off, shape = self.layout[name]
        n = int(np.prod(shape))
        x[off:off + n] = np.broadcast_to(np.asarray(value, dtype=float), shape).ravel()

    def unpack(self, x: np.ndarray) -> dict:
        out = {k: self.get(x, k).copy() for k in self.layout}
        if "gait_pattern" in out:
            out["gait_pattern"] = np.rint(out["gait_pattern"]).astype(int)
        return out

    def pack(self, traj: dict, slope_rad: float = 0.0) -> np.ndarray:
        x = np.zeros(self.n_x)
        for k in self.layout:
            if k in traj:
                self.put(x, k, traj[k])
        return x

    def trajectory(self, x: np.ndarray, p: np.ndarray) -> dict:
        """The solution as a trajectory dict (full transcription layout)."""
        return self.unpack(x)

    def params(self, v: float, T: float, slope_rad: float) -> np.ndarray:
        return np.array([v, T, slope_rad], dtype=float)

    # ---- gait-dependent bounds (fixed mode)
    def bounds_for_gait(self, gait_pattern: np.ndarray, slope_rad: float = 0.0):
        """lbx, ubx, lbg, ubg imposing eq. 35c-d for a given gait pattern (fixed mode)."""
        assert self.mode == "fixed"
        m, cfg = self.model, self.cfg
        G = np.asarray(gait_pattern, dtype=float).reshape(m.n_legs, cfg.n_phases)
        lbx, ubx, lbg, ubg = self.lbx.copy(), self.ubx.copy(), self.lbg.copy(), self.ubg.copy()
        Nk = cfg.knots_per_phase
        off_f, shp_f = self.layout["f"]  # (N, L, d)
        off_pd, shp_pd = self.layout["p_dot"]
        N, L, d = shp_f
        idx_f = off_f + np.arange(N * L * d).reshape(N, L, d)
        idx_pd = off_pd + np.arange(N * L * d).reshape(N, L, d)
        clear = self.row_groups["clearance"]  # rows (N, L): n.p
        clear_rows = np.asarray(clear).reshape(N, L)
        fs = self.row_groups["foot_speed"]  # rows (N, L, d)
        fs_rows = np.asarray(fs).reshape(N, L, d)
        for k in range(N):
            q = k // Nk
            for l in range(L):
                if G[l, q] < 0.5:  # eq. 35c: swing foot carries no force
                    lbx[idx_f[k, l]] = 0.0
                    ubx[idx_f[k, l]] = 0.0
                else:  # eq. 35d: stance foot on the ground, not moving
                    lbx[idx_pd[k, l]] = 0.0
                    ubx[idx_pd[k, l]] = 0.0
                    lbg[clear_rows[k, l]] = 0.0
                    ubg[clear_rows[k, l]] = 0.0
                    lbg[fs_rows[k, l]] = -np.inf
                    ubg[fs_rows[k, l]] = np.inf
        return lbx, ubx, lbg, ubg


def _posture_rows(add, model, cfg, N, L, d, normal, gamma, C, Cd, Th, Thd, Pf):
    """Rows shared by the MINLP and the fixed-gait NLP: periodic velocities (eq. 31, optional),
    CoM height above the slope and pitch about the slope-aligned attitude, box kinematics of
    every foot in the base frame (eq. 34), and the model's hip-centred reach if it has one."""
    if cfg.periodic_velocity:
        add("task", Cd(N) - Cd(0), 0.0, 0.0)
        add("task", Thd(N) - Thd(0), 0.0, 0.0)
    h_lo, h_hi = model.com_height_bounds
    for k in range(N):
        add("height", ca.dot(normal, C(k)), h_lo, h_hi)
    if d == 2:
        for k in range(N):
            add("attitude", Th(k)[0] - gamma, -model.pitch_bound, model.pitch_bound)
    for k in range(N):  # eq. 34
        RT = rotation(Th(k), d).T
        for l in range(L):
            add("kinematics", ca.mtimes(RT, Pf(k, l) - C(k)) - model.nominal_feet[l],
                -model.box_half, model.box_half)
            if model.hips is not None:  # hip-centred leg reach (ours, SingleRigidBodyModel.hips)
                r = ca.mtimes(RT, Pf(k, l) - C(k)) - model.hips[l]
                add("reach", ca.dot(r, r), -np.inf, float(model.leg_reach[l]) ** 2)


class _Variables:
    """Decision-variable blocks in declaration order (the layout) with their bounds."""

    def __init__(self):
        self.layout, self.blocks, self.lb, self.ub, self.n = {}, [], [], [], 0

    def add(self, name, shape, lb, ub):
        n = int(np.prod(shape))
        s = ca.SX.sym(name, n)
        self.layout[name] = (self.n, shape)
        self.n += n
        self.blocks.append(s)
        self.lb.append(np.broadcast_to(np.asarray(lb, float), shape).ravel())
        self.ub.append(np.broadcast_to(np.asarray(ub, float), shape).ravel())
        return s

    def stacked(self):
        return ca.vertcat(*self.blocks), np.concatenate(self.lb), np.concatenate(self.ub)


class _Constraints:
    """Constraint rows g with bounds, grouped by name (group -> row indices)."""

    def __init__(self):
        self.rows, self.lb, self.ub, self.groups, self.n = [], [], [], {}, 0

    def add(self, group, expr, lb, ub):
        expr = ca.vec(expr) if not isinstance(expr, list) else ca.vertcat(*expr)
        n = expr.shape[0]
        self.rows.append(expr)
        self.lb.append(np.broadcast_to(np.asarray(lb, float), (n,)).copy())
        self.ub.append(np.broadcast_to(np.asarray(ub, float), (n,)).copy())
        self.groups.setdefault(group, []).extend(range(self.n, self.n + n))
        self.n += n

    def stacked(self):
        return ca.vertcat(*self.rows), np.concatenate(self.lb), np.concatenate(self.ub)


def _body_constants(model: SingleRigidBodyModel):
    """(mass, gravity, inertia (n_rot x n_rot), its inverse) of the single rigid body (eq. 32)."""
    nr = model.n_rot
    Iner = np.asarray(model.inertia, dtype=float).reshape(nr, nr)
    return model.mass, model.g, Iner, np.linalg.inv(Iner)


def _body_state_variables(V, model: SingleRigidBodyModel, N: int):
    """The body's state over the N + 1 knots, first in every gait NLP's layout: CoM c, c_dot,
    Euler angles Theta (pitch bounded; 3-D: roll, pitch, yaw) and their rates, with bounds."""
    d, nr = model.dim, model.n_rot
    vmax, wmax = model.com_speed_max, model.ang_speed_max
    c_s = V.add("c", (N + 1, d), -np.inf, np.inf)
    cd_s = V.add("c_dot", (N + 1, d), -vmax, vmax)
    rot_lb = -np.pi if nr == 1 else np.array([-model.pitch_bound, -np.pi / 2, -np.pi])
    rot_ub = np.pi if nr == 1 else np.array([model.pitch_bound, np.pi / 2, np.pi])
    th_s = V.add("Theta", (N + 1, nr), rot_lb, rot_ub)
    thd_s = V.add("Theta_dot", (N + 1, nr), -wmax, wmax)
    return c_s, cd_s, th_s, thd_s


def build_gait_problem(model: SingleRigidBodyModel, objective: str, mode: str = "minlp",
                       cfg: GaitFormulationConfig | None = None, solver_opts: dict | None = None,
                       pattern_cuts: list | None = None) -> GaitProblem:
    """Transcribe eq. 30-38 for `model`; returns the problem with its CasADi solver.

    pattern_cuts (MINLP): list of (coeffs (n_legs, N_ph), lb, ub) linear rows on Lambda.
    """
    cfg = cfg or GaitFormulationConfig()
    if objective not in OBJECTIVES:
        raise ConfigError(f"gait.objective: got {objective!r}; allowed: {list(OBJECTIVES)}")
    if mode not in MODES:
        raise ConfigError(f"gait mode: got {mode!r}; allowed: {list(MODES)}")
    d, nr, L = model.dim, model.n_rot, model.n_legs
    Nph, Nk = cfg.n_phases, cfg.knots_per_phase
    N = Nph * Nk
    m, g0, Iner, Iinv = _body_constants(model)

    # ---- decision variables (in this order: the layout)
    V = _Variables()
    var, layout = V.add, V.layout

    inf = np.inf
    vmax = model.com_speed_max
    c_s, cd_s, th_s, thd_s = _body_state_variables(V, model, N)
    p_s = var("p", (N + 1, L, d), -inf, inf)
    vf = model.foot_speed_max
    pdot_max = vmax + vf  # world-frame bound implied by |p_dot - c_dot| <= vf (robot frame)
    pd_s = var("p_dot", (N, L, d), -pdot_max, pdot_max)
    f_s = var("f", (N, L, d), -model.f_max, model.f_max)
    s_s = var("phase_fractions", (Nph,), cfg.min_phase_fraction, 1.0)  # eq. 30c (>= 10 % of T)
    lam_s = None
    if mode == "minlp":
        lam_s = var("gait_pattern", (L, Nph), 0.0, 1.0)
    x, lbx, ubx = V.stacked()

    P = ca.SX.sym("p", 3)  # v, T, gamma
    v, T, gamma = P[0], P[1], P[2]

    def at(sym, shape, *idx):
        """Slice of a flat symbol as a column vector (row-major)."""
        arr = np.arange(int(np.prod(shape))).reshape(shape)
        sel = arr[idx].ravel()
        return sym[[int(i) for i in sel]]

    C = lambda k: at(c_s, (N + 1, d), k)
    Cd = lambda k: at(cd_s, (N + 1, d), k)
    Th = lambda k: at(th_s, (N + 1, nr), k)
    Thd = lambda k: at(thd_s, (N + 1, nr), k)
    Pf = lambda k, l: at(p_s, (N + 1, L, d), k, l)
    Pd = lambda k, l: at(pd_s, (N, L, d), k, l)
    F = lambda k, l: at(f_s, (N, L, d), k, l)
    Lam = (lambda l, q: lam_s[l * Nph + q]) if lam_s is not None else None

    tangents, normal = terrain_frame(gamma, d)
    gvec = np.zeros(d)
    gvec[-1] = -g0
    h = [T * s_s[q] / Nk for q in range(Nph)]  # variable time step (Fig. 38)

    G_rows = _Constraints()
    add, row_groups = G_rows.add, G_rows.groups

    # eq. 30c: timings sum to T (fractions sum to 1)
    add("timings", ca.sum1(s_s), 1.0, 1.0)
    # gauge: the cycle starts at tangential position 0 (translation invariance); 3-D: y = 0
    add("gauge", ca.dot(tangents[0], C(0)), 0.0, 0.0)
    if d == 3:
        add("gauge", C(0)[1], 0.0, 0.0)

    # eq. 32: Newton-Euler dynamics, forward Euler with step h_q
    for k in range(N):
        q = k // Nk
        hk = h[q]
        fsum = sum(F(k, l) for l in range(L))
        tau = sum(cross(Pf(k, l) - C(k), F(k, l), d) for l in range(L))  # eq. 32b (world)
        add("dyn", C(k + 1) - C(k) - hk * Cd(k), 0.0, 0.0)
        add("dyn", Cd(k + 1) - Cd(k) - hk * (fsum / m + gvec), 0.0, 0.0)  # eq. 32a
        add("dyn", Th(k + 1) - Th(k) - hk * Thd(k), 0.0, 0.0)
        if d == 2:
            add("dyn", Thd(k + 1) - Thd(k) - hk * (Iinv @ np.eye(1)) * tau, 0.0, 0.0)
        else:
            R = rotation(Th(k), d)
            w0 = body_rate(Th(k), Thd(k), d)
            w1 = body_rate(Th(k + 1), Thd(k + 1), d)
            tau_b = R.T @ tau
            wdot = ca.mtimes(Iinv, tau_b - cross(w0, ca.mtimes(Iner, w0), d))
            add("dyn", w1 - w0 - hk * wdot, 0.0, 0.0)  # eq. 32b in the base frame
        for l in range(L):
            add("dyn", Pf(k + 1, l) - Pf(k, l) - hk * Pd(k, l), 0.0, 0.0)

    # eq. 31: periodic task constraints
    add("task", C(N) - C(0) - v * T * tangents[0], 0.0, 0.0)  # eq. 31a
    add("task", Th(N) - Th(0), 0.0, 0.0)  # eq. 31b
    for l in range(L):
        # eq. 31c, read relative to the base: the feet return to their initial positions in
        # the frame travelling with the task (a literal P_T = P_0 would pin the stride to the box)
        add("task", Pf(N, l) - Pf(0, l) - v * T * tangents[0], 0.0, 0.0)
    _posture_rows(add, model, cfg, N, L, d, normal, gamma, C, Cd, Th, Thd, Pf)

    # swing-foot speed relative to the base, in the base frame (authors' code: 2.5 m/s);
    # not imposed on a stance foot (p_dot = 0 there): fixed mode relaxes the rows via bounds,
    # the MINLP via big-M on Lambda
    for k in range(N):
        RT = rotation(Th(k), d).T
        for l in range(L):
            rel = ca.mtimes(RT, Pd(k, l) - Cd(k))
            if mode == "fixed":
                add("foot_speed", rel, -vf, vf)
            else:
                lam = Lam(l, k // Nk)
                add("foot_speed", rel - (vf + 2 * vmax) * lam, -inf, vf)
                add("foot_speed", rel + (vf + 2 * vmax) * lam, -vf, inf)

    # eq. 33: friction pyramid;  eq. 35a: unilaterality
    for k in range(N):
        for l in range(L):
            fn = ca.dot(normal, F(k, l))
            for tv in tangents:
                ft = ca.dot(tv, F(k, l))
                add("friction", ft - model.mu * fn, -inf, 0.0)
                add("friction", ft + model.mu * fn, 0.0, inf)
    # eq. 35b: non-penetration sigma(p) = n . p >= 0 (fixed mode: = 0 on stance, via bounds)
    for k in range(N):
        for l in range(L):
            add("clearance", ca.dot(normal, Pf(k, l)), 0.0, inf)
    if mode == "fixed":
        for k in range(N):
            for l in range(L):
                add("unilateral", ca.dot(normal, F(k, l)), 0.0, inf)  # eq. 35a
    else:
        Mf, Mh, Mv = model.f_max, model.clearance_max, pdot_max
        for k in range(N):
            q = k // Nk
            for l in range(L):
                lam = Lam(l, q)
                fn = ca.dot(normal, F(k, l))
                add("unilateral", fn, 0.0, inf)  # eq. 35a
                add("bigM_force", fn - Mf * lam, -inf, 0.0)  # eq. 35c: Lambda = 0 => f = 0
                for tv in tangents:  # (tangential force follows from the friction pyramid)
                    pass
                add("bigM_clearance", ca.dot(normal, Pf(k, l)) + Mh * lam, -inf, Mh)  # eq. 35d
                pdl = Pd(k, l)
                for i in range(d):  # eq. 35d: Lambda = 1 => p_dot = 0
                    add("bigM_velocity", pdl[i] - Mv * (1 - lam), -inf, 0.0)
                    add("bigM_velocity", pdl[i] + Mv * (1 - lam), 0.0, inf)
        for coeffs, lb, ub in (pattern_cuts or []):
            coeffs = np.asarray(coeffs, float).reshape(L, Nph)
            add("pattern_cuts", sum(coeffs[l, q] * Lam(l, q) for l in range(L) for q in range(Nph)
                                    if coeffs[l, q] != 0.0), lb, ub)

    # ---- objectives (eq. 36-38), forward Euler quadrature
    J_rep, J_int = _objective(objective, model, cfg, h, C, Cd, Th, Thd, Pf, F, v, gamma)

    gexpr, lbg, ubg = G_rows.stacked()
    nlp = {"x": x, "p": P, "f": J_int, "g": gexpr}
    discrete = [False] * x.shape[0]
    if lam_s is not None:
        o, shp = layout["gait_pattern"]
        for i in range(o, o + int(np.prod(shp))):
            discrete[i] = True
    opts = dict(solver_opts or {})
    if mode == "minlp":
        # B-BB: the only Bonmin algorithm that is correct on this nonconvex MINLP (REFERENCE.md).
        # variable_selection=most-fractional segfaults in Bonmin 1.8 here; keep its default.
        bon = {"algorithm": "B-BB", "print_level": 0, "bb_log_level": 0, "nlp_log_level": 0,
               "time_limit": 600.0, "max_iter": 3000, "tol": 1e-6,
               "allowable_fraction_gap": 0.01}
        bon.update(opts.pop("bonmin", {}))
        base = {"discrete": discrete, "bonmin": bon, "print_time": False, "expand": True}
        base.update(opts)
        solver = ca.nlpsol("gait_minlp", "bonmin", nlp, base)
    else:
        ip = {"print_level": 0, "max_iter": 3000, "tol": 1e-6, "mu_strategy": "adaptive",
              "sb": "yes"}
        ip.update(opts.pop("ipopt", {}))
        base = {"ipopt": ip, "print_time": False, "expand": True}
        base.update(opts)
        solver = ca.nlpsol("gait_to", "ipopt", nlp, base)
    cost_fn = ca.Function("gait_cost", [x, P], [J_rep, J_int])
    return GaitProblem(model=model, objective=objective, mode=mode, cfg=cfg, solver=solver,
                       layout=layout, n_x=int(x.shape[0]), lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg,
                       row_groups=row_groups, discrete=discrete, cost_fn=cost_fn,
                       pattern_cut_rows=len(pattern_cuts or []), solver_opts=solver_opts or {})


# --------------------------------------------------------------------------------------------
# the fixed-gait NLP, specialised to one gait pattern (ch. 9.4.3: "TO with the gait pattern")


def full_layout(model: SingleRigidBodyModel, cfg: GaitFormulationConfig) -> tuple[dict, int]:
    """Layout of the full transcription's continuous variables (the order of build_gait_problem)."""
    d, nr, L = model.dim, model.n_rot, model.n_legs
    N = cfg.n_phases * cfg.knots_per_phase
    layout, off = {}, 0
    for name, shape in (("c", (N + 1, d)), ("c_dot", (N + 1, d)), ("Theta", (N + 1, nr)),
                        ("Theta_dot", (N + 1, nr)), ("p", (N + 1, L, d)), ("p_dot", (N, L, d)),
                        ("f", (N, L, d)), ("phase_fractions", (cfg.n_phases,))):
        layout[name] = (off, shape)
        off += int(np.prod(shape))
    return layout, off


def foot_structure(gait_pattern, knots_per_phase: int) -> dict:
    """Which foot positions / forces a gait pattern leaves free (eq. 35c-d solved by construction).

    For leg l and knot k in [0, N]: the foot is pinned to a foothold when knot k lies in a stance
    phase or ends one (p_{k+1} = p_k + h p_dot_k with p_dot_k = 0 on stance). Consecutive pinned
    knots share one foothold. Returns per leg the foothold id of each knot (-1: free position),
    the stance knots (force variables) and the swing knots (p_dot variables), k in [0, N).
    """
    G = np.asarray(gait_pattern, int)
    L, Nph = G.shape
    Nk = knots_per_phase
    N = Nph * Nk
    hold = -np.ones((N + 1, L), int)
    n_hold = 0
    for l in range(L):
        prev = False
        for k in range(N + 1):
            pinned = (k < N and G[l, k // Nk] == 1) or (k > 0 and G[l, (k - 1) // Nk] == 1)
            if pinned:
                if not prev:
                    n_hold += 1
                hold[k, l] = n_hold - 1
            prev = pinned
    stance = np.array([[G[l, k // Nk] == 1 for l in range(L)] for k in range(N)], bool)
    return {"hold": hold, "n_hold": n_hold, "stance": stance}


@dataclass
class GaitNLP(GaitProblem):
    """Fixed-gait TO for one gait pattern with the contact logic solved by construction:

    * a swing foot has no force variable (eq. 35c), a stance foot no velocity variable and one
      foothold per contact (eq. 35d): its position is the foothold on the slope, sigma(p) = 0
      exactly, so no clearance, no-slip or big-M rows;
    * friction (eq. 33) and unilaterality (eq. 35a) only on stance feet, the swing-speed bound
      and non-penetration (eq. 35b) only on free foot positions.
    `expand_fn(x, p)` maps the reduced vector to the full transcription's layout (`full`),
    `reduce(traj)` maps a full trajectory (warm start) to the reduced vector.
    """

    gait_pattern: np.ndarray = None
    full: dict = None  # full layout (name -> (offset, shape))
    n_full: int = 0
    expand_fn: object = None
    structure: dict = None

    def trajectory(self, x: np.ndarray, p: np.ndarray) -> dict:
        xf = np.asarray(self.expand_fn(x, p)).ravel()
        out = {}
        for k, (off, shape) in self.full.items():
            out[k] = xf[off:off + int(np.prod(shape))].reshape(shape).copy()
        out["gait_pattern"] = np.asarray(self.gait_pattern, int).copy()
        return out

    def pack(self, traj: dict, slope_rad: float = 0.0) -> np.ndarray:
        """Reduced vector from a full trajectory dict (footholds: mean pinned tangential position)."""
        m = self.model
        d, L = m.dim, m.n_legs
        tang, _ = terrain_frame(slope_rad, d, np)
        Tm = np.stack(tang, axis=0)  # (d-1, d): in-plane coordinates on the slope
        x = np.zeros(self.n_x)
        for k in ("c", "c_dot", "Theta", "Theta_dot", "phase_fractions"):
            if k in traj:
                self.put(x, k, traj[k])
        st = self.structure
        if "p" in traj:
            p = np.asarray(traj["p"], float)
            hold = st["hold"]
            acc = np.zeros((st["n_hold"], d - 1))
            cnt = np.zeros(st["n_hold"])
            free = []
            for l in range(L):
                for k in range(hold.shape[0]):
                    if hold[k, l] >= 0:
                        acc[hold[k, l]] += Tm @ p[k, l]
                        cnt[hold[k, l]] += 1
                    else:
                        free.append(p[k, l])
            if st["n_hold"]:
                self.put(x, "foothold", acc / np.maximum(cnt, 1)[:, None])
            if free:
                self.put(x, "p_free", np.array(free))
        sw = [(k, l) for l in range(L) for k in range(st["stance"].shape[0]) if not st["stance"][k, l]]
        stn = [(k, l) for l in range(L) for k in range(st["stance"].shape[0]) if st["stance"][k, l]]
        if "p_dot" in traj and sw:
            pd = np.asarray(traj["p_dot"], float)
            self.put(x, "p_dot_swing", np.array([pd[k, l] for k, l in sw]))
        if "f" in traj and stn:
            f = np.asarray(traj["f"], float)
            self.put(x, "f_stance", np.array([f[k, l] for k, l in stn]))
        return x

    def unpack(self, x: np.ndarray) -> dict:
        raise TypeError("GaitNLP: use trajectory(x, p) (foot positions depend on the slope)")


def build_gait_nlp(model: SingleRigidBodyModel, objective: str, gait_pattern,
                   cfg: GaitFormulationConfig | None = None,
                   solver_opts: dict | None = None) -> GaitNLP:
    """The fixed-gait TO of eq. 30-38 for one gait pattern, as small as the pattern allows."""
    cfg = cfg or GaitFormulationConfig()
    if objective not in OBJECTIVES:
        raise ConfigError(f"gait.objective: got {objective!r}; allowed: {list(OBJECTIVES)}")
    d, nr, L = model.dim, model.n_rot, model.n_legs
    Nph, Nk = cfg.n_phases, cfg.knots_per_phase
    N = Nph * Nk
    G = np.asarray(gait_pattern, int)
    if G.shape != (L, Nph) or not np.isin(G, (0, 1)).all():
        raise ConfigError(f"gait pattern: got shape {G.shape} / values {np.unique(G).tolist()}; "
                          f"need a 0/1 matrix of shape {(L, Nph)} (legs x gait.formulation.n_phases)")
    st = foot_structure(G, Nk)
    hold, stance = st["hold"], st["stance"]
    m, g0, Iner, Iinv = _body_constants(model)

    V = _Variables()
    var, layout = V.add, V.layout

    inf = np.inf
    vmax, vf = model.com_speed_max, model.foot_speed_max
    pdot_max = vmax + vf
    c_s, cd_s, th_s, thd_s = _body_state_variables(V, model, N)
    n_free = int((hold < 0).sum())
    swing_kl = [(k, l) for l in range(L) for k in range(N) if not stance[k, l]]
    stance_kl = [(k, l) for l in range(L) for k in range(N) if stance[k, l]]
    fh_s = var("foothold", (st["n_hold"], d - 1), -inf, inf) if st["n_hold"] else None
    pf_s = var("p_free", (n_free, d), -inf, inf) if n_free else None
    pd_s = var("p_dot_swing", (len(swing_kl), d), -pdot_max, pdot_max) if swing_kl else None
    f_s = var("f_stance", (len(stance_kl), d), -model.f_max, model.f_max) if stance_kl else None
    s_s = var("phase_fractions", (Nph,), cfg.min_phase_fraction, 1.0)  # eq. 30c
    x, lbx, ubx = V.stacked()

    P = ca.SX.sym("p", 3)  # v, T, gamma
    v, T, gamma = P[0], P[1], P[2]
    tangents, normal = terrain_frame(gamma, d)
    gvec = np.zeros(d)
    gvec[-1] = -g0
    h = [T * s_s[q] / Nk for q in range(Nph)]

    def row(sym, width, i):
        return sym[i * width:(i + 1) * width]

    C = lambda k: row(c_s, d, k)
    Cd = lambda k: row(cd_s, d, k)
    Th = lambda k: row(th_s, nr, k)
    Thd = lambda k: row(thd_s, nr, k)
    free_id = -np.ones((N + 1, L), int)  # index into p_free of each unpinned (knot, leg)
    i = 0
    for l in range(L):
        for k in range(N + 1):
            if hold[k, l] < 0:
                free_id[k, l] = i
                i += 1
    sw_id = {kl: i for i, kl in enumerate(swing_kl)}
    st_id = {kl: i for i, kl in enumerate(stance_kl)}

    def foothold(j):  # a point of the slope: tangential (, lateral) coordinates, sigma = 0
        a = row(fh_s, d - 1, j)
        return sum(a[i] * tangents[i] for i in range(d - 1))

    def Pf(k, l):
        return foothold(hold[k, l]) if hold[k, l] >= 0 else row(pf_s, d, free_id[k, l])

    def F(k, l):
        return row(f_s, d, st_id[(k, l)]) if stance[k, l] else None

    def Pd(k, l):
        return row(pd_s, d, sw_id[(k, l)]) if not stance[k, l] else ca.DM.zeros(d)

    G_rows = _Constraints()
    add, row_groups = G_rows.add, G_rows.groups

    add("timings", ca.sum1(s_s), 1.0, 1.0)  # eq. 30c
    add("gauge", ca.dot(tangents[0], C(0)), 0.0, 0.0)
    if d == 3:
        add("gauge", C(0)[1], 0.0, 0.0)
    for k in range(N):  # eq. 32 (forward Euler)
        hk = h[k // Nk]
        fk = [(l, F(k, l)) for l in range(L) if stance[k, l]]
        fsum = sum((f for _, f in fk), ca.DM.zeros(d))
        tau = sum((cross(Pf(k, l) - C(k), f, d) for l, f in fk), ca.DM.zeros(1 if d == 2 else 3))
        add("dyn", C(k + 1) - C(k) - hk * Cd(k), 0.0, 0.0)
        add("dyn", Cd(k + 1) - Cd(k) - hk * (fsum / m + gvec), 0.0, 0.0)  # eq. 32a
        add("dyn", Th(k + 1) - Th(k) - hk * Thd(k), 0.0, 0.0)
        if d == 2:
            add("dyn", Thd(k + 1) - Thd(k) - hk * float(Iinv[0, 0]) * tau, 0.0, 0.0)
        else:
            R = rotation(Th(k), d)
            w0 = body_rate(Th(k), Thd(k), d)
            w1 = body_rate(Th(k + 1), Thd(k + 1), d)
            wdot = ca.mtimes(Iinv, R.T @ tau - cross(w0, ca.mtimes(Iner, w0), d))
            add("dyn", w1 - w0 - hk * wdot, 0.0, 0.0)  # eq. 32b in the base frame
        for l in range(L):  # swing-foot kinematics (stance: p_{k+1} = p_k by construction)
            if not stance[k, l]:
                add("dyn", Pf(k + 1, l) - Pf(k, l) - hk * Pd(k, l), 0.0, 0.0)
    # eq. 31: periodic task constraints
    add("task", C(N) - C(0) - v * T * tangents[0], 0.0, 0.0)
    add("task", Th(N) - Th(0), 0.0, 0.0)
    for l in range(L):
        if hold[N, l] >= 0 and hold[0, l] >= 0:  # two footholds: in-plane coordinates only
            if hold[N, l] != hold[0, l]:
                a, b = row(fh_s, d - 1, hold[N, l]), row(fh_s, d - 1, hold[0, l])
                shift = ca.vertcat(v * T, *([0.0] * (d - 2)))
                add("task", a - b - shift, 0.0, 0.0)
        else:
            add("task", Pf(N, l) - Pf(0, l) - v * T * tangents[0], 0.0, 0.0)
    _posture_rows(add, model, cfg, N, L, d, normal, gamma, C, Cd, Th, Thd, Pf)
    for k in range(N):
        RT = rotation(Th(k), d).T
        for l in range(L):
            if not stance[k, l]:  # swing-foot speed relative to the base (base frame)
                add("foot_speed", ca.mtimes(RT, Pd(k, l) - Cd(k)), -vf, vf)
    for k in range(N):  # eq. 33, 35a on stance feet
        for l in range(L):
            if stance[k, l]:
                fn = ca.dot(normal, F(k, l))
                for tv in tangents:
                    ft = ca.dot(tv, F(k, l))
                    add("friction", ft - model.mu * fn, -inf, 0.0)
                    add("friction", ft + model.mu * fn, 0.0, inf)
                add("unilateral", fn, 0.0, inf)
    for k in range(N + 1):  # eq. 35b on free foot positions (footholds lie on the slope)
        for l in range(L):
            if hold[k, l] < 0 and k < N:
                add("clearance", ca.dot(normal, Pf(k, l)), 0.0, inf)

    J_rep, J_int = _objective(objective, model, cfg, h, C, Cd, Th, Thd, Pf, F, v, gamma)
    # the reduced vector in the full transcription's layout
    flay, n_full = full_layout(model, cfg)
    zeros = ca.DM.zeros(d)
    full = ca.vertcat(c_s, cd_s, th_s, thd_s,
                      *[Pf(k, l) for k in range(N + 1) for l in range(L)],
                      *[Pd(k, l) if not stance[k, l] else zeros for k in range(N) for l in range(L)],
                      *[F(k, l) if stance[k, l] else zeros for k in range(N) for l in range(L)],
                      s_s)
    assert full.shape[0] == n_full
    expand_fn = ca.Function("gait_expand", [x, P], [full])
    gexpr, lbg, ubg = G_rows.stacked()
    nlp = {"x": x, "p": P, "f": J_int, "g": gexpr}
    opts = dict(solver_opts or {})
    # MUMPS ordering AMD: its analysis runs once per solve and dominates a warm-started solve of a
    # few iterations (ANYmal: 0.041 -> 0.036 s, half-cheetah 0.011 -> 0.008 s vs the default)
    ip = {"print_level": 0, "max_iter": 3000, "tol": 1e-6, "mu_strategy": "adaptive", "sb": "yes",
          "mumps_pivot_order": 0}
    ip.update(opts.pop("ipopt", {}))
    base = {"ipopt": ip, "print_time": False, "expand": True}
    base.update(opts)
    solver = ca.nlpsol("gait_nlp", "ipopt", nlp, base)
    cost_fn = ca.Function("gait_cost", [x, P], [J_rep, J_int])
    return GaitNLP(model=model, objective=objective, mode="gait", cfg=cfg, solver=solver,
                   layout=layout, n_x=int(x.shape[0]), lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg,
                   row_groups=row_groups, discrete=[False] * int(x.shape[0]), cost_fn=cost_fn,
                   solver_opts=solver_opts or {}, gait_pattern=G.copy(), full=flay, n_full=n_full,
                   expand_fn=expand_fn, structure=st)


def _objective(objective, model, cfg, h, C, Cd, Th, Thd, Pf, F, v, gamma):
    """(reported, internal) cost of eq. 36-38 with forward-Euler quadrature over the N knots.

    F(k, l) may return None for a foot that carries no force (the fixed-gait NLP's swing feet).
    """
    d, L, m, g0 = model.dim, model.n_legs, model.mass, model.g
    Nk = cfg.knots_per_phase
    N = cfg.n_phases * Nk
    tangents, normal = terrain_frame(gamma, d)
    wscale = 1.0 / (m * g0) ** 2
    J1 = 0
    for k in range(N):  # eq. 36
        fk = [F(k, l) for l in range(L)]
        fk = [f for f in fk if f is not None]
        if fk:
            J1 += h[k // Nk] * sum(ca.sumsqr(f) for f in fk)
    if objective == "J1":
        return J1, J1 * wscale
    terms = 0
    for k in range(N):
        vt = ca.dot(tangents[0], Cd(k))
        vn = ca.dot(normal, Cd(k))
        if objective == "J2":  # eq. 37 (scaled by 1e6 as in the thesis)
            if d == 2:
                att = (Th(k)[0] - gamma) ** 2 + ca.sumsqr(Thd(k))
            else:
                att = ca.sumsqr(Th(k) - ca.vertcat(0, -gamma, 0)) + ca.sumsqr(Thd(k))
            terms += h[k // Nk] * ((vt - v) ** 2 + vn ** 2 + att)
        else:  # J3, eq. 38
            lat = 0
            if d == 3:
                RT = rotation(Th(k), d).T
                for l in range(L):
                    lat += (ca.mtimes(RT, Pf(k, l) - C(k))[1] - model.nominal_feet[l][1]) ** 2
            theta_ref = ca.vertcat(*aligned_pitch(gamma, d))
            terms += h[k // Nk] * ((vt - v) ** 2 + vn ** 2 + ca.sumsqr(Th(k) - theta_ref)
                                   + ca.sumsqr(Thd(k)) + lat)
    if objective == "J2":
        return cfg.j2_scale * terms, terms + cfg.force_regularization * J1 * wscale
    J_rep = cfg.j3_w1 * J1 + cfg.j3_w2 * terms
    # internal: eq. 38 itself, scaled so that its force part is J1 / (m g)^2 (order 1); J_rep / w2
    # was ~1e-4 at the optimum, below IPOPT's tol, and stopped warm-started solves early
    return J_rep, J_rep * wscale / cfg.j3_w1


# --------------------------------------------------------------------------------------------
# initial guesses


def random_initial_guess(prob: GaitProblem, v: float, T: float, slope_rad: float,
                         rng: np.random.Generator, gait_pattern=None, spread: str = "task") -> np.ndarray:
    """A random point. spread="task": every variable drawn uniformly in a box around the task's
    motion range (Bonmin restarts); spread="bounds": uniform within the variable bounds (positions
    within the stride +- 1 m), the thesis's "random initialisation" baseline of ch. 9.4.3.

    The phase fractions are random (>= s_min, summing to 1); the binaries random in {0, 1}.
    """
    if spread == "bounds":
        lo, hi = prob.lbx.copy(), prob.ubx.copy()
        span = abs(v) * T + 1.0
        lo = np.where(np.isfinite(lo), lo, -span)
        hi = np.where(np.isfinite(hi), hi, span)
        x0 = rng.uniform(lo, hi)
        s = rng.dirichlet(np.ones(prob.cfg.n_phases))
        prob.put(x0, "phase_fractions", prob.cfg.min_phase_fraction
                 + s * (1 - prob.cfg.n_phases * prob.cfg.min_phase_fraction))
        if "gait_pattern" in prob.layout:
            prob.put(x0, "gait_pattern", (rng.random((prob.model.n_legs, prob.cfg.n_phases)) < 0.5))
        return x0
    m, cfg = prob.model, prob.cfg
    d, L, N = m.dim, m.n_legs, prob.n_knots
    tang, normal = terrain_frame(slope_rad, d, np)
    traj = {}
    h0 = m.nominal_height
    span = v * T
    s_along = rng.uniform(-0.2, span + 0.2, size=(N + 1,))
    c = s_along[:, None] * tang[0][None, :] + rng.uniform(h0 - 0.1, h0 + 0.1, (N + 1, 1)) * normal[None, :]
    if d == 3:
        c[:, 1] += rng.uniform(-0.05, 0.05, N + 1)
    traj["c"] = c
    traj["c_dot"] = rng.uniform(-1, 1, (N + 1, d)) + v * tang[0]
    nr = m.n_rot
    th = rng.uniform(-0.2, 0.2, (N + 1, nr))
    th += np.array(aligned_pitch(slope_rad, d))[None, :]
    traj["Theta"] = th
    traj["Theta_dot"] = rng.uniform(-1, 1, (N + 1, nr))
    feet = c[:, None, :] + m.nominal_feet[None, :, :] + rng.uniform(-1, 1, (N + 1, L, d)) * m.box_half
    traj["p"] = feet
    traj["p_dot"] = rng.uniform(-1, 1, (N, L, d)) * m.foot_speed_max * 0.5
    fz = rng.uniform(0, 2 * m.mass * m.g / L, (N, L))
    f = rng.uniform(-0.3, 0.3, (N, L, d)) * fz[..., None]
    f += fz[..., None] * normal[None, None, :]
    traj["f"] = f
    s = rng.dirichlet(np.ones(cfg.n_phases))
    s = cfg.min_phase_fraction + s * (1 - cfg.n_phases * cfg.min_phase_fraction)
    traj["phase_fractions"] = s
    if "gait_pattern" in prob.layout:
        traj["gait_pattern"] = (rng.random((L, cfg.n_phases)) < 0.5).astype(float) \
            if gait_pattern is None else np.asarray(gait_pattern, float)
    x0 = prob.pack(traj, slope_rad)
    return np.clip(x0, prob.lbx, prob.ubx)


# --------------------------------------------------------------------------------------------
# solving

QUIET_BONMIN = True  # Bonmin prints NLP0014I lines whatever its log levels: silence fd 1 meanwhile


@contextlib.contextmanager
def _quiet_fd(active: bool):
    if not active:
        yield
        return
    import sys
    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


@dataclass
class GaitSolveResult:
    status: str
    success: bool
    cost: float  # the reported (thesis-scaled) objective
    gait_pattern: np.ndarray | None
    phase_durations: np.ndarray | None
    x: np.ndarray
    trajectory: dict
    wall_time: float
    iterations: int
    lam_g: np.ndarray | None = None
    lam_x: np.ndarray | None = None


SUCCESS_STATUSES = {"Solve_Succeeded", "Solved_To_Acceptable_Level", "SUCCESS", "success"}


def _status_ok(stats: dict, solver_kind: str) -> tuple[str, bool]:
    st = str(stats.get("return_status", "unknown"))
    ok = bool(stats.get("success", False))
    if solver_kind == "bonmin":
        ok = ok or st in ("SUCCESS", "success")
    return st, ok or st in SUCCESS_STATUSES


def solve(prob: GaitProblem, v: float, T: float, slope_rad: float, x0: np.ndarray,
          gait_pattern=None, lam_g0=None, lam_x0=None) -> GaitSolveResult:
    """Solve the MINLP (Bonmin) or the fixed-gait NLP (IPOPT) for task (v, T, gamma)."""
    p = prob.params(v, T, slope_rad)
    if prob.mode == "fixed":
        if gait_pattern is None:
            raise ValueError("fixed-gait TO needs gait_pattern")
        lbx, ubx, lbg, ubg = prob.bounds_for_gait(gait_pattern, slope_rad)
    else:  # the MINLP, or a GaitNLP built for its one pattern
        if prob.mode == "gait" and gait_pattern is not None and not np.array_equal(
                np.asarray(gait_pattern, int).reshape(prob.gait_pattern.shape), prob.gait_pattern):
            raise ValueError("this GaitNLP was built for another gait pattern")
        lbx, ubx, lbg, ubg = prob.lbx, prob.ubx, prob.lbg, prob.ubg
    x0 = np.clip(np.asarray(x0, float), lbx, ubx)
    kw = dict(x0=x0, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    if lam_g0 is not None:
        kw["lam_g0"] = lam_g0
    if lam_x0 is not None:
        kw["lam_x0"] = lam_x0
    t0 = time.perf_counter()
    try:
        with _quiet_fd(prob.mode == "minlp" and QUIET_BONMIN):
            sol = prob.solver(**kw)
        err = None
    except RuntimeError as e:  # bonmin raises on some infeasible trees
        sol, err = None, str(e)
    wall = time.perf_counter() - t0
    kind = "bonmin" if prob.mode == "minlp" else "ipopt"  # "fixed" / "gait": IPOPT
    if sol is None:  # (no stats: the solver may have stopped before setting up)
        return GaitSolveResult(status=f"error: {err[-300:]}", success=False, cost=np.inf,
                               gait_pattern=None, phase_durations=None, x=x0, trajectory={},
                               wall_time=wall, iterations=0)
    stats = prob.solver.stats()
    status, ok = _status_ok(stats, kind)
    x = np.asarray(sol["x"]).ravel()
    traj = prob.trajectory(x, p)
    if prob.mode == "fixed":
        traj["gait_pattern"] = np.asarray(gait_pattern, int).reshape(prob.model.n_legs, prob.cfg.n_phases)
    cost = float(prob.cost_fn(x, p)[0])
    iters = int(stats.get("iter_count", 0) or 0)
    durations = traj["phase_fractions"] * T
    traj["phase_durations"] = durations
    traj["t"] = np.concatenate([[0.0], np.cumsum(np.repeat(durations / prob.cfg.knots_per_phase,
                                                           prob.cfg.knots_per_phase))])
    return GaitSolveResult(status=status, success=ok, cost=cost,
                           gait_pattern=traj["gait_pattern"], phase_durations=durations, x=x,
                           trajectory=traj, wall_time=wall, iterations=iters,
                           lam_g=np.asarray(sol["lam_g"]).ravel(), lam_x=np.asarray(sol["lam_x"]).ravel())


# --------------------------------------------------------------------------------------------
# per-process cache: restarts only re-solve with new x0 and (v, T, gamma)

_CACHE: dict = {}


def cached_problem(model: SingleRigidBodyModel, objective: str, mode: str,
                   cfg: GaitFormulationConfig | None = None, solver_opts: dict | None = None,
                   pattern_cuts: list | None = None, cut_key=None) -> GaitProblem:
    cfg = cfg or GaitFormulationConfig()
    key = (model.name, objective, mode, repr(cfg), repr(sorted((solver_opts or {}).items())), cut_key)
    if key not in _CACHE:
        _CACHE[key] = build_gait_problem(model, objective, mode, cfg, solver_opts, pattern_cuts)
    return _CACHE[key]


def parametric_gait_nlp(model: SingleRigidBodyModel, objective: str,
                        cfg: GaitFormulationConfig | None = None,
                        solver_opts: dict | None = None) -> GaitProblem:
    """One NLP per robot, objective and phase count with the contact pattern as a parameter:
    the full transcription of eq. 30-38 where Lambda enters only through variable and row bounds
    (GaitProblem.bounds_for_gait: f = 0 on a swinging foot, p_dot = 0 and sigma = 0 on a stance
    foot, the swing-speed rows relaxed), so every pattern re-solves the same IPOPT instance.
    Built once per process (cached); the gait searches (pipeline.gait.local_search) use it."""
    return cached_problem(model, objective, "fixed", cfg, solver_opts)


def cached_gait_nlp(model: SingleRigidBodyModel, objective: str, gait_pattern,
                    cfg: GaitFormulationConfig | None = None,
                    solver_opts: dict | None = None) -> GaitNLP:
    """Per-process cache of the fixed-gait NLP per (model, objective, gait pattern, options);
    (v, T, gamma) stay parameters, so tasks and restarts re-solve it without rebuilding."""
    cfg = cfg or GaitFormulationConfig()
    G = np.asarray(gait_pattern, int)
    key = (model.name, objective, "gait", repr(cfg), repr(sorted((solver_opts or {}).items())),
           G.shape, tuple(G.ravel()))
    if key not in _CACHE:
        _CACHE[key] = build_gait_nlp(model, objective, G, cfg, solver_opts)
    return _CACHE[key]
