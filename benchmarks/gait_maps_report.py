"""Summary of the gait maps of an artifact store: per map, the held-out numbers of
stage `gait-map` (groups.json) and the search time per task of its `gait-search` input; JSON under
artifacts/bench/ and a markdown table on stdout.

python -m benchmarks.gait_maps_report /tmp/gaitscale-paper [artifacts/bench/gait_maps_paper.json]
(also writes the maps side by side with the thesis's regions in words: gait_maps_paper.png)
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np


def summarise_store(root) -> dict:
    import pyarrow.parquet as pq
    root = Path(root)
    out = {}
    from pipeline.artifacts import ArtifactError
    from pipeline.artifacts.latest import read_latest

    latest = read_latest(root / "gait-map", ArtifactError)  # a store that ran gait-map more than once: the latest
    found = [root / "gait-map" / latest / "groups.json"] if latest else sorted(root.glob("gait-map/*/groups.json"))
    for gj in found:
        man = json.loads((gj.parent / "manifest.json").read_text())
        gs = root / "gait-search" / man["inputs"]["gait-search"]
        best = pq.read_table(gs / "best.parquet", columns=["model", "objective", "slope_deg", "wall_time_total",
                                                           "found"]).to_pylist()
        for name, g in json.loads(gj.read_text()).items():
            w = [r["wall_time_total"] for r in best if f"{r['model']}_{r['objective']}_{r['slope_deg']:g}deg" == name]
            rr, rc = g.get("reliability_raw") or {}, g.get("reliability_calibrated") or {}
            out[name] = {
                "gait_map_version": gj.parent.name, "gait_search_version": gs.name,
                "n_train": g.get("n_train"), "n_calibration": g.get("n_calibration"), "n_test": g.get("n_test"),
                "n_unsolved": g.get("n_unsolved"), "train_gaits": g.get("gaits"), "test_gaits": g.get("test_gaits"),
                "test_accuracy": g.get("test_accuracy"), "test_accuracy_within_1pct": g.get("test_accuracy_within_0.01"),
                "test_accuracy_within_0.1pct": g.get("test_accuracy_within_0.001"),
                "test_accuracy_within_1pct_or_solved": g.get("test_accuracy_within_0.01_or_solved"),
                "test_misses": g.get("test_misses"), "confusion": g.get("confusion"),
                "n_train_decided_by_tie_rule": g.get("n_train_decided_by_tie_rule"),
                "n_test_decided_by_tie_rule": g.get("n_test_decided_by_tie_rule"),
                "temperature": g.get("temperature"), "ece_raw": rr.get("ece"), "ece_calibrated": rc.get("ece"),
                "nll_raw": rr.get("nll"), "nll_calibrated": rc.get("nll"),
                "reliability_raw": rr.get("table"), "reliability_calibrated": rc.get("table"),
                "test_knn_warm_start": g.get("test_knn_warm_start"),
                "test_knn_warm_start_training_only": g.get("test_knn_warm_start_training_only"),
                "knn_densify": g.get("knn_densify"),
                "search_time_per_task_median_s": float(np.median(w)) if w else None,
                "search_time_per_task_max_s": float(np.max(w)) if w else None,
                "search_time_total_s": float(np.sum(w)) if w else None, "n_search_tasks": len(w),
                "figure": str(gj.parent / f"gait_map_{name}.png"),
                "reliability_figure": str(gj.parent / f"reliability_{name}.png")}
    return out


# the thesis's regions in words (ch. 9.4.2; Fig. 40, 42, 43), beside our maps
THESIS_REGIONS = {
    "half_cheetah_J1_0deg": "Fig. 40: walk up to ~0.3 m/s; gallop-walk 0.5-0.7 m/s; gallop from 0.9 m/s; "
                            "bounding for T 1.2-1.6 s at 1.7-2.3 m/s; pronk and gallop-bound in small "
                            "transition regions",
    "half_cheetah_J2_0deg": "Fig. 42: bounding replaces galloping at medium speeds over the whole T range; "
                            "more gallop-bound at the borders; gallop-walk prevalent at low speed",
    "half_cheetah_J2_20deg": "Fig. 43: galloping replaces bounding at low T in the medium-speed range; "
                             "pronking more prominent on the boundary between them",
    "half_cheetah_J1_20deg": "(no thesis figure)",
    "anymal_J3_0deg": "Fig. 46 (ch. 9.4.3): at low speeds gaits without flying phases (gaits 1-5 of "
                      "Fig. 47: three-beat walk, walking trot, four-beat walk, ...); at higher speeds "
                      "gaits with noticeable flying phases (running trot, pace: gaits 6, 7)",
}


def side_by_side(s: dict, path) -> None:
    """Our map figures in one image, each titled with the thesis's regions in words."""
    import textwrap

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.image as mpimg
    import matplotlib.pyplot as plt
    names = [k for k in s if Path(s[k]["figure"]).is_file()]
    if not names:
        return
    n = len(names)
    cols = 2 if n > 1 else 1
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(10 * cols, 6.2 * rows), squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for ax, k in zip(axes.ravel(), names):
        ax.imshow(mpimg.imread(s[k]["figure"]))
        m = s[k]
        acc = "-" if m["test_accuracy"] is None else f"{m['test_accuracy']:.2f}"
        ax.set_title("\n".join(textwrap.wrap(f"ours {k}: held-out accuracy {acc} on {m['n_test']} random tasks. "
                                             f"Thesis {THESIS_REGIONS.get(k, '')}", 110)), fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def markdown(s: dict) -> str:
    L = ["| map | train / cal / test | test accuracy (within 1 %; or by the predicted gait's solve) | T | ECE raw -> cal | tie-rule labels train / test "
         "| k-NN warm start on test: it median, ms median, consistent (training solutions only: it, ms) | search s/task (median) |",
         "|---|---|---|---|---|---|---|---|"]
    for k, m in s.items():
        w = m.get("test_knn_warm_start") or {}
        w0 = m.get("test_knn_warm_start_training_only") or {}
        fmt = lambda x, f="{:.3f}": "-" if x is None else f.format(x)  # noqa: E731
        L.append(f"| {k} | {m['n_train']} / {m['n_calibration']} / {m['n_test']} | {fmt(m['test_accuracy'])} "
                 f"({fmt(m['test_accuracy_within_1pct'])}; {fmt(m.get('test_accuracy_within_1pct_or_solved'))}) | {fmt(m['temperature'], '{:.2f}')} | "
                 f"{fmt(m['ece_raw'])} -> {fmt(m['ece_calibrated'])} | {m['n_train_decided_by_tie_rule']} / "
                 f"{m['n_test_decided_by_tie_rule']} | {fmt(w.get('iterations_median'), '{:.0f}')}, "
                 f"{fmt(w.get('time_median_ms'), '{:.1f}')}, {w.get('consistent')}/{w.get('n')} "
                 f"({fmt(w0.get('iterations_median'), '{:.0f}')}, {fmt(w0.get('time_median_ms'), '{:.1f}')}) | "
                 f"{fmt(m['search_time_per_task_median_s'], '{:.2f}')} |")
    return "\n".join(L)


def main(argv=None):
    from benchmarks.common import write_bench
    a = list(sys.argv[1:] if argv is None else argv)
    s = summarise_store(a[0])
    out = Path(a[1] if len(a) > 1 else "artifacts/bench/gait_maps_paper.json")
    write_bench(out.stem, {"store": str(a[0]), "maps": s, "thesis_regions": THESIS_REGIONS}, out.parent)
    side_by_side(s, out.with_suffix(".png"))
    print(markdown(s))


if __name__ == "__main__":
    main()
