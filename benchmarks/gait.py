"""Benchmark of thesis Table 7 (2-D) and Table 8 (3-D): MINLP vs fixed-gait TO (random init) vs
fixed-gait TO (gait + mean-trajectory warm start).

Per case: a small training grid is solved for the optimal gait (2-D: exhaustive enumeration of
the pruned contact patterns with IPOPT, i.e. the MINLP's global answer by enumeration; 3-D: see
below), a gait-map classifier and per-region mean trajectories are fitted on it, then n random
tasks are solved by
  * the MINLP reference (the same search as the training grid; its time is reported),
  * Bonmin (B-BB, one restart) on the first `n_bonmin` tasks (time and agreement),
  * TO with the gait predicted by the map, random initialisation (uniform within bounds),
  * TO with the predicted gait and the region's mean trajectory as the initial guess (thesis),
  * TO with the predicted gait and the k-NN primal-dual warm start of the region
    (pipeline.gait.warmstart: the k nearest training solutions in (v, T), weighted),
  * beside the thesis: the same for the map's two most likely gaits, keeping the cheaper verified
    one (near-ties by the search's tie rule; time = both solves), and a hedged variant that
    solves the runner-up only when the map gives it >= HEDGE_PROB (at region boundaries the
    map's first choice is a coin toss; inside a region the second solve is wasted),
  * for comparison, the previous fixed-gait transcription (`nlp="full"`: every variable of the
    MINLP kept, the pattern imposed through bounds) from the same random / mean guesses.
The TO rows all solve the NLP specialised to the pattern (formulations.gait.build_gait_nlp) unless
marked "full NLP". Every TO solution must pass the numpy verifier to count as converged.
Consistency: converged and verified, the predicted gait is the reference's gait class, and the
cost is at most (1 + cost_rtol) times the reference cost (a lower cost also counts). The
reference's gait class is the task's answer as `gait-search` gives it: the cheapest verified
pattern, near-ties (within gait_search.tie_tolerance = 0.1 %) resolved to the gait with the most
contacts; rows keep the plain argmin too (minlp_argmin_gait / _cost).
3-D (ANYmal, J3, flat): the full 4-phase MINLP takes long (see report); the reference here is a
restricted enumeration over the thesis's seven discovered gaits (Fig. 47) and their rotations,
or the published `gait-search` solutions when a path is given.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from pipeline.gait.learning import GaitMapClassifier, GaitMapConfig
from pipeline.gait.patterns import ANYMAL_GAITS, canonical, gait_name, pattern_key, to_four_phases
from pipeline.gait.search import GaitSearchConfig, exhaustive_search, gait_model, gait_search_task, tie_broken
from pipeline.gait.verify import verify_result
from pipeline.gait.warmstart import (NT_FIELDS, align_to, fixed_gait_to, knn_region_data,
                                     mean_trajectories)

CASES_2D = {"J1_flat": ("J1", 0.0), "J2_flat": ("J2", 0.0), "J2_20deg": ("J2", 20.0)}





def reference_search(model_name, objective, v, T, slope_rad, cfg, seed, patterns=None):
    """The cheapest pattern whose IPOPT solution passes the numpy verifier."""
    res, wall = exhaustive_search(model_name, objective, v, T, slope_rad, cfg, seed=seed,
                                  patterns=patterns)
    model = gait_model(model_name)
    verified = [r for _, r in res if r.success and verify_result(
        r, model, objective, v, T, slope_rad, cfg)["ok"]]
    best = tie_broken(verified, model, cfg.tie_tolerance)  # as gait-search answers a task
    if best is not None:
        best.argmin_cost = min(r.cost for r in verified)
        best.argmin_gait = pattern_key(min(verified, key=lambda r: r.cost).gait_pattern,
                                       model.n_legs == 4)
    return best, wall, len(res)


def _summary(times, success, consistent, n, iterations=None, cost_consistent=None):
    t = np.asarray([x for x in times if x is not None], float)
    it = np.asarray([x for x in (iterations or []) if x is not None], float)
    return {"iterations_median": float(np.median(it)) if it.size else None,
            "cost_consistency": None if cost_consistent is None else f"{int(sum(cost_consistent))}/{n}",
            "time_mean_s": float(t.mean()) if t.size else None,
            "time_std_s": float(t.std()) if t.size else None,
            "time_median_s": float(np.median(t)) if t.size else None,
            "successful_convergence": f"{int(sum(success))}/{n}",
            "consistency": None if consistent is None else f"{int(sum(consistent))}/{n}",
            "n_success": int(sum(success)), "n": int(n),
            "n_consistent": None if consistent is None else int(sum(consistent))}


def run_case(model_name, objective, slope_deg, n_tasks, train_v, train_T, v_range, T_range,
             cfg: GaitSearchConfig, seed=0, n_bonmin=0, cost_rtol=1e-2, patterns=None, log=print,
             legacy=True):
    model = gait_model(model_name)
    slope = np.deg2rad(slope_deg)
    mirror = model.n_legs == 4
    fcfg = cfg.formulation()
    rng = np.random.default_rng(seed)
    # 1) training grid and the benchmark tasks' references (leave-one-out training data)
    def ref_of(v, T, sd):
        best, wall, n_nlp = reference_search(model_name, objective, v, T, slope, cfg, seed=sd,
                                             patterns=patterns)
        return best, wall, n_nlp

    knn_cache: dict = {}  # per region: the k-NN data of each training sample, computed once

    def region_data(samples):
        # the plain mean over the leave-one-out samples, and the k-NN data of the same samples
        # (each training solution is re-solved with its region's NLP once, then reused)
        means = mean_trajectories(samples, model, cfg.knots_per_phase)
        for key, m in means.items():
            G0 = m["gait_pattern"]
            parts = []
            for smp in samples:
                if pattern_key(smp["traj"]["gait_pattern"], mirror) != key:
                    continue
                ck = (key, tuple(G0.ravel()), smp["v"], smp["T"])
                if ck not in knn_cache:
                    al = align_to(smp["traj"], G0, cfg.knots_per_phase, smp["v"], smp["T"], slope)
                    knn_cache[ck] = None if al is None else knn_region_data(
                        [(smp, al)], G0, model, objective, fcfg)
                if knn_cache[ck] is not None:
                    parts.append(knn_cache[ck])
            if parts:
                m["X"] = np.concatenate([p["X"] for p in parts])
                m["samples"] = {f: np.concatenate([p["samples"][f] for p in parts]) for f in NT_FIELDS}
                m["lam_g"] = np.concatenate([p["lam_g"] for p in parts])
                m["lam_x"] = np.concatenate([p["lam_x"] for p in parts])
        return means

    t0 = time.perf_counter()
    train = []
    for i, v in enumerate(train_v):
        for j, T in enumerate(train_T):
            best, _, _ = ref_of(v, T, 1000 + 31 * i + j)
            if best is not None:
                train.append((v, T, best))
    train_time = time.perf_counter() - t0
    tasks = [(float(rng.uniform(*v_range)), float(rng.uniform(*T_range))) for _ in range(n_tasks)]
    refs = [ref_of(v, T, 5000 + t) for t, (v, T) in enumerate(tasks)]
    log(f"[{model_name} {objective} {slope_deg}] training grid {len(train)} tasks ({train_time:.0f} s), "
        f"gaits {sorted({pattern_key(b.gait_pattern, mirror) for _, _, b in train})}")
    rows = []
    for t, ((v, T), (ref, ref_wall, n_nlp)) in enumerate(zip(tasks, refs)):
        row = {"v": v, "T": T, "minlp_time_s": ref_wall, "minlp_success": ref is not None,
               "minlp_n_nlp": n_nlp}
        if ref is None:
            rows.append(row)
            continue
        ref_key = pattern_key(ref.gait_pattern, mirror)
        row.update(minlp_cost=ref.cost, minlp_gait=ref_key,
                   minlp_gait_name=gait_name(ref.gait_pattern, model_name),
                   minlp_argmin_gait=ref.argmin_gait, minlp_argmin_cost=ref.argmin_cost)
        # the gait map and mean trajectories without this task (leave-one-out)
        data = train + [(tasks[u][0], tasks[u][1], refs[u][0]) for u in range(n_tasks)
                        if u != t and refs[u][0] is not None]
        X = [[a, b] for a, b, _ in data]
        y = [pattern_key(r.gait_pattern, mirror) for _, _, r in data]
        clf = GaitMapClassifier(GaitMapConfig()).fit(X, y)
        means = region_data([{"traj": r.trajectory, "v": a, "T": b, "slope_rad": slope,
                              "cost": r.cost} for a, b, r in data])
        if t < n_bonmin:
            task = dict(task_id=f"b{t}", model=model_name, v=v, T=T, slope_deg=slope_deg,
                        objective=objective, search=dict(n_restarts=1, knots_per_phase=cfg.knots_per_phase,
                                                         n_phases=cfg.n_phases, time_limit=cfg.time_limit))
            out = gait_search_task(task, np.random.SeedSequence(seed + t))
            sol, rr = out["solutions"][0], out["restarts"][0]
            row.update(bonmin_time_s=rr["wall_time"], bonmin_success=bool(sol["found"]),
                       bonmin_gait=sol["gait_key"], bonmin_cost=sol["cost"],
                       bonmin_agrees=bool(sol["found"] and sol["gait_key"] == ref_key))
        pred = clf.predict([[v, T]])[0]
        row["predicted_gait"] = pred
        row["prediction_correct"] = pred == ref_key
        mean = means.get(pred)
        G = mean["gait_pattern"] if mean is not None else canonical(ref.gait_pattern)
        variants = [("random", "random", "reduced"), ("mean", "mean", "reduced"),
                    ("knn", "knn", "reduced")]
        if legacy:
            variants += [("random_full", "random", "full"), ("mean_full", "mean", "full")]
        results = {}
        for label, init, nlp in variants:
            if init != "random" and (mean is None or (init == "knn" and "X" not in mean)):
                row.update({f"{label}_success": False, f"{label}_time_s": None,
                            f"{label}_consistent": False})
                continue
            r = fixed_gait_to(model, objective, v, T, slope, G, init, mean=mean,
                              rng=np.random.default_rng(seed * 7 + t), cfg=fcfg, nlp=nlp)
            ok = r.success and verify_result(r, model, objective, v, T, slope, cfg, fcfg)["ok"]
            cons = bool(ok and pattern_key(G, mirror) == ref_key
                        and r.cost <= ref.cost * (1 + cost_rtol))
            results[label] = (r, ok)
            row.update({f"{label}_success": bool(ok), f"{label}_time_s": r.wall_time,
                        f"{label}_iterations": r.iterations, f"{label}_cost": float(r.cost),
                        f"{label}_consistent": cons,
                        # secondary: within cost_rtol of the MINLP cost whatever the gait
                        # (a near-tied gait predicted at a region boundary)
                        f"{label}_cost_consistent": bool(ok and r.cost <= ref.cost * (1 + cost_rtol))})
        if "knn" in results:
            _runner_up(row, results["knn"], clf, means, model, objective, v, T, slope, ref, ref_key,
                       fcfg, cfg, cost_rtol, mirror)
        log(f"  task {t}: v={v:.2f} T={T:.2f} ref {row.get('minlp_gait_name')} "
            f"pred_ok={row['prediction_correct']} random {row.get('random_time_s') or float('nan'):.3f}s "
            f"({row.get('random_iterations')} it) mean {row.get('mean_time_s') or float('nan'):.3f}s "
            f"({row.get('mean_iterations')} it) knn {row.get('knn_time_s') or float('nan'):.3f}s "
            f"({row.get('knn_iterations')} it) cons={row.get('knn_consistent')}")
        rows.append(row)
    X = [[a, b] for a, b, _ in train]
    y = [pattern_key(r.gait_pattern, mirror) for _, _, r in train]
    n = len(rows)
    summ = {"MINLP": _summary([r["minlp_time_s"] for r in rows], [r["minlp_success"] for r in rows],
                              None, n)}
    for label, prefix in KEYS[1:]:
        if any(f"{prefix}_success" in r for r in rows):
            summ[label] = _method_summary(rows, prefix)
    summ["gait_prediction_accuracy"] = float(np.mean([r.get("prediction_correct", False) for r in rows]))
    bon = [r for r in rows if "bonmin_time_s" in r]
    if bon:
        summ["MINLP (Bonmin B-BB, 1 restart)"] = _summary(
            [r["bonmin_time_s"] for r in bon], [r["bonmin_success"] for r in bon],
            [r["bonmin_agrees"] for r in bon], len(bon))
    return {"rows": rows, "summary": summ, "training_tasks": len(X), "training_time_s": train_time,
            "training_gaits": sorted(set(y))}


HEDGE_PROB = 0.2  # knn_hedged: the runner-up gait is solved too when the map gives it >= 20 %


def _runner_up(row, first, clf, means, model, objective, v, T, slope, ref, ref_key, fcfg, cfg,
               cost_rtol, mirror):
    """Columns of two variants beside the thesis's single-gait row, both starting from its k-NN
    solve `first` = (result, verified) of the map's most likely gait:
    `knn_top2_*`: the runner-up gait is always solved too (k-NN warm start of its region);
    `knn_hedged_*`: only when the map gives the runner-up at least HEDGE_PROB.
    The cheaper verified answer is kept (near-ties by the search's tie rule); the time is the sum
    of the solves. `runner_up_gait` / `runner_up_prob` let other thresholds be read off the rows."""
    ranked = clf.predict_ranked([[v, T]], 2)[0]
    key2, p2 = ranked[1] if len(ranked) > 1 else (None, 0.0)
    row.update(runner_up_gait=key2, runner_up_prob=float(p2))
    r1, ok1 = first
    second = None
    mean2 = means.get(key2) if key2 is not None else None
    if mean2 is not None and "X" in mean2:
        r2 = fixed_gait_to(model, objective, v, T, slope, mean2["gait_pattern"], "knn", mean=mean2, cfg=fcfg)
        ok2 = r2.success and verify_result(r2, model, objective, v, T, slope, cfg, fcfg)["ok"]
        second = (r2, ok2)
    for label, use in (("knn_top2", True), ("knn_hedged", p2 >= HEDGE_PROB)):
        runs = [(r1, ok1)] + ([second] if use and second is not None else [])
        best = tie_broken([r for r, ok in runs if ok], model, cfg.tie_tolerance)
        ok = best is not None
        gait = pattern_key(best.gait_pattern, mirror) if ok else None
        within = bool(ok and best.cost <= ref.cost * (1 + cost_rtol))
        row.update({f"{label}_success": ok, f"{label}_time_s": sum(r.wall_time for r, _ in runs),
                    f"{label}_iterations": sum(r.iterations for r, _ in runs),
                    f"{label}_cost": float(best.cost) if ok else None, f"{label}_gait": gait,
                    f"{label}_solves": len(runs), f"{label}_consistent": bool(within and gait == ref_key),
                    f"{label}_cost_consistent": within})


def _method_summary(rows: list, prefix: str) -> dict:
    """_summary of one TO variant's columns `<prefix>_time_s / _success / _consistent / ...`."""
    col = lambda k, default=None: [r.get(f"{prefix}_{k}", default) for r in rows]
    return _summary(col("time_s"), col("success", False), col("consistent", False), len(rows),
                    col("iterations"), col("cost_consistent", False))


def _pool(rows_by_case, key_sets):
    rows = [r for c in rows_by_case for r in c["rows"]]
    n = len(rows)
    out = {}
    for label, prefix in key_sets:
        if prefix == "minlp":
            out[label] = _summary([r["minlp_time_s"] for r in rows], [r["minlp_success"] for r in rows], None, n)
        elif any(f"{prefix}_success" in r for r in rows):
            out[label] = _method_summary(rows, prefix)
    t_r = [r.get("random_time_s") for r in rows if r.get("random_time_s") is not None]
    for warm in ("mean", "knn", "knn_top2", "knn_hedged"):
        t_w = [r.get(f"{warm}_time_s") for r in rows if r.get(f"{warm}_time_s") is not None]
        if t_r and t_w:
            out[f"speedup_median_random_over_{warm}"] = float(np.median(t_r) / np.median(t_w))
            out[f"speedup_mean_random_over_{warm}"] = float(np.mean(t_r) / np.mean(t_w))
    out["gait_prediction_accuracy"] = float(np.mean([r.get("prediction_correct", False) for r in rows]))
    return out


# training grids of the gait maps / warm starts (plus the other benchmark tasks, leave-one-out)
# (covering the benchmark tasks' box, edges included: the map must not extrapolate). Denser than
# the 6 x 4 / 3 x 3 grids of earlier runs: the k-NN warm start's neighbours are closer (ANYmal:
# 7 -> 5 iterations, measured on the Table 8 tasks) and the map's region boundaries move less
# between grid points (both earlier 2-D misses were boundary mispredictions).
TRAIN_V_2D = [0.3, 0.525, 0.75, 0.975, 1.2, 1.425, 1.65, 1.875, 2.1]
TRAIN_T_2D = [0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1]
TRAIN_V_3D, TRAIN_T_3D = [0.2, 0.35, 0.5, 0.65, 0.8], [0.6, 0.7, 0.8, 0.9]

KEYS = [("MINLP", "minlp"), ("TO (gait pattern only)", "random"),
        ("TO (gait pattern & warm-start: region mean)", "mean"),
        ("TO (gait pattern & warm-start: k-NN primal-dual)", "knn"),
        ("TO (top-2 predicted gaits & k-NN warm start, cheaper kept)", "knn_top2"),
        ("TO (runner-up gait too when its probability >= 0.2, k-NN warm start)", "knn_hedged"),
        ("TO (gait pattern only), full NLP", "random_full"),
        ("TO (gait pattern & warm-start: region mean), full NLP", "mean_full")]


def main(argv=None):
    from benchmarks.common import write_bench

    ap = argparse.ArgumentParser(description="thesis Table 7/8 benchmark (gait selection)")
    ap.add_argument("out", nargs="?", default="artifacts/bench/gait.json")
    ap.add_argument("--n-tasks", type=int, default=10, help="per 2-D case (thesis Table 7: 10)")
    ap.add_argument("--n-tasks-3d", type=int, default=10, help="thesis Table 8: 10")
    ap.add_argument("--n-bonmin", type=int, default=1, help="tasks per 2-D case also solved by Bonmin")
    ap.add_argument("--workers", type=int, default=1, help="processes of the exhaustive reference")
    ap.add_argument("--no-legacy", action="store_true", help="skip the full-NLP comparison rows")
    ap.add_argument("--skip-3d", action="store_true")
    ap.add_argument("--cases", default=",".join(CASES_2D))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--search-tasks-2d", type=int, default=10,
                    help="per 2-D case: local search vs enumeration (0: skip)")
    ap.add_argument("--search-tasks-3d", type=int, default=2, help="3-D 4-phase local search tasks")
    ap.add_argument("--search-tasks-3d-3phase", type=int, default=1,
                    help="3-D 3-phase tasks: local search vs full enumeration")
    ap.add_argument("--search-only", action="store_true", help="only the search benchmark")
    ap.add_argument("--local-preset", default="fast", choices=("fast", "default"),
                    help="2-D local search settings (bench_search.PRESETS)")
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    search = None
    if a.search_tasks_2d or a.search_tasks_3d or a.search_tasks_3d_3phase:
        from benchmarks.gait_search import search_benchmark
        search = search_benchmark(a.search_tasks_2d, a.search_tasks_3d, a.search_tasks_3d_3phase,
                                  seed=a.seed + 77, cases=a.cases.split(","), preset_2d=a.local_preset)
    if a.search_only:
        out = Path(a.out)
        write_bench(out.stem, json.loads(json.dumps({"search": search}, default=float)), out.parent)
        print(json.dumps({k: v for k, v in search.items() if k.endswith("pooled")}, indent=1, default=float))
        return {"search": search}
    # the reference search as the demo `gait-search` runs it (second pass on the 4 cheapest)
    cfg = GaitSearchConfig(method="exhaustive", exhaustive_workers=a.workers, time_limit=300,
                           exhaustive_refine_top=4, exhaustive_refine_inits=2)
    result = {"table7": {}, "table8": None,
              "settings": {"n_phases": cfg.n_phases, "knots_per_phase": cfg.knots_per_phase,
                           "reference": "exhaustive IPOPT enumeration of pruned patterns (2-D)",
                           "random_init": "uniform within variable bounds",
                           "warm_start": {"mean": "mean trajectory of the predicted gait region (ch. 9.4.3)",
                                          "knn": "k=3 nearest training solutions of the region, "
                                                 "inverse-distance weighted, primal and dual"},
                           "to_nlp": "fixed-gait NLP specialised to the pattern (build_gait_nlp); "
                                     "'full NLP' rows: the MINLP transcription with bounds",
                           "consistency": "verified, predicted gait = reference gait class, "
                                          "cost <= 1.01 x reference cost",
                           "exhaustive_max_iter": cfg.exhaustive_max_iter,
                           "exhaustive_refine": [cfg.exhaustive_refine_top, cfg.exhaustive_refine_inits],
                           "tie_tolerance": cfg.tie_tolerance,
                           "train_grid_2d": [TRAIN_V_2D, TRAIN_T_2D],
                           "train_grid_3d": [TRAIN_V_3D, TRAIN_T_3D],
                           "n_bonmin": a.n_bonmin, "hedge_prob": HEDGE_PROB}}
    cases = []
    for name in a.cases.split(","):
        obj, slope = CASES_2D[name]
        c = run_case("half_cheetah", obj, slope, a.n_tasks, train_v=TRAIN_V_2D,
                     train_T=TRAIN_T_2D, v_range=(0.3, 2.1), T_range=(0.5, 1.1), cfg=cfg,
                     seed=a.seed + len(cases), n_bonmin=a.n_bonmin, legacy=not a.no_legacy)
        result["table7"][name] = c
        cases.append(c)
    result["table7_pooled"] = _pool(cases, KEYS)
    if not a.skip_3d:
        pats = [G for g in ANYMAL_GAITS.values() for G in to_four_phases(g)]
        c3 = run_case("anymal", "J3", 0.0, a.n_tasks_3d, train_v=TRAIN_V_3D,
                      train_T=TRAIN_T_3D, v_range=(0.2, 0.8), T_range=(0.6, 0.9), cfg=cfg,
                      seed=a.seed + 10, n_bonmin=0, patterns=pats, legacy=not a.no_legacy)
        c3["reference_note"] = ("restricted enumeration over the thesis's 7 gaits (Fig. 47), "
                                f"{len(pats)} 4-phase patterns; not the full MINLP")
        result["table8"] = c3
        result["table8_pooled"] = _pool([c3], KEYS)
    result["search"] = search
    result["wall_time_s"] = time.perf_counter() - t0
    out = Path(a.out)
    write_bench(out.stem, json.loads(json.dumps(result, default=float)), out.parent)
    print(json.dumps({"table7_pooled": result["table7_pooled"],
                      "table8_pooled": result.get("table8_pooled")}, indent=1, default=float))
    return result


if __name__ == "__main__":
    main()
