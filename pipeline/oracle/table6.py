"""Thesis Table 6 (LG-RHP success per augmentation iteration) as markdown and a figure: on the
training terrains, as `augment` scores its iterations and the thesis reports them, and (ours) on
the held-out test terrains, as `lg-rollouts` measures them with every iteration's oracle
(`lg_rollouts.every_iteration`). Large slopes are scored over their window (ch. 7.4,
pipeline.rhp.report.scored_episodes)."""
from __future__ import annotations

import numpy as np
import pandas as pd

from pipeline.rhp.report import scored_episodes

# thesis Table 6 (targeted augmentation, training terrains), % per iteration 1..5
THESIS_TABLE6 = {"moderate": [67.2, 76.2, 80.3, 81.8, 82.1], "large": [71.5, 75.3, 79.5, 80.4, 81.0]}


def table6_markdown(table: pd.DataFrame, families, best) -> str:
    """augment's Table 6: one row per iteration of its `iterations` table; `best`: family ->
    (score, iteration) of the published oracle."""
    out = ["# Incremental training of the oracle (thesis Table 6)", "",
           "LG-RHP episodic success on the training terrains with the oracle of each iteration "
           f"(strategy {table.strategy.iloc[0]}); thesis numbers in brackets (3852 moderate / 6245 large "
           "training terrains; ours: the counts in the columns). Large slopes are scored over their "
           "window (ch. 7.4: the episodes that reached it; whole-episode success in parentheses), "
           "and each family's published oracle is its best iteration on this score.", "",
           "| iteration | " + " | ".join(f"{f} success [thesis] | {f} episodes" for f in families)
           + " | dataset rows | points added | recoveries (rejoined) | recovery cycles (median) |",
           "|---|" + "---|---|" * len(families) + "---|---|---|---|"]
    for r in table.to_dict("records"):
        cells = []
        for f in families:
            th = THESIS_TABLE6.get(f, [])
            t = f" [{th[r['iteration'] - 1]:.1f}%]" if r["iteration"] <= len(th) else ""
            whole = r.get(f"whole_episode_success_{f}")
            extra = f" ({100 * whole:.1f}% whole)" if f == "large" and whole is not None else ""
            cells.append(f"{100 * r[f'success_{f}']:.1f}%{t}{extra} | {r[f'episodes_{f}']}")
        out.append(f"| {r['iteration']} | " + " | ".join(cells)
                   + f" | {r['dataset_rows']} | {r['points_added']} | {r['recoveries']} ({r['recoveries_rejoined']}) | "
                   f"{r['recovery_cycles_median']:.1f} |")
    out += ["", "Published oracle (final/): " + ", ".join(f"{f}: iteration {it}" for f, (_, it) in sorted(best.items()))]
    return "\n".join(out) + "\n"


def heldout_by_iteration(episodes: pd.DataFrame) -> pd.DataFrame:
    """LG episodes on the test terrains with an `iteration` column -> one row per (family,
    iteration): success as the thesis scores it (large: over the window), the episodes scored,
    those that failed before a large window, and whole-episode success."""
    rows = []
    for (fam, it), g in episodes.groupby(["family", "iteration"], sort=True):
        e, n_approach = scored_episodes(g, fam)
        rows.append({"family": fam, "iteration": int(it), "success": float(e.success.mean()) if len(e) else float("nan"),
                     "episodes": int(len(e)), "succeeded": int(e.success.sum()), "approach_failed": int(n_approach),
                     "whole_episode_success": float(g.success.mean())})
    return pd.DataFrame(rows, columns=["family", "iteration", "success", "episodes", "succeeded", "approach_failed",
                                       "whole_episode_success"])


def heldout_markdown(heldout: pd.DataFrame, train: pd.DataFrame, final: dict) -> str:
    """Table 6 on the held-out test terrains (ours) with augment's train column beside it;
    `final`: family -> the iteration augment published."""
    fams = sorted(heldout.family.unique())
    out = ["# Incremental training on held-out terrains (ours, beside thesis Table 6)", "",
           "LG-RHP (`lg`) with the oracle of each augmentation iteration on the test terrains, which "
           "no iteration trained on or was chosen on; the train column is augment's Table 6. Large "
           "slopes over their window: succeeded / episodes that reached it.", "",
           "| iteration | " + " | ".join(f"{f} test | {f} train" for f in fams) + " |",
           "|---|" + "---|---|" * len(fams)]
    for it in sorted(heldout.iteration.unique()):
        cells = []
        for f in fams:
            h = heldout[(heldout.family == f) & (heldout.iteration == it)]
            test = "-" if h.empty else f"{100 * h.success.iloc[0]:.1f}% ({h.succeeded.iloc[0]}/{h.episodes.iloc[0]})"
            if final.get(f) == it:
                test += " (published)"
            tr = train[train.iteration == it]
            trs = "-" if tr.empty else f"{100 * tr[f'success_{f}'].iloc[0]:.1f}%"
            cells.append(f"{test} | {trs}")
        out.append(f"| {it} | " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"


def plot_success_per_iteration(table: pd.DataFrame, families, heldout: pd.DataFrame | None = None):
    """Success per iteration: augment's train terrains (solid), the thesis (dashed) and, when
    given, the held-out test terrains (dotted)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 3.5), layout="constrained")
    for k, f in enumerate(families):
        color, name = f"C{k}", "large windows" if f == "large" else f"{f} episodes"  # large: over its window (ch. 7.4)
        ax.plot(table.iteration, 100 * table[f"success_{f}"], "o-", color=color, label=f"{name}, train (ours)")
        if heldout is not None and (heldout.family == f).any():
            h = heldout[heldout.family == f].sort_values("iteration")
            ax.plot(h.iteration, 100 * h.success, "s:", color=color, label=f"{name}, test (ours)")
        th = THESIS_TABLE6.get(f)
        if th:
            ax.plot(np.arange(1, len(th) + 1), th, "x--", color=color, alpha=0.5, label=f"{name}, train (thesis)")
    from matplotlib.ticker import MaxNLocator
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("augmentation iteration")
    ax.set_ylabel("LG-RHP success [%]")
    ax.set_ylim(0, 100)
    ax.legend(fontsize=7)
    return fig
