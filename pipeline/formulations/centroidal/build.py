"""The built NLP (`BuiltNLP`: symbolic NLP, bounds, variable index, per-side views) and
`build_nlp`, which assembles the named pieces of eq. 11-21 for one horizon shape."""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from pipeline.checks import check_range
from pipeline.formulations.centroidal.config import (N_PHASES, NX_FULL, NX_LIN, SIDES, FormulationConfig,
                                                     HorizonShape, other)
from pipeline.formulations.centroidal.contacts import contact_forces, friction_generators, generator_weights
from pipeline.formulations.centroidal.costs import local_objective_terms, running_cost
from pipeline.formulations.centroidal.dynamics import euler_dynamics
from pipeline.formulations.centroidal.kinematics import (com_height_band, com_polytopes, footstep_on_patch,
                                                         relative_footstep, step_width)
from pipeline.formulations.centroidal.problem import parameter_layout
from pipeline.formulations.centroidal.relaxation import (angular_relaxation, junction_angular_momentum,
                                                         relaxed_angular_momentum)
from pipeline.formulations.centroidal.variables import Cons, Foot, Vars, duration_variables, rot3, state_bounds
from pipeline.kinematics.polytopes import KinematicPolytopes
from pipeline.robots.talos import RobotModel


@dataclass
class BuiltNLP:
    shape: HorizonShape
    cfg: FormulationConfig
    robot: RobotModel
    nlp: dict  # {'x','p','f','g'}
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    var_index: dict  # name -> (offset, rows, cols)
    step_info: list  # per step dict: model, swing, n_contacts per phase, names
    build_time: float
    g_tags: list
    polytopes: KinematicPolytopes = None  # values of the polytope parameters (eq. 15-16)
    param_layout: tuple = None  # (name -> (offset, size), size) of the parameter vector
    side_map: dict = field(default_factory=lambda: {s: s for s in SIDES})  # world foot -> NLP foot label
    solvers: dict = field(default_factory=dict)  # cached casadi nlpsol Functions (shared by views)

    def for_swing(self, first_swing: str) -> "BuiltNLP":
        """This NLP with the execution step swinging `first_swing`: a view that shares the
        symbolic NLP, its derivatives and solvers, with names and step info in world feet."""
        check_range("first_swing", first_swing, choices=SIDES)
        if first_swing == self.shape.first_swing:
            return self
        to_world = {self.side_map[s]: other(s) for s in SIDES}  # NLP label -> world foot of the view
        w2w = {w: to_world[self.side_map[w]] for w in SIDES}  # this object's world foot -> the view's
        def rename(name):
            return name[:-1] + w2w[name[-1]] if name[-2:] in ("_L", "_R") else name
        steps = [dict(info, swing=w2w[info["swing"]],
                      phases=[dict(ph, contacts=[w2w[c] for c in ph["contacts"]]) for ph in info["phases"]])
                 for info in self.step_info]
        return replace(self, shape=replace(self.shape, first_swing=first_swing),
                       var_index={rename(k): v for k, v in self.var_index.items()},
                       g_tags=[(rename(t), n) for t, n in self.g_tags], step_info=steps,
                       side_map={w: lab for lab, w in to_world.items()})

    @property
    def n_x(self) -> int:
        return len(self.lbx)

    @property
    def n_g(self) -> int:
        return len(self.lbg)

    def shift_duals(self, prev: "BuiltNLP", lam_g: np.ndarray, lam_x: np.ndarray):
        """Multipliers of `prev`'s solution shifted by one step (step j+1 -> j, last step
        repeated), when every step of both NLPs has the same block layout (baseline); else None."""
        a, b = prev.step_info, self.step_info
        if len(a) != len(b) or lam_g is None or lam_x is None:
            return None
        sizes = lambda info: (info["x_end"] - info["x_start"], info["g_end"] - info["g_start"])
        if len({sizes(i) for i in a + b}) != 1:
            return None
        src = list(range(1, len(a))) + [len(a) - 1]
        lg = np.concatenate([lam_g[a[j]["g_start"]:a[j]["g_end"]] for j in src])
        lx = np.concatenate([lam_x[a[j]["x_start"]:a[j]["x_end"]] for j in src])
        if lg.size != self.n_g or lx.size != self.n_x:
            return None
        return lg, lx

    def get_forces(self, x: np.ndarray, tag: str, side: str) -> np.ndarray:
        """Patch-frame forces (n_pts, 3) of foot `side` at knot `tag` from the primal vector."""
        if f"w_{tag}_{side}" in self.var_index:
            return self.get(x, f"w_{tag}_{side}") @ friction_generators(self.cfg.pyramid_mu).T
        return self.get(x, f"f_{tag}_{side}")

    def put_forces(self, x: np.ndarray, tag: str, side: str, f_hat: np.ndarray) -> None:
        if f"w_{tag}_{side}" in self.var_index:
            self.put(x, f"w_{tag}_{side}", generator_weights(f_hat, self.cfg.pyramid_mu))
        else:
            self.put(x, f"f_{tag}_{side}", f_hat)

    def parameter(self, P: np.ndarray, name: str) -> np.ndarray:
        """The value of parameter `name` in the packed vector P (what the NLP was solved with)."""
        o, size = self.param_layout[0][name]
        return np.asarray(P[o:o + size], float).copy()

    def get(self, x: np.ndarray, name: str) -> np.ndarray:
        o, r, c = self.var_index[name]
        v = np.asarray(x[o:o + r * c]).reshape(-1)
        return v.reshape(r, c) if c > 1 else v

    def put(self, x: np.ndarray, name: str, value) -> None:
        o, r, c = self.var_index[name]
        x[o:o + r * c] = np.broadcast_to(np.asarray(value, float), (r, c) if c > 1 else (r,)).reshape(-1)


def contacts_of_phase(model: str, swing: str, phase: int) -> list[str]:
    """Feet in contact in phase (0 pre-swing DS, 1 swing SS, 2 post-landing DS), stance foot first:
    every step then orders its blocks by role, so a step's multipliers carry over to the step
    that swings the same foot in the next cycle (`BuiltNLP.shift_duals`)."""
    stance = other(swing)
    return [stance] if phase == 1 else [stance, swing]


def build_nlp(shape: HorizonShape, cfg: FormulationConfig, robot: RobotModel,
              polytopes: KinematicPolytopes) -> BuiltNLP:
    """Assemble the NLP (eq. 11) for one horizon shape. The symbolic NLP always swings its foot
    "L" first; another first swing is a view of it (`BuiltNLP.for_swing`). The polytopes enter as
    parameters (their values travel with the BuiltNLP into `pack_parameters`)."""
    if shape.first_swing != "L":
        return build_nlp(replace(shape, first_swing="L"), cfg, robot, polytopes).for_swing(shape.first_swing)
    t0 = time.perf_counter()
    n_com = max(len(polytopes.com(s).b) for s in SIDES)
    n_foot = max(len(polytopes.foot(s).b) for s in SIDES)
    lay, n_p = param_layout = parameter_layout(shape.n_steps, shape.terminal, n_com, n_foot,
                                               cfg.steep_single_support is not None)
    P = ca.SX.sym("p", n_p)
    par = {k: P[o:o + s] for k, (o, s) in lay.items()}
    V, C = Vars(), Cons()
    Nk = cfg.knots_per_phase
    m, g0 = robot.mass, robot.gravity
    grav = ca.DM([0, 0, -g0])
    offsets = robot.contact_offsets
    cost = 0
    step_info = []

    # feet: side -> Foot (position and rotation expressions of the foot's current placement)
    feet = {s: Foot(par[f"foot_pos_{s}"], rot3(par[f"foot_rot_{s}"])) for s in SIDES}
    G = ca.DM(friction_generators(cfg.pyramid_mu))
    pred = cfg.prediction_settings(shape.method)  # thesis ch. 5.2 or our extension
    x_prev = par["x_init"]  # eq. 11b: x_0 = x_init
    L_rel = x_prev[6:9]  # angular momentum carried into a relaxed prediction step (mf2-L/mf3-L)
    for j in range(shape.n_steps):
        model = shape.step_model(j)
        swing = shape.swing_side(j)
        stance = other(swing)
        nx = NX_FULL if model == "centroidal" else NX_LIN
        point_feet = model == "mf3"
        n_pts = 1 if point_feet else 4
        info = {"model": model, "swing": swing, "nx": nx, "n_pts": n_pts, "phases": [],
                "x_start": V.n, "g_start": sum(n for _, n in C.tags)}
        # --- variables ------------------------------------------------------------------------
        T, fixed_T = duration_variables(V, cfg, j, model)
        if model == "centroidal" and cfg.steep_single_support is not None:  # ours: the per-step bound
            C.add(T[1] - par[f"ss_min_{j}"], 0.0, np.inf, f"ssmin_{j}")
        p_land = V.add(f"p_{j}", 3)  # footstep of step j (centre of the foot)
        R_land = rot3(par[f"rot_{j}"])
        land = Foot(p_land, R_land)
        # --- contact constraints on the footstep (eq. 14) --------------------------------------
        footstep_on_patch(C, cfg, robot, p_land, R_land, par[f"A_{j}"], par[f"b_{j}"], par[f"d_{j}"], j,
                           point_feet)
        # --- relative footstep polytope (eq. 15) ------------------------------------------------
        relative_footstep(C, par, n_foot, swing, p_land, feet[stance], j)
        if cfg.max_step_width > 0:  # ours
            step_width(C, cfg.max_step_width, p_land, feet[stance], j)
        for q in range(N_PHASES):
            contacts = contacts_of_phase(model, swing, q)
            tau = T[q] / Nk
            ph = {"contacts": contacts, "fixed_T": fixed_T[q] if fixed_T else None}
            info["phases"].append(ph)
            for k in range(Nk):
                tag = f"{j}_{q}_{k}"
                X = V.add(f"x_{tag}", nx, *state_bounds(cfg, nx))
                fmax = cfg.force_max * (4 if point_feet else 1)  # a point foot carries 4 corners
                F, W = contact_forces(V, C, cfg, contacts, n_pts, fmax, tag, G)  # eq. 18 + force bounds
                # positions / rotations of feet in contact in this phase
                geo = {s: land if (s == swing and q == 2) else feet[s] for s in contacts}
                # c_ddot lifted into its own variables, tied to the forces by a linear row: the
                # same NLP (same IPOPT iterates), but eq. 12's tau |c_ddot|^2 and eq. 17b's
                # tau c_ddot no longer put a dense (weights x weights) block per knot in the
                # Lagrangian Hessian (PS1 N_k 8: 51k instead of 182k instructions, IPOPT
                # time per iteration -20 to -30 %)
                A = V.add(f"a_{tag}", 3)
                x_next, acc, world = euler_dynamics(model, x_prev, F, W, geo, tau, m, grav, offsets, point_feet, G, A)
                C.add(A - acc, 0.0, 0.0, f"acc_{tag}")  # c_ddot = sum f / m + g
                acc = A
                C.add(X - x_next, 0.0, 0.0, f"dyn_{tag}")  # eq. 17 (and 17a-b only for mf)
                # CoM polytopes of every foot in contact (eq. 16), on the new knot
                com_polytopes(C, par, n_com, X[:3], geo, tag)
                if model != "centroidal":
                    com_height_band(C, pred.com_height, X[:3], feet[stance], f"mfz_{tag}")
                elif cfg.bound_com_height:  # REFERENCE: 0.6-0.8 m above the stance foot
                    com_height_band(C, cfg.com_height, X[:3], feet[stance], f"comz_{tag}")
                if model == "centroidal" and cfg.bound_L_rate:  # REFERENCE: |dL/dt| <= L_rate_max
                    dL = X[6:9] - x_prev[6:9]  # linear in (L, T): |L_{k+1} - L_k| <= L_rate_max tau
                    C.add(ca.vertcat(dL - cfg.L_rate_max * tau, -dL - cfg.L_rate_max * tau), -np.inf, 0.0,
                          f"Lrate_{tag}")
                # running cost (eq. 12 / 19) and the relaxation (eq. 20-21)
                cost = cost + running_cost(model, tau, acc, X, nx)  # eq. 12 sums knots k = 1..N_k
                if model in ("mf2", "mf3"):
                    fs = cfg.force_scale * (4 if point_feet else 1)
                    J_psi, torque_n = angular_relaxation(V, C, cfg, x_prev[:3], world, tau, tag, force_scale=fs,
                                                         weight=pred.psi_weight)
                    cost = cost + J_psi
                    if pred.relaxed_L:
                        L_rel, J_L = relaxed_angular_momentum(V, C, cfg, L_rel, torque_n, tau, tag,
                                                               cfg.lever_scale * fs)
                        cost = cost + J_L
                x_prev = X
                if model == "centroidal":
                    L_rel = X[6:9]
        if j == 0 and shape.n_steps > 1 and pred.junction_L_zero:
            junction_angular_momentum(C, x_prev, j)
        feet[swing] = land
        info["x_end"], info["g_end"] = V.n, sum(n for _, n in C.tags)
        step_info.append(info)
    if shape.terminal == "local_objective":
        # the shape has one step (checked in HorizonShape): T, p_land are the execution step's
        cost = cost + local_objective_terms(C, cfg, x_prev, p_land, ca.vertcat(*T), par)
    else:  # terminal cost (eq. 13)
        w = ca.DM(cfg.terminal_weights)
        e = x_prev[:3] - par["goal"]
        cost = cost + ca.dot(w, e * e)

    x_all = ca.vertcat(*V.syms)
    g_all = ca.vertcat(*C.g)
    nlp = {"x": x_all, "p": P, "f": cost, "g": g_all}
    built = BuiltNLP(shape=shape, cfg=cfg, robot=robot, nlp=nlp,
                     lbx=np.concatenate(V.lb), ubx=np.concatenate(V.ub),
                     lbg=np.concatenate(C.lb), ubg=np.concatenate(C.ub), var_index=V.index,
                     step_info=step_info, build_time=time.perf_counter() - t0, g_tags=C.tags,
                     polytopes=polytopes, param_layout=param_layout)
    return built
