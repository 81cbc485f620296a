"""Costs of the gait transcription (eq. 36-38) with forward-Euler quadrature over the N knots."""
from __future__ import annotations

import casadi as ca

from pipeline.formulations.gait.geometry import aligned_pitch, rotation, terrain_frame
from pipeline.formulations.gait.variables import Knots


def force_integral(kn: Knots):
    """J1 of eq. 36: the integral of sum_l |f_l|^2 (F(k, l) None: a foot with no force)."""
    J1 = 0
    for k in range(kn.N):
        fk = [kn.F(k, l) for l in range(kn.model.n_legs)]
        fk = [f for f in fk if f is not None]
        if fk:
            J1 += kn.h[k // kn.Nk] * sum(ca.sumsqr(f) for f in fk)
    return J1


def tracking_integral(objective: str, kn: Knots, tangents, normal):
    """The integral of the velocity / attitude terms of J2 (eq. 37, unscaled) or of the w2 terms of
    J3 (eq. 38, unweighted, 3-D with the feet's lateral offset)."""
    model, d, gamma = kn.model, kn.model.dim, kn.gamma
    C, Cd, Th, Thd = kn.C, kn.Cd, kn.Th, kn.Thd
    terms = 0
    for k in range(kn.N):
        vt = ca.dot(tangents[0], Cd(k))
        vn = ca.dot(normal, Cd(k))
        if objective == "J2":  # eq. 37
            if d == 2:
                att = (Th(k)[0] - gamma) ** 2 + ca.sumsqr(Thd(k))
            else:
                att = ca.sumsqr(Th(k) - ca.vertcat(0, -gamma, 0)) + ca.sumsqr(Thd(k))
            terms += kn.h[k // kn.Nk] * ((vt - kn.v) ** 2 + vn ** 2 + att)
        else:  # J3, eq. 38
            lat = 0
            if d == 3:
                RT = rotation(Th(k), d).T
                for l in range(model.n_legs):
                    lat += (ca.mtimes(RT, kn.Pf(k, l) - C(k))[1] - model.nominal_feet[l][1]) ** 2
            theta_ref = ca.vertcat(*aligned_pitch(gamma, d))
            terms += kn.h[k // kn.Nk] * ((vt - kn.v) ** 2 + vn ** 2 + ca.sumsqr(Th(k) - theta_ref)
                                         + ca.sumsqr(Thd(k)) + lat)
    return terms


def objective_costs(objective: str, kn: Knots):
    """(reported, internal) cost: the reported one is the thesis's (eq. 36-38, J2 scaled by
    cfg.j2_scale); the internal one is what the solver minimises, scaled to order 1."""
    model, cfg = kn.model, kn.cfg
    tangents, normal = terrain_frame(kn.gamma, model.dim)
    wscale = 1.0 / (model.mass * model.g) ** 2
    J1 = force_integral(kn)
    if objective == "J1":
        return J1, J1 * wscale
    terms = tracking_integral(objective, kn, tangents, normal)
    if objective == "J2":
        return cfg.j2_scale * terms, terms + cfg.force_regularization * J1 * wscale
    J_rep = cfg.j3_w1 * J1 + cfg.j3_w2 * terms
    # internal: eq. 38 itself, scaled so that its force part is J1 / (m g)^2 (order 1); J_rep / w2
    # is far below IPOPT's tol at the optimum and stopped warm-started solves early
    return J_rep, J_rep * wscale / cfg.j3_w1
