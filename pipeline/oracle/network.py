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

An averaged ensemble (ours, `oracle.ensemble` K > 1) is stored folded into one MLP; its JSON's
`ensemble_spread` keeps what the fold averages away (each member's last-layer bias) and the
spread's quantiles over the held-out validation rows, so `predict_with_spread` can say how much
the members disagree on an input (`lg-gated` plans such cycles without the oracle).

An oracle fitted with `oracle.symmetry: mirror` (ours) says so in its JSON (`symmetry`); its
`predict` reflects each right-foot swing's inputs into a left-foot swing and the outputs back
(pipeline.oracle.features, left-right mirror), so one function serves both sides.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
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
        es = self.meta.get("ensemble_spread")
        self.ensemble_spread = None if es is None else EnsembleSpread.from_meta(es, W[-1].shape[1])
        self.symmetry = self.meta.get("symmetry", "none")
        if self.symmetry not in SYMMETRIES:
            raise OracleFormatError(f"oracle symmetry: got {self.symmetry!r}; allowed: {list(SYMMETRIES)}")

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
        if self.ensemble_spread is not None:
            meta["ensemble_spread"] = self.ensemble_spread.to_meta()
        if self.symmetry != "none":
            meta["symmetry"] = self.symmetry
            meta["symmetry_meaning"] = SYMMETRY_MEANING[self.symmetry]
        meta.update(extra or {})
        js_path.write_text(json.dumps(meta, indent=1, sort_keys=True))
        return st_path, js_path

    # --- inference ---------------------------------------------------------------------------
    def predict(self, X) -> np.ndarray:
        """Physical-unit outputs (features.OUTPUT_NAMES) for inputs (85,) -> (14,) or (n, 85) -> (n, 14)."""
        X = np.asarray(X, dtype=np.float64)
        if self.symmetry == "mirror":
            Xc, right = self._canonical(X)
            return self._uncanonical(self._predict(Xc), right)
        return self._predict(X)

    def _canonical(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """`symmetry: mirror`: the inputs with every right-foot swing reflected into a left-foot
        one (features.mirror_inputs), and the mask of the reflected rows."""
        X2 = X[None] if X.ndim == 1 else X
        if X2.ndim != 2 or X2.shape[1] != features.N_INPUTS:
            raise ValueError(f"OracleNetwork.predict: inputs of shape {X.shape}; expected "
                             f"({features.N_INPUTS},) or (n, {features.N_INPUTS})")
        right = features.right_swings(X2)
        if right.any():
            X2 = X2.copy()
            X2[right] = features.mirror_inputs(X2[right])
        return (X2[0] if X.ndim == 1 else X2), right

    @staticmethod
    def _uncanonical(Y: np.ndarray, right: np.ndarray) -> np.ndarray:
        """The outputs of the reflected rows reflected back (features.mirror_outputs)."""
        if not right.any():
            return Y
        Y2 = Y[None] if Y.ndim == 1 else Y
        Y2[right] = features.mirror_outputs(Y2[right])
        return Y2[0] if Y.ndim == 1 else Y2

    def _predict(self, X: np.ndarray) -> np.ndarray:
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
        return self._hidden(X) @ self._W[-1] + self._b[-1]

    def _hidden(self, X: np.ndarray) -> np.ndarray:
        """The last hidden layer's activations for inputs (n, 85)."""
        h = X
        for W, b in zip(self._W[:-1], self._b[:-1]):
            h = np.maximum(h @ W + b, 0.0)
        return h

    def predict_with_spread(self, X) -> tuple[np.ndarray, np.ndarray]:
        """(outputs as `predict`, the members' spread (EnsembleSpread's definition)) for (85,) ->
        ((14,), float) or (n, 85) -> ((n, 14), (n,)); an oracle without members is refused."""
        es = self.ensemble_spread
        if es is None:
            raise OracleFormatError("predict_with_spread: this oracle is one network (oracle.ensemble 1, or "
                                    "trained before ensemble_spread was stored); it has no members to compare")
        X = np.asarray(X, dtype=np.float64)
        single = X.shape == (features.N_INPUTS,)
        if not single and (X.ndim != 2 or X.shape[1] != features.N_INPUTS):
            raise ValueError(f"OracleNetwork.predict_with_spread: inputs of shape {X.shape}; expected "
                             f"({features.N_INPUTS},) or (n, {features.N_INPUTS})")
        X = X[None] if single else X
        right = np.zeros(len(X), dtype=bool)
        if self.symmetry == "mirror":  # the spread is the same on the reflected outputs (entries negate or 1 - a)
            X, right = self._canonical(X)
        h = self._hidden(X)
        y = self._uncanonical(h @ self._W[-1] + self._b[-1], right)
        k, n_out = es.members, features.N_OUTPUTS
        # the fold's last layer is the members' side by side / K (pipeline.oracle.training)
        hk = h.reshape(len(h), k, -1)
        wk = self.weights[-1].reshape(n_out, k, -1)
        members = k * np.einsum("nkh,okh->nko", hk, wk) + es.member_output_biases[None]
        spread = members.std(axis=1).mean(axis=1)
        return (y[0], float(spread[0])) if single else (y, spread)


@dataclass(frozen=True)
class EnsembleSpread:
    """What an averaged ensemble's fold keeps apart (ours): K members, each member's last-layer
    bias (K, 14) on the standardised targets, and the quantiles of the spread over the validation
    rows (held-out terrains) as {"0.9": s, ...}."""

    members: int
    member_output_biases: np.ndarray
    validation_quantiles: dict

    @classmethod
    def from_meta(cls, d: dict, hidden_last: int) -> "EnsembleSpread":
        try:
            k, bk, q = int(d["members"]), np.asarray(d["member_output_biases"], dtype=np.float64), d["validation_quantiles"]
        except (KeyError, TypeError, ValueError) as e:
            raise OracleFormatError(f"oracle ensemble_spread: unusable ({e!r})") from None
        if k < 2 or bk.shape != (k, features.N_OUTPUTS) or hidden_last % k or not np.all(np.isfinite(bk)):
            raise OracleFormatError(f"oracle ensemble_spread: {k} members, biases {bk.shape}, last hidden "
                                    f"{hidden_last}; expected >= 2 members, ({k}, {features.N_OUTPUTS}), a "
                                    f"multiple of {k}")
        return cls(k, bk, {str(a): float(v) for a, v in dict(q).items()})

    def to_meta(self) -> dict:
        return {"members": self.members, "member_output_biases": self.member_output_biases.tolist(),
                "validation_quantiles": self.validation_quantiles,
                "meaning": "spread = mean over the 14 outputs of the members' standard deviation, on the "
                           "standardised targets; member k's output = K * W_last[:, k-th block] h_k + "
                           "member_output_biases[k]; quantiles over the validation rows"}

    def threshold(self, quantile: float) -> float:
        key = _quantile_key(quantile)
        if key not in self.validation_quantiles:
            raise OracleFormatError(f"rhp.gate_quantile: got {quantile}; this oracle has the spread's "
                                    f"quantiles {sorted(self.validation_quantiles, key=float)}")
        return self.validation_quantiles[key]


SYMMETRIES = ("none", "mirror")
SYMMETRY_MEANING = {
    "mirror": "ours: the network was fitted, and is evaluated, on inputs where every right-foot swing "
              "(swing_flag 1) is reflected y -> -y into a left-foot swing (pipeline.oracle.features."
              "mirror_inputs); its outputs for those rows are reflected back (mirror_outputs)"}


SPREAD_QUANTILES = (0.5, 0.75, 0.8, 0.9, 0.95, 0.98, 0.99)


def _quantile_key(q: float) -> str:
    return f"{float(q):g}"


def spread_quantiles(spread: np.ndarray) -> dict:
    """{"0.9": ...} of a spread sample, at SPREAD_QUANTILES (what EnsembleSpread stores)."""
    return {_quantile_key(q): float(np.quantile(spread, q)) for q in SPREAD_QUANTILES}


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
