"""Kinematic reachability polytopes K (c - p) <= k (thesis Fig. 13, eq. 15-16)."""
from pipeline.kinematics.polytopes import (KinematicPolytopes, project_com, KinematicsConfig, Polytope,
                                           compute_polytopes, default_polytopes, hull_polytope,
                                           plot_polytopes, sample_standing_configurations)

__all__ = ["POLYTOPE_SCHEMA", "KinematicPolytopes", "project_com", "KinematicsConfig", "Polytope", "compute_polytopes",
           "default_polytopes", "hull_polytope", "plot_polytopes", "sample_standing_configurations"]


def __getattr__(name):  # POLYTOPE_SCHEMA needs pyarrow: built on first use (the slim planner has none)
    if name == "POLYTOPE_SCHEMA":
        from pipeline.kinematics import polytopes

        return polytopes.POLYTOPE_SCHEMA
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
