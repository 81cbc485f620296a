"""Benchmark of the gait searches: the local search (pipeline.gait.local_search) against
the exhaustive enumeration, on random tasks, in one run (ratios measured side by side).

2-D half-cheetah (J1 flat, J2 flat, J2 20 deg): per task the local search (parametric NLP, one
process) and the enumeration of the pruned patterns as `gait-search` runs it (per-pattern NLPs,
one process, second pass on the 4 cheapest); same best gait class = the tie-broken answers'
classes are equal; cost ratio local / enumeration.
3-D ANYmal (J3 flat): the 4-phase enumeration (6396 pattern classes) is out of reach here; the
local search's 4-phase answer is compared with the enumeration of the thesis's 7 gaits (21
patterns), and, as an enumeration reference the machine affords, local vs full enumeration in
the 3-phase space (408 classes, both through the parametric NLP).
Optionally one Bonmin (B-BB) restart per case as a cross-check.

The 4-phase 3-D reference, task by task (32-53 min of enumeration per task on one core, measured):
`python -m benchmarks.gait_search --tasks-3d 10 --jobs 2 [--out artifacts/bench/gait_search_3d_enum.json]`
writes the JSON after every task and checkpoints every 100-class chunk (`<out stem>.parts/`);
rerun, it resumes after the tasks and chunks already there.
"""
from __future__ import annotations

import time

import numpy as np

from pipeline.gait.local_search import PatternScorer, feasible_by_rule, local_search
from pipeline.gait.patterns import candidate_patterns, gait_name, pattern_key
from pipeline.gait.search import (GaitSearchConfig, exhaustive_search, gait_model,
                                  gait_search_task, tie_broken, verify_result)

CASES_2D = {"J1_flat": ("J1", 0.0), "J2_flat": ("J2", 0.0), "J2_20deg": ("J2", 20.0)}
# thesis ranges: half-cheetah v 0.1-2.3 m/s, T 0.4-1.6 s (Fig. 40-43)
RANGE_2D = ((0.1, 2.3), (0.4, 1.6))
RANGE_3D = ((0.2, 0.8), (0.6, 0.9))
# the 2-D local search's screening settings (measured): one descent from the cheapest
# seed, no random restart, screening solves capped at 60 IPOPT iterations (converged screening
# solves took 22-60), a neighbour whose warm start fails retried from a random guess, then
# the 2 cheapest classes polished from 2 fresh guesses (cap 400)
FAST_2D = {"local_max_iter": 60, "local_restarts": 0, "local_beam": 1, "local_polish_top": 2,
           "local_retry_random": True}
PRESETS = {"fast": FAST_2D, "default": {}}
# 3-D candidates scored against the stored enumeration answers (run_3d_presets): "reference" is
# the settings the enumeration reference ran with (two descents + one random restart, cap 150)
PRESETS_3D = {"reference": {}, "one-descent": {"local_beam": 1, "local_restarts": 0},
              "two-descents": {"local_beam": 2, "local_restarts": 0}, "fast": FAST_2D}


def _answer(results, model, tol):
    best = tie_broken(results, model, tol)
    if best is None:
        return None, None, float("inf")
    return best, pattern_key(best.gait_pattern, model.n_legs == 4), float(best.cost)


def enumerate_parametric(model, objective, v, T, slope, cfg, seed, n_phases=None):
    """Every pruned pattern class through the parametric NLP (PatternScorer), random guesses."""
    sc = PatternScorer(model, objective, v, T, slope, cfg, seed)
    pats = candidate_patterns(model.n_legs, n_phases or cfg.n_phases, v, T, 0.0,
                              mirror=model.n_legs == 4)
    t0 = time.perf_counter()
    for P in pats:
        sc.score(P)
    return sc, time.perf_counter() - t0


def run_2d(case, n_tasks, seed, log=print, n_bonmin=0, local_overrides=None):
    objective, slope_deg = CASES_2D[case]
    slope = np.deg2rad(slope_deg)
    model = gait_model("half_cheetah")
    lcfg = GaitSearchConfig(method="local", **(local_overrides or {}))
    xcfg = GaitSearchConfig(method="exhaustive", exhaustive_refine_top=4, exhaustive_refine_inits=2)
    rng = np.random.default_rng(seed)
    rows = []
    for t in range(n_tasks):
        v, T = float(rng.uniform(*RANGE_2D[0])), float(rng.uniform(*RANGE_2D[1]))
        out = local_search(model, objective, v, T, slope, lcfg, seed=seed * 1000 + t)
        lb, lk, lc = _answer(out["scorer"].verified(), model, lcfg.tie_tolerance)
        res, xw = exhaustive_search("half_cheetah", objective, v, T, slope, xcfg, seed=seed * 1000 + t)
        ver = [r for _, r in res if r.success and verify_result(r, model, objective, v, T, slope, xcfg)["ok"]]
        xb, xk, xc = _answer(ver, model, xcfg.tie_tolerance)
        row = dict(v=v, T=T, local_time_s=out["wall_time"], local_evals=out["stats"]["n_evals"],
                   local_gait=lk, local_cost=lc, exhaustive_time_s=xw, exhaustive_evals=len(res),
                   exhaustive_gait=xk, exhaustive_cost=xc,
                   local_gait_name=gait_name(lb.gait_pattern) if lb else None,
                   exhaustive_gait_name=gait_name(xb.gait_pattern) if xb else None,
                   same_gait=bool(lk is not None and lk == xk),
                   cost_ratio=lc / xc if np.isfinite(xc) and np.isfinite(lc) else None,
                   stats=out["stats"])
        if t < n_bonmin:
            task = dict(task_id=f"b{t}", model="half_cheetah", v=v, T=T, slope_deg=slope_deg,
                        objective=objective, search=dict(n_restarts=1, time_limit=300))
            o = gait_search_task(task, np.random.SeedSequence(seed + t))
            s = o["solutions"][0]
            row.update(bonmin_time_s=o["restarts"][0]["wall_time"], bonmin_gait=s["gait_key"],
                       bonmin_cost=s["cost"], bonmin_found=bool(s["found"]))
        rows.append(row)
        log(f"[2-D {case}] v {v:.2f} T {T:.2f}: local {row['local_time_s']:.1f} s "
            f"({row['local_evals']} NLPs) {row['local_gait_name']} {lc:.6g} | enumeration "
            f"{xw:.1f} s ({len(res)}) {row['exhaustive_gait_name']} {xc:.6g} same {row['same_gait']}")
    return rows


def run_3d(n_tasks, seed, log=print, n_tasks_3phase=0):
    from pipeline.gait.patterns import ANYMAL_GAITS, to_four_phases
    model = gait_model("anymal")
    lcfg = GaitSearchConfig(method="local")
    rng = np.random.default_rng(seed)
    rows = []
    for t in range(n_tasks):
        v, T = float(rng.uniform(*RANGE_3D[0])), float(rng.uniform(*RANGE_3D[1]))
        out = local_search(model, "J3", v, T, 0.0, lcfg, seed=seed * 1000 + t)
        lb, lk, lc = _answer(out["scorer"].verified(), model, lcfg.tie_tolerance)
        # the thesis's 7 gaits' 21 four-phase patterns, same parametric NLP and guesses
        sc7 = PatternScorer(model, "J3", v, T, 0.0, lcfg, seed * 1000 + t)
        t0 = time.perf_counter()
        for P in [G for g in ANYMAL_GAITS.values() for G in to_four_phases(g)]:
            if feasible_by_rule(P, v, T):
                sc7.score(P)
        w7 = time.perf_counter() - t0
        b7, k7, c7 = _answer(sc7.verified(), model, lcfg.tie_tolerance)
        row = dict(v=v, T=T, n_phases=4, local_time_s=out["wall_time"],
                   local_evals=out["stats"]["n_evals"], local_gait=lk, local_cost=lc,
                   local_gait_name=gait_name(lb.gait_pattern, "anymal") if lb else None,
                   thesis7_time_s=w7, thesis7_gait=k7, thesis7_cost=c7,
                   local_vs_thesis7_cost=lc / c7 if np.isfinite(c7) else None,
                   stats=out["stats"])
        rows.append(row)
        log(f"[3-D J3 4 phases] v {v:.2f} T {T:.2f}: local {row['local_time_s']:.0f} s "
            f"({row['local_evals']} NLPs) {row['local_gait_name']} {lc:.6g} | thesis-7 "
            f"enumeration {w7:.0f} s {k7} {c7:.6g}")
    rows3 = []
    cfg3 = GaitSearchConfig(method="local", n_phases=3)
    for t in range(n_tasks_3phase):
        v, T = float(rng.uniform(*RANGE_3D[0])), float(rng.uniform(*RANGE_3D[1]))
        out = local_search(model, "J3", v, T, 0.0, cfg3, seed=seed * 1000 + 500 + t)
        lb, lk, lc = _answer(out["scorer"].verified(), model, cfg3.tie_tolerance)
        sc, w = enumerate_parametric(model, "J3", v, T, 0.0, cfg3, seed * 1000 + 500 + t)
        xb, xk, xc = _answer(sc.verified(), model, cfg3.tie_tolerance)
        row = dict(v=v, T=T, n_phases=3, local_time_s=out["wall_time"],
                   local_evals=out["stats"]["n_evals"], local_gait=lk, local_cost=lc,
                   exhaustive_time_s=w, exhaustive_evals=sc.n_evals, exhaustive_gait=xk,
                   exhaustive_cost=xc, same_gait=bool(lk is not None and lk == xk),
                   cost_ratio=lc / xc if np.isfinite(xc) else None, stats=out["stats"])
        rows3.append(row)
        log(f"[3-D J3 3 phases] v {v:.2f} T {T:.2f}: local {out['wall_time']:.0f} s "
            f"({row['local_evals']} NLPs) {lk} {lc:.6g} | enumeration {w:.0f} s ({sc.n_evals}) "
            f"{xk} {xc:.6g} same {row['same_gait']}")
    return rows, rows3


def summarise(rows) -> dict:
    if not rows:
        return {}
    out = {"n_tasks": len(rows),
           "local_time_median_s": float(np.median([r["local_time_s"] for r in rows])),
           "local_time_max_s": float(np.max([r["local_time_s"] for r in rows])),
           "local_evals_median": float(np.median([r["local_evals"] for r in rows]))}
    if "exhaustive_time_s" in rows[0]:
        out.update(
            exhaustive_time_median_s=float(np.median([r["exhaustive_time_s"] for r in rows])),
            exhaustive_evals_median=float(np.median([r["exhaustive_evals"] for r in rows])),
            speedup_median=float(np.median([r["exhaustive_time_s"] / r["local_time_s"] for r in rows])))
    if "same_gait" in rows[0]:
        out.update(
            same_gait=int(sum(r["same_gait"] for r in rows)),
            cost_ratio_max=float(np.nanmax([r["cost_ratio"] or np.nan for r in rows])),
            within_1pct=int(sum((r["cost_ratio"] or np.inf) <= 1.01 for r in rows)),
            local_at_most_5s=int(sum(r["local_time_s"] <= 5.0 for r in rows)),
            local_not_worse=int(sum((r["cost_ratio"] or np.inf) <= 1 + 1e-6 for r in rows)))
    if "thesis7_cost" in rows[0]:
        out.update(local_at_most_600s=int(sum(r["local_time_s"] <= 600 for r in rows)),
                   local_not_worse_than_thesis7=int(sum((r["local_vs_thesis7_cost"] or np.inf) <= 1 + 1e-6
                                                        for r in rows)))
    return out


def search_benchmark(n_2d: int, n_3d: int, n_3d_3phase: int, seed: int = 0, cases=None,
                     n_bonmin: int = 0, log=print, preset_2d: str = "fast") -> dict:
    import os
    t0 = time.perf_counter()
    res = {"2d": {}, "settings": {
        "local": "seeds: thesis gaits (one expansion each + tiling), steepest descent from the "
                 "local_beam best over flip/shift/swap moves, local_restarts random restarts; "
                 "parametric NLP; neighbours warm-started from the incumbent",
        "local_2d_preset": preset_2d, "local_2d_overrides": PRESETS[preset_2d],
        "load_average_start": list(os.getloadavg()),
        "exhaustive_2d": "pruned patterns, per-pattern NLPs, max_iter 400, 4 cheapest re-solved "
                         "from 2 more guesses (as the demo gait-search)",
        "ranges_2d": RANGE_2D, "ranges_3d": RANGE_3D, "processes": 1}}
    rows_all = []
    for case in (cases or list(CASES_2D)):
        rows = run_2d(case, n_2d, seed + len(res["2d"]), log, n_bonmin, PRESETS[preset_2d])
        res["2d"][case] = {"rows": rows, "summary": summarise(rows)}
        rows_all += rows
    res["2d_pooled"] = summarise(rows_all)
    if n_3d or n_3d_3phase:
        r4, r3 = run_3d(n_3d, seed + 10, log, n_3d_3phase)
        res["3d_4phase"] = {"rows": r4, "summary": summarise(r4)}
        res["3d_3phase"] = {"rows": r3, "summary": summarise(r3)}
    res["wall_time_s"] = time.perf_counter() - t0
    res["settings"]["load_average_end"] = list(os.getloadavg())
    return res


def _local_fields(model_name: str, objective: str, v: float, T: float, cfg, seed: int) -> dict:
    """The local search's answer for one task as bench-row fields (JSON-able)."""
    model = gait_model(model_name)
    out = local_search(model, objective, v, T, 0.0, cfg, seed=seed)
    lb, lk, lc = _answer(out["scorer"].verified(), model, cfg.tie_tolerance)
    return dict(local_time_s=out["wall_time"], local_evals=out["stats"]["n_evals"], local_gait=lk,
                local_cost=lc, local_gait_name=gait_name(lb.gait_pattern, model_name) if lb else None,
                stats=out["stats"])


def run_3d_enumeration(n_tasks: int, seed: int, out: str, log=print, n_jobs: int = 1,
                       chunk_size: int = 100) -> dict:
    """3-D ANYmal J3 flat, 4 phases: per random task (v, T uniform in RANGE_3D) the local search
    (gait-search's default local settings) and the enumeration of every pruned 4-phase pattern
    class through the same parametric NLP (enumeration.enumerate_checkpointed: `n_jobs`
    processes, chunks checkpointed in `<out stem>.parts/`); a row is written after every task
    and a rerun resumes after the tasks and chunks already there."""
    import json
    from pathlib import Path

    from benchmarks.common import write_bench
    from pipeline.gait.enumeration import enumerate_checkpointed

    path = Path(out)
    parts = path.parent / f"{path.stem}.parts"
    rows = []
    if path.exists():
        rows = json.loads(path.read_text())["results"]["rows"]
    model = gait_model("anymal")
    cfg = GaitSearchConfig(method="local")
    rng = np.random.default_rng(seed)
    tasks = [(float(rng.uniform(*RANGE_3D[0])), float(rng.uniform(*RANGE_3D[1]))) for _ in range(n_tasks)]
    done = {r["task"] for r in rows}
    for t, (v, T) in enumerate(tasks):
        if t in done:
            continue
        task_seed = seed * 1000 + t
        pats = candidate_patterns(model.n_legs, cfg.n_phases, v, T, 0.0, mirror=True)
        log(f"[3-D J3 4 phases, task {t}] v {v:.3f} T {T:.3f}: local search and {len(pats)} classes ...")
        t0 = time.perf_counter()
        sc, info = enumerate_checkpointed(
            model, "J3", v, T, 0.0, cfg, task_seed, pats, parts / f"task{t}.json", chunk_size=chunk_size,
            n_jobs=n_jobs, log=log, extra={"local": (_local_fields, ("anymal", "J3", v, T, cfg, task_seed))})
        loc = info["extra"]["local"]
        # one random guess per class is not a reference in 3-D (measured, task 0 of seed 0: the
        # enumeration's walk-4 solve missed its 209.01 optimum, which 6/6 other guesses reach):
        # the 8 cheapest classes re-solved from 3 more guesses each (polish)
        t1 = time.perf_counter()
        improved = sc.polish(top=8, n_inits=3, max_iter=400)
        w_polish = time.perf_counter() - t1
        xb, xk, xc = _answer(sc.verified(), model, cfg.tie_tolerance)
        lk, lc = loc["local_gait"], loc["local_cost"]
        row = dict(task=t, v=v, T=T, n_phases=4, **loc,
                   exhaustive_time_s=info["solve_time_s"] + w_polish,  # one core's solve time
                   exhaustive_wall_s=time.perf_counter() - t0, processes=n_jobs,
                   exhaustive_chunks_resumed=info["chunks_resumed"],
                   exhaustive_evals=sc.n_evals, exhaustive_gait=xk,
                   exhaustive_polish_time_s=w_polish, exhaustive_polish_improved=improved,
                   reach_rows=model.leg_reach is not None,  # the hip-centred reach (ours) in the NLP
                   exhaustive_cost=xc, exhaustive_gait_name=gait_name(xb.gait_pattern, "anymal") if xb else None,
                   same_gait=bool(lk is not None and lk == xk),
                   cost_ratio=lc / xc if np.isfinite(xc) else None)
        rows = sorted(rows + [row], key=lambda r: r["task"])
        log(f"  local {loc['local_time_s']:.0f} s {lk} {lc:.6g}; enumeration {info['solve_time_s']:.0f} s of "
            f"solves ({sc.n_evals} classes) {xk} {xc:.6g}: same {row['same_gait']}")
        write_bench(path.stem, {"rows": rows, "summary": summarise(rows), "seed": seed,
                                "n_tasks_planned": n_tasks, "range_3d": RANGE_3D}, root=path.parent)
    return {"rows": rows, "summary": summarise(rows)}


def _preset_row(row: dict, name: str, overrides: dict, seed: int) -> dict:
    cfg = GaitSearchConfig(method="local", **overrides)
    loc = _local_fields("anymal", "J3", row["v"], row["T"], cfg, seed * 1000 + row["task"])
    xc = row["exhaustive_cost"]
    return dict(task=row["task"], v=row["v"], T=row["T"], preset=name, **loc,
                exhaustive_gait=row["exhaustive_gait"], exhaustive_cost=xc,
                exhaustive_gait_name=row["exhaustive_gait_name"],
                same_gait=bool(loc["local_gait"] is not None and loc["local_gait"] == row["exhaustive_gait"]),
                cost_ratio=loc["local_cost"] / xc if np.isfinite(xc) else None)


def run_3d_presets(reference: str, presets: list, out: str, n_jobs: int = 1, seed: int = 0) -> dict:
    """The local search with other settings (PRESETS_3D) on the finished tasks of the 3-D
    enumeration reference (run_3d_enumeration's JSON), scored against its answers: a candidate
    for the thesis-scale 3-D map must find the enumeration's gait as the reference settings do."""
    import json
    from pathlib import Path

    from joblib import Parallel, delayed

    from benchmarks.common import write_bench

    unknown = [p for p in presets if p not in PRESETS_3D]
    if unknown:
        raise ValueError(f"--presets-3d: unknown {unknown}; allowed: {sorted(PRESETS_3D)}")
    ref = json.loads(Path(reference).read_text())["results"]["rows"]
    if not ref:
        raise ValueError(f"{reference}: no finished task to compare with")
    jobs = [(r, p) for p in presets for r in ref]
    rows = Parallel(n_jobs=n_jobs)(delayed(_preset_row)(r, p, PRESETS_3D[p], seed) for r, p in jobs)
    summary = {p: summarise([r for r in rows if r["preset"] == p]) for p in presets}
    path = Path(out)
    write_bench(path.stem, {"reference": str(reference), "presets": {p: PRESETS_3D[p] for p in presets},
                            "rows": rows, "summary": summary}, root=path.parent)
    return summary


def main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(description="3-D 4-phase gait search vs enumeration, resumable")
    ap.add_argument("--tasks-3d", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="artifacts/bench/gait_search_3d_enum.json")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes for the enumeration's chunks")
    ap.add_argument("--chunk-size", type=int, default=100, help="pattern classes per checkpointed chunk")
    ap.add_argument("--presets-3d", default="",
                    help=f"comma-separated local-search presets ({', '.join(PRESETS_3D)}) scored on the "
                         "finished tasks of --out instead of running the enumeration")
    ap.add_argument("--presets-out", default="artifacts/bench/gait_search_3d_presets.json")
    a = ap.parse_args(argv)
    if a.presets_3d:
        summary = run_3d_presets(a.out, [p for p in a.presets_3d.split(",") if p], a.presets_out,
                                 n_jobs=a.jobs, seed=a.seed)
        print(summary)
        return 0
    res = run_3d_enumeration(a.tasks_3d, a.seed, a.out, n_jobs=a.jobs, chunk_size=a.chunk_size)
    print(res["summary"])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
