"""Robot models (constant data, Pinocchio-style model/data split)."""
from pipeline.robots.talos import (TALOS_REFERENCE, RobotModel, foot_rectangle_from_model,
                                   load_talos_pinocchio, talos_robot_model, talos_urdf_path)

__all__ = ["TALOS_REFERENCE", "RobotModel", "foot_rectangle_from_model", "load_talos_pinocchio",
           "talos_robot_model", "talos_urdf_path"]
