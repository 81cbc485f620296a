"""Stage `gait-map`: gait-map classifiers, mean trajectories (warm starts) and figures (ch. 9.3.3,
9.4.3) per (model, slope, objective) group of `gait-search` results.

Per group `<model>_<objective>_<slope>deg/`: gait_map.json + gait_map_weights.npz (numpy-only
published classifier, pipeline.gait.export), mean_trajectories.npz, gait_map_<group>.png and
reliability_<group>.png. The published map and its warm starts are fitted on the `split` "train"
tasks of `gait-tasks` only; its probabilities are temperature-scaled on the "calibration" tasks
(when there are any) and it is scored on the "test" tasks, which it never saw
(pipeline.gait.heldout_map): accuracy, within 1 %, confusion, near-tie count, reliability, and the
published k-NN warm start solved on every test task.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import replace

import numpy as np

from pipeline.formulations.gait import GaitFormulationConfig
from pipeline.gait.calibration import plot_reliability
from pipeline.gait.heldout_map import score_map, tie_decided, warm_start_on
from pipeline.gait.learning import GaitMapClassifier, GaitMapConfig
from pipeline.gait.plots import plot_gait_map
from pipeline.gait.search import gait_model, trajectory_from_row
from pipeline.gait.warmstart import densify_knn_regions, export_mean_trajectories, mean_trajectories
from pipeline.stage import Stage, StageContext, execute

STAGE = Stage(
    name="gait-map",
    inputs=("gait-tasks", "gait-search"),
    config={"gait_map": GaitMapConfig},
    outputs=("groups.json",),
    description="gait-map MLP classifiers (numpy-loadable; fit on train tasks, calibrated, scored on held-out tasks), "
                "per-gait mean trajectories, map and reliability figures",
)


def compute(ctx: StageContext) -> dict:
    cfg: GaitMapConfig = ctx.config["gait_map"]
    tasks = ctx.inputs["gait-tasks"].read_table("tasks").set_index("task_id")
    best = ctx.inputs["gait-search"].read_table("best").to_dict("records")
    verify_tol = float(((ctx.inputs["gait-search"].manifest.get("config") or {}).get("gait_search") or {})
                       .get("verify_tol", 1e-4))
    groups: dict = {}
    for r in best:
        groups.setdefault((r["model"], r["objective"], float(r["slope_deg"])), []).append(r)
    metrics = {}
    for (model_name, obj, slope), rows in sorted(groups.items()):
        name = f"{model_name}_{obj}_{slope:g}deg"
        gdir = ctx.out_dir / name
        gdir.mkdir(parents=True, exist_ok=True)
        model = gait_model(model_name)
        found = [r for r in rows if r["found"]]
        split = {r["task_id"]: (tasks.loc[r["task_id"], "split"] if r["task_id"] in tasks.index else "train")
                 for r in rows}
        by = {s: [r for r in found if split[r["task_id"]] == s] for s in ("train", "calibration", "test")}
        m = {"n_tasks": len(rows), "n_found": len(found),
             "n_unsolved": {s: int(sum(1 for r in rows if split[r["task_id"]] == s and not r["found"]))
                            for s in ("train", "calibration", "test")},
             "gaits": dict(Counter(r["gait_name"] for r in by["train"])),
             "n_train": len(by["train"]), "n_train_decided_by_tie_rule": tie_decided(by["train"]),
             "published_map_fit_on": "train split only (test and calibration tasks unseen)"}
        if not by["train"]:
            metrics[name] = m
            continue
        Xtr = np.array([[r["v"], r["T"]] for r in by["train"]], float)
        ytr = np.array([r["gait_key"] for r in by["train"]])
        clf = GaitMapClassifier(cfg).fit(Xtr, ytr)
        m["train_accuracy"] = clf.score(Xtr, ytr)
        m["classifier"] = {"classifier": clf.kind, "features": clf.features, "selection": clf.selection}
        if by["calibration"]:
            clf.calibrate([[r["v"], r["T"]] for r in by["calibration"]],
                          [r["gait_key"] for r in by["calibration"]])
        held, pred = score_map(clf, by["test"], by["calibration"], model_name)
        m.update(held)
        if by["test"]:
            y_arg = [r.get("argmin_gait_key") or r["gait_key"] for r in by["test"]]
            ytr_arg = np.array([r.get("argmin_gait_key") or r["gait_key"] for r in by["train"]])
            fitted = replace(cfg, classifier=clf.kind, features=clf.features)  # no second selection
            m["test_accuracy_argmin_labels"] = GaitMapClassifier(fitted).fit(Xtr, ytr_arg).score(
                [[r["v"], r["T"]] for r in by["test"]], y_arg)
        clf.export(gdir, {"model": model_name, "objective": obj, "slope_deg": slope,
                          "fit_on": "train", "n_train": len(by["train"])})
        samples = [{"traj": trajectory_from_row(r, model), "v": r["v"], "T": r["T"],
                    "slope_rad": np.deg2rad(slope), "cost": r["cost"]} for r in by["train"]]
        fcfg = GaitFormulationConfig(n_phases=int(found[0]["n_phases"]),
                                     knots_per_phase=int(found[0]["knots_per_phase"]))
        # region means (thesis) plus the k-NN primal-dual warm-start data of every train solution
        means = mean_trajectories(samples, model, fcfg.knots_per_phase, obj, fcfg)
        m["mean_trajectories"] = {k: int(v["n"]) for k, v in means.items()}
        if by["test"] and any(cfg.knn_densify):  # the training-only k-NN data, for the report
            ws0 = warm_start_on(by["test"], pred, means, model, obj, np.deg2rad(slope), fcfg, verify_tol)
            ws0.pop("within_1pct_by_solve")
            m["test_knn_warm_start_training_only"] = ws0
        if any(cfg.knn_densify):
            rep = densify_knn_regions(means, clf.to_numpy().predict, densify_points(Xtr, cfg.knn_densify),
                                      model, obj, np.deg2rad(slope), fcfg, verify_tol)
            its = rep.pop("iterations")
            m["knn_densify"] = dict(rep, grid=list(cfg.knn_densify),
                                    iterations_median=float(np.median(its)) if its else None)
        export_mean_trajectories(means, gdir / "mean_trajectories.npz")
        if by["test"]:
            ws = warm_start_on(by["test"], pred, means, model, obj, np.deg2rad(slope), fcfg, verify_tol)
            by_solve = ws.pop("within_1pct_by_solve")
            m["test_knn_warm_start"] = ws
            # within 1 %: the search's per-class cost of the predicted gait, or its k-NN
            # warm-started solve on the task (verified), within 1 % of the search's answer
            gaps = {(x["v"], x["T"]): x["cost_gap"] for x in m.get("test_misses", [])}
            m["test_accuracy_within_0.01_or_solved"] = float(np.mean([
                p == r["gait_key"] or gaps.get((float(r["v"]), float(r["T"])), np.inf) <= 0.01 or b
                for p, r, b in zip(pred, by["test"], by_solve)]))
            plot_reliability({"raw": m["reliability_raw"], "calibrated": m["reliability_calibrated"]},
                             ctx.out_dir / f"reliability_{name}.png",
                             f"{name}: {m['n_test']} held-out tasks")
        pts = [{"v": r["v"], "T": r["T"], "gait_key": r["gait_key"] if r["found"] else ""}
               for r in rows if split[r["task_id"]] == "train"]
        plot_gait_map(pts, ctx.out_dir / f"gait_map_{name}.png", model_name,
                      f"{model_name} {obj}, slope {slope:g} deg", classifier=clf.to_numpy())
        metrics[name] = m
    ctx.write_json("groups.json", metrics)
    accs = [m["test_accuracy"] for m in metrics.values() if "test_accuracy" in m]
    return {"groups": {k: {q: v.get(q) for q in ("n_train", "n_test", "test_accuracy",
                                                 "test_accuracy_within_0.01", "temperature")}
                       for k, v in metrics.items()},
            "min_test_accuracy": min(accs) if accs else None}


def densify_points(X, grid) -> np.ndarray:
    """Centres of the n_v x n_T cells over the (v, T) range of X (the train tasks)."""
    lo, hi = X.min(axis=0), X.max(axis=0)
    axes = [lo[d] + (hi[d] - lo[d]) * (np.arange(n) + 0.5) / n for d, n in enumerate(grid)]
    return np.array([(v, T) for v in axes[0] for T in axes[1]], float).reshape(-1, 2)


def run(cfg):
    return execute(STAGE, compute, cfg)
