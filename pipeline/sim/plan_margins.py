"""The margins a published centroidal plan leaves its whole-body controller, per interval, from
the trajectory rows alone (pipeline.rhp.rollout's TRAJECTORY_SCHEMA: knot times, CoM, contact
points, patch-frame forces, the patch under each point) and the terrain.

Per interval k of the executed cycles (the forces of interval k, the CoM at knot k+1):
  t             s, knot k+1 from the episode's start (cycles laid end to end, as the simulator walks them)
  com_slack     m, eq. 16: the least slack, over the feet in contact, of the CoM in that foot's
                polytope, b - A R^T (c - p) (<= 0 on or outside a facet)
  friction_use  eq. 18: the largest tangential-to-allowed ratio max(|f_x|, |f_y|) / (mu f_n) over the
                loaded contact points (1 = on the pyramid's face)
  patch_slack   m, eq. 14: the least distance of a contact point in contact inside its patch's edges
  single_support, on_large_patch: a foot in the air; a point in contact on the terrain's large slope
"""
from __future__ import annotations

import numpy as np

POINTS_PER_FOOT = 4
MARGIN_KEYS = ("com_slack", "friction_use", "patch_slack")


def plan_margins(rows, terrain, polytopes, mu: float) -> dict:
    """Arrays (one entry per executed interval of every cycle, in order) of the module docstring's
    margins; rows: one episode's trajectory rows, any order (sorted by `cycle` here)."""
    out = {k: [] for k in ("t",) + MARGIN_KEYS + ("single_support", "on_large_patch")}
    edges = {p.index: p.halfspaces() for p in terrain.patches}  # once per patch, not per point
    t0 = 0.0
    for r in sorted(rows, key=lambda r: int(r["cycle"])):
        time = np.asarray(r["time"], float)
        K = len(time) - 1
        com = np.asarray(r["com"], float).reshape(K + 1, 3)
        n_pts = len(np.asarray(r["active"])) // K
        active = np.asarray(r["active"], bool).reshape(K, n_pts)
        pts = np.asarray(r["contact_points"], float).reshape(K, n_pts, 3)
        f = np.asarray(r["forces_patch"], float).reshape(K, n_pts, 3)
        patch_ix = np.asarray(r["contact_patch_index"], int).reshape(K, n_pts)
        for k in range(K):
            com_slack, fr, ps = np.inf, 0.0, np.inf
            for j, side in enumerate(("L", "R")):
                sl = slice(j * POINTS_PER_FOOT, (j + 1) * POINTS_PER_FOOT)
                if not active[k, sl].any():
                    continue
                patch = terrain.patches[int(patch_ix[k, sl][0])]
                R, p = patch.rotation, pts[k, sl][active[k, sl]].mean(axis=0)  # the foot centre (symmetric corners)
                com_slack = min(com_slack, -float(polytopes.com(side).violation(R.T @ (com[k + 1] - p))[0]))
            for q in np.flatnonzero(active[k]):
                A, b = edges[int(patch_ix[k, q])]
                ps = min(ps, float((b - A @ pts[k, q]).min()))
                fn = f[k, q, 2]
                if fn > 1e-6:
                    fr = max(fr, float(np.abs(f[k, q, :2]).max() / (mu * fn)))
            large = any(terrain.patches[int(i)].large_slope for i in patch_ix[k][active[k]])
            out["t"].append(t0 + time[k + 1])
            out["com_slack"].append(com_slack)
            out["friction_use"].append(fr)
            out["patch_slack"].append(ps)
            out["single_support"].append(not active[k].all())
            out["on_large_patch"].append(large)
        t0 += time[-1]
    return {k: np.asarray(v) for k, v in out.items()}


def window_summary(m: dict, t_from: float, t_to: float, on_large_patch_only: bool = False) -> dict:
    """The tightest margin of each kind over the intervals ending in [t_from, t_to] (s), those on the
    large slope alone with on_large_patch_only: least com_slack and patch_slack, largest
    friction_use; the fraction of them in single support and whether any stands on the large
    slope. Empty window: NaN."""
    sel = (m["t"] >= t_from) & (m["t"] <= t_to)
    if on_large_patch_only:
        sel &= m["on_large_patch"]
    if not sel.any():
        return {"com_slack_min": np.nan, "friction_use_max": np.nan, "patch_slack_min": np.nan,
                "single_support_fraction": np.nan, "on_large_patch": False, "intervals": 0}
    return {"com_slack_min": float(m["com_slack"][sel].min()), "friction_use_max": float(m["friction_use"][sel].max()),
            "patch_slack_min": float(m["patch_slack"][sel].min()),
            "single_support_fraction": float(m["single_support"][sel].mean()),
            "on_large_patch": bool(m["on_large_patch"][sel].any()), "intervals": int(sel.sum())}
