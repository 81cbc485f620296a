"""Contact-surface and kinematic constraints: footstep on its patch (eq. 14), relative footstep
polytope (eq. 15), CoM polytopes (eq. 16) and the multi-fidelity CoM height band."""
from __future__ import annotations

import casadi as ca
import numpy as np


def footstep_on_patch(C, cfg, robot, p, R, A12, b4, d1, j, point_feet):
    """eq. 14: n.p = d and S p <= s; with foot_inside_patch every contact point is inside."""
    n = R[:, 2]
    C.add(ca.dot(n, p) - d1, 0.0, 0.0, f"plane_{j}")
    A = ca.reshape(A12, 4, 3)
    if cfg.foot_inside_patch and not point_feet:
        for c, o in enumerate(robot.contact_offsets):
            C.add(A @ (p + R @ ca.DM(o)) - b4, -np.inf, 0.0, f"patch_{j}_{c}")
    else:
        C.add(A @ p - b4, -np.inf, 0.0, f"patch_{j}")


def relative_footstep(C, par, n_foot, swing, p, stance_geo, j):
    """eq. 15: R_i (p^i - p^{i-1}) <= r_i in the stance-foot frame (polytope of the swing foot)."""
    ps, Rs = stance_geo
    A = ca.reshape(par[f"foot_A_{swing}"], n_foot, 3)
    C.add(A @ (Rs.T @ (p - ps)) - par[f"foot_b_{swing}"], -np.inf, 0.0, f"relfoot_{j}")


def step_width(C, width, p, stance_geo, j):
    """Ours (FormulationConfig.max_step_width): |y| <= width for the footstep in the stance foot's
    frame, the lateral distance a swing hip can reach within its roll limit."""
    ps, Rs = stance_geo
    C.add((Rs.T @ (p - ps))[1], -width, width, f"stepw_{j}")


def com_polytopes(C, par, n_com, c, geo, tag):
    """eq. 16: K_l (R_l^T (c - p_l)) <= k_l for every foot l in contact."""
    for s, foot in geo.items():
        K = ca.reshape(par[f"com_A_{s}"], n_com, 3)
        C.add(foot.com_rows(s, K) @ (c - foot.p) - par[f"com_b_{s}"], -np.inf, 0.0, f"com_{tag}_{s}")


def com_height_band(C, band, c, stance_geo, tag):
    """CoM height above the stance foot, in its frame: `band` = (lo, hi). The multi-fidelity
    prediction steps use REFERENCE's 0.65-0.75 m (ch. 5), the full model 0.6-0.8 m."""
    p, R = stance_geo
    C.add((R.T @ (c - p))[2], band[0], band[1], tag)
