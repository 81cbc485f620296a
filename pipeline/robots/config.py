"""Config group `robot/`: which robot model the humanoid planner uses."""
from __future__ import annotations

from dataclasses import dataclass

from pipeline.checks import check_range

ROBOTS = ("talos",)
FOOT_SOURCES = ("model", "reference")


@dataclass
class RobotConfig:
    name: str = "talos"
    foot: str = "model"  # "model": sole rectangle measured on the URDF; "reference": 0.22 x 0.12 m

    def __post_init__(self):
        check_range("robot.name", self.name, choices=ROBOTS)
        check_range("robot.foot", self.foot, choices=FOOT_SOURCES)


def robot_model(cfg: RobotConfig):
    """The constant RobotModel (mass, foot rectangle) for `cfg`."""
    from pipeline.robots.talos import talos_robot_model

    return talos_robot_model(foot=cfg.foot)
