"""PyBullet scene: the terrain's contact patches as boxes and the robots' URDFs.

Each patch (thesis ch. 7: a tilted rectangle) becomes a static box whose top face passes through
the patch's 4 sampled vertices: the box frame is the patch frame (`Patch.rotation`, [t_x t_y n])
at the patch centre, lowered by half the box thickness along the normal. The patches of a terrain
are rectangles in 3-D (tilted about one world axis), so the top face matches all four corners.

Friction: PyBullet multiplies the two bodies' lateral friction coefficients, so the patches get
mu = 0.3 (the planner's, docs/thesis-reference.md) and the robot links 1.0; the product is the planner's mu.
"""
from __future__ import annotations

import functools
import os
import re
import tempfile
from dataclasses import dataclass

import numpy as np

from pipeline.robots.talos import share_dir
from pipeline.terrain.geometry import Patch, Terrain

PATCH_THICKNESS = 0.1  # m, box depth below the top face


def _resolve_packages(src: str, name: str) -> str:
    """A copy of `src` with `package://` mesh paths made absolute (PyBullet and placo read it)."""
    share = share_dir()
    text = open(src).read()
    text = re.sub(r"package://", share + "/", text)
    d = os.path.join(tempfile.gettempdir(), f"mclearn-urdf-{os.getuid()}")
    os.makedirs(d, exist_ok=True)
    out = os.path.join(d, name)
    tmp = f"{out}.{os.getpid()}.tmp"
    with open(tmp, "w") as f:
        f.write(text)
    os.replace(tmp, out)  # atomic: parallel workers may write it at once
    return out


@functools.lru_cache(maxsize=None)
def talos_urdf() -> str:
    """Resolved copy of example-robot-data's `talos_reduced_box.urdf`: the same kinematics and
    inertias as `talos_reduced.urdf` (the planner's mass), with box collision soles of
    0.21 x 0.13 m whose bottom is 3 mm below the sole frame."""
    src = os.path.join(share_dir(), "example-robot-data", "robots", "talos_data", "robots",
                       "talos_reduced_box.urdf")
    return _resolve_packages(src, "talos_reduced_box.urdf")


@functools.lru_cache(maxsize=None)
def anymal_urdf() -> str:
    src = os.path.join(share_dir(), "example-robot-data", "robots", "anymal_b_simple_description",
                       "robots", "anymal.urdf")
    return _resolve_packages(src, "anymal.urdf")


def patch_box_pose(patch: Patch, thickness: float = PATCH_THICKNESS):
    """(half extents, centre, rotation matrix) of the box whose top face is the patch."""
    R = patch.rotation
    v = patch.vertices
    local = (v - patch.center) @ R  # patch-frame corners (z = 0 on a planar patch)
    half = np.array([np.ptp(local[:, 0]) / 2, np.ptp(local[:, 1]) / 2, thickness / 2])
    mid = 0.5 * (local[:, :2].max(axis=0) + local[:, :2].min(axis=0))
    centre = patch.center + R @ np.array([mid[0], mid[1], -thickness / 2])
    return half, centre, R


def box_top_corners(half, centre, R) -> np.ndarray:
    """(4, 3) world corners of the box's top face (for the scene test)."""
    s = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], float)
    loc = np.column_stack([s * half[:2], np.full(4, half[2])])
    return centre + loc @ R.T


def quat_from_matrix(R: np.ndarray) -> list[float]:
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(R).as_quat().tolist()  # x, y, z, w (PyBullet's order)


@dataclass
class Scene:
    client: int
    terrain: Terrain
    patch_ids: list[int]  # PyBullet body id per patch (index = Patch.index)
    robot_id: int | None = None

    def disconnect(self):
        import pybullet as pb

        pb.disconnect(self.client)


def connect(gui: bool = False, dt: float = 1e-3) -> int:
    import pybullet as pb

    cid = pb.connect(pb.GUI if gui else pb.DIRECT)
    pb.setGravity(0, 0, -9.80665, physicsClientId=cid)
    pb.setTimeStep(dt, physicsClientId=cid)
    pb.setPhysicsEngineParameter(numSolverIterations=50, physicsClientId=cid)
    return cid


LARGE_SLOPE_RGBA = [0.85, 0.3, 0.2, 1.0]  # the large slope of a CS2 terrain, marked in every picture


def patch_colour(p: Patch) -> list[float]:
    """RGBA of a patch in the pictures: alternating sand shades, the large slope red."""
    if p.large_slope:
        return list(LARGE_SLOPE_RGBA)
    shade = 0.55 + 0.35 * (p.index % 2)
    return [shade, shade * 0.9, 0.7, 1.0]


def add_patches(cid: int, terrain: Terrain, mu: float = 0.3) -> list[int]:
    import pybullet as pb

    ids = []
    for p in terrain.patches:
        half, centre, R = patch_box_pose(p)
        col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half.tolist(), physicsClientId=cid)
        vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=half.tolist(), rgbaColor=patch_colour(p),
                                   physicsClientId=cid)
        bid = pb.createMultiBody(0, col, vis, centre.tolist(), quat_from_matrix(R), physicsClientId=cid)
        pb.changeDynamics(bid, -1, lateralFriction=mu, physicsClientId=cid)
        ids.append(bid)
    return ids


def build_scene(terrain: Terrain, gui: bool = False, dt: float = 1e-3, mu: float = 0.3) -> Scene:
    cid = connect(gui, dt)
    return Scene(client=cid, terrain=terrain, patch_ids=add_patches(cid, terrain, mu))


def load_robot(scene: Scene, urdf: str, base_pos=(0, 0, 1.0), base_quat=(0, 0, 0, 1)) -> int:
    """Load a floating-base robot; every link gets lateral friction 1 (x patch mu = planner mu)
    and PyBullet's default velocity motors are switched off (force 0) for torque control."""
    import pybullet as pb

    cid = scene.client
    rid = pb.loadURDF(urdf, list(base_pos), list(base_quat), useFixedBase=False,
                      flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=cid)
    pb.changeDynamics(rid, -1, linearDamping=0.0, angularDamping=0.0, physicsClientId=cid)
    for j in range(-1, pb.getNumJoints(rid, physicsClientId=cid)):
        # a separate call: with the damping arguments PyBullet left the links' friction at 0.5
        pb.changeDynamics(rid, j, lateralFriction=1.0, physicsClientId=cid)
    for j in range(-1, pb.getNumJoints(rid, physicsClientId=cid)):
        got = pb.getDynamicsInfo(rid, j, physicsClientId=cid)[1]
        if abs(got - 1.0) > 1e-9:
            raise RuntimeError(f"link {j}: lateral friction {got}, expected 1.0 (combined mu would be off)")
    for j in range(pb.getNumJoints(rid, physicsClientId=cid)):
        pb.setJointMotorControl2(rid, j, pb.VELOCITY_CONTROL, force=0.0, physicsClientId=cid)
    scene.robot_id = rid
    return rid


SOLE_CORNER_LINKS = {"L": ("left_sole_link", "left_sole_corner"), "R": ("right_sole_link", "right_sole_corner")}


@functools.lru_cache(maxsize=None)
def talos_placo_urdf(length: float = 0.21, width: float = 0.13) -> str:
    """`talos_urdf()` plus four massless frames per sole at the corners of the box sole
    (`left_sole_corner_0..3`, `right_sole_corner_0..3`, in the sole plane): the controller's model
    only (placo makes fixed joints frames, the configuration is unchanged); PyBullet loads
    `talos_urdf()`. Corner k is at (+-length/2, +-width/2, 0) in the sole frame."""
    text = open(talos_urdf()).read()
    extra = []
    signs = ((1, 1), (-1, 1), (-1, -1), (1, -1))
    for parent, stem in SOLE_CORNER_LINKS.values():
        for k, (sx, sy) in enumerate(signs):
            name = f"{stem}_{k}"
            extra.append(
                f'  <link name="{name}"/>\n'
                f'  <joint name="{name}_fix_joint" type="fixed">\n'
                f'    <parent link="{parent}"/>\n    <child link="{name}"/>\n'
                f'    <origin rpy="0 0 0" xyz="{sx * length / 2:.6f} {sy * width / 2:.6f} 0.0"/>\n'
                f'  </joint>\n')
    i = text.rindex("</robot>")
    text = text[:i] + "".join(extra) + text[i:]
    d = os.path.join(tempfile.gettempdir(), f"mclearn-urdf-{os.getuid()}")
    out = os.path.join(d, f"talos_reduced_box_corners_{length:.3f}_{width:.3f}.urdf")
    tmp = f"{out}.{os.getpid()}.tmp"
    with open(tmp, "w") as f:
        f.write(text)
    os.replace(tmp, out)
    return out
