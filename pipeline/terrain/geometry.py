"""Terrain geometry: rectangular contact patches (thesis ch. 4.3, assumption 7) and terrains.

A terrain is the two flat initial patches (left, right) followed by K stepping patches in
alternating left/right columns; the first step swings the left foot, so stepping patch 0 is a
left patch. Vertices are stored in the world frame, counter-clockwise seen from above, starting
at the front-outer corner of a left patch: (x_max, y_max), (x_min, y_max), (x_min, y_min),
(x_max, y_min).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

TILT_AXES = ("flat", "X+", "X-", "Y+", "Y-")
SIDES = ("L", "R")


@dataclass(frozen=True)
class Patch:
    """One planar rectangular contact surface."""

    vertices: np.ndarray  # (4, 3) world frame, CCW from above
    tilt_axis: str  # one of TILT_AXES
    tilt_angle: float  # rad, >= 0
    side: str  # "L" or "R": the foot that lands on it
    index: int  # position in Terrain.patches (0, 1: initial; 2..: stepping)
    large_slope: bool = False  # the large slope of a CS2 terrain (thesis ch. 7.4)

    @property
    def center(self) -> np.ndarray:
        return self.vertices.mean(axis=0)

    @property
    def normal(self) -> np.ndarray:
        """Unit normal pointing up (z > 0)."""
        v = self.vertices
        n = np.cross(v[1] - v[0], v[3] - v[0])
        n = n / np.linalg.norm(n)
        return n if n[2] > 0 else -n

    @property
    def rotation(self) -> np.ndarray:
        """Patch frame as a rotation matrix [t_x t_y n] (columns), world <- patch.

        t_x is the world x axis projected on the plane: the frame in which the foot's
        contact points, friction cones and polytopes are written (eq. 14-16)."""
        n = self.normal
        tx = np.array([1.0, 0.0, 0.0]) - n[0] * n
        tx /= np.linalg.norm(tx)
        ty = np.cross(n, tx)
        return np.column_stack([tx, ty, n])

    def halfspaces(self) -> tuple[np.ndarray, np.ndarray]:
        """In-plane edges as A p <= b (4 rows) plus the plane itself as n.p = d.

        Returns (A, b) with the 4 edge inequalities; use `plane()` for the equality."""
        v = self.vertices
        n = self.normal
        A, b = [], []
        for i in range(4):
            e = v[(i + 1) % 4] - v[i]
            out = np.cross(e, n)  # CCW from above -> cross(edge, n) points outward
            out /= np.linalg.norm(out)
            A.append(out)
            b.append(out @ v[i])
        return np.array(A), np.array(b)

    def plane(self) -> tuple[np.ndarray, float]:
        n = self.normal
        return n, float(n @ self.vertices[0])

    def height_at(self, x: float, y: float) -> float:
        n, d = self.plane()
        return (d - n[0] * x - n[1] * y) / n[2]

    def contains(self, p: np.ndarray, tol: float = 1e-6) -> bool:
        """True if p lies on the plane and inside the edges (within tol)."""
        A, b = self.halfspaces()
        n, d = self.plane()
        return bool(np.all(A @ p <= b + tol) and abs(n @ p - d) <= tol)


@dataclass(frozen=True)
class Terrain:
    terrain_id: str
    family: str
    patches: tuple[Patch, ...] = field(default_factory=tuple)
    split: str = "train"

    @property
    def initial_left(self) -> Patch:
        return self.patches[0]

    @property
    def initial_right(self) -> Patch:
        return self.patches[1]

    @property
    def stepping_patches(self) -> tuple[Patch, ...]:
        return self.patches[2:]

    @property
    def n_steps(self) -> int:
        return len(self.patches) - 2

    @property
    def large_step(self) -> int | None:
        """Step (0-based) that lands on the large slope, or None (thesis ch. 7.4)."""
        steps = [p.index - 2 for p in self.patches if p.large_slope]
        return steps[0] if steps else None

    def step_patch(self, step: int) -> Patch:
        """Patch on which step `step` (0-based) lands; step 0 swings the left foot."""
        return self.patches[2 + step]

    def seam_rise(self, patch: Patch) -> float:
        """How far the other column's patches rise above `patch` at the seam (y = 0, where the
        two columns meet) over its x-range (m; <= 0 when none stands higher, -inf when none lies beside it). A tilt raises a
        patch's seam edge up to ~16 cm above its neighbour's: a wall beside the foot that the
        whole-body shin meets, which the centroidal model does not see."""
        x0, x1 = patch.vertices[:, 0].min(), patch.vertices[:, 0].max()
        rise = -np.inf
        for q in self.patches:
            if q.side == patch.side:
                continue
            lo, hi = max(x0, q.vertices[:, 0].min()), min(x1, q.vertices[:, 0].max())
            if hi - lo <= 1e-9:  # touching at a corner only
                continue
            for x in (lo, hi):  # both heights are linear in x along the seam
                rise = max(rise, q.height_at(x, 0.0) - patch.height_at(x, 0.0))
        return float(rise)

    def front_rise(self, patch: Patch) -> float:
        """How far the next patch of `patch`'s column (the one whose back edge meets its front edge)
        stands above it at that edge, over the y-range they share (m; <= 0 when it is lower, -inf
        when none follows). Large terrains put the back edge of a steep lateral tilt up to ~30 cm
        above the patch before it: a wall in front of the stance foot that the whole-body shin
        meets as the knee moves forward over the toes, which the centroidal model does not see."""
        x1 = patch.vertices[:, 0].max()
        y0, y1 = patch.vertices[:, 1].min(), patch.vertices[:, 1].max()
        rise = -np.inf
        for q in self.patches:
            if q.side != patch.side or abs(q.vertices[:, 0].min() - x1) > 1e-6:
                continue
            lo, hi = max(y0, q.vertices[:, 1].min()), min(y1, q.vertices[:, 1].max())
            if hi - lo <= 1e-9:
                continue
            for y in (lo, hi):  # both heights are linear in y along the edge
                rise = max(rise, q.height_at(x1, y) - patch.height_at(x1, y))
        return float(rise)


def make_patch(x_range, y_range, tilt_axis: str, tilt_angle: float, side: str, index: int,
               center_z: float = 0.0, large_slope: bool = False) -> Patch:
    """A rectangle with the given projected extent, tilted about an axis through its centre.

    The projection on the ground stays exactly x_range x y_range (as in the authors'
    generator); z follows the tilted plane. "X+" tilts about the world x axis by +angle
    (the +y edge rises), "Y+" about the world y axis by +angle (the -x edge rises)."""
    if tilt_axis not in TILT_AXES:
        raise ValueError(f"tilt_axis must be one of {TILT_AXES}, got {tilt_axis!r}")
    x0, x1 = x_range
    y0, y1 = y_range
    xy = np.array([[x1, y1], [x0, y1], [x0, y0], [x1, y0]], dtype=float)
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    sign = -1.0 if tilt_axis.endswith("-") else 1.0
    t = np.tan(sign * tilt_angle) if tilt_axis != "flat" else 0.0
    if tilt_axis.startswith("X"):  # rotation about x: z = tan(a) * (y - cy)
        z = t * (xy[:, 1] - cy)
    elif tilt_axis.startswith("Y"):  # rotation about y: z = -tan(a) * (x - cx)
        z = -t * (xy[:, 0] - cx)
    else:
        z = np.zeros(4)
    vertices = np.column_stack([xy, z + center_z])
    return Patch(vertices=vertices, tilt_axis=tilt_axis,
                 tilt_angle=float(tilt_angle if tilt_axis != "flat" else 0.0),
                 side=side, index=index, large_slope=bool(large_slope))
