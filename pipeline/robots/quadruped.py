"""3-D quadruped single-rigid-body model with ANYmal's mass, inertia and nominal feet (ch. 9.4.4).

Mass, composite inertia about the CoM and the nominal foot positions (relative to the CoM, base
frame) come from the `anymal_b_simple` URDF of example-robot-data via pinocchio, evaluated in the
SRDF "standing" posture. Leg order (rows of the gait pattern matrix): LF, LH, RF, RH.
"""
from __future__ import annotations

import functools
import site
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.checks import check_range
from pipeline.robots.srb import SingleRigidBodyModel

LEGS = ("LF", "LH", "RF", "RH")
# m: anymal_b_simple's `*_FOOT` frame lies 0.02325 m below the centre of its 0.031 m collision
# sphere (along the shank), so with the shank along the normal it is this far above the ground
# contact point (the SRB model's foothold)
FOOT_RADIUS = 0.031 - 0.02325
FEET = tuple(f"{l}_FOOT" for l in LEGS)
# SRDF group_state "standing" of anymal_b_simple (HAA, HFE, KFE per leg)
STANDING = {"LF": (-0.1, 0.7, -1.0), "RF": (0.1, 0.7, -1.0),
            "LH": (-0.1, -0.7, 1.0), "RH": (0.1, -0.7, 1.0)}


def share_dir() -> Path:
    for sp in site.getsitepackages() + [site.getusersitepackages()]:
        p = Path(sp) / "cmeel.prefix" / "share"
        if (p / "example-robot-data").exists():
            return p
    raise FileNotFoundError("example-robot-data not found under any site-packages/cmeel.prefix/share")


def anymal_urdf() -> Path:
    return share_dir() / "example-robot-data/robots/anymal_b_simple_description/robots/anymal.urdf"


@functools.lru_cache(maxsize=1)
def anymal_urdf_properties() -> dict:
    """Mass, centroidal inertia (base frame) and foot positions relative to the CoM (base frame)."""
    import pinocchio as pin

    model = pin.buildModelFromUrdf(str(anymal_urdf()), pin.JointModelFreeFlyer())
    data = model.createData()
    q = pin.neutral(model)
    for leg, (haa, hfe, kfe) in STANDING.items():
        for jn, val in zip(("HAA", "HFE", "KFE"), (haa, hfe, kfe)):
            jid = model.getJointId(f"{leg}_{jn}")
            q[model.joints[jid].idx_q] = val
    pin.forwardKinematics(model, data, q)
    pin.updateFramePlacements(model, data)
    com = pin.centerOfMass(model, data, q)
    pin.ccrba(model, data, q, np.zeros(model.nv))
    inertia = np.array(data.Ig.inertia)  # about the CoM, world axes = base axes (identity base)
    feet = np.array([data.oMf[model.getFrameId(f)].translation - com for f in FEET])
    hips = np.array([data.oMi[model.getJointId(f"{l}_HFE")].translation - com for l in LEGS])
    q0 = pin.neutral(model)  # straight knees: the longest HFE -> FOOT distance
    pin.forwardKinematics(model, data, q0)
    pin.updateFramePlacements(model, data)
    lengths = np.array([np.linalg.norm(data.oMf[model.getFrameId(f"{l}_FOOT")].translation
                                       - data.oMi[model.getJointId(f"{l}_HFE")].translation) for l in LEGS])
    return {"mass": float(sum(i.mass for i in model.inertias)), "inertia": inertia,
            "nominal_feet": feet, "com": np.array(com), "hips": hips, "leg_lengths": lengths}


@dataclass
class AnymalConfig:
    """Config group `robot/anymal`: kinematic box (eq. 34), friction (eq. 33), force and foot-speed
    bounds; the values are the authors' code's (docs/thesis-reference.md)."""

    box_x: float = 0.5
    box_y: float = 0.2
    box_z: float = 0.14
    mu: float = 0.6
    f_max: float = 500.0
    foot_speed_max: float = 2.5
    use_urdf_inertia: bool = True  # False: the authors' diag(1.06933, 2.12851, 2.17389)
    # ours, beside eq. 34's box: every foothold within reach_ratio x the straight leg (HFE -> foot
    # centre) of its hip; 0 = the box only (the thesis). The box alone lets J3 plans put footholds
    # beyond the URDF leg (pipeline/sim/anymal/reach.py), and such plans did not walk in PyBullet;
    # 0.85 is the ratio whose plans walked in the validate-gait runs
    reach_ratio: float = 0.85

    def __post_init__(self):
        for k in ("box_x", "box_y", "box_z", "f_max", "foot_speed_max"):
            check_range(f"robot.{k}", getattr(self, k), lo=1e-6)
        check_range("robot.mu", self.mu, lo=0.0, hi=2.0)
        check_range("robot.reach_ratio", self.reach_ratio, lo=0.0, hi=1.0)


def anymal(cfg: AnymalConfig | None = None) -> SingleRigidBodyModel:
    c = cfg or AnymalConfig()
    props = anymal_urdf_properties()
    inertia = props["inertia"] if c.use_urdf_inertia else np.diag([1.06933, 2.12851, 2.17389])
    h = float(-props["nominal_feet"][:, 2].mean())
    return SingleRigidBodyModel(
        name="anymal", dim=3, mass=props["mass"], inertia=inertia, legs=LEGS,
        nominal_feet=props["nominal_feet"], box_half=np.array([c.box_x, c.box_y, c.box_z]) / 2,
        body_size=np.array([0.63, 0.235, 0.24]), mu=c.mu, f_max=c.f_max,
        foot_speed_max=c.foot_speed_max, com_height_bounds=(h - 0.2, h + 0.2),
        clearance_max=0.5, pitch_bound=np.pi / 6,
        # the SRB foothold is the contact point, FOOT_RADIUS below the foot centre the URDF leg ends at
        hips=props["hips"] if c.reach_ratio > 0 else None,
        leg_reach=c.reach_ratio * props["leg_lengths"] - FOOT_RADIUS if c.reach_ratio > 0 else None,
    ).check()
