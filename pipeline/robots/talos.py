"""Talos from example-robot-data's `talos_reduced.urdf` (thesis ch. 4.3, 7.1).

`RobotModel` is the constant data the planners need (mass, gravity, foot rectangle, sole frame
names); it never changes during a solve. The Pinocchio model (kinematic tree) is loaded once and
cached; per-evaluation buffers (`pinocchio.Data`) are created by the caller (model/data split).
"""
from __future__ import annotations

import functools
import os
import site
from dataclasses import dataclass

import numpy as np

GRAVITY = 9.80665  # docs/thesis-reference.md, humanoid centroidal TO


@dataclass(frozen=True)
class RobotModel:
    """Constant robot data used by the centroidal TO (thesis ch. 4.4)."""

    name: str
    mass: float  # kg, total mass of the URDF
    foot_length: float  # m, rectangle along the sole x axis
    foot_width: float  # m, along the sole y axis
    gravity: float = GRAVITY
    left_sole: str = "left_sole_link"
    right_sole: str = "right_sole_link"
    source: str = ""  # where mass and foot come from

    @property
    def contact_offsets(self) -> np.ndarray:
        """(4, 3) contact points (rectangle vertices) in the foot / patch frame (assumption 5)."""
        a, b = self.foot_length / 2, self.foot_width / 2
        return np.array([[a, b, 0.0], [-a, b, 0.0], [-a, -b, 0.0], [a, -b, 0.0]])

    @property
    def weight(self) -> float:
        return self.mass * self.gravity


# The values of docs/thesis-reference.md (authors' 95 kg replaced by the URDF sum): used when Pinocchio or
# the URDF are not importable; `talos_robot_model()` measures them from the model.
TALOS_REFERENCE = RobotModel(name="talos", mass=90.272192, foot_length=0.22, foot_width=0.12,
                             source="reference")


def share_dir() -> str:
    for sp in site.getsitepackages() + [site.getusersitepackages()]:
        d = os.path.join(sp, "cmeel.prefix", "share")
        if os.path.isdir(os.path.join(d, "example-robot-data")):
            return d
    raise FileNotFoundError("example-robot-data not found under site-packages/cmeel.prefix/share")


def talos_urdf_path() -> tuple[str, str]:
    """(urdf path, package dir) of example-robot-data's talos_reduced.urdf."""
    share = share_dir()
    urdf = os.path.join(share, "example-robot-data", "robots", "talos_data", "robots",
                        "talos_reduced.urdf")
    if not os.path.exists(urdf):
        raise FileNotFoundError(urdf)
    return urdf, share


@functools.lru_cache(maxsize=1)
def load_talos_pinocchio(with_collision: bool = False):
    """Pinocchio model with a free-flyer base (nq 39, nv 38); optionally the collision model."""
    import pinocchio as pin

    urdf, share = talos_urdf_path()
    model = pin.buildModelFromUrdf(urdf, pin.JointModelFreeFlyer())
    if not with_collision:
        return model, None
    geom = pin.buildGeomFromUrdf(model, urdf, pin.GeometryType.COLLISION, package_dirs=[share])
    return model, geom


def foot_rectangle_from_model(side: str = "left", contact_height: float = 0.005) -> tuple[float, float]:
    """Sole rectangle (length, width) measured on the foot's collision mesh.

    Takes the mesh vertices of the ankle-roll link (`leg_<side>_6_link`) that lie within
    `contact_height` of the sole plane, in the sole frame, and returns their x / y extents."""
    import pinocchio as pin

    model, geom = load_talos_pinocchio(with_collision=True)
    data, gdata = model.createData(), geom.createData()
    q = pin.neutral(model)
    pin.framesForwardKinematics(model, data, q)
    pin.updateGeometryPlacements(model, data, geom, gdata, q)
    sole = data.oMf[model.getFrameId(f"{side}_sole_link")]
    pts = []
    for i, obj in enumerate(geom.geometryObjects):
        if obj.name.startswith(f"leg_{side}_6_link"):
            V = np.asarray(obj.geometry.vertices())
            M = gdata.oMg[i]
            W = V @ M.rotation.T + M.translation
            pts.append((W - sole.translation) @ sole.rotation)  # sole frame
    if not pts:
        raise ValueError(f"no collision mesh for leg_{side}_6_link")
    S = np.vstack(pts)
    S = S[S[:, 2] <= S[:, 2].min() + contact_height]
    return float(np.ptp(S[:, 0])), float(np.ptp(S[:, 1]))


@functools.lru_cache(maxsize=4)
def talos_robot_model(foot: str = "model") -> RobotModel:
    """Talos with the mass summed from the URDF; foot = "model" (measured on the collision mesh)
    or "reference" (0.22 x 0.12 m, docs/thesis-reference.md)."""
    import pinocchio as pin

    model, _ = load_talos_pinocchio()
    mass = float(pin.computeTotalMass(model))
    if foot == "model":
        length, width = foot_rectangle_from_model("left")
        src = "urdf mass + collision-mesh sole footprint"
    elif foot == "reference":
        length, width = TALOS_REFERENCE.foot_length, TALOS_REFERENCE.foot_width
        src = "urdf mass + reference foot"
    else:
        raise ValueError(f"foot must be 'model' or 'reference', got {foot!r}")
    return RobotModel(name="talos", mass=mass, foot_length=round(length, 4),
                      foot_width=round(width, 4), source=src)
