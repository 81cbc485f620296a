"""The numpy gait-map loader (pipeline.gait.export) refuses damaged maps and bad inputs with a
ValueError that names what is wrong, at load and at predict."""
import json

import numpy as np
import pytest

from pipeline.gait.export import NumpyGaitMap, load_gait_map
from pipeline.gait.learning import GaitMapClassifier, GaitMapConfig
from pipeline.gait.patterns import HALF_CHEETAH_GAITS, pattern_key

KEYS = [pattern_key(HALF_CHEETAH_GAITS[g]) for g in ("walk", "gallop-walk", "gallop", "bound")]


@pytest.fixture(scope="module")
def published():
    rng = np.random.default_rng(0)
    X = rng.uniform([0.1, 0.4], [2.3, 1.6], (120, 2))
    y = np.array(KEYS)[np.digitize(X[:, 0], [0.5, 1.0, 1.7])]
    clf = GaitMapClassifier(GaitMapConfig(seed=0, max_iter=200, hidden_layers=(8, 8, 8))).fit(X, y)
    meta, w = clf.export_arrays()
    assert len(meta["classes"]) == 4
    return meta, w


def _map(meta, w, **changes):
    meta = json.loads(json.dumps(meta))
    w = {k: np.array(v, copy=True) for k, v in w.items()}
    for k, v in changes.items():
        (w if k.startswith(("coefs_", "intercepts_")) else meta)[k] = v
    return NumpyGaitMap(meta, w)


def test_intact_map_predicts_finite_probabilities(published):
    m = _map(*published)
    p = m.predict_proba([[1.0, 0.8], [2.0, 1.2]])
    assert p.shape == (2, 4) and np.isfinite(p).all() and np.allclose(p.sum(axis=1), 1.0)
    assert m.predict([1.0, 0.8])[0] in KEYS  # one task as a flat pair


@pytest.mark.parametrize("x", [[[np.nan, 0.8]], [[1.0, np.inf]], [[-np.inf, 0.8]]])
def test_non_finite_inputs_rejected(published, x):
    m = _map(*published)
    for f in (m.predict, m.predict_proba, m.predict_ranked):
        with pytest.raises(ValueError, match="non-finite task descriptor"):
            f(x)


@pytest.mark.parametrize("x", [[[1.0]], [1.0], [[1.0, 0.8, 0.0]], np.zeros((2, 2, 2))])
def test_wrong_input_width_rejected(published, x):
    with pytest.raises(ValueError, match=r"expected \(n, 2\)"):
        _map(*published).predict(x)


def test_nan_weights_rejected(published):
    meta, w = published
    W = w["coefs_1"].copy()
    W[3, 2] = np.nan
    with pytest.raises(ValueError, match=r"coefs_1 holds a non-finite value \(first at index \[3, 2\]\)"):
        _map(meta, w, coefs_1=W)
    b = w["intercepts_0"].copy()
    b[0] = np.inf
    with pytest.raises(ValueError, match="intercepts_0 holds a non-finite"):
        _map(meta, w, intercepts_0=b)


@pytest.mark.parametrize("scale,msg", [([0.0, 1.0], "input_scale must be > 0"),
                                       ([-1.0, 1.0], "input_scale must be > 0"),
                                       ([np.nan, 1.0], "input_scale holds a non-finite"),
                                       ([1.0], "same length")])
def test_bad_input_scaling_rejected(published, scale, msg):
    with pytest.raises(ValueError, match=msg):
        _map(*published, input_scale=scale)
    with pytest.raises(ValueError, match="input_mean holds a non-finite"):
        _map(*published, input_mean=[np.nan, 0.0])


def test_wrong_layer_shapes_rejected(published):
    meta, w = published
    with pytest.raises(ValueError, match=r"intercepts_0 has shape \(1,\), expected \(8,\)"):
        _map(meta, w, intercepts_0=np.array([0.5]))
    last = meta["n_layers"] - 1
    W, b = w[f"coefs_{last}"], w[f"intercepts_{last}"]
    with pytest.raises(ValueError, match="3 outputs for 4 classes"):
        _map(meta, w, **{f"coefs_{last}": W[:, :3], f"intercepts_{last}": b[:3]})
    with pytest.raises(ValueError, match="transposed"):
        _map(meta, w, **{f"coefs_{last}": W.T})
    with pytest.raises(ValueError, match="coefs_0 has shape"):  # a map for 1-feature inputs
        _map(meta, w, coefs_0=w["coefs_0"][:1], input_mean=meta["input_mean"],
             input_scale=meta["input_scale"])
    with pytest.raises(ValueError, match="lacks"):
        _map(meta, {k: v for k, v in w.items() if k != "coefs_2"})
    with pytest.raises(ValueError, match="n_layers"):
        _map(meta, w, n_layers=0)
    with pytest.raises(ValueError, match="activation"):
        _map(meta, w, activation="gelu")


def test_binary_map_with_one_logistic_output_loads():
    meta = {"format": "gait-map-mlp/1", "n_layers": 1, "classes": KEYS[:2], "activation": "relu",
            "out_activation": "logistic", "input_mean": [0.0, 0.0], "input_scale": [1.0, 1.0]}
    m = NumpyGaitMap(meta, {"coefs_0": np.array([[1.0], [0.0]]), "intercepts_0": np.array([0.0])})
    assert m.predict([[1.0, 0.0], [-1.0, 0.0]]) == [KEYS[1], KEYS[0]]
    with pytest.raises(ValueError, match="1 outputs for 3 classes"):
        NumpyGaitMap(dict(meta, classes=KEYS[:3]), {"coefs_0": np.array([[1.0], [0.0]]),
                                                   "intercepts_0": np.array([0.0])})


def test_damaged_json_names_the_file(tmp_path, published):
    meta, w = published
    d = tmp_path / "map"
    d.mkdir()
    (d / "gait_map.json").write_text(json.dumps(meta)[:-5])
    np.savez(d / "gait_map_weights.npz", **w)
    with pytest.raises(ValueError, match="gait_map.json is not valid JSON"):
        load_gait_map(d)
    (d / "gait_map.json").write_text(json.dumps(meta))
    assert load_gait_map(d).predict([[1.0, 0.8]])[0] in KEYS


# ---- the random-forest map (ours, gait_map.classifier=random-forest / cv)

@pytest.fixture(scope="module")
def forest():
    rng = np.random.default_rng(1)
    X = rng.uniform([0.1, 0.4], [2.3, 1.6], (120, 2))
    y = np.array(KEYS)[np.digitize(X[:, 0] * X[:, 1], [0.2, 0.6, 1.4])]  # regions by stride length
    clf = GaitMapClassifier(GaitMapConfig(classifier="random-forest", features="log", n_trees=20)).fit(X, y)
    return clf, X


def test_forest_published_form_predicts_as_scikit_learn(forest, tmp_path):
    """Written to files and loaded back with numpy only, the forest gives scikit-learn's own
    probabilities (the trees' mean leaf fractions) on unseen tasks, and the same classes."""
    from pipeline.gait.export import NumpyForestGaitMap, task_features
    clf, X = forest
    clf.export(tmp_path)
    m = load_gait_map(tmp_path)
    assert isinstance(m, NumpyForestGaitMap) and m.features == "log"
    Xq = np.random.default_rng(2).uniform([0.1, 0.4], [2.3, 1.6], (300, 2))
    ref = clf.clf.predict_proba(task_features(Xq, "log"))
    assert np.abs(m.proba(Xq) - ref).max() < 1e-12
    assert m.predict(Xq) == clf.predict(Xq)
    assert np.allclose(m.predict_proba(Xq).sum(axis=1), 1.0)
    assert m.predict_ranked(Xq[:1], 2)[0][0][0] == clf.predict(Xq[:1])[0]


def _forest_map(clf, **changes):
    from pipeline.gait.export import NumpyForestGaitMap
    meta, w = clf.export_arrays()
    meta = json.loads(json.dumps(meta))
    w = {k: np.array(v, copy=True) for k, v in w.items()}
    for k, v in changes.items():
        if callable(v):
            v(w)
        else:
            (meta if k in ("features", "format", "temperature") else w)[k] = v
    return NumpyForestGaitMap(meta, w)


def _first_inner(w):
    return int(np.flatnonzero(w["left"] >= 0)[0])


@pytest.mark.parametrize("change, msg", [
    ({"features": "sqrt"}, "features"),
    ({"temperature": 0.0}, "temperature"),
    ({"value": lambda w: w.__setitem__("value", w["value"][:, :2])}, "value has shape"),
    ({"value": lambda w: w["value"].__setitem__((0, 0), -0.5)}, ">= 0"),
    ({"value": lambda w: w["value"].__setitem__((0, 0), np.nan)}, "non-finite"),
    ({"left": lambda w: w["left"].__setitem__(_first_inner(w), _first_inner(w))}, "before its parent"),
    ({"right": lambda w: w["right"].__setitem__(_first_inner(w), -1)}, "one child"),
    ({"feature": lambda w: w["feature"].__setitem__(_first_inner(w), 7)}, "feature outside"),
    ({"tree_roots": lambda w: w.__setitem__("tree_roots", np.array([10 ** 6]))}, "tree_roots"),
    ({"threshold": lambda w: w.__setitem__("threshold", w["threshold"][:-1])}, "unequal length"),
    ({"tree_roots": lambda w: w.pop("tree_roots")}, "lacks"),
])
def test_damaged_forest_rejected(forest, change, msg):
    clf, _ = forest
    assert _forest_map(clf).predict([[1.0, 0.8]])  # the intact map loads
    with pytest.raises(ValueError, match=msg):
        _forest_map(clf, **change)


def test_cv_selects_the_best_cross_validated_classifier_and_says_so():
    """classifier=cv: candidates scored on the training tasks only; the published map is the
    winner's, and its meta carries the table; a bad name fails before work."""
    from pipeline.checks import ConfigError
    from pipeline.gait.learning import cv_accuracy
    rng = np.random.default_rng(3)
    X = rng.uniform([0.1, 0.4], [2.3, 1.6], (60, 2))
    y = np.array(KEYS)[np.digitize(np.log(X[:, 0] * X[:, 1]), [-1.5, -0.5, 0.3])]
    cfg = GaitMapConfig(classifier="cv", n_trees=20, max_iter=300, hidden_layers=(8, 8, 8))
    clf = GaitMapClassifier(cfg).fit(X, y)
    table = clf.selection["candidates"]
    assert [(c["classifier"], c["features"]) for c in table] == [
        ("mlp", "vT"), ("random-forest", "vT"), ("random-forest", "log")]
    best = max(table, key=lambda c: c["cv_accuracy"])
    assert (clf.kind, clf.features) == (best["classifier"], best["features"])
    from dataclasses import replace
    assert best["cv_accuracy"] == pytest.approx(cv_accuracy(X, y, replace(cfg, classifier=best["classifier"],
                                                                           features=best["features"])))
    assert clf.export_arrays()[0]["selection"]["classifier"] == clf.kind
    with pytest.raises(ConfigError, match="gait_map.classifier"):
        GaitMapConfig(classifier="svm")
    with pytest.raises(ConfigError, match="gait_map.features"):
        GaitMapConfig(features="sqrt")
