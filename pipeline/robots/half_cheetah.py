"""2-D half-cheetah single-rigid-body model with two mass-less legs (thesis ch. 9.4.2, Fig. 37).

Sagittal plane (x forward, z up); the pitch angle theta is counter-clockwise in the x-z plane
(nose up for theta > 0 with the front leg at +x). Values: REFERENCE.md "Gait-pattern MINLP".
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.checks import ConfigError, check_range


@dataclass
class SingleRigidBodyModel:
    """Parameters shared by the 2-D and 3-D single-rigid-body models (eq. 32-35)."""

    name: str
    dim: int  # 2 (x, z) or 3 (x, y, z)
    mass: float
    inertia: np.ndarray  # (1, 1) in 2-D (Iyy), (3, 3) in 3-D, body frame, about the CoM
    legs: tuple  # leg names, in the row order of the gait pattern matrix
    nominal_feet: np.ndarray  # (n_legs, dim): default foot position p~_l in the base frame (eq. 34)
    box_half: np.ndarray  # (dim,): half side lengths b of the kinematic box (eq. 34)
    body_size: np.ndarray  # (dim,): full body extents (for plots)
    mu: float = 0.6  # friction coefficient (eq. 33)
    f_max: float = 1000.0  # big-M / upper bound of each force component (eq. 35c)
    foot_speed_max: float = 2.5  # |p_dot| bound, also the big-M of eq. 35d (velocity)
    clearance_max: float = 1.0  # big-M of the non-penetration equality sigma(p) = 0 (eq. 35d)
    g: float = 9.80665
    com_height_bounds: tuple = (0.1, 1.0)  # along the terrain normal
    pitch_bound: float = np.pi / 3  # |theta - gamma| (2-D) / |roll|,|pitch| (3-D)
    com_speed_max: float = 6.0
    ang_speed_max: float = 10.0
    # hip-centred leg reach (ours, beside eq. 34's box): |R^T (p_l - c) - hips_l| <= leg_reach_l at
    # every knot; None: the box only (the thesis)
    hips: np.ndarray | None = None  # (n_legs, dim): hip joint in the base frame, relative to the CoM
    leg_reach: np.ndarray | None = None  # (n_legs,): m, largest foothold-hip distance

    @property
    def n_legs(self) -> int:
        return len(self.legs)

    @property
    def n_rot(self) -> int:
        return 1 if self.dim == 2 else 3

    @property
    def nominal_height(self) -> float:
        return float(-self.nominal_feet[:, -1].mean())

    def check(self):
        check_range(f"robot.{self.name}.mass", self.mass, lo=1e-3)
        check_range(f"robot.{self.name}.mu", self.mu, lo=0.0, hi=2.0)
        check_range(f"robot.{self.name}.f_max", self.f_max, lo=1.0)
        check_range(f"robot.{self.name}.foot_speed_max", self.foot_speed_max, lo=0.01)
        if self.nominal_feet.shape != (self.n_legs, self.dim):
            raise ConfigError(f"robot.{self.name}.nominal_feet: shape {self.nominal_feet.shape}, "
                              f"expected {(self.n_legs, self.dim)}")
        if np.any(np.asarray(self.box_half) <= 0):
            raise ConfigError(f"robot.{self.name}.box_half: must be > 0")
        if (self.hips is None) != (self.leg_reach is None):
            raise ConfigError(f"robot.{self.name}: hips and leg_reach are given together or not at all")
        if self.hips is not None:
            if np.shape(self.hips) != (self.n_legs, self.dim) or np.shape(self.leg_reach) != (self.n_legs,):
                raise ConfigError(f"robot.{self.name}.hips / leg_reach: shapes {np.shape(self.hips)} / "
                                  f"{np.shape(self.leg_reach)}, expected {(self.n_legs, self.dim)} / {(self.n_legs,)}")
            if np.any(np.asarray(self.leg_reach) <= 0):
                raise ConfigError(f"robot.{self.name}.leg_reach: must be > 0")
        return self


@dataclass
class HalfCheetahConfig:
    """Config group `robot/half_cheetah` (REFERENCE.md, Gait-pattern MINLP)."""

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
