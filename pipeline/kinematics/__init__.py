"""Kinematic reachability polytopes K (c - p) <= k (thesis Fig. 13, eq. 15-16)."""
from pipeline.kinematics.polytopes import (POLYTOPE_SCHEMA, KinematicPolytopes, KinematicsConfig, Polytope,
                                           compute_polytopes, default_polytopes, hull_polytope,
                                           plot_polytopes, sample_standing_configurations)

__all__ = ["POLYTOPE_SCHEMA", "KinematicPolytopes", "KinematicsConfig", "Polytope", "compute_polytopes",
           "default_polytopes", "hull_polytope", "plot_polytopes", "sample_standing_configurations"]
