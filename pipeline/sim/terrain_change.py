"""Terrain that changes on the fly (ours, after the thesis's ch. 8 experiments): mid-episode one
stepping patch two steps ahead of the robot is re-tilted, within its family's range, in the
PyBullet scene and in the terrain the planner is sent, at the same simulation step.

At the start of cycle i the robot walks step i (landing patch 2 + i) and the planner is asked
for cycle i + 1 (landing 3 + i, its prediction step 4 + i): the patch two steps ahead is 4 + i.
The new tilt: a random axis from X+-, Y+- and an angle drawn in the family's range (the large
slope keeps its large range); the patch keeps its projected rectangle and its centre height
(terrain.geometry.make_patch, as the generator makes them).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from pipeline.terrain.geometry import Patch, Terrain, make_patch

TILT_CHOICES = ("X+", "X-", "Y+", "Y-")


def retilted(patch: Patch, axis: str, angle: float) -> Patch:
    """The same projected rectangle and centre height, tilted `angle` rad about `axis`."""
    v = patch.vertices
    return make_patch((float(v[:, 0].min()), float(v[:, 0].max())), (float(v[:, 1].min()), float(v[:, 1].max())),
                      axis, angle, patch.side, patch.index, center_z=float(v[:, 2].mean()),
                      large_slope=patch.large_slope)


def with_patch(terrain: Terrain, patch: Patch) -> Terrain:
    patches = list(terrain.patches)
    patches[patch.index] = patch
    return dataclasses.replace(terrain, patches=tuple(patches))


@dataclasses.dataclass
class TerrainChange:
    """Re-tilt the patch two steps ahead at the start of cycle `at_cycle` (once)."""

    at_cycle: int
    seed: int = 0
    moderate_deg: tuple = (5.0, 12.0)  # configs/terrain: moderate_min/max_deg
    large_deg: tuple = (17.0, 26.0)  # large_min/max_deg, for the large slope itself
    applied_k: int = -1  # simulator step it was applied at
    patch_index: int = -1
    old: dict | None = None
    new: dict | None = None

    def draw(self, patch: Patch) -> Patch:
        rng = np.random.default_rng(self.seed)
        lo, hi = self.large_deg if patch.large_slope else self.moderate_deg
        for _ in range(20):  # a different tilt than the patch had
            axis, angle = str(rng.choice(TILT_CHOICES)), math.radians(float(rng.uniform(lo, hi)))
            if axis != patch.tilt_axis or abs(angle - patch.tilt_angle) > math.radians(1.0):
                break
        return retilted(patch, axis, angle)

    def maybe_apply(self, sim, cycle: int) -> bool:
        if cycle != self.at_cycle or self.applied_k >= 0:
            return False
        idx = 4 + cycle
        terrain = sim.scene.terrain
        if idx >= len(terrain.patches):
            return False
        old = terrain.patches[idx]
        new = self.draw(old)
        apply_patch(sim, new)
        self.applied_k, self.patch_index = int(sim.k), idx
        self.old = {"tilt_axis": old.tilt_axis, "tilt_deg": math.degrees(old.tilt_angle)}
        self.new = {"tilt_axis": new.tilt_axis, "tilt_deg": math.degrees(new.tilt_angle)}
        return True

    def summary(self) -> str:
        if self.applied_k < 0:
            return ""
        return (f"patch {self.patch_index} {self.old['tilt_axis']} {self.old['tilt_deg']:.1f} deg -> "
                f"{self.new['tilt_axis']} {self.new['tilt_deg']:.1f} deg at cycle {self.at_cycle}")


def apply_patch(sim, patch: Patch) -> None:
    """Replace one patch in the running scene (its box removed, the new one added) and in
    sim.scene.terrain, which the realtime loop sends the planner with its next request."""
    import pybullet as pb

    from pipeline.sim.scene import patch_box_pose, patch_colour, quat_from_matrix

    sc, cid = sim.scene, sim.scene.client
    old_id = sc.patch_ids[patch.index]
    pb.removeBody(old_id, physicsClientId=cid)
    half, centre, R = patch_box_pose(patch)
    col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half.tolist(), physicsClientId=cid)
    vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=half.tolist(), rgbaColor=patch_colour(patch),
                               physicsClientId=cid)
    bid = pb.createMultiBody(0, col, vis, centre.tolist(), quat_from_matrix(R), physicsClientId=cid)
    pb.changeDynamics(bid, -1, lateralFriction=sim.th.mu, physicsClientId=cid)
    sc.patch_ids[patch.index] = bid
    sim.patch_set = set(sc.patch_ids)
    sc.terrain = with_patch(sc.terrain, patch)


__all__ = ["TerrainChange", "retilted", "with_patch", "apply_patch"]
