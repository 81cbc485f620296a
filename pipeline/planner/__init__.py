"""The slim online planner: loads a published release and plans with numpy, casadi and
safetensors only (no torch, scikit-learn, pandas, pyarrow, hydra, omegaconf, joblib).

    from pipeline.planner import Planner
    planner = Planner.load("artifacts/publish")     # LATEST release; every sha256 checked
    cycles = list(planner.plan_episode("examples/terrain.json", n_cycles=4))
"""
from pipeline.planner.cycle import CycleResult
from pipeline.planner.gait import GaitSelection
from pipeline.planner.inputs import (InputShapeError, NonFiniteInputError, OutOfReachError, PatchGeometryError,
                                     PlannerInputError, PlannerState, TaskRangeError, parse_terrain, terrain_to_json)
from pipeline.planner.planner import MODES, Planner, ReleaseContents
from pipeline.planner.release import SCHEMA_VERSION, ReleaseError, verify_release

__all__ = ["Planner", "ReleaseContents", "PlannerState", "CycleResult", "GaitSelection", "terrain_to_json", "MODES", "SCHEMA_VERSION", "ReleaseError", "verify_release",
           "PlannerInputError", "InputShapeError", "NonFiniteInputError", "PatchGeometryError", "OutOfReachError",
           "TaskRangeError", "parse_terrain"]
