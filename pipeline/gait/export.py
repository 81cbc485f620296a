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
ACTIVATIONS = ("relu", "tanh", "logistic", "identity")
OUT_ACTIVATIONS = ("softmax", "logistic")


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


class NumpyGaitMap:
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
        # calibration (ours, issue 16): the logits are divided by a temperature fitted on held-out
        # calibration tasks (GaitMapClassifier.calibrate); 1.0 = the MLP's own probabilities
        try:
            self.temperature = float(meta.get("temperature", 1.0))
        except (TypeError, ValueError):
            raise ValueError(f"gait map: temperature must be a number > 0, got {meta.get('temperature')!r}") from None
        self._validate()

    def _validate(self) -> None:
        """Shapes chain layer to layer, the output has one unit per class (or one logistic unit
        for two classes), every weight and the input scaling are finite, the scale positive."""
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"gait map: activation {self.activation!r}; allowed: {list(ACTIVATIONS)}")
        if self.out_activation not in OUT_ACTIVATIONS:
            raise ValueError(f"gait map: out_activation {self.out_activation!r}; "
                             f"allowed: {list(OUT_ACTIVATIONS)}")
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

    @property
    def n_inputs(self) -> int:
        return int(self.mean.size)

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

    def decision(self, X) -> np.ndarray:
        a = (self._inputs(X) - self.mean) / self.scale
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


def load_gait_map(directory) -> NumpyGaitMap:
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
    return NumpyGaitMap(meta, weights)
