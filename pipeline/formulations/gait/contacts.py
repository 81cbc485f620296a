"""Contact rows of the gait transcription: friction pyramid (eq. 33), unilaterality (eq. 35a),
non-penetration (eq. 35b) and the contact complementarity of eq. 35c-d, either as big-M rows on
the gait pattern Lambda (the MINLP), as bounds that depend on Lambda (`gait_bounds`: the fixed-gait
NLP re-solved for every pattern), or by construction (`foot_structure`: the NLP specialised to a
pattern)."""
from __future__ import annotations

from typing import Callable, Iterable

import casadi as ca
import numpy as np

from pipeline.formulations.gait.variables import Knots


def friction_pyramid_rows(add, kn: Knots, f):
    """eq. 33 on one force f: |f . t_i| <= mu f . n for each tangent t_i; returns f . n."""
    fn = ca.dot(kn.normal, f)
    for tv in kn.tangents:
        ft = ca.dot(tv, f)
        add("friction", ft - kn.model.mu * fn, -np.inf, 0.0)
        add("friction", ft + kn.model.mu * fn, 0.0, np.inf)
    return fn


def friction_rows(add, kn: Knots) -> None:
    """eq. 33 on every foot at every knot (the full transcription)."""
    for k in range(kn.N):
        for l in range(kn.model.n_legs):
            friction_pyramid_rows(add, kn, kn.F(k, l))


def stance_force_rows(add, kn: Knots, loaded: Callable[[int], Iterable[int]]) -> None:
    """eq. 33 and eq. 35a on the feet loaded(k) that carry a force at knot k."""
    for k in range(kn.N):
        for l in loaded(k):
            add("unilateral", friction_pyramid_rows(add, kn, kn.F(k, l)), 0.0, np.inf)


def clearance_rows(add, kn: Knots, free: Callable[[int], Iterable[int]]) -> None:
    """eq. 35b: sigma(p) = n . p >= 0 on the feet free(k) whose position is a variable at knot k."""
    for k in range(kn.N):
        for l in free(k):
            add("clearance", ca.dot(kn.normal, kn.Pf(k, l)), 0.0, np.inf)


def unilateral_rows(add, kn: Knots) -> None:
    """eq. 35a on every foot at every knot (fixed mode: a swing foot's force is bounded to 0)."""
    for k in range(kn.N):
        for l in range(kn.model.n_legs):
            add("unilateral", ca.dot(kn.normal, kn.F(k, l)), 0.0, np.inf)


def complementarity_rows(add, kn: Knots, lam: Callable, pdot_max: float) -> None:
    """eq. 35a and the big-M form of eq. 35c-d on the gait pattern's binaries lam(l, q):
    Lambda = 0 => f . n = 0 (the tangential force follows from the friction pyramid);
    Lambda = 1 => sigma(p) = 0 and p_dot = 0. The big-Ms: the model's f_max and clearance_max,
    and the p_dot bound."""
    model = kn.model
    Mf, Mh, Mv = model.f_max, model.clearance_max, pdot_max
    for k in range(kn.N):
        q = k // kn.Nk
        for l in range(model.n_legs):
            lam_lq = lam(l, q)
            fn = ca.dot(kn.normal, kn.F(k, l))
            add("unilateral", fn, 0.0, np.inf)  # eq. 35a
            add("bigM_force", fn - Mf * lam_lq, -np.inf, 0.0)  # eq. 35c
            add("bigM_clearance", ca.dot(kn.normal, kn.Pf(k, l)) + Mh * lam_lq,  # eq. 35d
                -np.inf, Mh)
            pdl = kn.Pd(k, l)
            for i in range(model.dim):  # eq. 35d: p_dot = 0
                add("bigM_velocity", pdl[i] - Mv * (1 - lam_lq), -np.inf, 0.0)
                add("bigM_velocity", pdl[i] + Mv * (1 - lam_lq), 0.0, np.inf)


def pattern_cut_rows(add, lam: Callable, n_legs: int, n_phases: int, cuts) -> None:
    """Linear rows lb <= sum coeffs * Lambda <= ub on the gait pattern (MINLP pruning cuts)."""
    for coeffs, lb, ub in (cuts or []):
        coeffs = np.asarray(coeffs, float).reshape(n_legs, n_phases)
        add("pattern_cuts", sum(coeffs[l, q] * lam(l, q) for l in range(n_legs)
                                for q in range(n_phases) if coeffs[l, q] != 0.0), lb, ub)


def gait_bounds(layout: dict, row_groups: dict, gait_pattern, knots_per_phase: int,
                lbx, ubx, lbg, ubg) -> None:
    """Impose eq. 35c-d for one gait pattern through bounds, in place (the fixed-gait NLP): a
    swing foot's force is 0; a stance foot has p_dot = 0 and sigma(p) = 0, its speed row relaxed."""
    G = np.asarray(gait_pattern, dtype=float)
    off_f, shp_f = layout["f"]  # (N, L, d)
    off_pd, _ = layout["p_dot"]
    N, L, d = shp_f
    idx_f = off_f + np.arange(N * L * d).reshape(N, L, d)
    idx_pd = off_pd + np.arange(N * L * d).reshape(N, L, d)
    clear_rows = np.asarray(row_groups["clearance"]).reshape(N, L)  # rows (N, L): n.p
    fs_rows = np.asarray(row_groups["foot_speed"]).reshape(N, L, d)
    for k in range(N):
        q = k // knots_per_phase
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
