"""2-D half-cheetah single-rigid-body model with two mass-less legs (thesis ch. 9.4.2, Fig. 37).

Sagittal plane (x forward, z up); the pitch angle theta is counter-clockwise in the x-z plane
(nose up for theta > 0 with the front leg at +x). The body's values are not in the thesis text;
HalfCheetahConfig's defaults are the authors' code's (docs/thesis-reference.md).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.checks import check_range
from pipeline.robots.srb import SingleRigidBodyModel


@dataclass
class HalfCheetahConfig:
    """Config group `robot/half_cheetah` (thesis ch. 9.4.2, Fig. 37)."""

    mass: float = 45.0
    izz: float = 2.1  # pitch inertia (the thesis's "Izz" of the sagittal model)
    body_length: float = 0.6
    body_height: float = 0.2
    leg_length: float = 0.45  # nominal foot 0.45 m below the body's lower border
    box_x: float = 0.4  # full kinematic box size
    box_z: float = 0.4
    mu: float = 0.6
    f_max: float = 1000.0
    foot_speed_max: float = 2.5

    def __post_init__(self):
        for k in ("mass", "izz", "body_length", "body_height", "leg_length", "box_x", "box_z",
                  "f_max", "foot_speed_max"):
            check_range(f"robot.{k}", getattr(self, k), lo=1e-6)
        check_range("robot.mu", self.mu, lo=0.0, hi=2.0)


def half_cheetah(cfg: HalfCheetahConfig | None = None) -> SingleRigidBodyModel:
    """The 2-D half-cheetah: front leg F and hind leg H at the body's ends (rows F, H)."""
    c = cfg or HalfCheetahConfig()
    half_l = c.body_length / 2
    return SingleRigidBodyModel(
        name="half_cheetah", dim=2, mass=c.mass, inertia=np.array([[c.izz]]),
        legs=("F", "H"),
        nominal_feet=np.array([[half_l, -(c.body_height / 2 + c.leg_length)],
                               [-half_l, -(c.body_height / 2 + c.leg_length)]]),
        box_half=np.array([c.box_x / 2, c.box_z / 2]),
        body_size=np.array([c.body_length, c.body_height]),
        mu=c.mu, f_max=c.f_max, foot_speed_max=c.foot_speed_max,
        com_height_bounds=(0.2, 3.0), clearance_max=3.0,
    ).check()
