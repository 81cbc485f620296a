"""Multi-fidelity prediction-horizon pieces (ch. 5.2): the convex relaxation of the angular
dynamics (eq. 20-21) and the execution -> prediction junction of angular momentum."""
from __future__ import annotations

import casadi as ca
import numpy as np


def relaxed_angular_momentum(V, C, cfg, L_prev, torque_n, tau, tag, scale):
    """Relaxed angular dynamics of mf2/mf3: L_{k+1} = L_k + tau * (sum of eq. 21a terms) * scale
    (lever_scale * force_scale undoes the normalisation), |L| <= L_max, cost tau |L_{k+1}|^2 as in
    eq. 12. Convex (linear) in the variables; L starts from the execution horizon's terminal L, so
    the junction is continuous. Kept in its own variables `lrel_*` (the step's state stays (c, c_dot))."""
    L = V.add(f"lrel_{tag}", 3, -cfg.L_max, cfg.L_max)
    C.add(L - (L_prev + tau * scale * torque_n), 0.0, 0.0, f"dynrel_{tag}")
    return L, tau * ca.dot(L, L)


def junction_angular_momentum(C, cfg, x_T, n_pred_steps, j):
    """Execution -> relaxed prediction junction: the prediction models (ch. 5.2) carry no L, so
    the L reached at the end of the execution horizon would be free in the cost (eq. 12 only sees
    it with the weight tau of the last, possibly 0.05 s, knot) and the next cycle would start from
    an angular momentum it cannot absorb. "zero": L_T = 0 (a conservative end); "cost": the eq. 12
    term of L held constant over the prediction horizon, T_pred |L_T|^2."""
    L = x_T[6:9]
    if cfg.mf_junction_L == "zero":
        C.add(L, 0.0, 0.0, f"junctionL_{j}")
        return 0
    if cfg.mf_junction_L == "cost":
        return n_pred_steps * float(sum(cfg.prediction_phase_durations)) * ca.dot(L, L)
    return 0


def angular_relaxation(V, C, cfg, c, world, tau, tag, force_scale):
    """eq. 20-21: every bilinear term a*b of (p_c - c) x f is written psi+ - psi- with
    psi+ >= (a+b)^2/4, psi- >= (a-b)^2/4, psi in [0, psi_max] (trust region at psi = 0); lever arms
    normalised by lever_scale and forces by force_scale (x4 for a point foot, which carries the
    force of 4 corners). The cost adds psi_weight * tau * sum psi^2: the relaxation only holds
    psi+ - psi- = a*b when psi+- sit on their lower bounds, which this cost enforces (with weight
    1 the terminal cost dominates and psi+ - psi- becomes a free torque, i.e. mf2 ~ mf1). Returns
    (cost, normalised relaxed torque sum_c (l x f) from eq. 21a) for `relaxed_angular_momentum`."""
    pairs = ((1, 2), (2, 1), (2, 0), (0, 2), (0, 1), (1, 0))  # (lever idx, force idx) of l x f
    terms_a, terms_b = [], []
    for s, lst in world.items():
        for pc, fw in lst:
            l = (pc - c) / cfg.lever_scale
            f = fw / force_scale
            for a, b in pairs:
                terms_a.append(l[a])
                terms_b.append(f[b])
    n = len(terms_a)
    psi = V.add(f"psi_{tag}", (n, 2), 0.0, cfg.psi_max)  # columns: psi+, psi-
    a, b = ca.vertcat(*terms_a), ca.vertcat(*terms_b)
    C.add(psi[:, 0] - 0.25 * (a + b) ** 2, 0.0, np.inf, f"psip_{tag}")  # eq. 21b
    C.add(psi[:, 1] - 0.25 * (a - b) ** 2, 0.0, np.inf, f"psim_{tag}")  # eq. 21c
    ab = psi[:, 0] - psi[:, 1]  # eq. 21a: a*b ~ psi+ - psi-
    # (l x f)_x = l_y f_z - l_z f_y, ... : pairs 6i+0/6i+1 -> x, 6i+2/6i+3 -> y, 6i+4/6i+5 -> z
    torque = ca.vertcat(*[sum(ab[6 * i + 2 * ax] - ab[6 * i + 2 * ax + 1] for i in range(n // 6))
                          for ax in range(3)])
    return cfg.psi_weight * tau * ca.sumsqr(psi), torque
