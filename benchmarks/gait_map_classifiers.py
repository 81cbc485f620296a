"""How well can any classifier do on a gait map's held-out tasks? (the accuracy target)

For every map of an artifact store's `gait-map` stage (its `gait-search` and `gait-tasks` inputs):
- the thesis's MLP (pipeline.gait.learning, eq. 29) fitted with 10 seeds on the same train tasks:
  the test accuracy's spread over seeds (the published map uses one seed), and the 10 averaged;
- other classifiers (SVC, k-NN, random forest, Gaussian process; on (v, T) or log features),
  ranked by 5-fold cross-validation on the train grid only, the test tasks scored after the
  ranking (so the ranking cannot have seen them);
- label noise: for each pair of gaits the map confuses on its test tasks, the cost gap between the
  two over every task (train and test) where the search solved both, and how often one of the
  pair's solutions has a phase at its minimum duration (the two gaits then differ by a phase the
  optimiser shrinks away).

python -m benchmarks.gait_map_classifiers STORE [--out artifacts/bench/gait_map_classifiers.json]
(STORE: e.g. the artifacts of `make gait-maps-paper ARGS="paths.artifacts=STORE"`)
"""
from __future__ import annotations

import argparse
import json
import warnings
from pathlib import Path

import numpy as np

from pipeline.gait.export import task_features as _features  # log: v, T, stride vT

N_SEEDS = 10


def _alternatives():
    """name -> make(n_train) -> an unfitted scikit-learn classifier."""
    from sklearn.ensemble import RandomForestClassifier
    from sklearn.gaussian_process import GaussianProcessClassifier
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel
    from sklearn.neighbors import KNeighborsClassifier
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler
    from sklearn.svm import SVC

    out = {f"svc C{C} gamma{g}": (lambda n, C=C, g=g: make_pipeline(StandardScaler(), SVC(C=C, gamma=g)))
           for C in (10, 100, 1000) for g in (1, 3, 10)}
    out.update({f"knn{k}": (lambda n, k=k: make_pipeline(StandardScaler(), KNeighborsClassifier(min(k, n)))) for k in (1, 3, 5)})
    out["random-forest"] = lambda n: RandomForestClassifier(300, random_state=0)
    out["gaussian-process"] = lambda n: make_pipeline(StandardScaler(), GaussianProcessClassifier(
        ConstantKernel() * RBF(0.5), random_state=0))
    return out


class _ThesisMLP:
    """The thesis's learner (fit / predict on gait keys): the stage's gait_map MLP settings, another
    seed; always the MLP on (v, T), whatever gait_map.classifier the store was built with."""

    def __init__(self, settings: dict, seed=0):
        self.settings, self.seed = settings, seed

    def fit(self, X, y):
        from pipeline.gait.learning import GaitMapClassifier, GaitMapConfig
        cfg = GaitMapConfig(**{**self.settings, "seed": self.seed, "classifier": "mlp", "features": "vT"})
        self.map = GaitMapClassifier(cfg).fit(X, y).to_numpy()
        return self

    def predict(self, X):
        return np.asarray(self.map.predict(np.asarray(X, float)))


def _fit_predict(make, X, y, Xq, kind):
    if len(set(y.tolist())) == 1:  # a fold (or a tiny map) with one gait: the constant map
        return np.full(len(Xq), y[0])
    return make(len(X)).fit(_features(X, kind), y).predict(_features(Xq, kind))


def _cv_accuracy(make, X, y, kind, repeats=3) -> float:
    from pipeline.gait.learning import kfold_accuracy
    return kfold_accuracy(lambda Xa, ya, Xb: _fit_predict(make, Xa, ya, Xb, kind), X, y, repeats)


def _pair_gaps(rows, a, b, min_phase_fraction) -> dict:
    gaps, at_min = [], 0
    for r in rows:
        c = dict(zip(list(r["class_keys"]), list(r["class_costs"])))
        if r["gait_key"] in (a, b) and a in c and b in c:
            gaps.append(abs(c[a] / c[b] - 1.0))
            d = np.asarray(r["phase_durations"], float)
            at_min += int(d.min() <= (min_phase_fraction + 1e-3) * r["T"])
    g = np.asarray(gaps)
    return {"tasks_both_solved": len(gaps), "cost_gap_median": float(np.median(g)) if len(g) else None,
            "within_0.1pct": int((g <= 1e-3).sum()), "within_1pct": int((g <= 1e-2).sum()),
            "labelled_solution_with_a_phase_at_its_minimum": at_min}


def study_map(rows, split, model_name, min_phase_fraction, settings: dict, log=print) -> dict:
    from pipeline.gait.heldout_map import gait_name_of

    tr = [r for r in rows if split.get(r["task_id"], "train") == "train"]  # as the stage
    te = [r for r in rows if split.get(r["task_id"], "train") == "test"]
    if not tr or not te:
        return {"n_train": len(tr), "n_test": len(te)}
    X, y = np.array([[r["v"], r["T"]] for r in tr]), np.array([r["gait_key"] for r in tr])
    Xt, yt = np.array([[r["v"], r["T"]] for r in te]), np.array([r["gait_key"] for r in te])
    seeds, proba = [], 0.0
    seed0 = int(settings.get("seed", 0))  # the published map's seed first
    for s in [seed0] + [k for k in range(N_SEEDS) if k != seed0][:N_SEEDS - 1]:
        m = _ThesisMLP(settings, s).fit(X, y)
        seeds.append(float(np.mean(m.predict(Xt) == yt)))
        proba = proba + m.map.predict_proba(Xt)
        if s == seed0:
            pred0 = m.predict(Xt)
    ens = float(np.mean(np.asarray(m.map.classes)[np.argmax(proba, axis=1)] == yt))
    ranked = [{"classifier": "thesis MLP (the published seed)", "features": "vT",
               "cv_accuracy": _cv_accuracy(lambda n: _ThesisMLP(settings, seed0), X, y, "vT"), "test_accuracy": seeds[0]}]
    for name, make in _alternatives().items():
        for kind in ("vT", "log"):
            ranked.append({"classifier": name, "features": kind, "cv_accuracy": _cv_accuracy(make, X, y, kind),
                           "test_accuracy": float(np.mean(_fit_predict(make, X, y, Xt, kind) == yt))})
    ranked.sort(key=lambda d: -d["cv_accuracy"])
    pairs = sorted({tuple(sorted((t, p))) for t, p in zip(yt, pred0) if t != p})
    out = {"n_train": len(tr), "n_test": len(te),
           "thesis_mlp_test_accuracy_by_seed": seeds,  # [0]: the published map's seed
           "thesis_mlp_test_accuracy_min_median_max": [min(seeds), float(np.median(seeds)), max(seeds)],
           "thesis_mlp_10_seeds_averaged_test_accuracy": ens,
           "classifiers_ranked_by_train_cv": ranked,
           "cv_best": ranked[0],
           "confused_pairs": [{"gaits": [gait_name_of(a, model_name), gait_name_of(b, model_name)], "keys": [a, b],
                               **_pair_gaps(tr + te, a, b, min_phase_fraction)} for a, b in pairs]}
    log(f"  MLP over {N_SEEDS} seeds: test {min(seeds):.2f}-{max(seeds):.2f} (median {np.median(seeds):.2f}), "
        f"averaged {ens:.2f}; best by train CV: {ranked[0]['classifier']} ({ranked[0]['features']}) "
        f"cv {ranked[0]['cv_accuracy']:.3f} test {ranked[0]['test_accuracy']:.2f}")
    for p in out["confused_pairs"]:
        log(f"  confused {p['gaits'][0]} / {p['gaits'][1]}: {p['tasks_both_solved']} tasks with both solved, "
            f"gap median {p['cost_gap_median']}, within 0.1 % {p['within_0.1pct']}, within 1 % {p['within_1pct']}")
    return out


def run(store, log=print) -> dict:
    import pyarrow.parquet as pq

    from pipeline.formulations.gait import GaitFormulationConfig

    root = Path(store)
    res = {}
    for gj in sorted(root.glob("gait-map/*/groups.json")):
        man = json.loads((gj.parent / "manifest.json").read_text())
        gs = root / "gait-search" / man["inputs"]["gait-search"]
        tasks = pq.read_table(root / "gait-tasks" / man["inputs"]["gait-tasks"] / "tasks.parquet",
                              columns=["task_id", "split"]).to_pylist()
        split = {t["task_id"]: t["split"] for t in tasks}
        min_frac = GaitFormulationConfig().min_phase_fraction  # eq. 30c, not a stage setting
        best = [r for r in pq.read_table(gs / "best.parquet").to_pylist() if r["found"]]
        groups: dict = {}
        for r in best:
            groups.setdefault(f"{r['model']}_{r['objective']}_{float(r['slope_deg']):g}deg", []).append(r)
        for name, rows in sorted(groups.items()):
            log(f"{name}:")
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # lbfgs / GP convergence notes on 84-point grids
                res[name] = study_map(rows, split, rows[0]["model"], min_frac, man["config"]["gait_map"], log)
            res[name].update(gait_map_version=gj.parent.name, gait_search_version=gs.name)
    if not res:
        raise SystemExit(f"bench_map_classifiers: no gait-map artifact under {root}")
    return res


def main(argv=None):
    from benchmarks.common import write_bench

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("store")
    ap.add_argument("--out", default="artifacts/bench/gait_map_classifiers.json")
    a = ap.parse_args(argv)
    out = Path(a.out)
    path = write_bench(out.stem, json.loads(json.dumps({"store": str(a.store), "maps": run(a.store)}, default=float)),
                       out.parent)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
