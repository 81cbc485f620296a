"""Training the oracle (thesis ch. 6.2.2): a torch MLP regressor with a sklearn-like interface.

docs/thesis-reference.md: 4 x 256 ReLU, linear output, MSE, Adam (lr ~1e-4), 20 % validation. Inputs and
targets are standardised with the training split's mean / std; the validation split holds out
whole terrains (`groups`), so the validation loss measures new terrains, not neighbouring cycles
of a terrain it trained on. Early stopping keeps the weights of the best validation epoch.

Determinism: `fit` seeds torch and the shuffling generator from `seed`, runs with
`torch.use_deterministic_algorithms(True)` and one intra-op thread (restored afterwards), so two
fits on the same data give bit-identical weights on CPU.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pipeline.checks import ConfigError, check_range
from pipeline.oracle import features
from pipeline.oracle.network import SYMMETRIES, OracleNetwork, spread_quantiles

DTYPES = ("float64", "float32")
EARLY_STOPPING = ("mean", "median")


@dataclass
class OracleConfig:
    """Config section `oracle`: network and training hyper-parameters (the thesis's defaults)."""

    hidden: list[int] = field(default_factory=lambda: [256, 256, 256, 256])
    learning_rate: float = 1.0e-4
    epochs: int = 2000  # upper bound; early stopping usually ends sooner
    batch_size: int = 64
    patience: int = 100  # epochs without a better validation loss before stopping
    validation_fraction: float = 0.2  # of the terrains (not of the rows)
    weight_decay: float = 0.0
    seed: int = 0
    dtype: str = "float64"  # float64: the numpy planner's forward pass matches torch exactly
    min_terrains: int = 2  # a family needs this many terrains (>= 1 train + 1 validation)
    # Floor on each TARGET's training std, in the target's own unit (m, m/s, kg m^2/s, 1, s).
    # Near-constant targets (terminal L ~1e-7, t^1 at its bound) would otherwise be divided by
    # ~1e-3 and a few held-out terrains' 3 cm / 0.05 s deviations would dominate the MSE and the
    # early stopping (measured: large-family validation loss 87 vs 0.07 moderate at 1e-3).
    # 0.01 (1 cm, 1 cm/s, 10 ms) is an order below what LG-RHP resolves (eq. 26 slack 0.15 s).
    target_std_floor: float = 0.01
    # ours: K MLPs of the same architecture on the same data and split, seeds seed .. seed + K - 1,
    # averaged; folded into one block-diagonal MLP (hidden sizes x K) so the planner runs it as any
    # oracle. 1: the thesis's single network.
    ensemble: int = 1
    # ours: "mirror" fits (and evaluates) the network on inputs where each right-foot swing is
    # reflected into a left-foot one (pipeline.oracle.features, left-right mirror), so both swing
    # sides share every row; Talos's sampled polytopes are mirror images to within the hulls'
    # reduction. "none": the thesis's inputs as they are.
    symmetry: str = "none"
    # what early stopping minimises over the held-out rows, per row the mean squared standardised
    # error: "mean" (the MSE, as trained); ours "median": a few held-out rows far from every
    # train row (recoveries from rare LG states) cannot stop the fit at its first epochs
    early_stopping: str = "mean"

    def __post_init__(self):
        if not self.hidden:
            raise ConfigError("oracle.hidden: give at least one hidden layer size, e.g. [256, 256, 256, 256]")
        for i, h in enumerate(self.hidden):
            check_range(f"oracle.hidden[{i}]", h, lo=1)
        check_range("oracle.learning_rate", self.learning_rate, lo=1e-8, hi=1.0)
        check_range("oracle.epochs", self.epochs, lo=1)
        check_range("oracle.batch_size", self.batch_size, lo=1)
        check_range("oracle.patience", self.patience, lo=1)
        check_range("oracle.validation_fraction", self.validation_fraction, lo=0.01, hi=0.9)
        check_range("oracle.weight_decay", self.weight_decay, lo=0.0)
        check_range("oracle.seed", self.seed, lo=0)
        check_range("oracle.dtype", self.dtype, choices=DTYPES)
        check_range("oracle.min_terrains", self.min_terrains, lo=2)
        check_range("oracle.target_std_floor", self.target_std_floor, lo=1e-6, hi=1.0)
        check_range("oracle.ensemble", self.ensemble, lo=1, hi=16)
        check_range("oracle.symmetry", self.symmetry, choices=SYMMETRIES)
        check_range("oracle.early_stopping", self.early_stopping, choices=EARLY_STOPPING)

    def regressor_kwargs(self) -> dict:
        return {"hidden": tuple(self.hidden), "lr": self.learning_rate, "epochs": self.epochs,
                "batch_size": self.batch_size, "patience": self.patience,
                "validation_fraction": self.validation_fraction, "weight_decay": self.weight_decay,
                "seed": self.seed, "dtype": self.dtype, "target_std_floor": self.target_std_floor,
                "ensemble": self.ensemble, "symmetry": self.symmetry, "early_stopping": self.early_stopping}


def split_by_group(groups, validation_fraction: float, seed: int) -> np.ndarray:
    """Boolean validation mask: round(fraction x #groups) whole groups (>= 1, and >= 1 left to
    train), drawn by a seeded permutation of the sorted unique ids."""
    groups = np.asarray(groups).astype(str)
    uniq = np.unique(groups)
    if len(uniq) < 2:
        raise ValueError(f"the validation split holds out whole terrains: got {len(uniq)} terrain(s); need >= 2")
    n_val = int(min(max(1, round(validation_fraction * len(uniq))), len(uniq) - 1))
    rng = np.random.default_rng(seed)
    val = set(uniq[rng.permutation(len(uniq))[:n_val]].tolist())
    return np.isin(groups, list(val))


INPUT_STD_FLOOR = 1e-3  # physical units of each input column (m, m/s, kg m^2/s, 1)


def _validation_score(pred, target, how: str) -> float:
    """Early stopping's score of standardised predictions on the held-out rows: each row's mean
    squared error over the outputs, then their mean (the MSE) or median (`oracle.early_stopping`)."""
    import torch
    if how == "mean":  # the training loss itself, as before the option existed (bit for bit)
        return float(torch.nn.functional.mse_loss(pred, target))
    return float(((pred - target) ** 2).mean(dim=1).median())


def _standardiser(A: np.ndarray, floor: float) -> tuple[np.ndarray, np.ndarray]:
    """Column mean and std, the std floored at `floor`: a quantity that barely varies (the
    terminal L, ~1e-7 kg m^2/s since the eq. 12 cost keeps L near 0; a phase duration at its
    bound) would otherwise be amplified into noise that dominates the standardised MSE."""
    mu = A.mean(axis=0)
    sd = np.maximum(A.std(axis=0), floor)
    return mu, sd


class OracleRegressor:
    """MLP oracle: `fit(X, y, groups)`, `predict(X)`, `save(dir, family)`, `network()`."""

    def __init__(self, hidden=(256, 256, 256, 256), lr: float = 1e-4, epochs: int = 2000,
                 batch_size: int = 64, patience: int = 100, validation_fraction: float = 0.2,
                 weight_decay: float = 0.0, seed: int = 0, dtype: str = "float64",
                 target_std_floor: float = 0.01, ensemble: int = 1, symmetry: str = "none",
                 early_stopping: str = "mean", progress: bool = True, desc: str = "oracle"):
        OracleConfig(hidden=list(hidden), learning_rate=lr, epochs=epochs, batch_size=batch_size,
                     patience=patience, validation_fraction=validation_fraction, weight_decay=weight_decay,
                     seed=seed, dtype=dtype, target_std_floor=target_std_floor, ensemble=ensemble,
                     symmetry=symmetry, early_stopping=early_stopping)  # validates
        self.hidden, self.lr, self.epochs, self.batch_size = tuple(int(h) for h in hidden), lr, epochs, batch_size
        self.patience, self.validation_fraction, self.weight_decay = patience, validation_fraction, weight_decay
        self.seed, self.dtype, self.progress, self.desc = seed, dtype, progress, desc
        self.target_std_floor, self.ensemble, self.symmetry = target_std_floor, int(ensemble), symmetry
        self.early_stopping = early_stopping
        self.net_: OracleNetwork | None = None
        self.history_: dict = {}
        self.metrics_: dict = {}

    # --- torch model -------------------------------------------------------------------------
    def _module(self, n_in: int, n_out: int):
        import torch

        layers, d = [], n_in
        for h in self.hidden:
            layers += [torch.nn.Linear(d, h), torch.nn.ReLU()]
            d = h
        layers.append(torch.nn.Linear(d, n_out))
        return torch.nn.Sequential(*layers)

    def fit(self, X, y, groups) -> "OracleRegressor":
        """Train on X (n, 85), y (n, 14) in physical units; `groups` (n,) the terrain id of each row."""
        import torch

        X, y = np.asarray(X, dtype=np.float64), np.asarray(y, dtype=np.float64)
        if X.ndim != 2 or y.ndim != 2 or len(X) != len(y) or len(X) != len(groups):
            raise ValueError(f"fit: X {X.shape}, y {y.shape}, groups {len(groups)} rows do not match")
        if not (np.all(np.isfinite(X)) and np.all(np.isfinite(y))):
            raise ValueError("fit: non-finite inputs or targets")
        val = split_by_group(groups, self.validation_fraction, self.seed)
        tr = ~val
        Xc, yc = X, y
        if self.symmetry == "mirror":  # every row as a left-foot swing (OracleNetwork undoes it)
            right = features.right_swings(X)
            Xc, yc = X.copy(), y.copy()
            Xc[right], yc[right] = features.mirror_inputs(X[right]), features.mirror_outputs(y[right])
        mu_x, sd_x = _standardiser(Xc[tr], INPUT_STD_FLOOR)
        mu_y, sd_y = _standardiser(yc[tr], self.target_std_floor)
        tdt = torch.float64 if self.dtype == "float64" else torch.float32
        Xs, ys = (Xc - mu_x) / sd_x, (yc - mu_y) / sd_y
        Xt, yt = torch.tensor(Xs[tr], dtype=tdt), torch.tensor(ys[tr], dtype=tdt)
        Xv, yv = torch.tensor(Xs[val], dtype=tdt), torch.tensor(ys[val], dtype=tdt)

        threads, det = torch.get_num_threads(), torch.are_deterministic_algorithms_enabled()
        torch.set_num_threads(1)
        torch.use_deterministic_algorithms(True)
        try:
            members = [self._train_member(Xt, yt, Xv, yv, self.seed + k, tdt) for k in range(self.ensemble)]
        finally:
            torch.set_num_threads(threads)
            torch.use_deterministic_algorithms(det)

        layers = [_linear_layers(m) for m, _ in members]
        W, b = _fold_ensemble(layers)
        model, history = members[0]
        self.model_ = model
        meta = {} if self.symmetry == "none" else {"symmetry": self.symmetry}
        if self.ensemble > 1:  # what the fold averages away, and the spread on held-out terrains
            es = {"members": self.ensemble, "member_output_biases": [bs[-1].tolist() for _, bs in layers],
                  "validation_quantiles": {}}
            net = OracleNetwork(W, b, mu_x, sd_x, mu_y, sd_y, meta={**meta, "ensemble_spread": es})
            es["validation_quantiles"] = spread_quantiles(net.predict_with_spread(X[val])[1])
            meta["ensemble_spread"] = es
        self.net_ = OracleNetwork(W, b, mu_x, sd_x, mu_y, sd_y, meta=meta)
        self.history_ = {k: v for k, v in history.items() if k != "best_validation_loss"}
        if self.ensemble > 1:  # member 0's curves; every member's stopping epoch
            self.history_["member_best_epochs"] = [h["best_epoch"] for _, h in members]
        best_epoch, best = history["best_epoch"], history["best_validation_loss"]
        if self.ensemble > 1 or self.early_stopping != "mean":  # the (averaged) network's MSE, on the
            # same standardised targets, whatever early stopping minimised
            # (physical outputs: a reflected row's error has the same entries up to sign)
            best = float(np.mean(((self.net_.predict(X[val]) - mu_y) / sd_y - (y[val] - mu_y) / sd_y) ** 2))
        train_curve = history["train_loss"]
        self.validation_terrains_ = sorted(set(np.asarray(groups).astype(str)[val].tolist()))
        pred = self.net_.predict(X[val])
        rmse = np.sqrt(np.mean((pred - y[val]) ** 2, axis=0))
        std = np.sqrt(np.mean((y[val] - y[val].mean(axis=0)) ** 2, axis=0))
        self.metrics_ = {
            "n_rows": int(len(X)), "n_train_rows": int(tr.sum()), "n_validation_rows": int(val.sum()),
            "n_terrains": int(len(np.unique(np.asarray(groups).astype(str)))),
            "n_validation_terrains": len(self.validation_terrains_),
            "best_epoch": int(best_epoch), "epochs_run": len(train_curve), "ensemble": self.ensemble,
            "early_stopping": self.early_stopping,
            "best_validation_loss": float(best), "train_loss_at_best": float(train_curve[best_epoch]),
            "validation_rmse": {nm: float(r) for nm, r in zip(features.OUTPUT_NAMES, rmse)},
            "validation_target_std": {nm: float(s) for nm, s in zip(features.OUTPUT_NAMES, std)},
        }
        return self

    def _train_member(self, Xt, yt, Xv, yv, seed: int, tdt):
        """One MLP by Adam on the standardised MSE, early-stopped on the held-out terrains; returns
        (the module at its best validation epoch, its history)."""
        import torch
        from pipeline.progress import progress_bar

        torch.manual_seed(seed)
        model = self._module(Xt.shape[1], yt.shape[1]).to(tdt)
        opt = torch.optim.Adam(model.parameters(), lr=self.lr, weight_decay=self.weight_decay)
        loss_fn = torch.nn.MSELoss()
        gen = torch.Generator().manual_seed(seed)
        best, best_epoch, best_state = np.inf, -1, None
        train_curve, val_curve = [], []
        n = len(Xt)
        desc = self.desc if self.ensemble == 1 else f"{self.desc} [{seed - self.seed + 1}/{self.ensemble}]"
        bar = progress_bar(range(self.epochs), desc=desc, disable=not self.progress, leave=False)
        for epoch in bar:
            model.train()
            perm = torch.randperm(n, generator=gen)
            total = 0.0
            for s in range(0, n, self.batch_size):
                idx = perm[s:s + self.batch_size]
                opt.zero_grad()
                loss = loss_fn(model(Xt[idx]), yt[idx])
                loss.backward()
                opt.step()
                total += float(loss.detach()) * len(idx)
            model.eval()
            with torch.no_grad():
                vl = _validation_score(model(Xv), yv, self.early_stopping)
            train_curve.append(total / n)
            val_curve.append(vl)
            if vl < best:
                best, best_epoch = vl, epoch
                best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
            bar.set_postfix(train=f"{total / n:.4f}", val=f"{vl:.4f}", best=best_epoch, refresh=False)
            if epoch - best_epoch >= self.patience:
                break
        bar.close()
        model.load_state_dict(best_state)
        return model, {"train_loss": train_curve, "validation_loss": val_curve, "best_epoch": best_epoch,
                       "epochs_run": len(train_curve), "best_validation_loss": float(best)}

    def predict(self, X) -> np.ndarray:
        """Physical-unit outputs via the numpy forward pass (what the planner runs)."""
        if self.net_ is None:
            raise RuntimeError("OracleRegressor.predict before fit")
        return self.net_.predict(X)

    def network(self) -> OracleNetwork:
        if self.net_ is None:
            raise RuntimeError("OracleRegressor.network before fit")
        return self.net_

    def save(self, directory, family: str, extra: dict | None = None) -> dict:
        """Write oracle_<family>.safetensors + oracle_<family>.json (architecture, normalisation,
        layout hash, training hyper-parameters, metrics, learning curve). Returns the paths."""
        if self.net_ is None:
            raise RuntimeError("OracleRegressor.save before fit")
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        meta = {"training": {"hidden": list(self.hidden), "lr": self.lr, "epochs": self.epochs,
                             "batch_size": self.batch_size, "patience": self.patience,
                             "validation_fraction": self.validation_fraction,
                             "weight_decay": self.weight_decay, "seed": self.seed, "dtype": self.dtype,
                             "target_std_floor": self.target_std_floor, "ensemble": self.ensemble,
                             "symmetry": self.symmetry,
                             "loss": "MSE on standardised targets", "optimizer": "Adam",
                             "validation_terrains": self.validation_terrains_},
                "learning_curve": self.history_}
        meta.update(extra or {})
        st, js = self.net_.save(d / f"oracle_{family}", family, metrics=self.metrics_, extra=meta)
        return {"safetensors": st, "json": js}


def _linear_layers(model) -> tuple[list, list]:
    import torch
    lin = [m for m in model if isinstance(m, torch.nn.Linear)]
    return ([m.weight.detach().to(torch.float64).numpy().copy() for m in lin],
            [m.bias.detach().to(torch.float64).numpy().copy() for m in lin])


def _fold_ensemble(members: list[tuple[list, list]]) -> tuple[list, list]:
    """K MLPs (weights, biases) of one architecture -> one MLP whose output is their mean: the
    first layers stacked, the hidden ones block-diagonal, the last ones side by side over K.
    One member is returned as it is."""
    if len(members) == 1:
        return members[0]
    from scipy.linalg import block_diag

    k, n = len(members), len(members[0][0])
    W, b = [], []
    for i in range(n):
        Ws, bs = [m[0][i] for m in members], [m[1][i] for m in members]
        if i == 0:
            W.append(np.vstack(Ws))
        elif i < n - 1:
            W.append(block_diag(*Ws))
        else:
            W.append(np.hstack(Ws) / k)
        b.append(np.concatenate(bs) if i < n - 1 else np.mean(bs, axis=0))
    return W, b


def fit_schemas():
    """`fit_families`' task table: one row per fitted family (metrics and learning curve, JSON)."""
    import pyarrow as pa
    return {"fits": pa.schema([("family", pa.string()), ("metrics", pa.string()), ("history", pa.string())])}


def fit_family_task(params: dict, seed) -> dict:
    """map_tasks worker: fit one family's oracle on its dataset rows and save it (the fit seeds
    itself from the config and runs on one thread, so the families can train in parallel with
    the weights of a sequential run)."""
    from pipeline.oracle.dataset import design_matrices
    g = params["rows"]
    X, Y = design_matrices(g)
    reg = OracleRegressor(**params["regressor"], progress=params["progress"], desc=params["desc"])
    reg.fit(X, Y, g.terrain_id.to_numpy())
    reg.save(params["out_dir"], params["family"], extra=params["extra"])
    return {"fits": [{"family": params["family"], "metrics": json.dumps(reg.metrics_),
                      "history": json.dumps(reg.history_)}]}


def fit_families(ctx, dataset, cfg: OracleConfig, out_dir, name: str, desc: str, extra) -> dict:
    """One oracle per family of `dataset`, fitted in parallel through the stage's task map
    (resumable: a finished family is not refitted) and saved to `out_dir` as
    oracle_<family>.safetensors / .json. `extra(family, rows)`: the JSON's extra fields.
    Returns family -> {"path", "metrics", "history"}.

    The fits write next to their shards (kept when a killed stage resumes, unlike the stage's
    out dir, which is rebuilt) and are copied to `out_dir`, so a resumed stage has every oracle."""
    import shutil

    from pipeline.parallel import Task
    kept = Path(ctx.shard_root) / name / "oracles"
    tasks = [Task(f"oracle-{fam}", {"rows": g, "family": fam, "regressor": cfg.regressor_kwargs(),
                                    "progress": ctx.progress, "desc": f"{desc} {fam}",
                                    "out_dir": str(kept), "extra": extra(fam, g)},
                  cost=float(len(g)))
             for fam, g in dataset.groupby("family", sort=True)]
    fits = ctx.map_tasks(fit_family_task, tasks, fit_schemas(), name=name, write=False)["fits"].to_pylist()
    out_dir = Path(out_dir)
    for r in fits:
        for suffix in (".safetensors", ".json"):
            src = kept / f"oracle_{r['family']}{suffix}"
            if not src.is_file():
                raise FileNotFoundError(f"{name}: the fit of {r['family']} is recorded but {src} is missing; "
                                        f"delete {kept.parent} to refit")
            if src.resolve() != (out_dir / src.name).resolve():
                out_dir.mkdir(parents=True, exist_ok=True)
                shutil.copy2(src, out_dir / src.name)
    return {r["family"]: {"path": str(out_dir / f"oracle_{r['family']}.safetensors"),
                          "metrics": json.loads(r["metrics"]), "history": json.loads(r["history"])}
            for r in fits}


def plot_learning_curve(history: dict, family: str):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 3.5))
    ax.semilogy(history["train_loss"], label="train")
    ax.semilogy(history["validation_loss"], label="validation (held-out terrains)")
    ax.axvline(history["best_epoch"], color="k", ls=":", lw=1, label=f"best epoch {history['best_epoch']}")
    ax.set_xlabel("epoch")
    ax.set_ylabel("MSE (standardised targets)")
    ax.set_title(f"oracle, {family} terrains")
    ax.legend(fontsize=8)
    return fig


def rmse_markdown(per_family: dict[str, dict]) -> str:
    """Per-output validation RMSE table (physical units), families as columns."""
    fams = sorted(per_family)
    units = {d["name"]: d["unit"] for d in features.LAYOUT["outputs"]}
    lines = ["| output | unit | " + " | ".join(f"{f} RMSE | {f} target std" for f in fams) + " |",
             "|---|---|" + "---|---|" * len(fams)]
    for nm in features.OUTPUT_NAMES:
        cells = []
        for f in fams:
            m = per_family[f]
            cells += [f"{m['validation_rmse'][nm]:.4g}", f"{m['validation_target_std'][nm]:.4g}"]
        lines.append(f"| {nm} | {units[nm]} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def dumps(obj) -> str:
    return json.dumps(obj, indent=2, sort_keys=True)
