"""Multi-fidelity prediction-horizon pieces (ch. 5.2): the convex relaxation of the angular
dynamics (eq. 20-21) and the execution -> prediction junction of angular momentum."""
from __future__ import annotations

import casadi as ca
import numpy as np


def relaxed_angular_momentum(V, C, cfg, L_prev, torque_n, tau, tag, scale):
    """Relaxed angular dynamics of mf2-L/mf3-L (our extension): L_{k+1} = L_k + tau * (sum of eq. 21a terms) * scale
    (lever_scale * force_scale undoes the normalisation), |L| <= L_max, cost tau |L_{k+1}|^2 as in
    eq. 12. Convex (linear) in the variables; L starts from the execution horizon's terminal L, so
    the junction is continuous. Kept in its own variables `lrel_*` (the step's state stays (c, c_dot))."""
    L = V.add(f"lrel_{tag}", 3, -cfg.L_max, cfg.L_max)
    C.add(L - (L_prev + tau * scale * torque_n), 0.0, 0.0, f"dynrel_{tag}")
    return L, tau * ca.dot(L, L)


def junction_angular_momentum(C, x_T, j):
    """mf1-L0 (our extension): mf1's prediction horizon has no angular model, so the L reached at
    the end of the execution horizon is free but for eq. 12's last-knot term, and the next cycle
    can start from an angular momentum it cannot absorb; this ends the execution horizon at L = 0."""
    C.add(x_T[6:9], 0.0, 0.0, f"junctionL_{j}")


def angular_relaxation(V, C, cfg, c, world, tau, tag, force_scale, weight):
    """eq. 20-21: every bilinear term a*b of (p_c - c) x f is written psi+ - psi- with
    psi+ >= (a+b)^2/4, psi- >= (a-b)^2/4, psi in [0, psi_max] (trust region at psi = 0); lever arms
    normalised by lever_scale and forces by force_scale (x4 for a point foot, which carries the
    force of 4 corners). The cost adds weight * tau * sum psi^2 (ch. 5.2.2 "we penalize the magnitude of the
    auxiliary variables"; thesis: weight psi_weight = 1; our mf2-L/mf3-L: ext_psi_weight 1000): the
    relaxation only holds psi+ - psi- = a*b when psi+- sit on their lower bounds, which a strong
    cost enforces (with weight 1 the terminal cost dominates and psi+ - psi- acts as a free torque). Returns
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
    return weight * tau * ca.sumsqr(psi), torque
