"""Gait-map calibration and the independent held-out task set."""
import json

import numpy as np
import pytest

from pipeline.checks import ConfigError
from pipeline.gait.calibration import class_probabilities, fit_temperature, reliability, reliability_report
from pipeline.gait.export import load_gait_map
from pipeline.gait.learning import GaitMapClassifier, GaitMapConfig
from pipeline.gait_tasks import GaitTasksConfig, gait_task_rows
from tests.test_gait_map import synthetic_map


def test_heldout_tasks_are_random_independent_of_the_grid_and_the_stage_seed():
    cfg = GaitTasksConfig(objectives=["J1"], slopes_deg=[0.0], n_speeds=3, n_durations=2,
                          n_test_random=7, n_calibration_random=3)
    a = gait_task_rows(cfg, np.random.default_rng(0))
    b = gait_task_rows(cfg, np.random.default_rng(1))  # another stage seed: same held-out tasks
    assert [r["task_id"] for r in a] == [r["task_id"] for r in b]
    splits = [r["split"] for r in a]
    assert splits.count("train") == 6 and splits.count("calibration") == 3 and splits.count("test") == 7
    grid = {(r["v"], r["T"]) for r in a if r["split"] == "train"}
    held = [(r["v"], r["T"]) for r in a if r["split"] != "train"]
    assert not grid & set(held) and len(set(held)) == 10
    assert all(0.1 <= v <= 2.3 and 0.4 <= T <= 1.6 for v, T in held)
    c = gait_task_rows(GaitTasksConfig(**{**cfg.__dict__, "heldout_seed": 5}), np.random.default_rng(0))
    assert {(r["v"], r["T"]) for r in c if r["split"] == "test"} != {v for v in held}
    assert len({r["task_id"] for r in a}) == len(a)


def test_heldout_config_errors_name_the_field():
    with pytest.raises(ConfigError, match="n_test_random"):
        GaitTasksConfig(n_test_random=-1)
    with pytest.raises(ConfigError, match="n_calibration_random"):
        GaitTasksConfig(n_calibration_random=4)  # calibration without a test set


def test_temperature_scaling_lowers_overconfidence_and_keeps_predictions(tmp_path):
    X, y = synthetic_map(120, seed=0)
    rng = np.random.default_rng(3)
    flip = rng.random(len(y)) < 0.25  # noisy labels: the raw MLP is overconfident on them
    y_noisy = np.where(flip, np.roll(y, 7), y)
    clf = GaitMapClassifier(GaitMapConfig(seed=0, max_iter=600)).fit(X, y_noisy)
    Xc, yc = synthetic_map(200, seed=1)
    yc = np.where(np.random.default_rng(4).random(len(yc)) < 0.25, np.roll(yc, 7), yc)
    raw = reliability_report(clf.to_numpy(), Xc, yc, 1.0)
    pred_before = clf.predict(Xc)
    t = clf.calibrate(Xc, yc)
    cal = reliability_report(clf.to_numpy(), Xc, yc, t)
    assert t > 1.0 and cal["nll"] < raw["nll"]  # softer probabilities fit the noisy labels better
    clf.export(tmp_path / "m")
    loaded = load_gait_map(tmp_path / "m")
    assert json.loads((tmp_path / "m" / "gait_map.json").read_text())["temperature"] == pytest.approx(t)
    assert loaded.predict(Xc) == pred_before  # same classes, rescaled probabilities
    raw_top = class_probabilities(loaded, Xc, 1.0).max(1)
    assert loaded.predict_proba(Xc).max(1).mean() < raw_top.mean()  # t > 1: less confident


def test_reliability_bins_count_and_damaged_temperature_is_refused(tmp_path):
    tab = reliability(np.array([0.95, 0.95, 0.6, 1.0]), np.array([1, 0, 1, 1], bool))
    assert sum(b["n"] for b in tab) == 4
    b9 = [b for b in tab if b["p_lo"] == 0.9][0]
    assert b9["n"] == 2 and b9["freq_correct"] == 0.5
    X, y = synthetic_map(60)
    clf = GaitMapClassifier(GaitMapConfig(seed=0, max_iter=300)).fit(X, y)
    clf.export(tmp_path / "m")
    meta = json.loads((tmp_path / "m" / "gait_map.json").read_text())
    meta["temperature"] = -1.0
    (tmp_path / "m" / "gait_map.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="temperature"):
        load_gait_map(tmp_path / "m")
    assert fit_temperature(clf.to_numpy(), [], []) == 1.0
