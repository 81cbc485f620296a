"""The slim online planner: loads a published release and plans with numpy, casadi and
safetensors only (no torch, scikit-learn, pandas, pyarrow, hydra, omegaconf, joblib).

    from pipeline.planner import Planner
    planner = Planner.load("artifacts/publish")     # LATEST release; every sha256 checked
    cycles = list(planner.rhp("pipeline/planner/sample_terrain.json", n_cycles=4))
"""
from pipeline.planner.cycle import CycleResult
from pipeline.planner.inputs import (InputShapeError, NonFiniteInputError, OutOfReachError, PatchGeometryError,
                                     PlannerInputError, PlannerState, TaskRangeError, parse_terrain)
from pipeline.planner.planner import MODES, Planner
from pipeline.planner.release import SCHEMA_VERSION, ReleaseError, verify_release

__all__ = ["Planner", "PlannerState", "CycleResult", "MODES", "SCHEMA_VERSION", "ReleaseError", "verify_release",
           "PlannerInputError", "InputShapeError", "NonFiniteInputError", "PatchGeometryError", "OutOfReachError",
           "TaskRangeError", "parse_terrain"]
