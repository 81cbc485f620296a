"""Gait map (thesis ch. 9.3.3): classifier fit, numpy-only published form, mean trajectories, figure."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from pipeline.gait.export import load_gait_map
from pipeline.gait.learning import GaitMapClassifier, GaitMapConfig, fit_gait_map
from pipeline.gait.patterns import HALF_CHEETAH_GAITS, pattern_key

ROOT = Path(__file__).resolve().parent.parent


def synthetic_map(n=300, seed=0):
    """Regions shaped like thesis Fig. 40: walk at low speed, gallop-walk, gallop, bound."""
    rng = np.random.default_rng(seed)
    v = rng.uniform(0.1, 2.3, n)
    T = rng.uniform(0.4, 1.6, n)
    keys = {k: pattern_key(p) for k, p in HALF_CHEETAH_GAITS.items()}
    y = np.where(v < 0.4, keys["walk"], np.where(v < 0.8, keys["gallop-walk"],
                 np.where((v > 1.6) & (T > 1.1), keys["bound"], keys["gallop"])))
    return np.c_[v, T], y


def test_classifier_fits_and_reloads_with_identical_predictions(tmp_path):
    X, y = synthetic_map()
    clf, report = fit_gait_map(X, y, GaitMapConfig(seed=0, max_iter=600))
    assert sum(clf.cfg.hidden_layers) == 230 and len(clf.cfg.hidden_layers) == 3
    assert report["test_accuracy"] >= 0.9, report
    clf.export(tmp_path / "map")
    meta = json.loads((tmp_path / "map" / "gait_map.json").read_text())
    assert meta["n_layers"] == 4 and sorted(meta["classes"]) == sorted(set(y.tolist()))
    loaded = load_gait_map(tmp_path / "map")
    Xq = np.random.default_rng(1).uniform([0.1, 0.4], [2.3, 1.6], (500, 2))
    assert loaded.predict(Xq) == clf.predict(Xq)
    # the predicted class is a contact matrix
    G = loaded.gait_pattern(0.2, 0.8)
    assert G.shape[0] == 2 and pattern_key(G) == pattern_key(HALF_CHEETAH_GAITS["walk"])
    # ranked predictions: the first is the prediction, the second another class; next to the
    # walk / gallop-walk boundary (v = 0.4) the runner-up is the neighbouring region
    ranked = loaded.predict_ranked(Xq, 2)
    assert [r[0][0] for r in ranked] == loaded.predict(Xq)
    assert all(r[0][0] != r[1][0] and 0 <= r[1][1] <= r[0][1] <= 1 for r in ranked)
    np.testing.assert_allclose(loaded.predict_proba(Xq).sum(1), 1.0)
    near = loaded.predict_ranked([[0.39, 0.8], [0.41, 0.8]], 2)
    walk, gw = pattern_key(HALF_CHEETAH_GAITS["walk"]), pattern_key(HALF_CHEETAH_GAITS["gallop-walk"])
    assert all({c for c, _ in r} == {walk, gw} for r in near), near
    inner = loaded.predict_ranked([[0.15, 0.8]], 2)[0]  # deep inside the walk region: confident
    assert inner[0][0] == walk and inner[1][1] < 0.5


def test_numpy_loader_does_not_import_sklearn(tmp_path):
    X, y = synthetic_map(120)
    GaitMapClassifier(GaitMapConfig(max_iter=300)).fit(X, y).export(tmp_path / "m")
    code = (f"import sys; sys.path.insert(0, {str(ROOT)!r});"
            "from pipeline.gait.export import load_gait_map;"
            f"m = load_gait_map({str(tmp_path / 'm')!r}); print(m.predict([[0.2, 0.8]])[0]);"
            "assert 'sklearn' not in sys.modules")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr


def test_mean_trajectories_roundtrip_and_map_figure(tmp_path):
    from pipeline.gait.plots import plot_gait_map
    from pipeline.gait.warmstart import export_mean_trajectories, load_mean_trajectories

    X, y = synthetic_map(60)
    pts = [{"v": a, "T": b, "gait_key": k} for (a, b), k in zip(X, y)]
    clf = GaitMapClassifier(GaitMapConfig(max_iter=300)).fit(X, y)
    png = plot_gait_map(pts, tmp_path / "map.png", "half_cheetah", "synthetic", classifier=clf.to_numpy())
    assert Path(png).stat().st_size > 10_000
    means = {"0111|1101": {"gait_pattern": np.array(HALF_CHEETAH_GAITS["walk"]), "n": 3,
                           **{k: np.random.default_rng(0).normal(size=(5, 2)) for k in
                              ("c", "c_dot", "Theta", "Theta_dot", "p", "p_dot", "f", "phase_fractions")}}}
    export_mean_trajectories(means, tmp_path / "means.npz")
    back = load_mean_trajectories(tmp_path / "means.npz")
    assert back.keys() == means.keys()
    np.testing.assert_array_equal(back["0111|1101"]["p"], means["0111|1101"]["p"])
    assert back["0111|1101"]["n"] == 3
