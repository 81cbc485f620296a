"""Numpy-only loader of a published gait-map classifier (for the online planner; no sklearn).

Published form (directory): `gait_map.json` (architecture, classes, input scaling, activation)
and `gait_map_weights.npz` (coefs_0..coefs_{n-1}, intercepts_0..). Writing is done by
pipeline.gait.learning.GaitMapClassifier.export; this module only reads and predicts.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

FORMAT = "gait-map-mlp/1"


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


class NumpyGaitMap:
    """Forward pass of the exported MLP: task descriptor (v, T) -> gait class key."""

    def __init__(self, meta: dict, weights: dict):
        if meta.get("format") != FORMAT:
            raise ValueError(f"not a {FORMAT} gait map: {meta.get('format')!r}")
        self.meta = meta
        n = int(meta["n_layers"])
        self.coefs = [np.asarray(weights[f"coefs_{i}"], float) for i in range(n)]
        self.intercepts = [np.asarray(weights[f"intercepts_{i}"], float) for i in range(n)]
        self.classes = list(meta["classes"])
        self.mean = np.asarray(meta["input_mean"], float)
        self.scale = np.asarray(meta["input_scale"], float)
        self.activation = meta["activation"]
        self.out_activation = meta["out_activation"]

    def decision(self, X) -> np.ndarray:
        a = (np.atleast_2d(np.asarray(X, float)) - self.mean) / self.scale
        for i, (W, b) in enumerate(zip(self.coefs, self.intercepts)):
            a = a @ W + b
            if i < len(self.coefs) - 1:
                a = _act(self.activation, a)
        return a

    def predict_index(self, X) -> np.ndarray:
        z = self.decision(X)
        if z.shape[1] == 1:  # binary: logistic output
            return (z[:, 0] > 0).astype(int)
        return np.argmax(z, axis=1)

    def predict(self, X) -> list:
        return [self.classes[i] for i in self.predict_index(X)]

    def predict_proba(self, X) -> np.ndarray:
        """(n, len(classes)) class probabilities (softmax, or logistic for two classes)."""
        z = self.decision(X)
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


def load_gait_map(directory) -> NumpyGaitMap:
    d = Path(directory)
    meta = json.loads((d / "gait_map.json").read_text())
    with np.load(d / "gait_map_weights.npz", allow_pickle=False) as z:
        weights = {k: z[k] for k in z.files}
    return NumpyGaitMap(meta, weights)
