"""Which way a patch slopes, and what its friction pyramid demands of the CoM (thesis ch. 7.4).

A patch tilted by more than the friction angle atan(mu) cannot hold the robot statically (thesis
Fig. 22: "the friction cone does not contain the contact force vectors that can cancel the
gravity"). While it is the only stance (single support), the impulse J of its contact forces lies
in its friction pyramid (eq. 18; a convex cone, so the sum over contact points and time stays in
it). With the patch frame of pipeline.terrain.geometry (t_x the world x projected, the slope along
one tangent axis for the X / Y tilts sampled here), |J_t| <= mu J_n along the slope gives, with
J = m (dv + g T e_z) and the vertical velocity change neglected,

    dv_downhill >= g T tan(theta - atan(mu))            (theta > atan(mu))

over a single support of duration T: the CoM must speed up towards the downhill side. Which side
that is decides how hard it is. On a `lateral-outward` patch (it descends away from the other
foot's column) the CoM must accelerate outward over its stance foot, against the sway of walking,
whose single-support force points inward; `lateral-inward` and the pitch slopes ask for the
direction walking already takes (inward sway, forward speed-up or braking).
"""
from __future__ import annotations

import numpy as np

SLOPE_ORIENTATIONS = ("flat", "lateral-outward", "lateral-inward", "pitch-up", "pitch-down")
GRAVITY = 9.81


def slope_orientation(normal, side: str, tol: float = 1e-6) -> str:
    """`normal`: the patch's upward unit normal (world); `side`: "L" (column y > 0) or "R".

    lateral: the normal leans along y; outward when it leans away from the other column (the
    patch descends outward). pitch: the normal leans along x; pitch-up when it leans back (-x:
    the patch rises in the walking direction)."""
    n = np.asarray(normal, dtype=float)
    if side not in ("L", "R"):
        raise ValueError(f"side: got {side!r}; allowed: 'L', 'R'")
    if abs(n[0]) <= tol and abs(n[1]) <= tol:
        return "flat"
    if abs(n[1]) >= abs(n[0]):
        outward = n[1] > 0 if side == "L" else n[1] < 0
        return "lateral-outward" if outward else "lateral-inward"
    return "pitch-up" if n[0] < 0 else "pitch-down"


def downhill_velocity_change(tilt_angle, mu: float, single_support_s: float, gravity: float = GRAVITY):
    """Least CoM velocity change [m/s] towards the downhill side over a single support of
    `single_support_s` on a patch tilted `tilt_angle` [rad] (module docstring); 0 where the
    pyramid contains the vertical."""
    excess = np.asarray(tilt_angle, dtype=float) - np.arctan(mu)
    return np.where(excess > 0, gravity * single_support_s * np.tan(np.clip(excess, 0.0, None)), 0.0)


def large_slopes(patches, mu: float, single_support_s: float):
    """One row per terrain with a large slope: terrain_id, large_orientation, large_tilt_deg,
    large_dv_min [m/s] (downhill_velocity_change at the shortest single support). `patches`:
    the terrains stage's patch table (pandas)."""
    import pandas as pd

    big = patches[patches.large_slope.astype(bool)]
    return pd.DataFrame({
        "terrain_id": big.terrain_id.to_numpy(),
        "large_orientation": [slope_orientation(n, s) for n, s in zip(big.normal, big.side)],
        "large_tilt_deg": np.degrees(big.tilt_angle.to_numpy(dtype=float)),
        "large_dv_min": downhill_velocity_change(big.tilt_angle.to_numpy(dtype=float), mu, single_support_s),
    })
