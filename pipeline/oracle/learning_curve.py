"""The oracle's learning curve: LG-RHP success on fixed held-out terrains against the number of
ground-truth train terrains the oracle was fitted on (ours; the thesis reports one data size).

Per family, the train terrains of the dataset are split once (seeded) into a fixed RMSE hold-out
(`rmse_holdout_fraction` of them, never fitted on) and a pool; the oracle of size n is fitted on
the first n terrains of a seeded permutation of the pool, so the subsets are nested and a larger n
only adds data. Every fitted oracle is scored on the same hold-out rows (per-output RMSE in
physical units) and drives LG-RHP (thesis eq. 25-26) on the same test terrains. The perfect-oracle
ceiling (`expert`: a ground-truth solve from LG-RHP's own state, pipeline.rhp.perfect_oracle) is
the line any oracle is bounded by.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from pipeline.checks import ConfigError, check_range, check_unique
from pipeline.oracle import features
from pipeline.rhp.rescue import RESOLVES
from pipeline.terrain import FAMILIES

THESIS_TERRAINS = {"moderate": 3852, "large": 6245}  # thesis ch. 7: the train terrains of its datasets


@dataclass
class LearningCurveConfig:
    """Config section `learning_curve`."""

    # per family, nested subsets; -1: every train terrain left after the RMSE hold-out
    train_terrains: list[int] = field(default_factory=lambda: [6, 12, 24])
    families: list[str] = field(default_factory=lambda: ["moderate", "large"])
    rmse_holdout_fraction: float = 0.2  # of each family's train terrains, never fitted on
    subset_seed: int = 0
    max_test_terrains_per_family: int = -1
    ceiling: bool = True  # the expert (perfect-oracle) line on the same test terrains
    expert_prediction_steps: int = 3
    expert_rescue: list[str] = field(default_factory=lambda: ["cold", "perturbed", "iterations_x3",
                                                              "more_prediction"])

    def __post_init__(self):
        if not self.train_terrains:
            raise ConfigError("learning_curve.train_terrains: give at least one terrain count, e.g. [40, 100, 200]")
        for i, n in enumerate(self.train_terrains):
            if n != -1:
                check_range(f"learning_curve.train_terrains[{i}] (or -1: all)", n, lo=2)
        check_unique("learning_curve.train_terrains", self.train_terrains)
        if not self.families:
            raise ConfigError(f"learning_curve.families: give at least one of {list(FAMILIES)}")
        for f in self.families:
            check_range("learning_curve.families", f, choices=FAMILIES)
        check_unique("learning_curve.families", self.families)
        check_range("learning_curve.rmse_holdout_fraction", self.rmse_holdout_fraction, lo=0.05, hi=0.5)
        check_range("learning_curve.subset_seed", self.subset_seed, lo=0)
        v = self.max_test_terrains_per_family
        if v == 0 or v < -1:
            raise ConfigError(f"learning_curve.max_test_terrains_per_family: got {v}; allowed: a positive "
                              "count or -1 (all)")
        check_range("learning_curve.expert_prediction_steps", self.expert_prediction_steps, lo=1, hi=5)
        for kind in self.expert_rescue:
            check_range("learning_curve.expert_rescue", kind, choices=RESOLVES)
        check_unique("learning_curve.expert_rescue", self.expert_rescue)


def nested_subsets(terrain_ids, sizes, holdout_fraction: float, seed: int, family: str) -> tuple[list, dict]:
    """(hold-out ids, {label: the first n ids of the pool's permutation}) for one family, label
    "n<n>" or "all" for n = -1 (the whole pool). Raises ConfigError naming
    `learning_curve.train_terrains` when a size exceeds the pool."""
    ids = np.array(sorted(set(str(t) for t in terrain_ids)))
    rng = np.random.default_rng([seed, FAMILIES.index(family)])
    perm = ids[rng.permutation(len(ids))]
    n_hold = max(1, int(round(holdout_fraction * len(ids))))
    hold, pool = perm[:n_hold].tolist(), perm[n_hold:].tolist()
    too_big = [n for n in sizes if n > len(pool)]
    if too_big:
        raise ConfigError(f"learning_curve.train_terrains: {too_big} exceed the {len(pool)} {family} train terrains "
                          f"left after the RMSE hold-out of {n_hold} (of {len(ids)} in the dataset); allowed: "
                          f"2..{len(pool)} or -1 (all)")
    return hold, {size_label(n): pool[:len(pool) if n == -1 else int(n)] for n in sizes}


def size_label(n: int) -> str:
    """The name of a curve point in task ids, folders and variants: n<n>, or all for -1."""
    return "all" if int(n) == -1 else f"n{int(n)}"


def holdout_rmse(network, rows: pd.DataFrame) -> dict[str, float]:
    """Per-output RMSE (physical units) of `network` on dataset rows."""
    from pipeline.oracle.dataset import design_matrices
    X, Y = design_matrices(rows)
    err = network.predict(X) - Y
    return {nm: float(r) for nm, r in zip(features.OUTPUT_NAMES, np.sqrt(np.mean(err ** 2, axis=0)))}


def extrapolate(points: pd.DataFrame, at: float, cap: float | None) -> float | None:
    """Success (%) at `at` terrains from a least-squares line in log10(terrains) through the
    measured points (>= 3 sizes), clipped to [0, cap or 100]. None with fewer points. A trend,
    not a measurement: the report labels it so."""
    p = points.dropna(subset=["success"])
    if p.train_terrains.nunique() < 3:
        return None
    b, a = np.polyfit(np.log10(p.train_terrains.astype(float)), p.success.astype(float), 1)
    hi = 100.0 if cap is None or np.isnan(cap) else float(cap)
    return float(np.clip(a + b * np.log10(at), 0.0, hi))


def plot(curve: pd.DataFrame, ceiling: pd.DataFrame):
    """Success against train terrains per family (log x), the ceiling as a dashed line; the
    hold-out RMSE of the terminal CoM position beside it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fams = sorted(curve.family.unique())
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for i, fam in enumerate(fams):
        c = curve[curve.family == fam].sort_values("train_terrains")
        col = f"C{i}"
        axes[0].plot(c.train_terrains, c.success, "o-", color=col, label=f"{fam}: trained oracle")
        ce = ceiling[ceiling.family == fam] if len(ceiling) else ceiling
        if len(ce):
            axes[0].axhline(float(ce.success.iloc[0]), color=col, ls="--", lw=1,
                            label=f"{fam}: perfect oracle (expert)")
        rm = c[[f"rmse_{n}" for n in features.OUTPUT_NAMES if n.startswith("terminal_com_")
                 and "vel" not in n]].pow(2).sum(axis=1).pow(0.5)
        axes[1].plot(c.train_terrains, 100 * rm, "o-", color=col, label=fam)
    sizes = sorted(int(n) for n in curve.train_terrains.unique())
    for ax in axes:
        ax.set_xscale("log")
        ax.minorticks_off()
        ax.set_xticks(sizes, [str(n) for n in sizes])
        ax.set_xlabel("ground-truth train terrains per family")
    axes[0].set_ylabel("LG-RHP episodic success, test terrains (%)")
    axes[0].set_ylim(-3, 103)
    axes[0].set_title("LG-RHP success vs oracle data")
    axes[0].legend(fontsize=7)
    axes[1].set_ylabel("terminal CoM position RMSE, hold-out (cm)")
    axes[1].set_title("oracle error vs data")
    axes[1].legend(fontsize=7)
    fig.tight_layout()
    return fig


def to_markdown(curve: pd.DataFrame, ceiling: pd.DataFrame, predicted: dict) -> str:
    """Report: one table per family (terrains, rows, success, cycle success, time, RMSE)."""
    out = ["# Oracle learning curve", "",
           "LG-RHP (thesis eq. 25-26) with an oracle fitted on the first n ground-truth train terrains "
           "(nested subsets), scored on the same held-out test terrains (large: over the slope window, "
           "thesis ch. 7.4; moderate: whole episodes). Times over all cycles. RMSE on a fixed hold-out of "
           "train terrains that no subset contains, physical units (m, m/s, s).", ""]
    shown = [n for n in features.OUTPUT_NAMES
             if n.startswith(("terminal_com_", "switching_time_")) and "vel" not in n]
    for fam in sorted(curve.family.unique()):
        c = curve[curve.family == fam].sort_values("train_terrains")
        out += [f"## {fam}", "",
                "| train terrains | rows | test episodes scored | success % | cycle success % | median / p90 s | "
                + " | ".join(f"RMSE {n}" for n in shown) + " |",
                "|---|---|---|---|---|---|" + "---|" * len(shown)]
        for r in c.itertuples():
            out.append(f"| {r.train_terrains} | {r.rows} | {r.episodes} | {r.success:.1f} | {r.cycle_success:.1f} | "
                       f"{r.solve_time_median:.3f} / {r.solve_time_p90:.3f} | "
                       + " | ".join(f"{getattr(r, 'rmse_' + n):.4f}" for n in shown) + " |")
        ce = ceiling[ceiling.family == fam] if len(ceiling) else ceiling
        if len(ce):
            r = ce.iloc[0]
            out.append(f"| perfect oracle (expert; its times include its PS3 solve) | - | {r.episodes} | {r.success:.1f} | {r.cycle_success:.1f} | "
                       f"{r.solve_time_median:.3f} / {r.solve_time_p90:.3f} | " + " | ".join("-" for _ in shown) + " |")
        p = predicted.get(fam)
        out += ["", f"Log-linear trend through the measured sizes, at the thesis's {THESIS_TERRAINS[fam]} {fam} terrains "
                    + ("(capped at the ceiling): " if len(ce) else "(no ceiling in this run: capped at 100 %): ")
                    + ("-" if p is None else f"{p:.0f} %") + " (an extrapolation, "
                    "not a measurement).", ""]
    return "\n".join(out) + "\n"
