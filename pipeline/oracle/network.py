"""The oracle at plan time: a numpy forward pass of the trained MLP (no torch when planning).

An oracle artifact is two files with one stem (written by `pipeline.oracle.training`):
    oracle_<family>.safetensors   layer weights `layers.<i>.weight` (out, in) and `layers.<i>.bias`
                                  (out,), float64, torch's nn.Linear convention
    oracle_<family>.json          architecture (inputs, hidden sizes, outputs, activation), the
                                  input/output standardisation (mean, std in physical units),
                                  the feature layout hash, family, weights file sha256, metrics
`OracleNetwork.load(path)` refuses a layout hash other than `features.layout_hash()` (the planner
would feed the inputs in another order or frame), weights whose shapes do not chain 85 -> ... -> 14,
and non-finite numbers.
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from pipeline.oracle import features

FORMAT = "mclearn-oracle/1"


class OracleLayoutError(ValueError):
    """The oracle was trained on another feature layout than the planner's."""


class OracleFormatError(ValueError):
    """The oracle files are inconsistent (shapes, non-finite values, missing keys, checksum)."""


def _sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def oracle_paths(path) -> tuple[Path, Path]:
    """(safetensors, json) of an oracle given either file (or the common stem)."""
    p = Path(path)
    stem = p.with_suffix("") if p.suffix in (".json", ".safetensors") else p
    return stem.with_suffix(".safetensors"), stem.with_suffix(".json")


def canonical_safetensors(tensors: dict, metadata: dict) -> bytes:
    """safetensors bytes with the JSON header's keys sorted, so the same weights give the same
    file (safetensors writes its metadata map in an order that changes from run to run)."""
    from safetensors.numpy import save

    raw = save(tensors, metadata=metadata)
    n = int.from_bytes(raw[:8], "little")
    header = json.dumps(json.loads(raw[8:8 + n]), sort_keys=True, separators=(",", ":")).encode()
    header += b" " * (-len(header) % 8)  # the format pads the header to 8 bytes with spaces
    return len(header).to_bytes(8, "little") + header + raw[8 + n:]


class OracleNetwork:
    """ReLU MLP y = W_n relu(... relu(W_1 s(x) + b_1) ...) + b_n, un-standardised outputs.

    The input standardisation is folded into the first layer and the output's into the last one,
    so one call is n matrix products, n bias adds and n - 1 ReLUs on preallocated buffers
    (float64). `predict` is not re-entrant for single (85,) calls (shared buffers)."""

    def __init__(self, weights: list, biases: list, input_mean, input_std, output_mean, output_std,
                 meta: dict | None = None):
        self.meta = dict(meta or {})
        W = [np.asarray(w, dtype=np.float64) for w in weights]
        b = [np.asarray(v, dtype=np.float64) for v in biases]
        mu_x, sd_x = (np.asarray(a, dtype=np.float64) for a in (input_mean, input_std))
        mu_y, sd_y = (np.asarray(a, dtype=np.float64) for a in (output_mean, output_std))
        _check_shapes(W, b, mu_x, sd_x, mu_y, sd_y)
        self.weights, self.biases = W, b
        self.input_mean, self.input_std, self.output_mean, self.output_std = mu_x, sd_x, mu_y, sd_y
        # folded: first layer sees raw x, last layer emits physical units
        Wf = [w.T.copy() for w in W]  # (in, out): x @ W^T
        bf = [v.copy() for v in b]
        Wf[0] = Wf[0] / sd_x[:, None]
        bf[0] = bf[0] - (mu_x / sd_x) @ W[0].T
        Wf[-1] = Wf[-1] * sd_y[None, :]
        bf[-1] = bf[-1] * sd_y + mu_y
        self._W = [np.ascontiguousarray(w) for w in Wf]
        self._b = bf
        self._buf = [np.empty(w.shape[1]) for w in self._W]

    # --- I/O ---------------------------------------------------------------------------------
    @classmethod
    def load(cls, path) -> "OracleNetwork":
        """Load `oracle_<family>.safetensors` + `.json` (either path, or their common stem)."""
        from safetensors.numpy import load_file

        st_path, js_path = oracle_paths(path)
        for p in (st_path, js_path):
            if not p.is_file():
                raise FileNotFoundError(f"oracle file missing: {p}")
        meta = json.loads(js_path.read_text())
        if meta.get("format") != FORMAT:
            raise OracleFormatError(f"{js_path}: format {meta.get('format')!r}; expected {FORMAT!r}")
        theirs, ours = meta.get("layout_hash"), features.layout_hash()
        if theirs != ours:
            raise OracleLayoutError(
                f"{js_path}: the oracle was trained on feature layout {theirs}, the planner's layout is "
                f"{ours} (pipeline.oracle.features.LAYOUT); retrain it (make train-oracle)")
        want = meta.get("weights_sha256")
        if want is not None and _sha256(st_path) != want:
            raise OracleFormatError(f"{st_path}: sha256 differs from the one recorded in {js_path.name}")
        t = load_file(str(st_path))
        n = int(meta["architecture"]["n_layers"])
        try:
            W = [t[f"layers.{i}.weight"] for i in range(n)]
            b = [t[f"layers.{i}.bias"] for i in range(n)]
            norm = meta["normalisation"]
        except KeyError as e:
            raise OracleFormatError(f"{path}: missing {e}") from None
        net = cls(W, b, norm["input_mean"], norm["input_std"], norm["output_mean"], norm["output_std"], meta)
        hidden = [w.shape[0] for w in W[:-1]]
        if hidden != list(meta["architecture"]["hidden"]):
            raise OracleFormatError(f"{path}: weights have hidden sizes {hidden}, the JSON says "
                                    f"{meta['architecture']['hidden']}")
        return net

    def save(self, path, family: str, metrics: dict | None = None, extra: dict | None = None) -> tuple[Path, Path]:
        """Write `<path>.safetensors` + `<path>.json` (path: the stem, or either file name)."""
        st_path, js_path = oracle_paths(path)
        tensors = {}
        for i, (w, v) in enumerate(zip(self.weights, self.biases)):
            tensors[f"layers.{i}.weight"] = np.ascontiguousarray(w)
            tensors[f"layers.{i}.bias"] = np.ascontiguousarray(v)
        st_path.write_bytes(canonical_safetensors(tensors, {"format": FORMAT, "layout_hash": features.layout_hash(),
                                                            "family": str(family)}))
        meta = {
            "format": FORMAT,
            "family": str(family),
            "layout_hash": features.layout_hash(),
            "feature_layout": features.LAYOUT,
            "architecture": {"n_inputs": features.N_INPUTS, "n_outputs": features.N_OUTPUTS,
                             "hidden": [int(w.shape[0]) for w in self.weights[:-1]],
                             "n_layers": len(self.weights), "activation": "relu", "output": "linear",
                             "weights": "layers.<i>.weight (out, in), layers.<i>.bias (out,): "
                                        "h_i = relu(W_i h_{i-1} + b_i), last layer linear"},
            "normalisation": {"input_mean": self.input_mean.tolist(), "input_std": self.input_std.tolist(),
                              "output_mean": self.output_mean.tolist(), "output_std": self.output_std.tolist(),
                              "meaning": "network input (x - input_mean) / input_std; physical output "
                                         "= network output * output_std + output_mean"},
            "weights_file": st_path.name,
            "weights_sha256": _sha256(st_path),
            "metrics": metrics or {},
        }
        meta.update(extra or {})
        js_path.write_text(json.dumps(meta, indent=1, sort_keys=True))
        return st_path, js_path

    # --- inference ---------------------------------------------------------------------------
    def predict(self, X) -> np.ndarray:
        """Physical-unit outputs (features.OUTPUT_NAMES) for inputs (85,) -> (14,) or (n, 85) -> (n, 14)."""
        X = np.asarray(X, dtype=np.float64)
        if X.shape == (features.N_INPUTS,):
            h = X
            last = len(self._W) - 1
            for i, (W, b, buf) in enumerate(zip(self._W, self._b, self._buf)):
                np.dot(h, W, out=buf)
                buf += b
                if i < last:
                    np.maximum(buf, 0.0, out=buf)
                h = buf
            return h.copy()
        if X.ndim != 2 or X.shape[1] != features.N_INPUTS:
            raise ValueError(f"OracleNetwork.predict: inputs of shape {X.shape}; expected "
                             f"({features.N_INPUTS},) or (n, {features.N_INPUTS})")
        h = X
        for i, (W, b) in enumerate(zip(self._W, self._b)):
            h = h @ W + b
            if i < len(self._W) - 1:
                np.maximum(h, 0.0, out=h)
        return h


def _check_shapes(W, b, mu_x, sd_x, mu_y, sd_y) -> None:
    if not W or len(W) != len(b):
        raise OracleFormatError(f"oracle: {len(W)} weight matrices and {len(b)} bias vectors")
    n_in = features.N_INPUTS
    for i, (w, v) in enumerate(zip(W, b)):
        if w.ndim != 2 or w.shape[1] != n_in or v.shape != (w.shape[0],):
            raise OracleFormatError(f"oracle layer {i}: weight {w.shape}, bias {v.shape}; expected "
                                    f"(out, {n_in}) and (out,)")
        n_in = w.shape[0]
    if n_in != features.N_OUTPUTS:
        raise OracleFormatError(f"oracle: last layer has {n_in} outputs; the layout has {features.N_OUTPUTS}")
    for name, a, n in (("input_mean", mu_x, features.N_INPUTS), ("input_std", sd_x, features.N_INPUTS),
                       ("output_mean", mu_y, features.N_OUTPUTS), ("output_std", sd_y, features.N_OUTPUTS)):
        if a.shape != (n,):
            raise OracleFormatError(f"oracle {name}: shape {a.shape}; expected ({n},)")
    for name, arrs in (("weights", W), ("biases", b), ("normalisation", [mu_x, sd_x, mu_y, sd_y])):
        if not all(np.all(np.isfinite(a)) for a in arrs):
            raise OracleFormatError(f"oracle {name}: non-finite values")
    if np.any(sd_x <= 0) or np.any(sd_y <= 0):
        raise OracleFormatError("oracle input_std / output_std: must be > 0")
