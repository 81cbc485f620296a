"""Held-out evaluation of a gait map: accuracy on independent random tasks, confusion,
reliability of the map's probabilities, and the warm-started TO on those tasks.

The map is trained as `gait-map` trains it (GaitMapClassifier, 3 hidden layers / 230 neurons) on
a (v, T) grid labelled by the exhaustive search (the demo's `gait-search`); the test tasks are
drawn uniformly in the grid's (v, T) box with a seed no grid uses and labelled by the same
search. A prediction is correct when it is the search's gait class; "within 1 %" also accepts a
class whose verified cost (the search's per-class costs) is within 1 % of the best.
Reliability: the map's top probability binned against the frequency of a correct prediction.
Warm start: the TO with the predicted gait from the k-NN primal-dual warm start of the region
(pipeline.gait.warmstart), iterations and time, verified, consistent with the search.

python -m benchmarks.gait_heldout [--objective J1 --slope 0 --grid 8x5 --n-test 50]
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from pipeline.gait.learning import GaitMapClassifier, GaitMapConfig
from pipeline.gait.patterns import pattern_key
from pipeline.gait.search import GaitSearchConfig, class_costs, exhaustive_search, gait_model, tie_broken
from pipeline.gait.verify import verify_result

BINS = (0.0, 0.5, 0.7, 0.9, 0.99, 1.0 + 1e-12)


def label(model_name, objective, v, T, slope, cfg, seed):
    model = gait_model(model_name)
    res, wall = exhaustive_search(model_name, objective, v, T, slope, cfg, seed=seed)
    ver = [r for _, r in res if r.success and verify_result(r, model, objective, v, T, slope, cfg)["ok"]]
    best = tie_broken(ver, model, cfg.tie_tolerance)
    keys, costs = class_costs(ver, model)
    return best, dict(zip(keys, costs)), wall


def reliability(top_p, correct) -> list:
    out = []
    for lo, hi in zip(BINS[:-1], BINS[1:]):
        m = (top_p >= lo) & (top_p < hi)
        if m.any():
            out.append({"p_lo": lo, "p_hi": min(hi, 1.0), "n": int(m.sum()),
                        "mean_p": float(top_p[m].mean()), "freq_correct": float(correct[m].mean())})
    return out


def heldout_report(objective="J1", slope_deg=0.0, n_speeds=8, n_durations=5, n_test=50,
                   v_range=(0.1, 2.3), T_range=(0.4, 1.6), seed=9191, log=print) -> dict:
    from pipeline.gait.warmstart import fixed_gait_to, mean_trajectories
    model_name = "half_cheetah"
    model = gait_model(model_name)
    slope = np.deg2rad(slope_deg)
    cfg = GaitSearchConfig(method="exhaustive", exhaustive_refine_top=4, exhaustive_refine_inits=2)
    t0 = time.perf_counter()
    grid = [(float(v), float(T)) for v in np.linspace(*v_range, n_speeds)
            for T in np.linspace(*T_range, n_durations)]
    train = []
    for i, (v, T) in enumerate(grid):
        b, _, _ = label(model_name, objective, v, T, slope, cfg, 1000 + i)
        if b is not None:
            train.append((v, T, b))
    log(f"grid {len(train)}/{len(grid)} labelled ({time.perf_counter() - t0:.0f} s)")
    clf = GaitMapClassifier(GaitMapConfig()).fit([[v, T] for v, T, _ in train],
                                                 [pattern_key(b.gait_pattern) for _, _, b in train])
    nmap = clf.to_numpy()
    means = mean_trajectories([{"traj": b.trajectory, "v": v, "T": T, "slope_rad": slope, "cost": b.cost}
                               for v, T, b in train], model, cfg.knots_per_phase, objective,
                              cfg.formulation())
    rng = np.random.default_rng(seed)
    rows = []
    for t in range(n_test):
        v, T = float(rng.uniform(*v_range)), float(rng.uniform(*T_range))
        b, cc, wall = label(model_name, objective, v, T, slope, cfg, 7000 + t)
        if b is None:
            rows.append({"v": v, "T": T, "labelled": False})
            continue
        truth = pattern_key(b.gait_pattern)
        (pred, p1), *rest = nmap.predict_ranked([[v, T]], 2)[0]
        row = {"v": v, "T": T, "labelled": True, "truth": truth, "pred": pred, "p_top": p1,
               "runner_up": rest[0][0] if rest else None, "correct": pred == truth,
               "within_1pct": bool(pred == truth or cc.get(pred, np.inf) <= 1.01 * b.cost),
               "search_time_s": wall}
        mean = means.get(pred)
        if mean is not None and "X" in mean:
            r = fixed_gait_to(model, objective, v, T, slope, None, "knn", mean=mean, cfg=cfg.formulation())
            ok = bool(r.success and verify_result(r, model, objective, v, T, slope, cfg)["ok"])
            row.update(knn_iterations=int(r.iterations), knn_time_s=float(r.wall_time), knn_verified=ok,
                       knn_consistent=bool(ok and pred == truth and r.cost <= 1.01 * b.cost))
        rows.append(row)
        log(f"test {t}: v {v:.2f} T {T:.2f} truth {truth} pred {pred} p {p1:.2f} "
            f"{'ok' if row['correct'] else 'MISS'} knn it {row.get('knn_iterations')}")
    lab = [r for r in rows if r["labelled"]]
    top = np.array([r["p_top"] for r in lab])
    cor = np.array([r["correct"] for r in lab], bool)
    conf: dict = {}
    for r in lab:
        conf.setdefault(r["truth"], {}).setdefault(r["pred"], 0)
        conf[r["truth"]][r["pred"]] += 1
    kn = [r for r in lab if "knn_iterations" in r]
    ece = float(sum(abs(b["mean_p"] - b["freq_correct"]) * b["n"] for b in reliability(top, cor)) / max(len(lab), 1))
    return {"objective": objective, "slope_deg": slope_deg, "grid": [n_speeds, n_durations],
            "n_train": len(train), "n_test": len(lab), "test_seed": seed,
            "accuracy": float(cor.mean()) if len(lab) else None,
            "accuracy_within_1pct": float(np.mean([r["within_1pct"] for r in lab])) if lab else None,
            "confusion": conf, "reliability": reliability(top, cor), "expected_calibration_error": ece,
            "knn_warm_start": {"n": len(kn),
                               "iterations_median": float(np.median([r["knn_iterations"] for r in kn])) if kn else None,
                               "time_median_s": float(np.median([r["knn_time_s"] for r in kn])) if kn else None,
                               "verified": int(sum(r["knn_verified"] for r in kn)),
                               "consistent": int(sum(r["knn_consistent"] for r in kn))},
            "rows": rows, "wall_time_s": time.perf_counter() - t0}


def main(argv=None):
    from benchmarks.common import write_bench
    ap = argparse.ArgumentParser(description="held-out gait-map accuracy")
    ap.add_argument("out", nargs="?", default="artifacts/bench/gait_heldout.json")
    ap.add_argument("--objective", default="J1")
    ap.add_argument("--slope", type=float, default=0.0)
    ap.add_argument("--grid", default="8x5", help="n_speeds x n_durations of the training grid")
    ap.add_argument("--n-test", type=int, default=50)
    a = ap.parse_args(argv)
    ns, nd = (int(x) for x in a.grid.split("x"))
    rep = heldout_report(a.objective, a.slope, ns, nd, a.n_test,
                         log=lambda s: print(s, flush=True))
    out = Path(a.out)
    write_bench(out.stem, json.loads(json.dumps(rep, default=float)), out.parent)
    print(json.dumps({k: v for k, v in rep.items() if k != "rows"}, indent=1, default=float))


if __name__ == "__main__":
    main()
