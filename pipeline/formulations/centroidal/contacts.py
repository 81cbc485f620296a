"""Contact forces and the linearised friction pyramid (eq. 18)."""
from __future__ import annotations

import casadi as ca
import numpy as np


def friction_generators(mu: float) -> np.ndarray:
    """(3, 4) edges (+-mu, +-mu, 1) of the linearised friction pyramid (eq. 18) in the patch frame.
    Their non-negative combinations are exactly {|f_t1| <= mu f_n, |f_t2| <= mu f_n, f_n >= 0}."""
    return np.array([[mu, mu, -mu, -mu], [mu, -mu, mu, -mu], [1.0, 1.0, 1.0, 1.0]])


def generator_weights(f_hat: np.ndarray, mu: float) -> np.ndarray:
    """(n, 4) weights w >= 0 with G w = f_hat for patch-frame forces (n, 3) inside the pyramid
    (projected onto it first): the product of the two 1-D splits f_t = mu f_n (w+ - w-)."""
    f = np.atleast_2d(np.asarray(f_hat, float)).copy()
    fn = np.maximum(f[:, 2], 0.0)
    safe = np.where(fn > 0, fn, 1.0)
    a = np.clip(f[:, 0] / (mu * safe), -1, 1)
    b = np.clip(f[:, 1] / (mu * safe), -1, 1)
    pa, pb = np.stack([(1 + a) / 2, (1 - a) / 2], 1), np.stack([(1 + b) / 2, (1 - b) / 2], 1)
    # column order of friction_generators: (+,+), (+,-), (-,+), (-,-)
    w = np.stack([pa[:, 0] * pb[:, 0], pa[:, 0] * pb[:, 1], pa[:, 1] * pb[:, 0], pa[:, 1] * pb[:, 1]], 1)
    return w * fn[:, None]


def contact_forces(V, C, cfg, contacts, n_pts, fmax, tag, G: ca.DM) -> tuple[dict, dict]:
    """Patch-frame contact forces f_hat (n_pts, 3) per foot in contact, and the generator weights
    w (n_pts, 4) per foot ({} for "rows").

    cfg.friction_cone == "generators": f_hat = G w with w >= 0 on the pyramid's 4 edges, so the
    friction cone and unilaterality (eq. 18) are variable bounds, and only the normal force bound
    f_n = sum w <= force_max stays a row (|f_t| <= mu f_n <= force_max follows for mu <= 1).
    "rows": f_hat are the variables, f_n >= 0 and |f| <= force_max bounds, eq. 18 as 4 rows each.
    Both describe the same set; generators cut the inequality rows ~4x (IPOPT adds a slack and a
    multiplier per row)."""
    F, W = {}, {}
    if cfg.friction_cone == "generators":  # G = friction_generators(cfg.pyramid_mu)
        for s in contacts:
            W[s] = V.add(f"w_{tag}_{s}", (n_pts, 4), 0.0, fmax)
            F[s] = (G @ W[s].T).T  # (n_pts, 3)
            C.add(ca.sum2(W[s]), -np.inf, fmax, f"fmax_{tag}_{s}")
        return F, W
    for s in contacts:
        lb_f = np.tile([-fmax, -fmax, 0.0], n_pts)
        ub_f = np.full(3 * n_pts, fmax)
        F[s] = V.add(f"f_{tag}_{s}", (n_pts, 3), lb_f, ub_f)
    mu, rows = cfg.pyramid_mu, []
    for f in F.values():
        for r in range(f.shape[0]):
            fx, fy, fz = f[r, 0], f[r, 1], f[r, 2]
            rows += [fx - mu * fz, -fx - mu * fz, fy - mu * fz, -fy - mu * fz]
    C.add(ca.vertcat(*rows), -np.inf, 0.0, f"fric_{tag}")
    return F, W
