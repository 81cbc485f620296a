"""Numpy-only loader of a published gait-map classifier (for the online planner; no sklearn).

Published form (directory): `gait_map.json` (architecture, classes, input scaling, activation)
and `gait_map_weights.npz` (coefs_0..coefs_{n-1}, intercepts_0..); or, for the random-forest map
(ours), the trees' node arrays (NumpyForestGaitMap). Writing is done by
pipeline.gait.learning.GaitMapClassifier.export; this module only reads and predicts.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

FORMAT = "gait-map-mlp/1"
FOREST_FORMAT = "gait-map-forest/1"  # ours: a random forest, gait_map.classifier
FEATURES = ("vT", "log")
ACTIVATIONS = ("relu", "tanh", "logistic", "identity")
OUT_ACTIVATIONS = ("softmax", "logistic")


def task_features(X, kind: str = "vT") -> np.ndarray:
    """The classifier's inputs from task descriptors (v, T): "vT" as they are, "log" (ours)
    log v, log T and log vT (the stride length), on which region boundaries are straighter."""
    X = np.asarray(X, float)
    if kind == "vT":
        return X
    if kind == "log":
        if (X <= 0).any():
            bad = X[(X <= 0).any(axis=1)][:3].tolist()
            raise ValueError(f"gait map: log features need v > 0 and T > 0, got rows {bad}")
        return np.c_[np.log(X), np.log(X[:, 0] * X[:, 1])]
    raise ValueError(f"gait map: features {kind!r}; allowed: {list(FEATURES)}")


def _finite(name: str, a: np.ndarray) -> None:
    if not np.isfinite(a).all():
        bad = np.argwhere(~np.isfinite(a))[0].tolist()
        raise ValueError(f"gait map: {name} holds a non-finite value (first at index {bad}); "
                         "the published map is damaged: re-run gait-map")


def _act(name: str, z: np.ndarray) -> np.ndarray:
    if name == "relu":
        return np.maximum(z, 0.0)
    if name == "tanh":
        return np.tanh(z)
    if name == "logistic":
        return 1.0 / (1.0 + np.exp(-z))
    if name == "identity":
        return z
    raise ValueError(f"unknown activation {name!r}")


def _temperature(meta: dict) -> float:
    try:
        return float(meta.get("temperature", 1.0))
    except (TypeError, ValueError):
        raise ValueError(f"gait map: temperature must be a number > 0, got {meta.get('temperature')!r}") from None


class _GaitMap:
    """What every published gait map answers (meta, classes, temperature and `decision`, the
    logits, come from the subclass)."""

    @property
    def n_inputs(self) -> int:
        return len(self.meta.get("inputs", ["v", "T"]))

    def _inputs(self, X) -> np.ndarray:
        X = np.asarray(X, float)
        if X.ndim == 1 and X.size == self.n_inputs:
            X = X[None, :]
        names = self.meta.get("inputs", [f"x{i}" for i in range(self.n_inputs)])
        if X.ndim != 2 or X.shape[1] != self.n_inputs:
            raise ValueError(f"gait map: inputs of shape {X.shape}; expected (n, {self.n_inputs}) "
                             f"rows of {names}")
        if not np.isfinite(X).all():
            rows = np.flatnonzero(~np.isfinite(X).all(axis=1)).tolist()
            raise ValueError(f"gait map: non-finite task descriptor {names} in rows {rows[:10]}")
        return X

    def predict_index(self, X) -> np.ndarray:
        z = self.decision(X)
        if z.shape[1] == 1:  # binary: logistic output
            return (z[:, 0] > 0).astype(int)
        return np.argmax(z, axis=1)

    def predict(self, X) -> list:
        return [self.classes[i] for i in self.predict_index(X)]

    def predict_proba(self, X) -> np.ndarray:
        """(n, len(classes)) class probabilities (softmax, or logistic for two classes)."""
        z = self.decision(X) / self.temperature
        if z.shape[1] == 1:  # binary: logistic output for classes[1]
            z = np.hstack([np.zeros_like(z), z])
        z = z - z.max(axis=1, keepdims=True)
        e = np.exp(z)
        return e / e.sum(axis=1, keepdims=True)

    def predict_ranked(self, X, k: int = 2) -> list[list[tuple[str, float]]]:
        """Per task, the k most likely gait classes with their probabilities, most likely first
        (distinct classes; fewer when the map has fewer). Near a region boundary the runner-up
        is the usual answer."""
        out = []
        for p in self.predict_proba(X):
            best: dict = {}
            for i in np.argsort(-p, kind="stable"):
                best[self.classes[i]] = best.get(self.classes[i], 0.0) + float(p[i])
            out.append(sorted(best.items(), key=lambda t: -t[1])[:k])
        return out

    def gait_pattern(self, v: float, T: float) -> np.ndarray:
        """The predicted gait pattern matrix (legs x phases) for one task."""
        key = self.predict([[v, T]])[0]
        return np.array([[int(ch) for ch in row] for row in key.split("|")], dtype=int)


class NumpyGaitMap(_GaitMap):
    """Forward pass of the exported MLP: task descriptor (v, T) -> gait class key."""

    def __init__(self, meta: dict, weights: dict):
        if meta.get("format") != FORMAT:
            raise ValueError(f"not a {FORMAT} gait map: {meta.get('format')!r}")
        for k in ("n_layers", "classes", "input_mean", "input_scale", "activation", "out_activation"):
            if k not in meta:
                raise ValueError(f"gait map: gait_map.json lacks {k!r}")
        self.meta = meta
        n = meta["n_layers"]
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ValueError(f"gait map: n_layers must be an integer >= 1, got {n!r}")
        missing = [k for i in range(n) for k in (f"coefs_{i}", f"intercepts_{i}") if k not in weights]
        if missing:
            raise ValueError(f"gait map: gait_map_weights.npz lacks {missing} (n_layers = {n})")
        self.coefs = [np.asarray(weights[f"coefs_{i}"], float) for i in range(n)]
        self.intercepts = [np.asarray(weights[f"intercepts_{i}"], float) for i in range(n)]
        self.classes = list(meta["classes"])
        self.mean = np.asarray(meta["input_mean"], float)
        self.scale = np.asarray(meta["input_scale"], float)
        self.activation = meta["activation"]
        self.out_activation = meta["out_activation"]
        self.features = meta.get("features", "vT")
        # calibration (ours): the logits are divided by a temperature fitted on held-out
        # calibration tasks (GaitMapClassifier.calibrate); 1.0 = the MLP's own probabilities
        self.temperature = _temperature(meta)
        self._validate()

    def _validate(self) -> None:
        """Shapes chain layer to layer, the output has one unit per class (or one logistic unit
        for two classes), every weight and the input scaling are finite, the scale positive."""
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"gait map: activation {self.activation!r}; allowed: {list(ACTIVATIONS)}")
        if self.out_activation not in OUT_ACTIVATIONS:
            raise ValueError(f"gait map: out_activation {self.out_activation!r}; "
                             f"allowed: {list(OUT_ACTIVATIONS)}")
        if self.features not in FEATURES:
            raise ValueError(f"gait map: features {self.features!r}; allowed: {list(FEATURES)}")
        if self.mean.ndim != 1 or self.scale.shape != self.mean.shape or self.mean.size < 1:
            raise ValueError(f"gait map: input_mean {self.mean.shape} and input_scale "
                             f"{self.scale.shape} must be vectors of the same length")
        if not (np.isfinite(self.temperature) and self.temperature > 0):
            raise ValueError(f"gait map: temperature must be a finite number > 0, got {self.temperature!r}")
        _finite("input_mean", self.mean)
        _finite("input_scale", self.scale)
        if (self.scale <= 0).any():
            raise ValueError(f"gait map: input_scale must be > 0 per input, got {self.scale.tolist()}")
        width = self.mean.size
        for i, (W, b) in enumerate(zip(self.coefs, self.intercepts)):
            if W.ndim != 2 or W.shape[0] != width:
                raise ValueError(f"gait map: coefs_{i} has shape {W.shape}, expected ({width}, n): "
                                 f"layer {i} takes {width} inputs (a transposed or misplaced layer?)")
            if b.shape != (W.shape[1],):
                raise ValueError(f"gait map: intercepts_{i} has shape {b.shape}, expected "
                                 f"({W.shape[1]},) to match coefs_{i} {W.shape}")
            _finite(f"coefs_{i}", W)
            _finite(f"intercepts_{i}", b)
            width = W.shape[1]
        n_cls = len(self.classes)
        if n_cls < 1 or not all(isinstance(c, str) for c in self.classes):
            raise ValueError(f"gait map: classes must be a non-empty list of gait keys, got {self.classes!r}")
        binary = width == 1 and n_cls == 2 and self.out_activation == "logistic"
        if not binary and width != n_cls:
            raise ValueError(f"gait map: the last layer has {width} outputs for {n_cls} classes "
                             f"(out_activation {self.out_activation!r}); expected {n_cls}"
                             + (" or 1 logistic output" if n_cls == 2 else ""))

    def decision(self, X) -> np.ndarray:
        a = (task_features(self._inputs(X), self.features) - self.mean) / self.scale
        for i, (W, b) in enumerate(zip(self.coefs, self.intercepts)):
            a = a @ W + b
            if i < len(self.coefs) - 1:
                a = _act(self.activation, a)
        return a


class NumpyForestGaitMap(_GaitMap):
    """Random-forest gait map (ours, gait_map.classifier=random-forest): the trees as flat arrays
    (node children, split feature and threshold, the class fractions of each node's training
    samples), trees one after the other (`tree_roots`); probabilities = the trees' mean leaf
    fractions, as scikit-learn's predict_proba; logits = log probabilities (clipped at 1e-6),
    so the temperature scales them as it scales the MLP's."""

    ARRAYS = ("left", "right", "feature", "threshold", "value", "tree_roots")

    def __init__(self, meta: dict, weights: dict):
        if meta.get("format") != FOREST_FORMAT:
            raise ValueError(f"not a {FOREST_FORMAT} gait map: {meta.get('format')!r}")
        for k in ("classes", "features"):
            if k not in meta:
                raise ValueError(f"gait map: gait_map.json lacks {k!r}")
        missing = [k for k in self.ARRAYS if k not in weights]
        if missing:
            raise ValueError(f"gait map: gait_map_weights.npz lacks {missing}")
        self.meta = meta
        self.classes = list(meta["classes"])
        self.features = meta["features"]
        self.left, self.right = (np.asarray(weights[k], np.int64) for k in ("left", "right"))
        self.feature = np.asarray(weights["feature"], np.int64)
        self.threshold = np.asarray(weights["threshold"], float)
        self.value = np.asarray(weights["value"], float)
        self.roots = np.asarray(weights["tree_roots"], np.int64)
        self.temperature = _temperature(meta)
        self._validate()

    def _validate(self) -> None:
        """Every child index inside the node arrays and after its parent (no cycle), a leaf
        (-1, -1) or a split on an existing feature; class fractions per node finite, >= 0, one
        column per class."""
        if self.features not in FEATURES:
            raise ValueError(f"gait map: features {self.features!r}; allowed: {list(FEATURES)}")
        n = self.left.size
        n_feat = task_features(np.ones((1, 2)), self.features).shape[1]
        if not (self.right.size == self.feature.size == self.threshold.size == n and self.value.shape[0] == n):
            raise ValueError(f"gait map: forest arrays of unequal length (left {n}, right {self.right.size}, "
                             f"feature {self.feature.size}, threshold {self.threshold.size}, value {self.value.shape})")
        if self.value.ndim != 2 or self.value.shape[1] != len(self.classes):
            raise ValueError(f"gait map: forest value has shape {self.value.shape}, expected (nodes, {len(self.classes)})")
        if self.roots.size < 1 or (self.roots < 0).any() or (self.roots >= n).any():
            raise ValueError(f"gait map: tree_roots must index nodes 0..{n - 1}, got {self.roots[:5].tolist()}...")
        leaf = self.left < 0
        idx = np.arange(n)
        if ((self.right < 0) != leaf).any():
            raise ValueError("gait map: a forest node has one child (left and right must both be -1 or both set)")
        for name, c in (("left", self.left), ("right", self.right)):
            if ((~leaf) & ((c <= idx) | (c >= n))).any():
                raise ValueError(f"gait map: forest {name} child out of range or before its parent "
                                 f"(node {int(np.flatnonzero((~leaf) & ((c <= idx) | (c >= n)))[0])})")
        if ((~leaf) & ((self.feature < 0) | (self.feature >= n_feat))).any():
            raise ValueError(f"gait map: forest split on a feature outside 0..{n_feat - 1}")
        _finite("forest threshold", self.threshold[~leaf])
        _finite("forest value", self.value)
        if (self.value < 0).any():
            raise ValueError("gait map: forest value (class fractions) must be >= 0")
        if not (np.isfinite(self.temperature) and self.temperature > 0):
            raise ValueError(f"gait map: temperature must be a finite number > 0, got {self.temperature!r}")

    def proba(self, X) -> np.ndarray:
        """The forest's own probabilities (mean of the trees' leaf class fractions)."""
        # scikit-learn compares float32 inputs with the thresholds: the same rounding here
        F = task_features(self._inputs(X), self.features).astype(np.float32).astype(float)
        node = np.broadcast_to(self.roots, (len(F), self.roots.size)).copy()
        rows = np.arange(len(F))[:, None]
        while True:  # all trees at once, one level per pass
            inner = self.left[node] >= 0
            if not inner.any():
                break
            go_left = F[rows, np.where(inner, self.feature[node], 0)] <= self.threshold[node]
            node = np.where(inner, np.where(go_left, self.left[node], self.right[node]), node)
        return self.value[node].mean(axis=1)

    def decision(self, X) -> np.ndarray:
        return np.log(np.clip(self.proba(X), 1e-6, None))


def load_gait_map(directory) -> _GaitMap:
    """Read and validate a published gait map (ValueError naming the file or the array)."""
    d = Path(directory)
    try:
        meta = json.loads((d / "gait_map.json").read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"gait map: {d / 'gait_map.json'} is not valid JSON ({e})") from None
    if not isinstance(meta, dict):
        raise ValueError(f"gait map: {d / 'gait_map.json'} must hold a JSON object")
    with np.load(d / "gait_map_weights.npz", allow_pickle=False) as z:
        weights = {k: z[k] for k in z.files}
    return map_from_arrays(meta, weights)


def map_from_arrays(meta: dict, weights: dict):
    """The numpy gait map of a published form, by its format."""
    if meta.get("format") == FOREST_FORMAT:
        return NumpyForestGaitMap(meta, weights)
    return NumpyGaitMap(meta, weights)
