"""gait-map on an independent held-out set: the published map never sees the test
or calibration tasks; it is scored and calibrated on them (smoke config, seconds)."""
import json

from pipeline import stage as st
from pipeline.gait.export import load_gait_map


def test_published_map_is_fit_on_train_tasks_only_and_scored_on_random_ones(make_cfg):
    cfg = make_cfg("gait_tasks.n_test_random=3", "gait_tasks.n_calibration_random=2")
    gmap = st.run_by_name("gait-map", cfg)
    store = st.store_of(cfg)
    tasks = store.load("gait-tasks", gmap.manifest["inputs"]["gait-tasks"]).read_table("tasks")
    assert sorted(tasks.split.value_counts().items()) == [("calibration", 2), ("test", 3), ("train", 6)]
    (name, g), = json.loads(gmap.file("groups.json").read_text()).items()
    meta = json.loads((gmap.path / name / "gait_map.json").read_text())
    n_train_found = g["n_train"]
    assert meta["fit_on"] == "train" and meta["n_train"] == n_train_found <= 6
    assert sum(g["mean_trajectories"].values()) == n_train_found  # warm starts: train tasks only
    assert g["n_test"] + g["n_unsolved"]["test"] == 3 and g["n_calibration"] + g["n_unsolved"]["calibration"] == 2
    assert 0.0 <= g["test_accuracy"] <= g["test_accuracy_within_0.01"] <= g["test_accuracy_within_0.01_or_solved"] <= 1.0
    assert sum(sum(row.values()) for row in g["confusion"].values()) == g["n_test"]
    assert meta["temperature"] == g["temperature"] > 0
    assert sum(b["n"] for b in g["reliability_calibrated"]["table"]) == g["n_test"]
    w = g["test_knn_warm_start"]
    assert w["n"] <= g["n_test"] and w["verified"] <= w["n"] and w["consistent"] <= w["verified"]
    d = g["knn_densify"]  # ours: the k-NN data also at the 4 x 4 grid centres (default config)
    assert d["grid"] == [4, 4] and d["added"] + d["not_verified"] + d["no_region"] == d["points"] == 16
    assert d["added"] >= 1 and g["test_knn_warm_start_training_only"]["n"] == w["n"]
    from pipeline.gait.warmstart import load_mean_trajectories
    regions = load_mean_trajectories(gmap.path / name / "mean_trajectories.npz").values()
    assert sum(int((r["is_training"] == 0).sum()) for r in regions if "X" in r) == d["added"]
    assert sum(int(r["is_training"].sum()) for r in regions if "X" in r) <= n_train_found
    assert load_gait_map(gmap.path / name).temperature == meta["temperature"]
    assert (gmap.path / f"reliability_{name}.png").is_file()
    from benchmarks.gait_maps_report import markdown, summarise_store
    s = summarise_store(cfg.paths.artifacts)[name]
    assert s["n_test"] == g["n_test"] and s["n_search_tasks"] == 11 and s["search_time_per_task_median_s"] > 0
    assert name in markdown({name: s})
    # the classifier study re-fits the published map's learner: its seed scores as the stage did
    from benchmarks.gait_map_classifiers import run
    b = run(cfg.paths.artifacts, log=lambda *_: None)[name]
    assert b["thesis_mlp_test_accuracy_by_seed"][0] == g["test_accuracy"]
    assert len(b["thesis_mlp_test_accuracy_by_seed"]) == 10 and b["n_test"] == g["n_test"]
    cv = [c["cv_accuracy"] for c in b["classifiers_ranked_by_train_cv"]]
    assert cv == sorted(cv, reverse=True) and all(0.0 <= c <= 1.0 for c in cv)
