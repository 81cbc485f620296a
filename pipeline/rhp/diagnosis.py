"""Tables of the `rhp-diagnosis` stage: the failure anatomy (method x cause) and the
perfect-oracle ceiling of locally-guided RHP beside the trained oracle and the ground truth.

Every success rate follows pipeline.rhp.report: large slopes are scored over their window (thesis
ch. 7.4), moderate terrains over the whole episode; every time statistic is over all cycles."""
from __future__ import annotations

import numpy as np
import pandas as pd

from pipeline.rhp.report import scored_episodes


def anatomy_table(anatomy: pd.DataFrame) -> pd.DataFrame:
    """method x cause x count, per family and source, with the re-solve that rescued first."""
    if not len(anatomy):
        return pd.DataFrame(columns=["source", "family", "method", "prediction_steps", "failed_cycles", "solver",
                                     "not_found", "in_window", "rescued_by", "largest_violation"])
    rows = []
    for key, g in anatomy.groupby(["source", "family", "method", "prediction_steps"], sort=True):
        rows.append({**dict(zip(["source", "family", "method", "prediction_steps"], key)),
                     "failed_cycles": len(g), "solver": int((g.cause == "solver").sum()),
                     "not_found": int((g.cause == "not found").sum()),
                     "in_window": int(g.in_window.fillna(False).astype(bool).sum()),
                     "rescued_by": ", ".join(f"{k} {v}" for k, v in g.rescued_by[g.rescued_by != ""].value_counts().items()),
                     "largest_violation": ", ".join(f"{k} {v}" for k, v in g.largest_violation.value_counts().items())})
    return pd.DataFrame(rows)


def _times(cy: pd.DataFrame) -> tuple[float, float]:
    t = cy.solve_time.dropna()
    return (float(t.median()), float(t.quantile(0.9))) if len(t) else (np.nan, np.nan)


def episode_rates(episodes: pd.DataFrame, cycles: pd.DataFrame, group: list) -> pd.DataFrame:
    """Episodic success (large: window) and cycle time over all cycles, per `group`."""
    rows = []
    for key, ep in episodes.groupby(group, sort=True, dropna=False):
        fam = ep.family.iloc[0]
        scored, n_before = scored_episodes(ep, fam)
        cy = cycles.merge(ep[["terrain_id", "variant"]], on=["terrain_id", "variant"])
        if fam == "large":
            cy = cy[cy.in_window.fillna(False).astype(bool)]
        med, p90 = _times(cy)
        timed = cy[cy.time_budget.notna()]
        rows.append({**dict(zip(group, key if isinstance(key, tuple) else (key,))), "episodes": len(scored),
                     "failed_before_window": n_before,
                     "success": float(100 * scored.success.mean()) if len(scored) else np.nan,
                     "succeeded": int(scored.success.sum()), "cycles": len(cy),
                     "cycle_success": float(100 * cy.success.mean()) if len(cy) else np.nan,
                     "online_f1": float(100 * (timed.success & (timed.solve_time < timed.time_budget)).mean())
                     if len(timed) else np.nan,
                     "solve_time_median": med, "solve_time_p90": p90})
    return pd.DataFrame(rows)


def _f(x, fmt="{:.1f}"):
    return "-" if x is None or (isinstance(x, float) and np.isnan(x)) else fmt.format(x)


def to_markdown(anatomy_tab: pd.DataFrame, ceiling_tab: pd.DataFrame) -> str:
    out = ["# RHP diagnosis: failure anatomy and the perfect-oracle ceiling", ""]
    out += ["## Failure anatomy", "",
            "Every failed cycle, re-solved from its own start state (pipeline.rhp.rescue): cold guess, 3 "
            "perturbed cold guesses, 3x the iteration cap, one more prediction step (LG: the baseline with "
            "1). 'solver': some re-solve verified; 'not found': none did. Largest violation: the "
            "verifier's check with the largest violation / tolerance at the failed cycle's last iterate.", "",
            "| source | family | method | PH | failed cycles | in window | solver | not found | rescued first by | "
            "largest violation |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in anatomy_tab.itertuples():
        out.append(f"| {r.source} | {r.family} | {r.method} | {r.prediction_steps} | {r.failed_cycles} | "
                   f"{r.in_window} | {r.solver} | {r.not_found} | {r.rescued_by or '-'} | {r.largest_violation} |")
    if not len(anatomy_tab):
        out.append("| – | – | – | – | 0 | – | – | – | – | – |")
    out += ["", "## Perfect-oracle ceiling of LG-RHP", "",
            "LG-RHP (the same execution-horizon NLP, eq. 25-26) driven by: `replay`, the ground truth's own "
            "verified targets of the same cycle; `expert`, a ground-truth solve (baseline, 3 prediction "
            "steps, its re-solves) from the LG episode's current state; `trained`, the published oracle "
            "(lg-rollouts); `ground truth` itself. Large: success over the large-slope window (episodes "
            "that reached it); moderate: whole episodes. Times over all cycles of the scored scope.", "",
            "| family | split | driven by | eq. 26 slack | episodes | success % | cycles | cycle success % | "
            "online f=1 % | median / p90 cycle [s] |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in ceiling_tab.itertuples():
        out.append(f"| {r.family} | {r.split} | {r.driven_by} | {r.slack} | {r.episodes} | {_f(r.success)} "
                   f"({r.succeeded}) | {r.cycles} | {_f(r.cycle_success)} | {_f(r.online_f1)} | "
                   f"{_f(r.solve_time_median, '{:.3f}')} / {_f(r.solve_time_p90, '{:.3f}')} |")
    return "\n".join(out) + "\n"
