"""Stage `publish`: one planner release (pipeline.publish, read by pipeline.planner).

Output `release/`: manifest.json (schema version, sha256 per file, lineage to every input stage
version, package versions, held-out metrics), README.md (model card), robot.json, polytopes.npz,
planner.json, gait/ (maps, warm starts, models) and oracle/ (augment's final oracles).
`publish.name` tags the release; `artifacts/publish/LATEST` names the last one.
"""
from __future__ import annotations

from pipeline.formulations.centroidal import FormulationConfig
from pipeline.publish import PublishConfig, build_release
from pipeline.rhp.loop import RHPConfig
from pipeline.solvers.nlp import SolverConfig
from pipeline.stage import Stage, StageContext, execute

# the oracle: augment's final iteration per family
_ORACLE = ("augment",)

STAGE = Stage(
    name="publish",
    inputs=("kinematics", "gait-tasks", "gait-search", "gait-map") + _ORACLE,
    config={"publish": PublishConfig, "formulation": FormulationConfig, "solver": SolverConfig, "rhp": RHPConfig},
    outputs=("release/manifest.json", "release/README.md"),
    description="planner release: oracle, gait maps + warm starts, polytopes, settings; manifest + model card",
)


def compute(ctx: StageContext) -> dict:
    return build_release(ctx, ctx.config["publish"])


def run(cfg):
    return execute(STAGE, compute, cfg)
