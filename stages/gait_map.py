"""Stage `gait-map`: gait-map classifiers, mean trajectories (warm starts) and figures (ch. 9.3.3,
9.4.3) per (model, slope, objective) group of `gait-search` results.

Per group `<model>_<objective>_<slope>deg/`: gait_map.json + gait_map_weights.npz (numpy-only
published classifier, pipeline.gait.export), mean_trajectories.npz, and gait_map_<group>.png.
Held-out accuracy uses the `split` column of `gait-tasks`.
"""
from __future__ import annotations

from collections import Counter

import numpy as np

from pipeline.formulations.gait_minlp import GaitFormulationConfig
from pipeline.gait.learning import GaitMapClassifier, GaitMapConfig, near_tie_report
from pipeline.gait.plots import plot_gait_map
from pipeline.gait.search import gait_model, trajectory_from_row
from pipeline.gait.warmstart import export_mean_trajectories, mean_trajectories
from pipeline.stage import Stage, StageContext, execute

STAGE = Stage(
    name="gait-map",
    inputs=("gait-tasks", "gait-search"),
    config={"gait_map": GaitMapConfig},
    outputs=("groups.json",),
    description="gait-map MLP classifiers (numpy-loadable), per-gait mean trajectories, map figures",
)


def compute(ctx: StageContext) -> dict:
    cfg: GaitMapConfig = ctx.config["gait_map"]
    tasks = ctx.inputs["gait-tasks"].read_table("tasks").set_index("task_id")
    best = ctx.inputs["gait-search"].read_table("best").to_dict("records")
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
        X = np.array([[r["v"], r["T"]] for r in found], float).reshape(-1, 2)
        y = np.array([r["gait_key"] for r in found])
        split = np.array([tasks.loc[r["task_id"], "split"] if r["task_id"] in tasks.index else "train"
                          for r in found])
        m = {"n_tasks": len(rows), "n_found": len(found), "gaits": dict(Counter(r["gait_name"] for r in found))}
        if len(found) == 0:
            metrics[name] = m
            continue
        tr, te = split != "test", split == "test"
        if te.any() and tr.any():
            held = GaitMapClassifier(cfg).fit(X[tr], y[tr])
            m["test_accuracy"] = held.score(X[te], y[te])
            m["n_test"] = int(te.sum())
            m.update(near_tie_report(held.predict(X[te]), [r for r, t in zip(found, te) if t]))
            y_arg = np.array([r.get("argmin_gait_key") or r["gait_key"] for r in found])
            if not np.array_equal(y_arg, y):  # labels without the tie-break (plain argmin)
                m["test_accuracy_argmin_labels"] = GaitMapClassifier(cfg).fit(
                    X[tr], y_arg[tr]).score(X[te], y_arg[te])
            else:
                m["test_accuracy_argmin_labels"] = m["test_accuracy"]
            m["n_tie_broken_labels"] = int((y_arg != y).sum())
        clf = GaitMapClassifier(cfg).fit(X, y)
        m["train_accuracy_all"] = clf.score(X, y)
        clf.export(gdir, {"model": model_name, "objective": obj, "slope_deg": slope})
        samples = [{"traj": trajectory_from_row(r, model), "v": r["v"], "T": r["T"],
                    "slope_rad": np.deg2rad(slope), "cost": r["cost"]} for r in found]
        fcfg = GaitFormulationConfig(n_phases=int(found[0]["n_phases"]),
                                     knots_per_phase=int(found[0]["knots_per_phase"]))
        # region means (thesis) plus the k-NN primal-dual warm-start data of every solution
        means = mean_trajectories(samples, model, fcfg.knots_per_phase, obj, fcfg)
        export_mean_trajectories(means, gdir / "mean_trajectories.npz")
        m["mean_trajectories"] = {k: int(v["n"]) for k, v in means.items()}
        pts = [{"v": r["v"], "T": r["T"], "gait_key": r["gait_key"] if r["found"] else ""} for r in rows]
        plot_gait_map(pts, ctx.out_dir / f"gait_map_{name}.png", model_name,
                      f"{model_name} {obj}, slope {slope:g} deg", classifier=clf.to_numpy())
        metrics[name] = m
    ctx.write_json("groups.json", metrics)
    accs = [m["test_accuracy"] for m in metrics.values() if "test_accuracy" in m]
    return {"groups": metrics, "min_test_accuracy": min(accs) if accs else None}


def run(cfg):
    return execute(STAGE, compute, cfg)
