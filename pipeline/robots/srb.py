"""The single-rigid-body legged model of the gait-pattern MINLP (thesis ch. 9.3.2, eq. 32-35):
one rigid body with mass-less legs, in 2-D (sagittal plane) or 3-D."""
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
    hips: np.ndarray | None = None  # (n_legs, dim): hip joint in the base frame, from the CoM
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
            raise ConfigError(f"robot.{self.name}: hips and leg_reach are given together or "
                              f"not at all")
        if self.hips is not None:
            want_hips, want_reach = (self.n_legs, self.dim), (self.n_legs,)
            if np.shape(self.hips) != want_hips or np.shape(self.leg_reach) != want_reach:
                raise ConfigError(f"robot.{self.name}.hips / leg_reach: shapes "
                                  f"{np.shape(self.hips)} / {np.shape(self.leg_reach)}, "
                                  f"expected {want_hips} / {want_reach}")
            if np.any(np.asarray(self.leg_reach) <= 0):
                raise ConfigError(f"robot.{self.name}.leg_reach: must be > 0")
        return self
