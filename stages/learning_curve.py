"""Stage `learning-curve`: LG-RHP success on the fixed test terrains against the number of
ground-truth train terrains its oracle was fitted on, per family, with the perfect-oracle ceiling
as a line and the oracle's hold-out RMSE beside it (pipeline.oracle.learning_curve).

Not part of `make all` (`make learning-curve`; at medium scale `make medium` runs it). Every fit and
every episode is a resumable task; the fitted oracles are kept under oracles/n<terrains>/.
"""
from __future__ import annotations

import dataclasses

import pandas as pd
import pyarrow as pa

from pipeline.config import ConfigError
from pipeline.formulations.centroidal import FormulationConfig
from pipeline.oracle.learning_curve import (THESIS_TERRAINS, LearningCurveConfig, extrapolate,
                                            holdout_rmse, nested_subsets, plot, size_label,
                                            to_markdown)
from pipeline.oracle.network import OracleNetwork
from pipeline.oracle.training import OracleConfig, fit_families
from pipeline.parallel import Task
from pipeline.rhp.diagnosis import episode_rates
from pipeline.rhp.loop import CHAIN_ONLY_KEYS, RHPConfig
from pipeline.rhp.report import large_slope_section
from pipeline.rhp.rollout import SCHEMAS, rollout_with_variant, shared_task_params
from pipeline.solvers.nlp import SolverConfig
from pipeline.stage import Stage, StageContext, execute

STAGE = Stage(
    name="learning-curve",
    inputs=("terrains", "kinematics", "oracle-dataset"),
    config={"learning_curve": LearningCurveConfig, "oracle": OracleConfig, "rhp": RHPConfig,
            "formulation": FormulationConfig, "solver": SolverConfig},
    outputs=("curve.csv", "report.md", "learning_curve.png", "episodes.parquet", "cycles.parquet"),
    description="LG-RHP success on fixed test terrains vs oracle train terrains, with the perfect-oracle line",
    in_all=False,
    unused_keys=CHAIN_ONLY_KEYS,  # runs no method with a fallback chain
)


def _with_variant(task: dict, seed=None) -> dict:
    out = rollout_with_variant(task, seed)
    out.pop("trajectories")  # the curve needs cycles and episodes only
    return out


def compute(ctx: StageContext) -> dict:
    cfg: LearningCurveConfig = ctx.config["learning_curve"]
    ocfg: OracleConfig = ctx.config["oracle"]
    data = ctx.inputs["oracle-dataset"].read_table("dataset")
    data = data[data.origin == "ground_truth"]
    patches = ctx.inputs["terrains"].read_table("patches")
    by_terrain = {tid: g.to_dict("records") for tid, g in patches[patches.split == "test"].groupby("terrain_id")}

    # plan everything before any work: a size that does not fit fails here
    plan = {}
    for fam in cfg.families:
        rows = data[data.family == fam]
        test_ids = sorted(t for t, r in by_terrain.items() if r[0]["family"] == fam)
        if not test_ids:
            raise ConfigError(f"learning_curve.families: no {fam} test terrain (set terrain.test_counts or "
                              "terrain.test_fraction)")
        if cfg.max_test_terrains_per_family > 0:
            test_ids = test_ids[:cfg.max_test_terrains_per_family]
        hold, subsets = nested_subsets(rows.terrain_id.unique(), cfg.train_terrains, cfg.rmse_holdout_fraction,
                                       cfg.subset_seed, fam)
        plan[fam] = (rows, test_ids, hold, subsets)

    n_rows = {}
    labels = [size_label(n) for n in cfg.train_terrains]
    for lab in labels:  # one resumable fit per size, both families in parallel
        sub = pd.concat([rows[rows.terrain_id.isin(subsets[lab])] for rows, _, _, subsets in plan.values()])
        n_rows.update({(f, lab): int(c) for f, c in sub.family.value_counts().items()})
        fit_families(ctx, sub, ocfg, ctx.out_dir / "oracles" / lab, f"fit-{lab}", f"learning-curve {lab}",
                     lambda fam, g: {"dataset_version": ctx.inputs["oracle-dataset"].version,
                                     "train_terrains": sorted(g.terrain_id.unique().tolist())})

    shared = shared_task_params(ctx)
    ep_tasks = []
    for fam, (_, test_ids, _, subsets) in plan.items():
        for lab in labels:
            oracle = str(ctx.out_dir / "oracles" / lab / f"oracle_{fam}.safetensors")
            ep_tasks += [Task(f"lg-{lab}-{tid}", dict(shared, patches=by_terrain[tid], method="lg", prediction_steps=0,
                                                     oracle=oracle, variant=lab), affinity=f"{lab}-{fam}")
                         for tid in test_ids]
        if cfg.ceiling:
            spec = {"kind": "expert", "prediction_steps": cfg.expert_prediction_steps,
                    "rescue": list(cfg.expert_rescue), "duration_slack": None}
            ep_tasks += [Task(f"expert-{tid}", dict(shared, patches=by_terrain[tid], method="lg", prediction_steps=0,
                                                   perfect_oracle=spec, variant="expert"), affinity="expert", cost=8.0)
                         for tid in test_ids]
    schemas = {k: s.append(pa.field("variant", pa.string())) for k, s in SCHEMAS.items() if k != "trajectories"}
    tabs = ctx.map_tasks(_with_variant, ep_tasks, schemas, name="episodes")
    ep, cy = tabs["episodes"].to_pandas(), tabs["cycles"].to_pandas()
    rates = episode_rates(ep, cy, ["family", "variant"])

    curve_rows = []
    for fam, (rows, _, hold, subsets) in plan.items():
        hold_rows = rows[rows.terrain_id.isin(hold)]
        for lab in labels:
            net = OracleNetwork.load(ctx.out_dir / "oracles" / lab / f"oracle_{fam}.safetensors")
            r = rates[(rates.family == fam) & (rates.variant == lab)].iloc[0].to_dict()
            curve_rows.append({**r, "train_terrains": len(subsets[lab]), "rows": n_rows[(fam, lab)],
                               "holdout_terrains": len(hold), "holdout_rows": len(hold_rows),
                               **{f"rmse_{k}": v for k, v in holdout_rmse(net, hold_rows).items()}})
    curve = pd.DataFrame(curve_rows).drop(columns=["variant"])
    ceiling = rates[rates.variant == "expert"].drop(columns=["variant"])
    predicted = {fam: extrapolate(curve[curve.family == fam], THESIS_TERRAINS[fam],
                                  float(ceiling[ceiling.family == fam].success.iloc[0])
                                  if (ceiling.family == fam).any() else None)
                 for fam in plan}
    curve.to_csv(ctx.out_dir / "curve.csv", index=False)
    ceiling.to_csv(ctx.out_dir / "ceiling.csv", index=False)
    ctx.savefig(plot(curve, ceiling), "learning_curve.png")
    slopes = large_slope_section(ep, patches, dataclasses.asdict(ctx.config["formulation"]))
    (ctx.out_dir / "report.md").write_text(to_markdown(curve, ceiling, predicted) + ("\n" + slopes if slopes else ""))
    return {"curve": curve.to_dict("records"), "ceiling": ceiling.to_dict("records"),
            "predicted_at_thesis_scale": predicted}


def run(cfg):
    return execute(STAGE, compute, cfg)
