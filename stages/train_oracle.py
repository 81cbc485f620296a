"""Stage `train-oracle`: one oracle per terrain family (thesis ch. 6.2.2, trained separately).

Per family: oracle_<family>.safetensors + oracle_<family>.json (pipeline.oracle.network format:
architecture, normalisation, layout hash, metrics, learning curve), learning_curve_<family>.png.
validation_rmse.json / .md: per-output RMSE on the held-out terrains, physical units.
"""
from __future__ import annotations

from pipeline.oracle.training import OracleConfig, fit_families, plot_learning_curve, rmse_markdown
from pipeline.stage import Stage, StageContext, execute

STAGE = Stage(
    name="train-oracle",
    inputs=("oracle-dataset",),
    config={"oracle": OracleConfig},
    outputs=("validation_rmse.json", "validation_rmse.md"),
    description="torch MLP oracle per family (safetensors + JSON), learning curves, validation RMSE",
)


def compute(ctx: StageContext) -> dict:
    cfg: OracleConfig = ctx.config["oracle"]
    ds = ctx.inputs["oracle-dataset"]
    df = ds.read_table("dataset")
    fams = sorted(df.family.unique())
    short = {f: int(df[df.family == f].terrain_id.nunique()) for f in fams}
    short = {f: n for f, n in short.items() if n < cfg.min_terrains}
    if short:  # fail before training anything
        raise RuntimeError(f"train-oracle: families {short} have fewer than oracle.min_terrains="
                           f"{cfg.min_terrains} terrains in the dataset (the validation split holds out whole "
                           f"terrains); raise terrain.counts or ground_truth.max_terrains_per_family")
    fits = fit_families(ctx, df, cfg, ctx.out_dir, "fit", "train-oracle",
                        lambda fam, g: {"dataset_version": ds.version, "origins": sorted(g.origin.unique().tolist())})
    per_family = {}
    for fam in fams:
        ctx.savefig(plot_learning_curve(fits[fam]["history"], fam), f"learning_curve_{fam}.png")
        per_family[fam] = fits[fam]["metrics"]
    ctx.write_json("validation_rmse.json", per_family)
    (ctx.out_dir / "validation_rmse.md").write_text(
        "Oracle validation RMSE per output (held-out terrains, physical units; frame W_Sigma)\n\n"
        + rmse_markdown(per_family))
    return {"families": {f: {k: m[k] for k in ("n_rows", "n_validation_rows", "n_terrains", "best_epoch",
                                               "epochs_run", "best_validation_loss")}
                         for f, m in per_family.items()}}


def run(cfg):
    return execute(STAGE, compute, cfg)
