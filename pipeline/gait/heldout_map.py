"""Held-out scoring of a published gait map (ours): `gait-map` fits the map on the
grid's training tasks only and scores it here on tasks it never saw.

Per test task (split "test" of `gait-tasks`): the map's top class against the search's answer
(same gait class), "within 1 %" (the predicted class's verified cost in the search's per-class
costs is within 1 % of the answer's), the confusion between gait names, whether the label was
decided by the near-tie rule (gait_search.tie_tolerance: within 0.1 % -> the gait with most
contacts), the reliability of the raw and temperature-calibrated probabilities
(pipeline.gait.calibration; temperature fitted on the "calibration" split), and the published
k-NN warm start solved on the task (iterations, ms, verified, consistent with the search).
"""
from __future__ import annotations

from collections import Counter

import numpy as np

from pipeline.gait.calibration import reliability_report
from pipeline.gait.learning import near_tie_report
from pipeline.gait.patterns import gait_name


def confusion(truth_keys, pred_keys, model_name: str) -> dict:
    """{true gait name: {predicted gait name: count}}."""
    out: dict = {}
    for t, p in zip(truth_keys, pred_keys):
        tn, pn = gait_name_of(t, model_name), gait_name_of(p, model_name)
        out.setdefault(tn, {}).setdefault(pn, 0)
        out[tn][pn] += 1
    return out


def gait_name_of(key: str, model_name: str) -> str:
    from pipeline.gait.patterns import key_to_matrix
    return gait_name(key_to_matrix(key), model_name) if key else "none"


def tie_decided(rows) -> int:
    """Tasks whose label the near-tie rule chose (answer differs from the plain argmin)."""
    return int(sum(1 for r in rows if r.get("argmin_gait_key") and r["argmin_gait_key"] != r["gait_key"]))


def warm_start_on(rows, pred, means, model, objective, slope_rad, fcfg, verify_tol: float) -> dict:
    """The published k-NN warm start (region of the predicted gait) on each task; verified."""
    from pipeline.gait.warmstart import fixed_gait_to, verified
    out = []
    for r, p in zip(rows, pred):
        mean = means.get(p)
        if mean is None or "X" not in mean:
            out.append({"task_id": r["task_id"], "solved": False})
            continue
        w = fixed_gait_to(model, objective, r["v"], r["T"], slope_rad, None, "knn", mean=mean, cfg=fcfg)
        ok = verified(w, model, objective, r["v"], r["T"], slope_rad, fcfg, verify_tol)
        out.append({"task_id": r["task_id"], "solved": True, "iterations": int(w.iterations),
                    "time_s": float(w.wall_time), "verified": ok,
                    "cost_ratio": float(w.cost / r["cost"]) if ok else float("inf"),
                    "consistent": bool(ok and p == r["gait_key"] and w.cost <= 1.01 * r["cost"])})
    s = [o for o in out if o["solved"]]
    # the predicted gait's own verified cost on the task (the search may not have solved that
    # class): a prediction within 1 % of the search's answer by this solve
    within = [o["solved"] and o["cost_ratio"] <= 1.01 for o in out]
    return {"n": len(s), "within_1pct_by_solve": within,
            "iterations_median": float(np.median([o["iterations"] for o in s])) if s else None,
            "iterations_max": int(max(o["iterations"] for o in s)) if s else None,
            "time_median_ms": 1e3 * float(np.median([o["time_s"] for o in s])) if s else None,
            "verified": int(sum(o["verified"] for o in s)),
            "consistent": int(sum(o["consistent"] for o in s))}


def score_map(clf, test_rows, cal_rows, model_name: str) -> dict:
    """Accuracy, within-1 %, confusion, near-tie count and reliability (raw / calibrated) of the
    fitted (and calibrated) map `clf` on the test rows (gait-search `best` rows)."""
    if not test_rows:
        return {"n_test": 0, "n_calibration": len(cal_rows)}, []
    X = np.array([[r["v"], r["T"]] for r in test_rows], float)
    y = [r["gait_key"] for r in test_rows]
    nmap = clf.to_numpy()
    pred = nmap.predict(X)
    m = {"n_test": len(test_rows), "test_accuracy": float(np.mean([p == t for p, t in zip(pred, y)])),
         "confusion": confusion(y, pred, model_name),
         "test_gaits": dict(Counter(gait_name_of(k, model_name) for k in y)),
         "n_test_decided_by_tie_rule": tie_decided(test_rows),
         "n_calibration": len(cal_rows)}
    m.update(near_tie_report(pred, test_rows))
    m["reliability_raw"] = reliability_report(nmap, X, y, 1.0)
    m["reliability_calibrated"] = reliability_report(nmap, X, y, clf.temperature)
    m["temperature"] = float(clf.temperature)
    return m, pred
