"""RHP evaluation tables (thesis Tables 2/5 and 3) and figures (CoM path, solve time vs budget).

Definitions (thesis ch. 7.3): an episode succeeds offline if every cycle converged and passed
verification; online if, in addition, every cycle solved within its time budget (the duration of
the motion being executed, i.e. the previous cycle's execution horizon). The first cycle has no
budget (nothing is being executed yet) and is left out of the online counts.

Large slopes (ch. 7.4): "each episode starts from the cycle when the large slope is captured
inside the lookahead horizon and ends at the cycle when the robot gets off the large slope". So
for the `large` family the episode is its window (episodes.window_start .. window_end): episodic
rates count the episodes that reached the window, cycle-wise rates the window's cycles only;
episodes that failed in the approach (before the window) are counted apart.
"""
from __future__ import annotations

import re

import numpy as np
import pandas as pd

from pipeline.rhp.budget import OUT_OF_TIME
from pipeline.rhp.guided import GUIDED_METHODS as GUIDED

KEYS = ["family", "method", "prediction_steps", "evaluated_on"]
BUDGET_FACTORS = (1.0, 0.25, 0.1)  # online under budget f x the previous execution duration


def with_evaluated_on(df: pd.DataFrame) -> pd.DataFrame:
    """`evaluated_on`: the terrain split for the learned methods (train terrains as the thesis
    reports, held-out test terrains), "all" for the methods that learn nothing."""
    return df.assign(evaluated_on=np.where(df.method.isin(GUIDED), df.split, "all"))


def scored_episodes(ep: pd.DataFrame, family: str) -> tuple[pd.DataFrame, int]:
    """The episodes of one family as the thesis scores them (module docstring): for `large`, the
    episodes that reached their window with success = window success; also the number that
    failed in the approach. Other families: unchanged, 0."""
    if family != "large":
        return ep, 0
    reached = ep.window_reached.fillna(False).astype(bool)
    ep = ep[reached]
    return (ep.assign(success=ep.window_success.astype(bool), online_success=ep.window_online_success.astype(bool)),
            int((~reached).sum()))


def _pct(x) -> float:
    return float(100.0 * np.mean(x)) if len(x) else float("nan")


# Thesis Tables 2 (moderate) and 5 (large), in %: (episodic offline, episodic online, cycle-wise
# offline, cycle-wise online) per (family, method, prediction steps). None: not reported.
THESIS = {
    ("moderate", "baseline", 1): (100.0, 0.0, 100.0, 51.31),
    ("moderate", "mf1", 1): (0.0, None, None, None), ("moderate", "mf1", 2): (0.0, None, None, None),
    ("moderate", "mf1", 3): (0.0, None, None, None),
    ("moderate", "mf2", 1): (72.50, 0.0, 98.83, 69.22), ("moderate", "mf2", 2): (76.32, 0.0, 99.05, 44.88),
    ("moderate", "mf2", 3): (97.37, 0.0, 99.91, 5.66),
    ("moderate", "mf3", 1): (79.49, 0.0, 99.16, 75.11), ("moderate", "mf3", 2): (83.78, 0.0, 99.38, 67.08),
    ("moderate", "mf3", 3): (97.5, 0.0, 99.91, 49.78),
    ("moderate", "lg", 0): (75.68, 67.57, 99.05, 98.63),
    ("large", "baseline", 1): (78.47, 0.25, 94.37, 22.93), ("large", "baseline", 2): (100.0, 0.0, 100.0, 7.99),
    ("large", "mf1", 1): (0.0, None, None, None), ("large", "mf1", 2): (0.0, None, None, None),
    ("large", "mf1", 3): (0.0, None, None, None),
    ("large", "mf2", 1): (40.13, 2.36, 83.0, 43.63), ("large", "mf2", 2): (52.66, 0.27, 89.90, 26.58),
    ("large", "mf2", 3): (53.38, 0.0, 91.81, 8.00),
    ("large", "mf3", 1): (36.51, 4.89, 81.98, 52.50), ("large", "mf3", 2): (57.27, 0.77, 90.92, 37.54),
    ("large", "mf3", 3): (58.19, 0.0, 92.64, 20.65),
    ("large", "lg", 0): (79.9, 76.1, 95.99, 95.0),
}


def success_table(episodes: pd.DataFrame, cycles: pd.DataFrame) -> pd.DataFrame:
    """Thesis Table 2 (moderate) / Table 5 (large): episodic and cycle-wise rates in %, with the
    thesis's numbers beside. Large slopes are scored over their window (module docstring)."""
    rows = []
    episodes, cycles = with_evaluated_on(episodes), with_evaluated_on(cycles)
    for key, ep in episodes.groupby(KEYS, sort=True):
        cy = cycles.merge(ep[["terrain_id", "method", "prediction_steps"]], on=["terrain_id", "method", "prediction_steps"])
        windowed = key[0] == "large"
        ep, n_approach_failed = scored_episodes(ep, key[0])  # thesis ch. 7.4: large = its window
        if windowed:
            cy = cy[cy.in_window.fillna(False).astype(bool)]
        timed = cy[cy.online.notna()]
        online = timed.online.astype(bool)
        th = THESIS.get(tuple(key[:3]), (None,) * 4)
        tighter = {f"cy_online_f{int(100 * f):03d}": _pct(timed.success & (timed.solve_time < f * timed.time_budget))
                   for f in BUDGET_FACTORS}
        rows.append({
            **dict(zip(KEYS, key)),
            "scope": "large-slope window (ch. 7.4)" if windowed else "whole episode",
            "episodes": len(ep),
            "failed_before_window": n_approach_failed,
            "ep_success_offline": _pct(ep.success),
            "ep_success_online": _pct(ep.online_success),
            "ep_time_out": _pct(ep.success & ~ep.online_success),
            "ep_fail_to_converge": _pct(~ep.success),
            "cycles": len(cy),
            "cy_success_offline": _pct(cy.success),
            "cy_success_online": _pct(timed.success & online),
            "cy_time_out": _pct(timed.success & ~online),
            "cy_fail_to_converge": _pct(~cy.success),
            "cy_solver_ok_but_unverified": int((cy.solver_success & ~cy.verified).sum()),
            **tighter,
            "thesis_ep_success_offline": th[0], "thesis_ep_success_online": th[1],
            "thesis_cy_success_offline": th[2], "thesis_cy_success_online": th[3],
        })
    return pd.DataFrame(rows)


LARGE_SLOPE_HEADING = "## Large slopes by orientation"
TILT_BANDS = (17.0, 19.0, 21.0, 23.0, 26.0)  # deg, the large family's 17-26 deg in 4 bands


def run_label(episodes: pd.DataFrame) -> pd.Series:
    """One label per rollout run: the stage's `variant` where it has one (learning curve, diagnosis),
    else method and prediction steps; the split beside it."""
    base = (episodes.variant.astype(str) if "variant" in episodes
            else episodes.method.astype(str) + " PS" + episodes.prediction_steps.astype(str))
    return base + " (" + episodes.split.astype(str) + ")"


def _natural(label: str) -> list:
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", label)]


def large_slope_table(episodes: pd.DataFrame, slopes: pd.DataFrame) -> pd.DataFrame:
    """Large-slope windows (ch. 7.4 scoring) per run, by the large patch's orientation and tilt band:
    `slopes` from pipeline.terrain.slope.large_slopes. Rows: orientation x band with the friction
    impulse bound's range (large_dv_min); one `k/n` column per run (episodes that reached the
    window, the windows crossed)."""
    ep = episodes[episodes.family == "large"]
    if not len(ep):
        return pd.DataFrame()
    ep = ep.merge(slopes, on="terrain_id", how="left").assign(run=lambda d: run_label(d))
    ep["band"] = pd.cut(ep.large_tilt_deg, TILT_BANDS, include_lowest=True).astype(str)
    runs = sorted(ep.run.unique(), key=_natural)  # n30 before n120

    def row(orient, band, g):
        out = {"orientation": orient, "tilt_deg": band, "dv_min": f"{g.large_dv_min.min():.2f}-{g.large_dv_min.max():.2f}"}
        for r in runs:
            scored, _ = scored_episodes(g[g.run == r], "large")
            out[r] = f"{int(scored.success.sum())}/{len(scored)}" if len(scored) else "-"
        return out

    rows = [row(o, b, g) for (o, b), g in ep.groupby(["large_orientation", "band"], sort=True)]
    rows += [row(o, "all", g) for o, g in ep.groupby("large_orientation", sort=True)]
    return pd.DataFrame(rows)


def large_slope_markdown(tab: pd.DataFrame, mu: float, single_support_s: float) -> str:
    if not len(tab):
        return ""
    cols = list(tab.columns)
    out = [LARGE_SLOPE_HEADING, "",
           f"Windows crossed / reached, by which way the large patch slopes (pipeline.terrain.slope) and its "
           f"tilt. dv_min: the least CoM velocity change towards the downhill side that eq. 18 "
           f"(mu {mu:g}) demands over a single support of {single_support_s:g} s on the patch "
           f"(g T tan(theta - atan mu), m/s). lateral-outward asks it against the sway of walking.", "",
           "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    out += ["| " + " | ".join(str(v) for v in r) + " |" for r in tab.itertuples(index=False)]
    return "\n".join(out) + "\n"


def large_slope_section(episodes: pd.DataFrame, patches: pd.DataFrame, formulation: dict) -> str:
    """The 'Large slopes by orientation' section for these episodes ('' without large ones);
    `formulation`: the rollouts' formulation config (mu, single_support, steep_single_support: the
    shortest single support on a patch steeper than atan(mu) when set, the only ones dv_min > 0)."""
    from pipeline.terrain.slope import large_slopes

    if not (episodes.family == "large").any():
        return ""
    steep = formulation.get("steep_single_support")
    mu = float(formulation["mu"])
    t_ss = float(steep) if steep is not None else float(list(formulation["single_support"])[0])
    return large_slope_markdown(large_slope_table(episodes, large_slopes(patches, mu, t_ss)), mu, t_ss)


def timing_table(cycles: pd.DataFrame) -> pd.DataFrame:
    """Thesis Table 3: mean +- std solve time and time budget of the converged, budgeted cycles;
    `all_*`: the median and p90 over every budgeted cycle, failed ones included."""
    rows = []
    for key, cy in with_evaluated_on(cycles).groupby(KEYS, sort=True):
        budgeted = cy[cy.time_budget.notna()]
        ok = budgeted[budgeted.success]
        rows.append({**dict(zip(KEYS, key)), "cycles": len(ok),
                     "solve_time_mean": ok.solve_time.mean(), "solve_time_std": ok.solve_time.std(ddof=0),
                     "solve_time_median": ok.solve_time.median(),
                     "all_cycles": len(budgeted), "all_solve_time_median": budgeted.solve_time.median(),
                     "all_solve_time_p90": budgeted.solve_time.quantile(0.9),
                     "time_budget_mean": ok.time_budget.mean(), "time_budget_std": ok.time_budget.std(ddof=0)})
    return pd.DataFrame(rows)


# how a cycle's solve started (rollout cycles: `cycle`, `warm_start`, `retried_cold`)
START_KINDS = ("cold, cycle 0", "warm, cycle 1", "warm, cycle >= 2", "warm, retried cold", "cold, later cycle")


def start_kind(cycles: pd.DataFrame) -> pd.Series:
    """Each cycle's start (START_KINDS). With rhp.warm_start_source "same_side" (the default),
    cycle 1 starts from cycle 0's solve shifted by one step (no solve with its swing foot exists
    yet) and later cycles from the solve two cycles back; a failed warm solve re-solved cold counts
    both solves' iterations."""
    warm = cycles.warm_start.fillna(False).astype(bool)
    retried = cycles.retried_cold.fillna(False).astype(bool)
    kind = np.where(retried, START_KINDS[3],
                    np.where(~warm, np.where(cycles.cycle == 0, START_KINDS[0], START_KINDS[4]),
                             np.where(cycles.cycle == 1, START_KINDS[1], START_KINDS[2])))
    return pd.Series(kind, index=cycles.index)


def iterations_table(cycles: pd.DataFrame) -> pd.DataFrame:
    """Where the solver's iterations go: per family, method and prediction steps, every cycle
    (failed ones and large-slope cycles outside the window included) by how its solve started:
    cycles, success, IPOPT iterations median / p90 and the cycle's solve time median."""
    cy = cycles.assign(start=start_kind(cycles))
    rows = []
    for (fam, method, ps), g in cy.groupby(["family", "method", "prediction_steps"], sort=True):
        for kind in START_KINDS:
            k = g[g.start == kind]
            if not len(k):
                continue
            rows.append({"family": fam, "method": method, "prediction_steps": ps, "start": kind, "cycles": len(k),
                         "success": _pct(k.success), "iterations_median": k.iterations.median(),
                         "iterations_p90": k.iterations.quantile(0.9), "solve_time_median": k.solve_time.median()})
    return pd.DataFrame(rows)


def lg_timing_table(cycles: pd.DataFrame) -> pd.DataFrame:
    """Thesis Table 4: LG-RHP computation time vs time budget. The thesis's columns are over the
    cycles that converged online; `all_*` are over every cycle the planner ran (failed and late
    ones included), the time a user of the planner sees."""
    cy = with_evaluated_on(cycles)
    cy = cy[cy.method.isin(GUIDED)]
    rows = []
    for key, every in cy.groupby(["family", "method", "evaluated_on"], sort=True):
        g = every[every.online.fillna(False).astype(bool)]
        rows.append({**dict(zip(["family", "method", "evaluated_on"], key)), "cycles": len(g),
                     "solve_time_mean": g.solve_time.mean(), "solve_time_std": g.solve_time.std(ddof=0),
                     "solve_time_median": g.solve_time.median(), "solve_time_p90": g.solve_time.quantile(0.9),
                     "all_cycles": len(every), "all_solve_time_median": every.solve_time.median(),
                     "all_solve_time_p90": every.solve_time.quantile(0.9),
                     "oracle_time_median": every.oracle_time.median(),
                     "time_budget_mean": g.time_budget.mean(), "time_budget_std": g.time_budget.std(ddof=0),
                     "budget_used_mean": (g.solve_time / g.time_budget).mean()})
    return pd.DataFrame(rows)


def fallback_table(cycles: pd.DataFrame) -> pd.DataFrame:
    """lg-fallback (ours): per family and split, the cycles the LG solve planned, those each link
    of the fallback chain rescued, those nothing planned, and the online rate at budgets f = 1 and
    0.25 (a cycle is online if the whole chain it ran fit in f x its budget)."""
    cy = cycles[cycles.method == "lg-fallback"]
    if "fallback_link" not in cy:
        cy = cy.assign(fallback_link=np.where(cy.fallback_used, "baseline-1", ""))
    rows = []
    for (fam, split), g in cy.groupby(["family", "split"], sort=True):
        timed = g[g.time_budget.notna()]
        link = g.fallback_link.fillna("")
        row = {"family": fam, "split": split, "cycles": len(g), "lg": int((g.success & (link == "")).sum())}
        for name in ("lg-wide", "baseline-1", "baseline-2"):
            row[name] = int((g.success & (link == name)).sum())
        row["failed"] = int((~g.success).sum())
        # rhp.fallback_budget (ours): failed cycles whose last solve had no time left or was cut by it
        row["out_of_budget"] = int((~g.success & g.status.isin(OUT_OF_TIME)).sum())
        for f in (1.0, 0.25):
            row[f"online_f{int(100 * f):03d}"] = _pct(timed.success & (timed.solve_time < f * timed.time_budget))
        rows.append(row)
    return pd.DataFrame(rows)


THESIS_TABLE4 = {"moderate": (0.37, 0.19, 1.97, 0.23), "large": (0.36, 0.23, 2.01, 0.48)}


def to_markdown(success: pd.DataFrame, timing: pd.DataFrame, lg_timing: pd.DataFrame | None = None,
                table6: str = "", fallback: pd.DataFrame | None = None,
                iterations: pd.DataFrame | None = None) -> str:
    def f(x):
        return "-" if pd.isna(x) else f"{x:.2f}%"

    out = ["# RHP computation performance", "",
           "Episodic and cycle-wise success (thesis Table 2: moderate slopes, Table 5: large slopes). "
           "Offline: every cycle converged and verified. Online: also solved within the time budget "
           "(the first cycle has no budget and is not counted online). Large slopes: each episode is "
           "its window, from the cycle whose horizon first holds the large slope to the cycle that "
           "takes the foot off it (thesis ch. 7.4); episodes that failed before it are counted apart. "
           "Thesis numbers in brackets. Methods mf1-L0, mf2-L, mf3-L are our extensions "
           "(not the thesis's mf1-3).", ""]
    for fam, tab in success.groupby("family", sort=True):
        out += [f"## {fam} terrains ({tab['scope'].iloc[0]})", "",
                "| method | PH steps | terrains | episodes | failed before window | ep. success offline [thesis] | "
                "ep. success online [thesis] | ep. time out | ep. fail to converge | cycles | "
                "cycle success offline [thesis] | cycle success online [thesis] | cycle time out | "
                "cycle fail to converge | cycles online, budget x0.25 | x0.1 |",
                "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in tab.itertuples():
            th = lambda v: "" if v is None or pd.isna(v) else f" [{v:.2f}%]"  # noqa: E731
            out.append(f"| {r.method} | {r.prediction_steps} | {r.evaluated_on} | {r.episodes} | {r.failed_before_window} | "
                       f"{f(r.ep_success_offline)}{th(r.thesis_ep_success_offline)} | "
                       f"{f(r.ep_success_online)}{th(r.thesis_ep_success_online)} | {f(r.ep_time_out)} | "
                       f"{f(r.ep_fail_to_converge)} | {r.cycles} | "
                       f"{f(r.cy_success_offline)}{th(r.thesis_cy_success_offline)} | "
                       f"{f(r.cy_success_online)}{th(r.thesis_cy_success_online)} | {f(r.cy_time_out)} | "
                       f"{f(r.cy_fail_to_converge)} | {f(r.cy_online_f025)} | {f(r.cy_online_f010)} |")
        out.append("")
    out += ["Tighter budgets (last two columns): a cycle is online if it solves within f x the previous "
            "execution duration (replanning 4 or 10 times per step); at f = 1 this is the thesis's online "
            "rate.", ""]
    out += ["## Computation time vs time budget (thesis Table 3)", "",
            "The thesis's columns are over the converged cycles that have a budget (every cycle but the first); "
            "'all cycles' is over every cycle with a budget, failed ones included.", "",
            "| terrain | method | PH steps | terrains | converged cycles | solve time, converged [s] | "
            "median, converged [s] | all cycles | median / p90, all cycles [s] | time budget [s] |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    for r in timing.itertuples():
        out.append(f"| {r.family} | {r.method} | {r.prediction_steps} | {r.evaluated_on} | {r.cycles} | "
                   f"{r.solve_time_mean:.3f} +/- {r.solve_time_std:.3f} | {r.solve_time_median:.3f} | "
                   f"{r.all_cycles} | {r.all_solve_time_median:.3f} / {r.all_solve_time_p90:.3f} | "
                   f"{r.time_budget_mean:.2f} +/- {r.time_budget_std:.2f} |")
    if lg_timing is not None and len(lg_timing):
        out += ["", "## LG-RHP computation time vs time budget (thesis Table 4)", "",
                "Cycle time is the wall time of the whole cycle (oracle, NLP builds, every solve and verification, "
                "the fallback chain's links). The thesis's columns are over the cycles that converged online; "
                "'all cycles' is over every cycle run, failed and late ones included.", "",
                "| terrain | method | terrains | all cycles | median / p90, all cycles [s] | cycles converged online | "
                "solve time, converged online [s] [thesis] | median / p90, converged online [s] | oracle call median [ms] | "
                "time budget [s] [thesis] | budget used |", "|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in lg_timing.itertuples():
            t = THESIS_TABLE4.get(r.family)
            ts = f" [{t[0]:.2f} +/- {t[1]:.2f}]" if t else ""
            tb = f" [{t[2]:.2f} +/- {t[3]:.2f}]" if t else ""
            out.append(f"| {r.family} | {r.method} | {r.evaluated_on} | {r.all_cycles} | {r.all_solve_time_median:.3f} / "
                       f"{r.all_solve_time_p90:.3f} | {r.cycles} | {r.solve_time_mean:.3f} +/- "
                       f"{r.solve_time_std:.3f}{ts} | {r.solve_time_median:.3f} / {r.solve_time_p90:.3f} | "
                       f"{1000 * r.oracle_time_median:.3f} | {r.time_budget_mean:.2f} +/- {r.time_budget_std:.2f}{tb} | "
                       f"{100 * r.budget_used_mean:.1f}% |")
    if fallback is not None and len(fallback):
        out += ["", "## lg-fallback's chain (ours): which link planned each cycle", "",
                "After a failed LG cycle the chain tries lg-wide (eq. 26 slack widened), baseline-1, baseline-2, "
                "each from the same start state. Online at f: the whole chain the cycle ran fit in f x its budget. "
                "Out of budget: failed cycles whose last solve was cut at, or not started for, the time left "
                "(with rhp.fallback_budget, or a solve at solver.max_wall_time).", "",
                "| terrain | split | cycles | LG | lg-wide | baseline-1 | baseline-2 | failed | out of budget | "
                "online f=1 | online f=0.25 |",
                "|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in fallback.itertuples():
            out.append(f"| {r.family} | {r.split} | {r.cycles} | {r.lg} | {getattr(r, '_5')} | {getattr(r, '_6')} | "
                       f"{getattr(r, '_7')} | {r.failed} | {r.out_of_budget} | {r.online_f100:.1f}% | {r.online_f025:.1f}% |")
    if iterations is not None and len(iterations):
        out += ["", "## Where the iterations go: IPOPT iterations per cycle by its start", "",
                "Every cycle of the rollouts (failed ones, and large-slope cycles outside the window, included). "
                "Cycle 0 starts cold. With rhp.warm_start_source same_side (the default) cycle 1 starts from "
                "cycle 0's solve shifted by one step, later cycles from the solve two cycles back (same swing "
                "foot); a warm solve that failed and was re-solved cold counts both solves.", "",
                "| terrain | method | PH steps | start | cycles | success | iterations median / p90 | "
                "solve time median [s] |", "|---|---|---|---|---|---|---|---|"]
        for r in iterations.itertuples():
            out.append(f"| {r.family} | {r.method} | {r.prediction_steps} | {r.start} | {r.cycles} | "
                       f"{r.success:.1f}% | {r.iterations_median:.0f} / {r.iterations_p90:.0f} | "
                       f"{r.solve_time_median:.3f} |")
    if table6:
        out += ["", table6.replace("# Incremental", "## Incremental")]
    return "\n".join(out) + "\n"


def plot_episode(terrain, trajectories: pd.DataFrame, cycles: pd.DataFrame, title: str = ""):
    """Top view and side view of one episode: patches, executed CoM path, planned footsteps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection

    tr = trajectories.sort_values("cycle")
    com = np.vstack([np.asarray(c).reshape(-1, 3) for c in tr.com])
    steps = np.array([np.asarray(f) for f in cycles.sort_values("cycle").footstep])
    sides = cycles.sort_values("cycle").swing_side.tolist()
    fig, (top, side) = plt.subplots(2, 1, figsize=(10, 7), layout="constrained", height_ratios=[2, 1])
    tilt = [np.rad2deg(p.tilt_angle) for p in terrain.patches]
    top.add_collection(PolyCollection([p.vertices[:, :2] for p in terrain.patches], array=np.asarray(tilt),
                                      cmap="Greys", edgecolors="k", linewidths=0.4, alpha=0.6))
    top.plot(com[:, 0], com[:, 1], "-", color="tab:green", lw=2, label="CoM (executed)")
    for s, col in (("L", "tab:blue"), ("R", "tab:red")):
        m = np.array([x == s for x in sides])
        if m.any():
            top.plot(steps[m, 0], steps[m, 1], "s", color=col, ms=7, label=f"footstep {s}")
    xmax = max(com[:, 0].max(), steps[:, 0].max() if len(steps) else 0) + 0.4
    top.set_xlim(-0.3, xmax)
    top.set_ylim(-1.0, 1.0)
    top.set_aspect("equal")
    top.set_xlabel("x [m]")
    top.set_ylabel("y [m]")
    top.legend(loc="upper right", fontsize=8)
    top.set_title(title)
    side.plot(com[:, 0], com[:, 2], "-", color="tab:green", lw=2, label="CoM height")
    if len(steps):
        side.plot(steps[:, 0], steps[:, 2], "s", color="k", ms=5, label="footstep z")
    side.set_xlim(-0.3, xmax)
    side.set_xlabel("x [m]")
    side.set_ylabel("z [m]")
    side.legend(fontsize=8)
    return fig


def plot_solve_time_vs_budget(cycles: pd.DataFrame):
    """Like thesis Fig. 24: per-cycle solve time against the time budget, one panel per variant."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = list(with_evaluated_on(cycles).groupby(KEYS, sort=True))
    n = max(len(groups), 1)
    fig, axes = plt.subplots(n, 2, figsize=(12, 2.6 * n), squeeze=False, layout="constrained",
                             width_ratios=[2, 1])
    for i, (key, cy) in enumerate(groups):
        label = f"{key[1]} PH={key[2]} ({key[0]})"
        ep_id = cy.terrain_id.iloc[0]
        one = cy[cy.terrain_id == ep_id].sort_values("cycle")
        ax = axes[i, 0]
        ax.bar(one.cycle - 0.2, one.time_budget.fillna(0), width=0.4, color="tab:orange", label="time budget")
        ax.bar(one.cycle + 0.2, one.solve_time, width=0.4,
               color=np.where(one.success, "tab:green", "tab:red"), label="solve time (red: failed)")
        ax.set_xlabel("cycle")
        ax.set_ylabel("s")
        ax.set_title(f"{label}: episode {ep_id}", fontsize=9)
        ax.legend(fontsize=7)
        ax = axes[i, 1]
        b = cy[cy.time_budget.notna()]
        ax.scatter(b.time_budget, b.solve_time, s=8, c=np.where(b.success, "tab:green", "tab:red"))
        lim = max(float(b.time_budget.max()) if len(b) else 1.0, float(b.solve_time.max()) if len(b) else 1.0) * 1.05
        ax.plot([0, lim], [0, lim], "k--", lw=1, label="online limit")
        ax.set_xlabel("time budget [s]")
        ax.set_ylabel("solve time [s]")
        ax.set_title(f"{label}: all cycles", fontsize=9)
        ax.legend(fontsize=7)
    return fig
