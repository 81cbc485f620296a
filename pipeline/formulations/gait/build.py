"""Building the gait problems (thesis ch. 9.3.2, "Transcription to a MINLP"): the full
transcription of eq. 30-38 (`build_gait_problem`: the MINLP solved by Bonmin, or the fixed-gait NLP
whose pattern enters through bounds) and the fixed-gait NLP specialised to one pattern
(`build_gait_nlp`, ch. 9.4.3 "TO with the gait pattern"). Both write their rows with the same
dynamics, contact, kinematics and cost functions over a `Knots` view of their variables.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from pipeline.checks import ConfigError
from pipeline.formulations.gait.config import GaitFormulationConfig, check_mode, check_objective
from pipeline.formulations.gait.contacts import (clearance_rows, complementarity_rows,
                                                 foot_structure, friction_rows, pattern_cut_rows,
                                                 stance_force_rows, unilateral_rows)
from pipeline.formulations.gait.costs import objective_costs
from pipeline.formulations.gait.dynamics import (cycle_rows, foot_return, newton_euler_rows,
                                                 periodic_task_rows)
from pipeline.formulations.gait.geometry import terrain_frame
from pipeline.formulations.gait.kinematics import kinematic_rows, posture_rows, swing_speed_rows
from pipeline.formulations.gait.problem import GaitNLP, GaitProblem
from pipeline.formulations.gait.variables import (ConstraintRows, Knots, VariableBlocks,
                                                  body_state_variables, full_layout, make_knots,
                                                  pdot_bound, phase_fraction_variables,
                                                  task_parameters)
from pipeline.robots.srb import SingleRigidBodyModel

IPOPT_DEFAULTS = {"print_level": 0, "max_iter": 3000, "tol": 1e-6, "mu_strategy": "adaptive",
                  "sb": "yes"}
# B-BB: nonlinear branch-and-bound, the thesis's MINLP algorithm (ch. 9.4.1, there KNITRO's);
# Bonmin's other algorithms assume a convex MINLP. variable_selection=most-fractional segfaults in
# Bonmin 1.8 here: keep its default.
BONMIN_DEFAULTS = {"algorithm": "B-BB", "print_level": 0, "bb_log_level": 0, "nlp_log_level": 0,
                   "time_limit": 600.0, "max_iter": 3000, "tol": 1e-6,
                   "allowable_fraction_gap": 0.01}


def ipopt_solver(name: str, nlp: dict, solver_opts: dict | None, **ipopt_options):
    """IPOPT on `nlp` with IPOPT_DEFAULTS, then ipopt_options, then solver_opts["ipopt"]."""
    opts = dict(solver_opts or {})
    ip = {**IPOPT_DEFAULTS, **ipopt_options}
    ip.update(opts.pop("ipopt", {}))
    base = {"ipopt": ip, "print_time": False, "expand": True}
    base.update(opts)
    return ca.nlpsol(name, "ipopt", nlp, base)


def bonmin_solver(nlp: dict, discrete: list, solver_opts: dict | None):
    """Bonmin on `nlp` with BONMIN_DEFAULTS, then solver_opts["bonmin"]."""
    opts = dict(solver_opts or {})
    bon = dict(BONMIN_DEFAULTS)
    bon.update(opts.pop("bonmin", {}))
    base = {"discrete": discrete, "bonmin": bon, "print_time": False, "expand": True}
    base.update(opts)
    return ca.nlpsol("gait_minlp", "bonmin", nlp, base)


# --------------------------------------------------------------------------------------------
# the full transcription


def _full_variables(V: VariableBlocks, model: SingleRigidBodyModel, cfg: GaitFormulationConfig,
                    mode: str) -> dict:
    """Body state, every foot's position, velocity and force at every knot, the phase fractions
    and (MINLP) the gait pattern Lambda (n_legs x N_ph, relaxed to [0, 1], eq. 28)."""
    d, L, N = model.dim, model.n_legs, cfg.n_phases * cfg.knots_per_phase
    syms = dict(zip(("c", "c_dot", "Theta", "Theta_dot"), body_state_variables(V, model, N)))
    syms["p"] = V.add("p", (N + 1, L, d), -np.inf, np.inf)
    syms["p_dot"] = V.add("p_dot", (N, L, d), -pdot_bound(model), pdot_bound(model))
    syms["f"] = V.add("f", (N, L, d), -model.f_max, model.f_max)
    syms["phase_fractions"] = phase_fraction_variables(V, cfg)
    if mode == "minlp":
        syms["gait_pattern"] = V.add("gait_pattern", (L, cfg.n_phases), 0.0, 1.0)
    return syms


def _element_view(sym, shape):
    """at(*idx): the elements sym[idx] of a flat symbol read as a row-major array, as a column."""
    arr = np.arange(int(np.prod(shape))).reshape(shape)
    return lambda *idx: sym[[int(i) for i in arr[idx].ravel()]]


def _full_knots(model, cfg, P, syms) -> Knots:
    d, nr, L = model.dim, model.n_rot, model.n_legs
    N = cfg.n_phases * cfg.knots_per_phase
    body = (_element_view(syms["c"], (N + 1, d)), _element_view(syms["c_dot"], (N + 1, d)),
            _element_view(syms["Theta"], (N + 1, nr)),
            _element_view(syms["Theta_dot"], (N + 1, nr)))
    return make_knots(model, cfg, P, body, syms["phase_fractions"],
                      Pf=_element_view(syms["p"], (N + 1, L, d)),
                      Pd=_element_view(syms["p_dot"], (N, L, d)),
                      F=_element_view(syms["f"], (N, L, d)))


def _full_rows(add, kn: Knots, phase_fractions, lam, pattern_cuts) -> None:
    """eq. 30c-35 on every foot; lam(l, q) (MINLP): the complementarity eq. 35c-d as big-M rows;
    without lam (fixed mode) GaitProblem.bounds_for_gait imposes it for one pattern."""
    legs = range(kn.model.n_legs)
    every_leg = lambda k: legs
    cycle_rows(add, kn, phase_fractions)
    newton_euler_rows(add, kn, loaded=every_leg, moving=every_leg)
    periodic_task_rows(add, kn)
    posture_rows(add, kn)
    kinematic_rows(add, kn)
    swing_speed_rows(add, kn, every_leg, lam)
    friction_rows(add, kn)
    clearance_rows(add, kn, every_leg)  # fixed mode: = 0 on stance, via bounds
    if lam is None:
        unilateral_rows(add, kn)
    else:
        complementarity_rows(add, kn, lam, pdot_bound(kn.model))
        pattern_cut_rows(add, lam, kn.model.n_legs, kn.cfg.n_phases, pattern_cuts)


def _discrete_flags(layout: dict, n_x: int) -> list:
    discrete = [False] * n_x
    if "gait_pattern" in layout:
        o, shp = layout["gait_pattern"]
        for i in range(o, o + int(np.prod(shp))):
            discrete[i] = True
    return discrete


def build_gait_problem(model: SingleRigidBodyModel, objective: str, mode: str = "minlp",
                       cfg: GaitFormulationConfig | None = None, solver_opts: dict | None = None,
                       pattern_cuts: list | None = None) -> GaitProblem:
    """Transcribe eq. 30-38 for `model`; returns the problem with its CasADi solver.

    mode "minlp": the gait pattern Lambda is a decision variable, eq. 35c-d big-M rows, Bonmin;
    mode "fixed": Lambda is given to `solve`, the same constraints imposed through variable / row
    bounds (GaitProblem.bounds_for_gait), so one IPOPT solver serves every gait pattern.
    pattern_cuts (MINLP): list of (coeffs (n_legs, N_ph), lb, ub) linear rows on Lambda.
    """
    cfg = cfg or GaitFormulationConfig()
    check_objective(objective)
    check_mode(mode)
    V = VariableBlocks()
    syms = _full_variables(V, model, cfg, mode)
    x, lbx, ubx = V.stacked()
    P = task_parameters()
    kn = _full_knots(model, cfg, P, syms)
    lam = None
    if mode == "minlp":
        lam_s, Nph = syms["gait_pattern"], cfg.n_phases
        lam = lambda l, q: lam_s[l * Nph + q]
    rows = ConstraintRows()
    _full_rows(rows.add, kn, syms["phase_fractions"], lam, pattern_cuts)
    J_rep, J_int = objective_costs(objective, kn)
    gexpr, lbg, ubg = rows.stacked()
    nlp = {"x": x, "p": P, "f": J_int, "g": gexpr}
    discrete = _discrete_flags(V.layout, x.shape[0])
    if mode == "minlp":
        solver = bonmin_solver(nlp, discrete, solver_opts)
    else:
        solver = ipopt_solver("gait_to", nlp, solver_opts)
    cost_fn = ca.Function("gait_cost", [x, P], [J_rep, J_int])
    return GaitProblem(model=model, objective=objective, mode=mode, cfg=cfg, solver=solver,
                       layout=V.layout, n_x=int(x.shape[0]), lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg,
                       row_groups=rows.groups, discrete=discrete, cost_fn=cost_fn,
                       pattern_cut_rows=len(pattern_cuts or []), solver_opts=solver_opts or {})


# --------------------------------------------------------------------------------------------
# the fixed-gait NLP specialised to one gait pattern


def _row(sym, width, i):
    return sym[i * width:(i + 1) * width]


def _checked_pattern(model: SingleRigidBodyModel, cfg: GaitFormulationConfig,
                     gait_pattern) -> np.ndarray:
    G = np.asarray(gait_pattern, int)
    shape = (model.n_legs, cfg.n_phases)
    if G.shape != shape or not np.isin(G, (0, 1)).all():
        raise ConfigError(f"gait pattern: got shape {G.shape} / values {np.unique(G).tolist()}; "
                          f"need a 0/1 matrix of shape {shape} (legs x gait.formulation.n_phases)")
    return G


def _pattern_variables(V: VariableBlocks, model: SingleRigidBodyModel, cfg: GaitFormulationConfig,
                       st: dict) -> dict:
    """Body state, one in-plane foothold per contact, the free foot positions, the swing feet's
    velocities and the stance feet's forces (leg-major), the phase fractions."""
    d, L, N = model.dim, model.n_legs, cfg.n_phases * cfg.knots_per_phase
    hold, stance = st["hold"], st["stance"]
    syms = dict(zip(("c", "c_dot", "Theta", "Theta_dot"), body_state_variables(V, model, N)))
    n_free = int((hold < 0).sum())
    syms["swing_kl"] = [(k, l) for l in range(L) for k in range(N) if not stance[k, l]]
    syms["stance_kl"] = [(k, l) for l in range(L) for k in range(N) if stance[k, l]]
    syms["foothold"] = (V.add("foothold", (st["n_hold"], d - 1), -np.inf, np.inf)
                        if st["n_hold"] else None)
    syms["p_free"] = V.add("p_free", (n_free, d), -np.inf, np.inf) if n_free else None
    syms["p_dot_swing"] = (V.add("p_dot_swing", (len(syms["swing_kl"]), d), -pdot_bound(model),
                                 pdot_bound(model)) if syms["swing_kl"] else None)
    syms["f_stance"] = (V.add("f_stance", (len(syms["stance_kl"]), d), -model.f_max, model.f_max)
                        if syms["stance_kl"] else None)
    syms["phase_fractions"] = phase_fraction_variables(V, cfg)
    return syms


def _pattern_knots(model, cfg, P, syms, st) -> Knots:
    """Knots whose stance feet sit on footholds of the slope (sigma = 0) and whose swing feet
    carry no force (F None) and stance feet no velocity (P_dot 0)."""
    d, nr, L = model.dim, model.n_rot, model.n_legs
    N = cfg.n_phases * cfg.knots_per_phase
    hold, stance = st["hold"], st["stance"]
    frame = terrain_frame(P[2], d)
    tangents = frame[0]
    free_id = -np.ones((N + 1, L), int)  # index into p_free of each unpinned (knot, leg)
    i = 0
    for l in range(L):
        for k in range(N + 1):
            if hold[k, l] < 0:
                free_id[k, l] = i
                i += 1
    sw_id = {kl: i for i, kl in enumerate(syms["swing_kl"])}
    st_id = {kl: i for i, kl in enumerate(syms["stance_kl"])}

    def foothold(j):  # a point of the slope: tangential (, lateral) coordinates, sigma = 0
        a = _row(syms["foothold"], d - 1, j)
        return sum(a[i] * tangents[i] for i in range(d - 1))

    def Pf(k, l):
        return foothold(hold[k, l]) if hold[k, l] >= 0 else _row(syms["p_free"], d, free_id[k, l])

    def F(k, l):
        return _row(syms["f_stance"], d, st_id[(k, l)]) if stance[k, l] else None

    def Pd(k, l):
        return _row(syms["p_dot_swing"], d, sw_id[(k, l)]) if not stance[k, l] else ca.DM.zeros(d)

    body = (lambda k: _row(syms["c"], d, k), lambda k: _row(syms["c_dot"], d, k),
            lambda k: _row(syms["Theta"], nr, k), lambda k: _row(syms["Theta_dot"], nr, k))
    return make_knots(model, cfg, P, body, syms["phase_fractions"], Pf=Pf, Pd=Pd, F=F, frame=frame)


def _foothold_return(hold: np.ndarray, fh_s):
    """eq. 31c where both ends of the cycle are footholds: their in-plane coordinates differ by the
    stride (v T, 0); the same foothold at both ends needs no row."""
    def feet_return(kn: Knots, l: int):
        N, d = kn.N, kn.model.dim
        if hold[N, l] >= 0 and hold[0, l] >= 0:
            if hold[N, l] == hold[0, l]:
                return None
            a, b = _row(fh_s, d - 1, hold[N, l]), _row(fh_s, d - 1, hold[0, l])
            return a - b - ca.vertcat(kn.v * kn.T, *([0.0] * (d - 2)))
        return foot_return(kn, l)
    return feet_return


def _pattern_rows(add, kn: Knots, syms: dict, st: dict) -> None:
    """eq. 30c-35 where the pattern leaves them: forces on stance feet, speeds on swing feet,
    non-penetration on free foot positions (stance feet lie on the slope by construction)."""
    L = kn.model.n_legs
    hold, stance = st["hold"], st["stance"]
    stance_legs = lambda k: [l for l in range(L) if stance[k, l]]
    swing_legs = lambda k: [l for l in range(L) if not stance[k, l]]
    cycle_rows(add, kn, syms["phase_fractions"])
    newton_euler_rows(add, kn, loaded=stance_legs, moving=swing_legs)
    periodic_task_rows(add, kn, _foothold_return(hold, syms["foothold"]))
    posture_rows(add, kn)
    kinematic_rows(add, kn)
    swing_speed_rows(add, kn, swing_legs)
    stance_force_rows(add, kn, stance_legs)
    clearance_rows(add, kn, lambda k: [l for l in range(L) if hold[k, l] < 0])


def _expand_function(kn: Knots, x, P, syms: dict, stance: np.ndarray, n_full: int):
    """gait_expand(x, p): the reduced vector in the full transcription's layout (full_layout)."""
    d, L, N = kn.model.dim, kn.model.n_legs, kn.N
    zeros = ca.DM.zeros(d)
    full = ca.vertcat(syms["c"], syms["c_dot"], syms["Theta"], syms["Theta_dot"],
                      *[kn.Pf(k, l) for k in range(N + 1) for l in range(L)],
                      *[kn.Pd(k, l) if not stance[k, l] else zeros
                        for k in range(N) for l in range(L)],
                      *[kn.F(k, l) if stance[k, l] else zeros for k in range(N) for l in range(L)],
                      syms["phase_fractions"])
    assert full.shape[0] == n_full
    return ca.Function("gait_expand", [x, P], [full])


def build_gait_nlp(model: SingleRigidBodyModel, objective: str, gait_pattern,
                   cfg: GaitFormulationConfig | None = None,
                   solver_opts: dict | None = None) -> GaitNLP:
    """The fixed-gait TO of eq. 30-38 for one gait pattern, as small as the pattern allows."""
    cfg = cfg or GaitFormulationConfig()
    check_objective(objective)
    G = _checked_pattern(model, cfg, gait_pattern)
    st = foot_structure(G, cfg.knots_per_phase)
    V = VariableBlocks()
    syms = _pattern_variables(V, model, cfg, st)
    x, lbx, ubx = V.stacked()
    P = task_parameters()
    kn = _pattern_knots(model, cfg, P, syms, st)
    rows = ConstraintRows()
    _pattern_rows(rows.add, kn, syms, st)
    J_rep, J_int = objective_costs(objective, kn)
    flay, n_full = full_layout(model, cfg)
    expand_fn = _expand_function(kn, x, P, syms, st["stance"], n_full)
    gexpr, lbg, ubg = rows.stacked()
    nlp = {"x": x, "p": P, "f": J_int, "g": gexpr}
    # MUMPS ordering AMD: its analysis runs once per solve and dominates a warm-started solve of a
    # few iterations
    solver = ipopt_solver("gait_nlp", nlp, solver_opts, mumps_pivot_order=0)
    cost_fn = ca.Function("gait_cost", [x, P], [J_rep, J_int])
    return GaitNLP(model=model, objective=objective, mode="gait", cfg=cfg, solver=solver,
                   layout=V.layout, n_x=int(x.shape[0]), lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg,
                   row_groups=rows.groups, discrete=[False] * int(x.shape[0]), cost_fn=cost_fn,
                   solver_opts=solver_opts or {}, gait_pattern=G.copy(), full=flay, n_full=n_full,
                   expand_fn=expand_fn, structure=st)
