"""Held-out evaluation through the PUBLISHED planner (stage `evaluate`).

Gait half (thesis Tables 7 / 8): every held-out gait task (gait-tasks split `test`) with a
verified gait-search answer is solved by `Planner.select_gait` with each warm start (k-NN
primal-dual, the region mean of ch. 9.4.3, none = random initial guess), beside the search's own
time (exhaustive enumeration or Bonmin, the MINLP reference).
RHP half (thesis Tables 2, 4, 5): the held-out terrains through `Planner.rhp` per variant
(baseline 1 prediction step, mf2, mf3 in mode "baseline"; LG and LG-fallback when the release has
an oracle, otherwise reported as not available).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from pipeline.checks import ConfigError, check_range, check_unique

WARM_STARTS = ("knn", "mean", "none")
THESIS_TABLE7 = {"MINLP": "93.66 +- 53.7 s, 30/30", "TO (gait pattern only)": "3.05 +- 3.26 s, 25/30, 13/30 consistent",
                 "TO (gait pattern & warm-start)": "0.115 +- 0.02 s, 30/30, 30/30 consistent"}
THESIS_TABLE8 = {"MINLP": "5+ hours, 10/10", "TO (gait pattern only)": "19.136 +- 10.23 s, 7/10, 5/10 consistent",
                 "TO (gait pattern & warm-start)": "0.3159 +- 0.05 s, 10/10, 10/10 consistent"}
RHP_VARIANTS = {  # name -> (planner mode, method, prediction steps)
    "baseline-ps1": ("baseline", "baseline", 1), "mf2-ps1": ("baseline", "mf2", 1),
    "mf3-ps1": ("baseline", "mf3", 1), "lg": ("lg", "baseline", 0), "lg-fallback": ("lg-fallback", "baseline", 0)}


@dataclass
class EvaluateConfig:
    """Config section `evaluate`."""

    gait_warm_starts: list = field(default_factory=lambda: ["knn", "mean", "none"])
    gait_split: str = "test"
    cost_rtol: float = 0.01  # consistent: the reference's gait class and cost within 1 %
    rhp_variants: list = field(default_factory=lambda: list(RHP_VARIANTS))
    terrain_split: str = "test"
    max_terrains_per_family: int = 2
    max_cycles: int = 10

    def __post_init__(self):
        if not self.gait_warm_starts:
            raise ConfigError(f"evaluate.gait_warm_starts: empty; give some of {list(WARM_STARTS)}")
        check_unique("evaluate.gait_warm_starts", self.gait_warm_starts)
        for w in self.gait_warm_starts:
            check_range("evaluate.gait_warm_starts", w, choices=WARM_STARTS)
        for v in self.rhp_variants:
            check_range("evaluate.rhp_variants", v, choices=tuple(RHP_VARIANTS))
        check_range("evaluate.gait_split", self.gait_split, choices=("train", "test", "all"))
        check_range("evaluate.terrain_split", self.terrain_split, choices=("train", "test", "all"))
        check_range("evaluate.cost_rtol", self.cost_rtol, lo=0.0, hi=1.0)  # a relative tolerance: at most 100 %
        check_range("evaluate.max_cycles", self.max_cycles, lo=1)
        if self.max_terrains_per_family == 0 or self.max_terrains_per_family < -1:
            raise ConfigError(f"evaluate.max_terrains_per_family: got {self.max_terrains_per_family}; "
                              "allowed: a positive count or -1 (all)")


def evaluate_gaits(planner, tasks, best, cfg: EvaluateConfig) -> list[dict]:
    from pipeline.planner import PlannerInputError

    rows = []
    ref = best.set_index("task_id")
    sel = tasks if cfg.gait_split == "all" else tasks[tasks["split"] == cfg.gait_split]
    for t in sel.to_dict("records"):
        if t["task_id"] not in ref.index or not bool(ref.loc[t["task_id"], "found"]):
            continue
        r = ref.loc[t["task_id"]]
        base = {"task_id": t["task_id"], "model": t["model"], "objective": t["objective"],
                "slope_deg": float(t["slope_deg"]), "v": float(t["v"]), "T": float(t["T"]),
                "reference_gait": r["gait_key"], "reference_cost": float(r["cost"]),
                "reference_time_s": float(r["wall_time_total"]), "reference_method": str(r["method"])}
        for ws in cfg.gait_warm_starts:
            row = dict(base, warm_start=ws)
            try:
                g = planner.select_gait(t["model"], t["objective"], float(t["slope_deg"]), float(t["v"]),
                                        float(t["T"]), warm_start=ws)
            except PlannerInputError as e:  # e.g. a held-out task outside the map's training range
                row.update(refused=str(e), success=False, consistent=False)
                rows.append(row)
                continue
            within = bool(g.success and g.cost <= r["cost"] * (1 + cfg.cost_rtol) + 1e-9)
            row.update(refused="", predicted_gait=g.gait_key, predicted_prob=float(g.probabilities[g.gait_key]),
                       gait_correct=g.gait_key == r["gait_key"], success=bool(g.success), cost=float(g.cost),
                       solve_time_s=g.solve_time, select_time_s=g.select_time, iterations=g.iterations,
                       consistent=bool(within and g.gait_key == r["gait_key"]), cost_within=within)
            rows.append(row)
    return rows


def heldout_terrains(terrains, cfg: EvaluateConfig) -> list:
    """The terrains of `terrain_split`, at most `max_terrains_per_family` per family, in order."""
    out, per_fam = [], {}
    for t in terrains:
        if cfg.terrain_split != "all" and t.split != cfg.terrain_split:
            continue
        per_fam[t.family] = per_fam.get(t.family, 0) + 1
        if cfg.max_terrains_per_family == -1 or per_fam[t.family] <= cfg.max_terrains_per_family:
            out.append(t)
    return out


def evaluate_rhp(planner, terrains, cfg: EvaluateConfig) -> list[dict]:
    """Every variant on each of the given terrains (see heldout_terrains)."""
    rows = []
    for t in terrains:
        for name in cfg.rhp_variants:
            mode, method, ps = RHP_VARIANTS[name]
            row = {"variant": name, "terrain_id": t.terrain_id, "family": t.family}
            if mode != "baseline" and planner.oracle is None:
                rows.append(dict(row, available=False, success=False, cycles_run=0, cycles_succeeded=0,
                                 fallback_cycles=0, median_solve_time_s=math.nan,
                                 note="release has no oracle (stage augment not published)"))
                continue
            cyc = list(planner.plan_episode(t, cfg.max_cycles, mode=mode, method=method, prediction_steps=ps))
            ok = [c.success for c in cyc]
            n_planned = min(cfg.max_cycles, t.n_steps - (ps if mode == "baseline" else 3))
            rows.append(dict(row, available=True, success=bool(cyc and all(ok) and len(cyc) == n_planned),
                             cycles_run=len(cyc), cycles_succeeded=int(sum(ok)),
                             fallback_cycles=int(sum(c.fallback_used for c in cyc)),
                             median_solve_time_s=float(np.median([c.solve_time for c in cyc])) if cyc else math.nan,
                             note=""))
    return rows


def _json_value(o):
    return o.item() if hasattr(o, "item") else str(o)


def evaluate_task(params: dict, seed=None) -> dict[str, list[dict]]:
    """Stage worker: the gait half (part 'gait') or one held-out terrain's RHP variants (part
    'rhp') through the release loaded in this process; rows as JSON (heterogeneous columns)."""
    import json

    from pipeline.planner import Planner
    planner = Planner.load(params["release"])
    cfg = EvaluateConfig(**params["cfg"])
    if params["part"] == "gait":
        rows = evaluate_gaits(planner, params["tasks"], params["best"], cfg)
    else:
        rows = evaluate_rhp(planner, [params["terrain"]], cfg)
    return {"rows": [{"part": params["part"], "row": json.dumps(r, default=_json_value)} for r in rows]}


def _stat(v):
    v = np.asarray([x for x in v if x is not None and np.isfinite(x)], float)
    return (float(np.mean(v)), float(np.std(v)), float(np.median(v))) if v.size else (math.nan,) * 3


def gait_summary(rows: list[dict]) -> dict:
    out = {}
    groups = sorted({(r["model"], r["objective"], r["slope_deg"]) for r in rows})
    for key in groups + [("all",)]:
        rs = [r for r in rows if key == ("all",) or (r["model"], r["objective"], r["slope_deg"]) == key]
        name = "all" if key == ("all",) else f"{key[0]}_{key[1]}_{key[2]:g}deg"
        tasks = {r["task_id"]: r for r in rs}
        s = {"n_tasks": len(tasks), "reference": dict(zip(("mean_s", "std_s", "median_s"),
                                                            _stat([r["reference_time_s"] for r in tasks.values()])))}
        for ws in sorted({r["warm_start"] for r in rs}):
            w = [r for r in rs if r["warm_start"] == ws]
            m, sd, med = _stat([r.get("solve_time_s") for r in w])
            s[ws] = {"n": len(w), "converged": int(sum(r["success"] for r in w)),
                     "consistent": int(sum(r["consistent"] for r in w)),
                     "refused": int(sum(bool(r.get("refused")) for r in w)),
                     "gait_correct": int(sum(bool(r.get("gait_correct")) for r in w)),
                     "mean_s": m, "std_s": sd, "median_s": med,
                     "median_iterations": _stat([r.get("iterations") for r in w])[2]}
        out[name] = s
    return out


def rhp_summary(rows: list[dict]) -> dict:
    out = {}
    for name in dict.fromkeys(r["variant"] for r in rows):
        rs = [r for r in rows if r["variant"] == name]
        av = [r for r in rs if r["available"]]
        out[name] = {"available": bool(av), "episodes": len(av), "success": int(sum(r["success"] for r in av)),
                     "cycles_run": int(sum(r["cycles_run"] for r in av)),
                     "cycles_succeeded": int(sum(r["cycles_succeeded"] for r in av)),
                     "fallback_cycles": int(sum(r["fallback_cycles"] for r in av)),
                     "median_solve_time_s": _stat([r["median_solve_time_s"] for r in av])[2],
                     "note": rs[0]["note"] if not av else ""}
    return out


def report_markdown(release_name, gsum: dict, rsum: dict) -> str:
    L = [f"# Evaluation of release `{release_name}` (through the published planner)", "",
         "## Gait selection (thesis Tables 7 / 8)", "",
         "Held-out gait tasks; reference = the gait-search answer (its wall time is the MINLP row). "
         "Consistent = verified, the reference's gait class, cost within 1 %. Times: mean +- std (median).",
         "", "The published map and its k-NN warm starts are fit on the `train` tasks only (stage "
         "`gait-map`), so these `test` tasks are unseen by the release; the map's own held-out scores "
         "(accuracy, calibration, confusion) are `heldout_metrics.gait_maps` of the release manifest.", ""]
    labels = {"knn": "TO, gait map + k-NN primal-dual warm start (ours)",
              "mean": "TO, gait map + region-mean warm start (thesis)", "none": "TO, gait map only (random init)"}
    for name, s in gsum.items():
        L += [f"### {name} ({s['n_tasks']} tasks)", "", "| method | time [s] | converged | consistent | refused |",
              "|---|---|---|---|---|",
              f"| MINLP reference (gait-search) | {s['reference']['mean_s']:.3f} +- {s['reference']['std_s']:.3f} "
              f"({s['reference']['median_s']:.3f}) | - | - | - |"]
        for ws in ("none", "mean", "knn"):
            if ws in s:
                w = s[ws]
                L.append(f"| {labels[ws]} | {w['mean_s']:.4f} +- {w['std_s']:.4f} ({w['median_s']:.4f}) | "
                         f"{w['converged']}/{w['n']} | {w['consistent']}/{w['n']} | {w['refused']} |")
        L.append("")
    L += ["Thesis Table 7 (2-D, 30 tasks): " + "; ".join(f"{k}: {v}" for k, v in THESIS_TABLE7.items()) + ".",
          "", "Thesis Table 8 (3-D, 10 tasks): " + "; ".join(f"{k}: {v}" for k, v in THESIS_TABLE8.items()) + ".",
          "", "## RHP on held-out terrains (thesis Tables 2, 4, 5)", "",
          "| variant | episodes succeeded | cycles succeeded / run | fallback cycles | median solve [s] | note |",
          "|---|---|---|---|---|---|"]
    for name, s in rsum.items():
        if not s["available"]:
            L.append(f"| {name} | - | - | - | - | {s['note']} |")
        else:
            L.append(f"| {name} | {s['success']}/{s['episodes']} | {s['cycles_succeeded']}/{s['cycles_run']} | "
                     f"{s['fallback_cycles']} | {s['median_solve_time_s']:.3f} | |")
    L.append("")
    return "\n".join(L)


def plot_gait_times(rows, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    ref = {r["task_id"]: r["reference_time_s"] for r in rows}
    data = [list(ref.values())] + [[r["solve_time_s"] for r in rows if r["warm_start"] == ws and r.get("solve_time_s")]
                                   for ws in ("none", "mean", "knn")]
    ax.boxplot([d if d else [np.nan] for d in data])
    ax.set_xticks([1, 2, 3, 4], ["search", "no warm start", "region mean", "k-NN"])
    ax.set_yscale("log")
    ax.set_ylabel("time [s]")
    ax.set_title("gait selection on held-out tasks (published planner)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
