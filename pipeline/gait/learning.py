"""Gait map (thesis ch. 9.3.3, eq. 29): MLP classifier from task descriptor (v, T) to gait class.

scikit-learn `MLPClassifier`, 3 hidden layers with 230 neurons in total (default 80-80-70).
Exported without pickle (pipeline.gait.export: JSON + npz) and re-loaded with numpy only.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.checks import ConfigError, check_range
from pipeline.gait.export import FEATURES, FOREST_FORMAT, FORMAT, map_from_arrays, task_features

CLASSIFIERS = ("mlp", "random-forest", "cv")


@dataclass
class GaitMapConfig:
    """Config section `gait_map`."""

    hidden_layers: tuple = (80, 80, 70)  # 230 neurons in total (thesis)
    activation: str = "relu"
    alpha: float = 1e-4
    max_iter: int = 2000
    test_fraction: float = 0.2
    seed: int = 0
    # ours: k-NN warm-start data beyond the training solutions, at the centres of an
    # n_v x n_T grid over the train tasks' (v, T) range, each point the map's gait solved from the
    # k-NN start and verified (pipeline.gait.warmstart.densify_knn_regions); [0, 0]: training only
    knn_densify: tuple = (0, 0)
    # ours: "mlp" (the thesis), "random-forest" (n_trees trees, published as node
    # arrays), or "cv": the one of {mlp on `features`, random-forest on vT, random-forest on log}
    # with the best 5-fold cross-validated accuracy on the training tasks (3 shuffles)
    classifier: str = "mlp"
    features: str = "vT"  # the classifier's inputs (export.task_features): vT, or log v, log T, log vT
    n_trees: int = 300

    def __post_init__(self):
        check_range("gait_map.classifier", self.classifier, choices=CLASSIFIERS)
        check_range("gait_map.features", self.features, choices=FEATURES)
        check_range("gait_map.n_trees", self.n_trees, lo=1, hi=5000)
        try:
            kd = tuple(int(n) for n in self.knn_densify)
        except (TypeError, ValueError):
            raise ConfigError(f"gait_map.knn_densify: got {self.knn_densify!r}; need [n_v, n_T], integers >= 0") from None
        if len(kd) != 2 or min(kd) < 0 or max(kd) > 50:
            raise ConfigError(f"gait_map.knn_densify: got {list(kd)}; need [n_v, n_T], integers in 0..50")
        self.knn_densify = kd
        try:
            hl = tuple(int(h) for h in self.hidden_layers)
        except (TypeError, ValueError):
            raise ConfigError(f"gait_map.hidden_layers: got {self.hidden_layers!r}; need 3 positive integer sizes") from None
        if len(hl) != 3 or min(hl) < 1:
            raise ConfigError(f"gait_map.hidden_layers: got {list(hl)}; need 3 positive sizes")
        self.hidden_layers = hl
        check_range("gait_map.activation", self.activation, choices=("relu", "tanh", "logistic"))
        check_range("gait_map.alpha", self.alpha, lo=0.0)
        check_range("gait_map.max_iter", self.max_iter, lo=10)
        check_range("gait_map.test_fraction", self.test_fraction, lo=0.0, hi=0.9)


class GaitMapClassifier:
    """fit / predict / export. Classes are gait keys (pipeline.gait.patterns.pattern_key)."""

    def __init__(self, cfg: GaitMapConfig | None = None):
        self.cfg = cfg or GaitMapConfig()
        self.clf = None
        self.mean = None
        self.scale = None
        self.single_class = None
        self.temperature = 1.0  # calibration (ours): set by `calibrate`
        self.kind, self.features = self.cfg.classifier, self.cfg.features
        self.selection = None  # classifier "cv": the candidates' CV accuracies

    def fit(self, X, y):
        from sklearn.neural_network import MLPClassifier

        X = np.asarray(X, float)
        y = np.asarray(y)
        if self.cfg.classifier == "cv":
            self.selection = cv_select(X, y, self.cfg)
            self.kind, self.features = self.selection["classifier"], self.selection["features"]
        F = task_features(X, self.features)
        self.mean = F.mean(axis=0)
        self.scale = np.where(F.std(axis=0) > 1e-12, F.std(axis=0), 1.0)
        self.classes_ = sorted(set(y.tolist()))
        self.single_class = None
        if len(self.classes_) == 1:
            self.single_class = self.classes_[0]
            return self
        if self.kind == "random-forest":
            from sklearn.ensemble import RandomForestClassifier
            self.clf = RandomForestClassifier(int(self.cfg.n_trees), random_state=self.cfg.seed).fit(F, y)
            return self
        self.clf = MLPClassifier(hidden_layer_sizes=self.cfg.hidden_layers,
                                 activation=self.cfg.activation, alpha=self.cfg.alpha,
                                 max_iter=self.cfg.max_iter, random_state=self.cfg.seed,
                                 solver="lbfgs" if len(X) < 2000 else "adam")
        from threadpoolctl import threadpool_limits

        with threadpool_limits(limits=1):  # tiny matrices: BLAS threads only oversubscribe
            self.clf.fit((F - self.mean) / self.scale, y)
        return self

    def calibrate(self, X, y) -> float:
        """Temperature scaling on calibration tasks (pipeline.gait.calibration): the classes
        predicted stay the same, the probabilities are rescaled; returns the temperature."""
        from pipeline.gait.calibration import fit_temperature
        self.temperature = 1.0
        self.temperature = fit_temperature(self.to_numpy(), X, y) if len(y) else 1.0
        return self.temperature

    def predict(self, X) -> list:
        X = np.asarray(X, float)
        if self.single_class is not None:
            return [self.single_class] * len(X)
        F = task_features(X, self.features)
        return list(self.clf.predict(F if self.kind == "random-forest" else (F - self.mean) / self.scale))

    def predict_ranked(self, X, k: int = 2) -> list[list[tuple[str, float]]]:
        """The k most likely (gait class, probability) per task (the published form's forward pass)."""
        return self.to_numpy().predict_ranked(X, k)

    def score(self, X, y) -> float:
        return float(np.mean(np.asarray(self.predict(X)) == np.asarray(y)))

    # ---- published form (no pickle)
    def export_arrays(self) -> tuple[dict, dict]:
        if self.single_class is not None:  # a constant map: zero weights, one class
            meta = {"format": FORMAT, "n_layers": 1, "classes": [self.single_class, self.single_class],
                    "activation": "relu", "out_activation": "softmax", "features": self.features,
                    "input_mean": self.mean.tolist(), "input_scale": self.scale.tolist()}
            return meta, {"coefs_0": np.zeros((len(self.mean), 2)), "intercepts_0": np.array([1.0, 0.0])}
        c = self.clf
        if self.kind == "random-forest":
            return self._export_forest()
        meta = {"format": FORMAT, "n_layers": len(c.coefs_), "classes": [str(k) for k in c.classes_],
                "activation": c.activation, "out_activation": c.out_activation_,
                "hidden_layers": list(self.cfg.hidden_layers),
                "input_mean": self.mean.tolist(), "input_scale": self.scale.tolist(),
                "inputs": ["v", "T"], "features": self.features, "temperature": float(self.temperature)}
        if self.selection:
            meta["selection"] = self.selection
        w = {}
        for i, (W, b) in enumerate(zip(c.coefs_, c.intercepts_)):
            w[f"coefs_{i}"] = np.asarray(W)
            w[f"intercepts_{i}"] = np.asarray(b)
        return meta, w

    def _export_forest(self) -> tuple[dict, dict]:
        """The trees as flat node arrays, tree after tree (export.NumpyForestGaitMap)."""
        parts = {k: [] for k in ("left", "right", "feature", "threshold", "value")}
        roots, off = [], 0
        for est in self.clf.estimators_:
            t = est.tree_
            inner = t.children_left >= 0
            parts["left"].append(np.where(inner, t.children_left + off, -1))
            parts["right"].append(np.where(inner, t.children_right + off, -1))
            parts["feature"].append(np.where(inner, t.feature, -1))
            parts["threshold"].append(np.where(inner, t.threshold, 0.0))
            v = t.value[:, 0, :]
            parts["value"].append(v / np.maximum(v.sum(axis=1, keepdims=True), 1e-300))
            roots.append(off)
            off += t.node_count
        w = {k: np.concatenate(v) for k, v in parts.items()}
        w["tree_roots"] = np.asarray(roots, np.int64)
        meta = {"format": FOREST_FORMAT, "classes": [str(k) for k in self.clf.classes_],
                "inputs": ["v", "T"], "features": self.features, "n_trees": len(roots),
                "temperature": float(self.temperature)}
        if self.selection:
            meta["selection"] = self.selection
        return meta, w

    def export(self, directory, extra_meta: dict | None = None) -> Path:
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        meta, w = self.export_arrays()
        meta.update(extra_meta or {})
        (d / "gait_map.json").write_text(json.dumps(meta, indent=1))
        np.savez(d / "gait_map_weights.npz", **w)
        return d

    def to_numpy(self):
        meta, w = self.export_arrays()
        return map_from_arrays(meta, w)


def kfold_accuracy(fit_predict, X, y, repeats: int = 3) -> float:
    """Mean accuracy of fit_predict(X_train, y_train, X_held) over `repeats` shuffled 5-fold splits."""
    from sklearn.model_selection import KFold
    acc = []
    for s in range(repeats):
        for a, b in KFold(min(5, len(X)), shuffle=True, random_state=s).split(X):
            acc.append(float(np.mean(np.asarray(fit_predict(X[a], y[a], X[b])) == y[b])))
    return float(np.mean(acc))


def cv_accuracy(X, y, cfg: GaitMapConfig, repeats: int = 3) -> float:
    """kfold_accuracy of GaitMapClassifier(cfg)."""
    return kfold_accuracy(lambda Xa, ya, Xb: GaitMapClassifier(cfg).fit(Xa, ya).predict(Xb), X, y, repeats)


def cv_select(X, y, cfg: GaitMapConfig) -> dict:
    """classifier "cv": the candidate with the best cross-validated accuracy on (X, y) only
    (the first listed wins a tie: the thesis's MLP)."""
    from dataclasses import replace
    cands = [("mlp", cfg.features), ("random-forest", "vT"), ("random-forest", "log")]
    trivial = len(set(y.tolist())) < 2 or len(X) < 5  # one gait, or too few tasks to fold
    table = [{"classifier": kind, "features": feats,
              "cv_accuracy": 1.0 if trivial else cv_accuracy(X, y, replace(cfg, classifier=kind, features=feats))}
             for kind, feats in cands]
    best = max(table, key=lambda d: d["cv_accuracy"])  # max keeps the first of equal scores
    return {"classifier": best["classifier"], "features": best["features"], "candidates": table}


def split_indices(n: int, test_fraction: float, seed: int = 0):
    rng = np.random.default_rng(seed)
    idx = rng.permutation(n)
    n_test = int(round(test_fraction * n))
    return np.sort(idx[n_test:]), np.sort(idx[:n_test])


def fit_gait_map(X, y, cfg: GaitMapConfig | None = None) -> tuple[GaitMapClassifier, dict]:
    """Fit on a random split; report held-out accuracy; refit on all data for publication."""
    cfg = cfg or GaitMapConfig()
    X, y = np.asarray(X, float), np.asarray(y)
    tr, te = split_indices(len(X), cfg.test_fraction, cfg.seed)
    report = {"n": int(len(X)), "n_train": int(len(tr)), "n_test": int(len(te)),
              "classes": sorted(set(y.tolist()))}
    if len(te) > 0 and len(tr) > 0:
        m = GaitMapClassifier(cfg).fit(X[tr], y[tr])
        report["train_accuracy"] = m.score(X[tr], y[tr])
        report["test_accuracy"] = m.score(X[te], y[te])
    final = GaitMapClassifier(cfg).fit(X, y)
    report["full_fit_accuracy"] = final.score(X, y)
    return final, report


TIE_TOLERANCES = (1e-3, 1e-2)


def near_tie_report(pred, rows) -> dict:
    """Held-out predictions against the search's per-class verified costs: the accuracy counting
    a prediction whose gait class costs at most (1 + tol) x the cheapest as right, and every miss
    with its cost gap (inf: the search found no verified solution of the predicted class)."""
    gaps = []
    for p, r in zip(pred, rows):
        keys, vals = r.get("class_keys"), r.get("class_costs")
        costs = dict(zip(list(keys) if keys is not None else [], list(vals) if vals is not None else []))
        c = costs.get(p, np.inf)
        c0 = r.get("argmin_cost") if np.isfinite(r.get("argmin_cost") or np.inf) else r["cost"]
        gaps.append(0.0 if p == r["gait_key"] else float(c / c0 - 1.0))
    out = {f"test_accuracy_within_{tol:g}": float(np.mean([g <= tol for g in gaps])) for tol in TIE_TOLERANCES}
    out["test_misses"] = [{"v": float(r["v"]), "T": float(r["T"]), "optimal": r["gait_key"],
                           "predicted": str(p), "cost_gap": g}
                          for p, r, g in zip(pred, rows, gaps) if p != r["gait_key"]]
    return out
