"""Costs: running cost (eq. 12 / 19) and the locally-guided terminal cost and timing bounds
(eq. 25-26)."""
from __future__ import annotations

import casadi as ca
import numpy as np


def local_objective_terms(C, cfg, x_T, p1, T, par):
    """Locally-guided RHP (ch. 6.2.3): eq. 25 terminal cost w (|x_T - x*|^2 + |p^1 - p*|^2)
    towards the oracle's targets, and eq. 26 (1 - eps) t~^q <= t^q <= (1 + eps) t~^q on the
    execution step's phase SWITCHING times t^q = T_1 + ... + T_q (rows: t~ and eps are parameters)."""
    e_x, e_p = x_T - par["x_star"], p1 - par["p_star"]
    t_tilde, eps = par["t_tilde"], par["epsilon"]
    t_q = ca.vertcat(T[0], T[0] + T[1], T[0] + T[1] + T[2])  # cumulative, eq. 26 as written
    C.add(t_q - (1 - eps) * t_tilde, 0.0, np.inf, "eq26_lo")
    C.add(t_q - (1 + eps) * t_tilde, -np.inf, 0.0, "eq26_hi")
    return cfg.local_objective_weight * (ca.dot(e_x, e_x) + ca.dot(e_p, e_p))


def running_cost(model, tau, acc, x, nx):
    """eq. 12: tau (c_ddot^T c_ddot + L^T L); eq. 19 for the linear model."""
    J = ca.dot(acc, acc)
    if model == "centroidal":
        L = x[6:9]
        J = J + ca.dot(L, L)
    return tau * J
