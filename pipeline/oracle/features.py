"""Oracle feature layout (thesis ch. 6.2.1, eq. 22-23; docs/thesis-reference.md, oracle).

The oracle maps (delta_l/r, x_0, p_0, Omega) to (x*, p*, T*) (eq. 22). This module fixes how those
quantities become the network's 85 inputs and 14 outputs, and back. It is imported by the slim
planner, so it depends on numpy (and the terrain geometry) only.

Frame W_Sigma (eq. 22, Fig. 19-a): origin at the stance (non-swing) foot's position, axes those
of the patch under the stance foot, as columns [t_x t_y n] (world <- frame):
    n   the patch's upward unit normal (`Patch.normal`),
    t_x the patch's front edge v1 -> v0 (the +x edge, vertices CCW from above starting at the
        front-outer corner, see pipeline.terrain.geometry), normalised,
    t_y = n x t_x.
For every patch the generator makes (flat or tilted about the world x or y axis) this is exactly
`Patch.rotation` (world x projected on the plane); unlike that one it is built from the vertices
alone, so it turns with the scene: the inputs are invariant to a rigid yaw + translation of the
whole scene. A point p is written R^T (p - o), a velocity or angular momentum R^T v (the
centroidal L is taken about the CoM, so the origin does not enter).

Inputs (85, in this order):
    swing_flag (1)                 0: left foot swings, 1: right foot (delta_l/r)
    com, com_vel, L (9)            initial CoM position [m], velocity [m/s], centroidal angular
                                   momentum [kg m^2/s] (x_0)
    swing_foot (3)                 swing foot position before lift-off [m] (p_0)
    left_patch, right_patch (24)   the patches under the left / right foot at the cycle's start,
                                   4 vertices x 3 [m] (S_l0, S_r0)
    preview0..3 (48)               the next 4 stepping patches, 4 vertices x 3 [m] (S_1..S_4);
                                   preview0 is the execution step's landing patch
Outputs (14, in this order):
    terminal_com, terminal_com_vel, terminal_L (9)  the execution horizon's terminal state x*
    alpha1, alpha2 (2)             landing foot p* on the landing patch (eq. 23):
                                   p* = v2 + alpha1 (v3 - v2) + alpha2 (v1 - v2), v2 the
                                   back-right corner (x_min, y_min); alpha1 runs forward, alpha2
                                   to the left; both in [0, 1] on the patch; frame-free (affine)
    switching_time_1..3 (3)        the phase switching times t^1 < t^2 < t^3 [s], cumulative from
                                   the cycle's start (eq. 22 T*, eq. 26): t^q = T_1 + ... + T_q
"""
from __future__ import annotations

import hashlib
import json

import numpy as np

N_INPUTS = 85
N_OUTPUTS = 14
N_PREVIEW = 4
FRAME = "W_Sigma"  # the stance-foot contact frame

_AX = ("x", "y", "z")


def _vec(prefix: str, unit: str, frame: str = FRAME) -> list[dict]:
    return [{"name": f"{prefix}_{a}", "unit": unit, "frame": frame} for a in _AX]


def _patch(prefix: str) -> list[dict]:
    return sum((_vec(f"{prefix}_v{k}", "m") for k in range(4)), [])


LAYOUT = {
    "layout_version": 1,
    "thesis": "ch. 6.2.1, eq. 22-23, eq. 26",
    "frame": {
        "name": FRAME,
        "origin": "stance (non-swing) foot position",
        "axes": "columns [t_x, t_y, n] of the stance patch: n its upward normal, t_x its front edge "
                "v1->v0 normalised, t_y = n x t_x (equals pipeline.terrain.Patch.rotation for patches "
                "tilted about one world axis)",
        "points": "R^T (p - origin)", "vectors": "R^T v (velocities, angular momentum about the CoM)",
    },
    "vertex_order": "v0 (x_max, y_max), v1 (x_min, y_max), v2 (x_min, y_min), v3 (x_max, y_min): "
                    "CCW from above",
    "alpha": "footstep = v2 + alpha1 (v3 - v2) + alpha2 (v1 - v2) on the landing patch (preview0)",
    "inputs": ([{"name": "swing_flag", "unit": "1", "frame": "none",
                 "meaning": "0 left foot swings, 1 right foot swings"}]
               + _vec("com", "m") + _vec("com_vel", "m/s") + _vec("L", "kg m^2/s")
               + _vec("swing_foot", "m") + _patch("left_patch") + _patch("right_patch")
               + sum((_patch(f"preview{k}") for k in range(N_PREVIEW)), [])),
    "outputs": (_vec("terminal_com", "m") + _vec("terminal_com_vel", "m/s") + _vec("terminal_L", "kg m^2/s")
                + [{"name": "alpha1", "unit": "1", "frame": "landing patch borders (eq. 23)"},
                   {"name": "alpha2", "unit": "1", "frame": "landing patch borders (eq. 23)"}]
                + [{"name": f"switching_time_{q}", "unit": "s", "frame": "time from the cycle's start"}
                   for q in (1, 2, 3)]),
}
INPUT_NAMES = tuple(d["name"] for d in LAYOUT["inputs"])
OUTPUT_NAMES = tuple(d["name"] for d in LAYOUT["outputs"])
assert len(INPUT_NAMES) == N_INPUTS and len(OUTPUT_NAMES) == N_OUTPUTS

# slices into the vectors
IN_SWING_FLAG = 0
IN_X0 = slice(1, 10)
IN_SWING_FOOT = slice(10, 13)
IN_LEFT_PATCH = slice(13, 25)
IN_RIGHT_PATCH = slice(25, 37)
IN_PREVIEW = slice(37, 85)
OUT_X = slice(0, 9)
OUT_ALPHA = slice(9, 11)
OUT_SWITCHING = slice(11, 14)


def layout_hash() -> str:
    """sha256 of the canonical JSON of LAYOUT: an oracle trained on another layout is refused."""
    text = json.dumps(LAYOUT, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(text.encode()).hexdigest()


# --- frames -------------------------------------------------------------------------------------
def _vertices(v) -> np.ndarray:
    v = np.asarray(v, dtype=float).reshape(4, 3)
    return v


def _cross(a, b) -> list:
    # np.cross costs ~15 us per call on 3-vectors; this runs once per planning cycle
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def patch_frame_rotation(vertices) -> np.ndarray:
    """Rotation world <- patch [t_x t_y n] from a patch's 4 vertices (see the module docstring)."""
    v = _vertices(vertices).tolist()
    e1 = [v[1][i] - v[0][i] for i in range(3)]
    e3 = [v[3][i] - v[0][i] for i in range(3)]
    n = _cross(e1, e3)  # same normal as Patch.normal
    s = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]) ** 0.5
    s = s if n[2] >= 0 else -s  # upward
    n = [c / s for c in n]
    tx = [v[0][i] - v[1][i] for i in range(3)]  # front edge, +x for an unrotated terrain
    d = tx[0] * n[0] + tx[1] * n[1] + tx[2] * n[2]
    tx = [tx[i] - d * n[i] for i in range(3)]  # already in the plane; guards rounding
    s = (tx[0] * tx[0] + tx[1] * tx[1] + tx[2] * tx[2]) ** 0.5
    tx = [c / s for c in tx]
    ty = _cross(n, tx)
    return np.array([tx, ty, n]).T


def contact_frame(stance_foot, stance_patch_vertices) -> tuple[np.ndarray, np.ndarray]:
    """(origin (3,), R (3, 3) world <- W_Sigma) of the stance-foot contact frame (eq. 22)."""
    return np.asarray(stance_foot, dtype=float).reshape(3), patch_frame_rotation(stance_patch_vertices)


def _to_frame_points(P, o, R) -> np.ndarray:
    return (np.asarray(P, dtype=float).reshape(-1, 3) - o) @ R  # rows: R^T (p - o)


def _swing_flag(swing_side) -> float:
    if swing_side in ("L", 0, 0.0, False):
        return 0.0
    if swing_side in ("R", 1, 1.0, True):
        return 1.0
    raise ValueError(f"swing_side: got {swing_side!r}; allowed: 'L' (flag 0) or 'R' (flag 1)")


def _finite(name: str, a: np.ndarray) -> np.ndarray:
    if not np.all(np.isfinite(a)):
        raise ValueError(f"oracle features: {name} has non-finite values (a preview patch past the "
                         f"terrain's end, or a failed cycle?)")
    return a


# --- world -> features --------------------------------------------------------------------------
def oracle_inputs(x_init, swing_side, swing_foot, stance_foot, stance_patch_vertices,
                  left_patch_vertices, right_patch_vertices, preview_patch_vertices) -> np.ndarray:
    """The 85 oracle inputs (see module docstring) from world-frame values.

    x_init (9,) CoM position, velocity, L; swing_side 'L'/'R' (or 0/1); swing_foot, stance_foot
    (3,) foot positions before lift-off; *_patch_vertices (12,) or (4, 3); preview_patch_vertices
    (48,) or (4, 4, 3): the next 4 stepping patches, the landing patch first. All world frame."""
    o, R = contact_frame(stance_foot, stance_patch_vertices)
    x = np.asarray(x_init, dtype=float).reshape(9)
    out = np.empty(N_INPUTS)
    out[IN_SWING_FLAG] = _swing_flag(swing_side)
    out[1:4] = R.T @ (x[:3] - o)
    out[4:7] = R.T @ x[3:6]
    out[7:10] = R.T @ x[6:9]
    out[IN_SWING_FOOT] = R.T @ (np.asarray(swing_foot, dtype=float).reshape(3) - o)
    out[IN_LEFT_PATCH] = _to_frame_points(left_patch_vertices, o, R).reshape(-1)
    out[IN_RIGHT_PATCH] = _to_frame_points(right_patch_vertices, o, R).reshape(-1)
    pv = np.asarray(preview_patch_vertices, dtype=float).reshape(-1)
    if pv.size != 12 * N_PREVIEW:
        raise ValueError(f"preview_patch_vertices: got {pv.size} values; need {N_PREVIEW} patches x 12")
    out[IN_PREVIEW] = _to_frame_points(pv, o, R).reshape(-1)
    return _finite("inputs", out)


def landing_coefficients(footstep, landing_patch_vertices) -> np.ndarray:
    """(alpha1, alpha2) of eq. 23: footstep = v2 + alpha1 (v3 - v2) + alpha2 (v1 - v2).

    Least squares on the patch's plane; exact for a point on the (parallelogram) patch plane."""
    v = _vertices(landing_patch_vertices)
    r = np.column_stack([v[3] - v[2], v[1] - v[2]])
    a, *_ = np.linalg.lstsq(r, np.asarray(footstep, dtype=float).reshape(3) - v[2], rcond=None)
    return a


def footstep_from_coefficients(alpha, landing_patch_vertices) -> np.ndarray:
    """World footstep of eq. 23 from (alpha1, alpha2)."""
    v = _vertices(landing_patch_vertices)
    a = np.asarray(alpha, dtype=float).reshape(2)
    return v[2] + a[0] * (v[3] - v[2]) + a[1] * (v[1] - v[2])


def switching_times(phase_durations) -> np.ndarray:
    """t^q = T_1 + ... + T_q (eq. 26 bounds these, not the durations)."""
    return np.cumsum(np.asarray(phase_durations, dtype=float).reshape(3))


def phase_durations_from_switching_times(t) -> np.ndarray:
    """T_q = t^q - t^(q-1), t^0 = 0."""
    return np.diff(np.r_[0.0, np.asarray(t, dtype=float).reshape(3)])


def oracle_targets(x_terminal, footstep, phase_durations, stance_foot, stance_patch_vertices,
                   landing_patch_vertices) -> np.ndarray:
    """The 14 oracle outputs (see module docstring) from a cycle's world-frame execution horizon:
    x_terminal (9,), footstep (3,), phase_durations (3,) (durations; stored as switching times)."""
    o, R = contact_frame(stance_foot, stance_patch_vertices)
    x = np.asarray(x_terminal, dtype=float).reshape(9)
    out = np.empty(N_OUTPUTS)
    out[0:3] = R.T @ (x[:3] - o)
    out[3:6] = R.T @ x[3:6]
    out[6:9] = R.T @ x[6:9]
    out[OUT_ALPHA] = landing_coefficients(footstep, landing_patch_vertices)
    out[OUT_SWITCHING] = switching_times(phase_durations)
    return _finite("targets", out)


# --- features -> world --------------------------------------------------------------------------
def local_objective_from_outputs(y, stance_foot, stance_patch_vertices, landing_patch_vertices) -> dict:
    """The local objective (eq. 22) in the world frame from 14 oracle outputs (physical units).

    Returns dict(x_terminal (9,) x*, footstep (3,) p*, switching_times (3,) t~^1..3 [s]). Nothing
    is clipped: a predicted alpha outside [0, 1] gives a footstep off the patch, and predicted
    switching times need not increase; the planner's constraints (patch, eq. 26) decide."""
    y = np.asarray(y, dtype=float).reshape(N_OUTPUTS)
    o, R = contact_frame(stance_foot, stance_patch_vertices)
    x = np.empty(9)
    x[:3] = o + R @ y[0:3]
    x[3:6] = R @ y[3:6]
    x[6:9] = R @ y[6:9]
    return {"x_terminal": x, "footstep": footstep_from_coefficients(y[OUT_ALPHA], landing_patch_vertices),
            "switching_times": y[OUT_SWITCHING].copy()}


# --- left-right mirror (ours, `oracle.symmetry: mirror`) ---------------------------------------
# Talos, the friction pyramid, the goal (y = 0) and the terrain sampler (left / right columns,
# tilts about X+- and Y+-) are symmetric under the reflection y -> -y of the world. In W_Sigma
# the reflected scene is the same cycle with the other foot swinging: the frame of the reflected
# stance patch is M R M (M = diag(1, -1, 1)), so every point and velocity keeps its x, z and
# negates y; the angular momentum is a pseudo-vector (L -> -M L: x and z negate); a patch's
# vertices reflect and re-order to stay CCW from above (v0 v1 v2 v3 -> M v3, M v2, M v1, M v0);
# the left and right patches trade places; the landing coefficients become (alpha1, 1 - alpha2)
# (eq. 23 on the reflected parallelogram); switching times do not change. mirror_inputs /
# mirror_outputs apply it to rows; each is its own inverse.
_POINT = np.array([1.0, -1.0, 1.0])
_PSEUDO = np.array([-1.0, 1.0, -1.0])


def _mirror_patches(P: np.ndarray) -> np.ndarray:
    """(n, 12 k) patch blocks (k patches of 4 vertices x 3) reflected and re-ordered."""
    n, m = P.shape
    v = P.reshape(n, m // 12, 4, 3) * _POINT
    return v[:, :, ::-1, :].reshape(n, m)


def mirror_inputs(X) -> np.ndarray:
    """The oracle inputs (n, 85) of the reflected scenes (module section above): the swing flag
    flips, so the rows of right-foot swings become left-foot swings."""
    X = np.asarray(X, dtype=float)
    out = np.empty_like(X)
    out[:, IN_SWING_FLAG] = 1.0 - X[:, IN_SWING_FLAG]
    out[:, 1:4] = X[:, 1:4] * _POINT
    out[:, 4:7] = X[:, 4:7] * _POINT
    out[:, 7:10] = X[:, 7:10] * _PSEUDO
    out[:, IN_SWING_FOOT] = X[:, IN_SWING_FOOT] * _POINT
    out[:, IN_LEFT_PATCH] = _mirror_patches(X[:, IN_RIGHT_PATCH])
    out[:, IN_RIGHT_PATCH] = _mirror_patches(X[:, IN_LEFT_PATCH])
    out[:, IN_PREVIEW] = _mirror_patches(X[:, IN_PREVIEW])
    return out


def mirror_outputs(Y) -> np.ndarray:
    """The oracle outputs (n, 14) of the reflected scenes (module section above)."""
    Y = np.asarray(Y, dtype=float)
    out = Y.copy()
    out[:, 0:3] *= _POINT
    out[:, 3:6] *= _POINT
    out[:, 6:9] *= _PSEUDO
    out[:, OUT_ALPHA.start + 1] = 1.0 - Y[:, OUT_ALPHA.start + 1]
    return out


def right_swings(X) -> np.ndarray:
    """Boolean mask of the rows (n, 85) whose right foot swings (swing flag 1)."""
    return np.asarray(X, dtype=float)[:, IN_SWING_FLAG] > 0.5


# --- cycles.parquet rows ------------------------------------------------------------------------
def inputs_from_cycle(row) -> np.ndarray:
    """oracle_inputs from one cycles.parquet row (a dict or pandas row)."""
    return oracle_inputs(row["x_init"], row["swing_side"], row["swing_foot"], row["stance_foot"],
                         row["stance_patch_vertices"], row["left_patch_vertices"],
                         row["right_patch_vertices"], row["preview_patch_vertices"])


def targets_from_cycle(row) -> np.ndarray:
    """oracle_targets from one cycles.parquet row (the landing patch is preview patch 0)."""
    return oracle_targets(row["x_terminal"], row["footstep"], row["phase_durations"], row["stance_foot"],
                          row["stance_patch_vertices"], np.asarray(row["preview_patch_vertices"])[:12])
