"""Oracle dataset: one row per verified successful RHP cycle (thesis ch. 6.2.2, D_0 and D_i*).

Columns of `dataset_from_cycles` (and of the `oracle-dataset` stage's dataset.parquet):
    terrain_id, family, split, method, prediction_steps, cycle, swing_side    ids of the source cycle
    origin         "ground_truth" (D_0) or "augment-<k>" (the recovery points of iteration k)
    inputs         list<float64>[85]  features.INPUT_NAMES, stance-foot contact frame W_Sigma
    outputs        list<float64>[14]  features.OUTPUT_NAMES, same frame (alpha on the landing
                                      patch, switching times in s)
Two fixed-size list columns rather than 99 scalar ones: `np.stack(df.inputs)` is the design
matrix, and the names, units and frame travel in `feature_layout.json` (features.LAYOUT).

Only cycles with `success` (solver converged) AND `verified` (the independent check passed) enter;
every other cycle is rejected and counted, never silently kept.

Outliers (thesis ch. 7; docs/thesis-reference.md): a row is dropped if the CoM velocity or angular momentum
of its initial state x_0 (inputs) OR of its target x* (outputs), both in W_Sigma, exceeds
|v_x|, |v_y| > 0.5 m/s, |v_z| > 0.225 m/s, |L_x|, |L_y| > 0.75, |L_z| > 0.35 kg m^2/s.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from pipeline.checks import ConfigError, check_range
from pipeline.oracle import features

ID_COLUMNS = ("terrain_id", "family", "split", "method", "prediction_steps", "cycle", "swing_side")
ORIGIN_RE = re.compile(r"^(ground_truth|augment-\d+)$")


@dataclass
class OutlierLimits:
    """|component| limits in W_Sigma (docs/thesis-reference.md); a row beyond any of them is dropped."""

    vx: float = 0.5
    vy: float = 0.5
    vz: float = 0.225
    Lx: float = 0.75
    Ly: float = 0.75
    Lz: float = 0.35

    def __post_init__(self):
        # physical ranges: the formulation bounds |c_dot| by 1.5 m/s and |L| by 5 kg m^2/s
        for k in ("vx", "vy", "vz"):
            check_range(f"oracle_dataset.outlier_limits.{k}", getattr(self, k), lo=0.0, hi=5.0)
        for k in ("Lx", "Ly", "Lz"):
            check_range(f"oracle_dataset.outlier_limits.{k}", getattr(self, k), lo=0.0, hi=50.0)

    def as_array(self) -> np.ndarray:
        """Limits on (v_x, v_y, v_z, L_x, L_y, L_z), i.e. x[3:9]."""
        return np.array([self.vx, self.vy, self.vz, self.Lx, self.Ly, self.Lz])


@dataclass
class OracleDatasetConfig:
    """Config section `oracle_dataset`."""

    drop_outliers: bool = True
    outlier_limits: OutlierLimits = field(default_factory=OutlierLimits)

    def __post_init__(self):
        if isinstance(self.outlier_limits, dict):
            self.outlier_limits = OutlierLimits(**self.outlier_limits)


def _check_origin(origin: str) -> None:
    if not isinstance(origin, str) or not ORIGIN_RE.match(origin):
        raise ConfigError(f"origin: got {origin!r}; allowed: 'ground_truth' or 'augment-<k>' (k an integer)")


def dataset_from_cycles(cycles_df: pd.DataFrame, origin: str) -> pd.DataFrame:
    """Dataset rows (see module docstring) from cycles.parquet rows; only verified successful cycles.

    The returned frame's `attrs["rejected_unverified"]` counts the rows left out because they did not
    both converge and pass verification."""
    _check_origin(origin)
    missing = [c for c in ("x_init", "swing_side", "swing_foot", "stance_foot", "stance_patch_vertices",
                           "left_patch_vertices", "right_patch_vertices", "preview_patch_vertices",
                           "footstep", "phase_durations", "x_terminal", "success", "verified")
               if c not in cycles_df.columns]
    if missing:
        raise ValueError(f"dataset_from_cycles: cycles table lacks columns {missing}")
    ok = cycles_df["success"].astype(bool).to_numpy() & cycles_df["verified"].astype(bool).to_numpy()
    good = cycles_df[ok]
    X, Y = [], []
    for row in good.to_dict("records"):
        X.append(features.inputs_from_cycle(row))
        Y.append(features.targets_from_cycle(row))
    out = pd.DataFrame({c: good[c].to_numpy() if c in good.columns else np.full(len(good), None)
                        for c in ID_COLUMNS})
    out.insert(len(ID_COLUMNS), "origin", origin)
    out["inputs"] = [x.tolist() for x in X]
    out["outputs"] = [y.tolist() for y in Y]
    out = out.reset_index(drop=True)
    out.attrs["rejected_unverified"] = int((~ok).sum())
    return out


def outlier_mask(df: pd.DataFrame, limits: OutlierLimits | None = None) -> np.ndarray:
    """True for rows whose x_0 or x* (W_Sigma) has a velocity / angular momentum beyond `limits`."""
    lim = (limits or OutlierLimits()).as_array()
    if len(df) == 0:
        return np.zeros(0, dtype=bool)
    X, Y = design_matrices(df)
    x0 = X[:, features.IN_X0][:, 3:9]
    xT = Y[:, features.OUT_X][:, 3:9]
    return np.any(np.abs(x0) > lim, axis=1) | np.any(np.abs(xT) > lim, axis=1)


def drop_outliers(df: pd.DataFrame, limits: OutlierLimits | None = None) -> tuple[pd.DataFrame, int]:
    """(rows within the limits, number dropped)."""
    m = outlier_mask(df, limits)
    return df[~m].reset_index(drop=True), int(m.sum())


def design_matrices(df: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """(X (n, 85), Y (n, 14)) float64 from the list columns."""
    if len(df) == 0:
        return np.zeros((0, features.N_INPUTS)), np.zeros((0, features.N_OUTPUTS))
    return (np.stack([np.asarray(v, float) for v in df["inputs"]]),
            np.stack([np.asarray(v, float) for v in df["outputs"]]))
