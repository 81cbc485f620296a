"""Stage `augment`: the oracle's incremental training (thesis ch. 6.2.2, Fig. 20-21, Table 6).

Iteration i = 1..augment.iterations: train O_i on D_i (one oracle per family, as train-oracle),
roll out LG-RHP (`lg`) with O_i on the training terrains, then (except after the last iteration)
add recovery demonstrations of the ground-truth RHP from the states the strategy picks
(pipeline.oracle.dagger): D_{i+1} = D_i + new. Every LG rollout, recovery and trained oracle is
kept in the stage's shards, so a killed run resumes at the iteration and shard where it stopped.

Outputs: iterations.parquet + table6.md (episodic LG success per iteration and family, dataset
size, points added, recovery lengths), lg_cycles / lg_episodes / recoveries.parquet (with an
`iteration` column), lg_trajectories.parquet (the episodes of each family's published oracle:
lg-rollouts reuses them for its train terrains), dataset.parquet (D of the last iteration, rows tagged by origin),
iter_<i>/oracle_<family>.{safetensors,json} for every iteration and final/ = the iteration with
the best episodic success per family, large slopes over their window (later iterations win ties;
the thesis uses "the oracle with the best prediction accuracy"), success_per_iteration.png.
"""
from __future__ import annotations

import shutil

import numpy as np
import pandas as pd

from pipeline.oracle.dagger import AugmentConfig, noisy_copies, recovery_starts, rejoin_reference, rejoined
from pipeline.oracle.dataset import OracleDatasetConfig, dataset_from_cycles, drop_outliers
from pipeline.oracle.training import OracleConfig, fit_families
from pipeline.parallel import Task
from pipeline.rhp.loop import RHPConfig
from pipeline.rhp.report import scored_episodes
from pipeline.rhp.rollout import SCHEMAS, rollout_episode_task, shared_task_params
from pipeline.formulations.centroidal import FormulationConfig
from pipeline.solvers.nlp import SolverConfig
from pipeline.stage import Stage, StageContext, execute

STAGE = Stage(
    name="augment",
    inputs=("terrains", "kinematics", "ground-truth", "oracle-dataset"),
    config={"augment": AugmentConfig, "oracle": OracleConfig, "oracle_dataset": OracleDatasetConfig,
            "rhp": RHPConfig, "formulation": FormulationConfig, "solver": SolverConfig},
    outputs=("iterations.parquet", "table6.md", "lg_cycles.parquet", "lg_episodes.parquet", "lg_trajectories.parquet",
             "recoveries.parquet", "dataset.parquet"),
    description="DAgger-style targeted augmentation: O_i on D_i, LG rollouts, recoveries, Table 6",
)


def _train(ctx: StageContext, dataset: pd.DataFrame, it: int, cfg: OracleConfig) -> dict:
    """O_it per family, fitted in parallel and kept in the shards (a resumed run reloads instead
    of retraining)."""
    fits = fit_families(ctx, dataset, cfg, ctx.shard_root / f"oracle_iter_{it}" / "oracles", f"oracle_iter_{it}",
                        f"augment O_{it}", lambda fam, g: {"iteration": it, "rows": int(len(g)),
                                                          "origins": sorted(g.origin.unique().tolist())})
    return {fam: f["path"] for fam, f in fits.items()}


def window_end(patch_rows: list) -> int:
    """The cycle that takes the foot off the terrain's large slope (thesis ch. 7.4); -1 without one."""
    from pipeline.terrain import terrain_from_rows

    step = terrain_from_rows(patch_rows).large_step
    return -1 if step is None else int(step) + 2


def compute(ctx: StageContext) -> dict:
    acfg: AugmentConfig = ctx.config["augment"]
    dcfg: OracleDatasetConfig = ctx.config["oracle_dataset"]
    patches = ctx.inputs["terrains"].read_table("patches")
    dataset = ctx.inputs["oracle-dataset"].read_table("dataset")
    gt = ctx.inputs["ground-truth"]
    gt_cycles = gt.read_table("cycles")
    gt_cfg = gt.manifest["config"]["ground_truth"]
    if acfg.split != "all":
        patches = patches[patches.split == acfg.split]
    families = sorted(dataset.family.unique())
    by_terrain = {tid: g.to_dict("records") for tid, g in patches.groupby("terrain_id", sort=True)
                  if g.family.iloc[0] in families}
    if acfg.max_terrains_per_family > 0:
        keep = []
        for fam in families:
            keep += [t for t, rows in by_terrain.items() if rows[0]["family"] == fam][:acfg.max_terrains_per_family]
        by_terrain = {t: by_terrain[t] for t in keep}
    if not by_terrain:
        raise RuntimeError(f"augment: no {acfg.split} terrain of the dataset's families {families}")
    shared = shared_task_params(ctx)
    ref = rejoin_reference(gt_cycles, acfg)
    rows, lg_cy, lg_ep, recs, lg_tr = [], [], [], [], {}
    best = {}  # family -> (success, iteration)
    stale = 0
    for it in range(1, acfg.iterations + 1):
        oracles = _train(ctx, dataset, it, ctx.config["oracle"])
        tasks = [Task(f"lg-{tid}", dict(shared, patches=p, method="lg", prediction_steps=0,
                                        oracle=oracles[p[0]["family"]]), affinity="lg")
                 for tid, p in by_terrain.items()]
        t = ctx.map_tasks(rollout_episode_task, tasks, SCHEMAS, name=f"lg_iter_{it}", write=False)
        ep, cy = t["episodes"].to_pandas().assign(iteration=it), t["cycles"].to_pandas().assign(iteration=it)
        lg_ep.append(ep), lg_cy.append(cy)
        lg_tr[it] = t["trajectories"].to_pandas().assign(iteration=it)
        row = {"iteration": it, "strategy": acfg.strategy, "dataset_rows": int(len(dataset))}
        for fam in families:
            whole = ep[ep.family == fam]
            e, n_approach = scored_episodes(whole, fam)  # large: over the large-slope window (ch. 7.4)
            row[f"success_{fam}"] = float(e.success.mean()) if len(e) else float("nan")
            row[f"episodes_{fam}"] = int(len(e))
            row[f"approach_failed_{fam}"] = n_approach
            row[f"whole_episode_success_{fam}"] = float(whole.success.mean()) if len(whole) else float("nan")
            if len(e) and (fam not in best or row[f"success_{fam}"] >= best[fam][0]):
                best[fam] = (row[f"success_{fam}"], it)
        mean_success = float(np.nanmean([row[f"success_{fam}"] for fam in families]))
        improved = not rows or mean_success > max(r["mean_success"] for r in rows)
        stale = 0 if improved else stale + 1
        row["mean_success"] = mean_success
        last = it == acfg.iterations or (acfg.patience and stale >= acfg.patience)
        new = pd.DataFrame()
        if not last:
            if acfg.strategy == "noise":
                new = noisy_copies(dataset, acfg, it)
            else:
                starts = recovery_starts(ep, cy, acfg)
                rtasks = []
                for s in starts:
                    p = by_terrain[s["terrain_id"]]
                    not_before = window_end(p) if acfg.recover_through_window else -1
                    n_rec = max(acfg.max_recovery_cycles, not_before + 1 - s["cycle"])
                    rtasks.append(Task(
                        f"rec-{s['terrain_id']}-c{s['cycle']}",
                        # the ground truth's own solve, its re-solves included (its labels)
                        dict(shared, patches=p, method=gt_cfg["method"], prediction_steps=gt_cfg["prediction_steps"],
                             rhp=dict(shared["rhp"], max_cycles=s["cycle"] + n_rec, rescue=list(gt_cfg.get("rescue", []))),
                             initial_state={k: s[k] for k in ("cycle", "x", "foot_pos", "foot_patch_index")},
                             rejoin={**ref, "cycles": ref["cycles"].get(s["terrain_id"], {}), "not_before": not_before}),
                        affinity="recovery"))
                r = ctx.map_tasks(rollout_episode_task, rtasks, SCHEMAS, name=f"recovery_iter_{it}", write=False)
                rcy = r["cycles"].to_pandas()
                for tid, g in rcy.groupby("task_id"):
                    g = g.sort_values("cycle")
                    last_row = g.iloc[-1].to_dict()
                    terr = str(g.terrain_id.iloc[0])
                    recs.append({"iteration": it, "task_id": tid, "terrain_id": terr, "family": g.family.iloc[0],
                                 "start_cycle": int(g.cycle.min()), "cycles": int(len(g)),
                                 "succeeded": int(g.success.sum()),
                                 "rejoined": rejoined(last_row, {**ref, "cycles": ref["cycles"].get(terr, {})})})
                new = dataset_from_cycles(rcy, origin=f"augment-{it}") if len(rcy) else pd.DataFrame()
            if len(new) and dcfg.drop_outliers:
                new, _ = drop_outliers(new, dcfg.outlier_limits)
            dataset = pd.concat([dataset, new], ignore_index=True) if len(new) else dataset
        row["points_added"] = int(len(new))
        it_recs = [r for r in recs if r["iteration"] == it]
        row["recoveries"] = len(it_recs)
        row["recoveries_rejoined"] = int(sum(r["rejoined"] for r in it_recs))
        row["recovery_cycles_median"] = float(pd.Series([r["cycles"] for r in it_recs]).median()) if it_recs else float("nan")
        rows.append(row)
        out = ctx.out_dir / f"iter_{it}"
        out.mkdir(exist_ok=True)
        for fam, pth in oracles.items():
            for ext in ("safetensors", "json"):
                shutil.copy2(pth.replace(".safetensors", f".{ext}"), out / f"oracle_{fam}.{ext}")
        if last:
            break
    final = ctx.out_dir / "final"
    final.mkdir()
    for fam, (_, it) in best.items():
        for ext in ("safetensors", "json"):
            shutil.copy2(ctx.out_dir / f"iter_{it}" / f"oracle_{fam}.{ext}", final / f"oracle_{fam}.{ext}")
    table = pd.DataFrame(rows)
    ctx.write_table("iterations", table)
    ctx.write_table("lg_cycles", pd.concat(lg_cy, ignore_index=True).drop(columns=["task_id"]))
    ctx.write_table("lg_episodes", pd.concat(lg_ep, ignore_index=True).drop(columns=["task_id"]))
    # the trajectories of each family's published oracle (lg-rollouts reuses these train episodes)
    kept = [lg_tr[it][lg_tr[it].family == fam] for fam, (_, it) in sorted(best.items())]
    ctx.write_table("lg_trajectories", pd.concat(kept or [lg_tr[max(lg_tr)].iloc[:0]], ignore_index=True)
                    .drop(columns=["task_id"]))
    ctx.write_table("recoveries", pd.DataFrame(recs, columns=["iteration", "task_id", "terrain_id", "family",
                                                              "start_cycle", "cycles", "succeeded", "rejoined"]))
    ctx.write_table("dataset", dataset)
    (ctx.out_dir / "table6.md").write_text(table6_markdown(table, families, best))
    ctx.savefig(_plot(table, families), "success_per_iteration.png")
    return {"iterations": rows, "final_oracle_iteration": {f: it for f, (_, it) in best.items()},
            "dataset_rows": int(len(dataset))}


THESIS_TABLE6 = {"moderate": [67.2, 76.2, 80.3, 81.8, 82.1], "large": [71.5, 75.3, 79.5, 80.4, 81.0]}


def table6_markdown(table: pd.DataFrame, families, best) -> str:
    out = ["# Incremental training of the oracle (thesis Table 6)", "",
           "LG-RHP episodic success on the training terrains with the oracle of each iteration "
           f"(strategy {table.strategy.iloc[0]}); thesis numbers in brackets (3852 moderate / 6245 large "
           "training terrains; ours: the counts in the columns). Large slopes are scored over their "
           "window (ch. 7.4: the episodes that reached it; whole-episode success in parentheses), "
           "and each family's published oracle is its best iteration on this score.", "",
           "| iteration | " + " | ".join(f"{f} success [thesis] | {f} episodes" for f in families)
           + " | dataset rows | points added | recoveries (rejoined) | recovery cycles (median) |",
           "|---|" + "---|---|" * len(families) + "---|---|---|---|"]
    for r in table.to_dict("records"):
        cells = []
        for f in families:
            th = THESIS_TABLE6.get(f, [])
            t = f" [{th[r['iteration'] - 1]:.1f}%]" if r["iteration"] <= len(th) else ""
            whole = r.get(f"whole_episode_success_{f}")
            extra = f" ({100 * whole:.1f}% whole)" if f == "large" and whole is not None else ""
            cells.append(f"{100 * r[f'success_{f}']:.1f}%{t}{extra} | {r[f'episodes_{f}']}")
        out.append(f"| {r['iteration']} | " + " | ".join(cells)
                   + f" | {r['dataset_rows']} | {r['points_added']} | {r['recoveries']} ({r['recoveries_rejoined']}) | "
                   f"{r['recovery_cycles_median']:.1f} |")
    out += ["", "Published oracle (final/): " + ", ".join(f"{f}: iteration {it}" for f, (_, it) in sorted(best.items()))]
    return "\n".join(out) + "\n"


def _plot(table: pd.DataFrame, families):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 3.5), layout="constrained")
    for f in families:
        ax.plot(table.iteration, 100 * table[f"success_{f}"], "o-", label=f"{f} (ours)")
        th = THESIS_TABLE6.get(f)
        if th:
            ax.plot(range(1, len(th) + 1), th, "x--", alpha=0.6, label=f"{f} (thesis)")
    ax.set_xlabel("iteration")
    ax.set_ylabel("LG-RHP episodic success [%]")
    ax.set_ylim(0, 100)
    ax.legend(fontsize=8)
    return fig


def run(cfg):
    return execute(STAGE, compute, cfg)
