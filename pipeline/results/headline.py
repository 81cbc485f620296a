"""The headline table (README block and the top of docs/results.md)."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

from pipeline.results.store import THESIS_TABLE4, THESIS_TABLE7_WARM, Store, fmt, num


def success_rows(store: Store) -> list[dict]:
    return store.csv("rhp-report", "success.csv") or []


def pick(rows, family, method, ps, evaluated_on=None) -> dict | None:
    for r in rows:
        if (r["family"], r["method"], str(r["prediction_steps"])) == (family, method, str(ps)) and (
            evaluated_on is None or r["evaluated_on"] == evaluated_on
        ):
            return r
    return None


# the medium experiment's rows: (label, family, method, prediction steps), on its held-out test terrains
MEDIUM_ROWS = (
    ("baseline, 1 prediction step, large-slope windows", "large", "baseline", 1),
    ("baseline, 2 prediction steps, large-slope windows", "large", "baseline", 2),
    ("LG-RHP, large-slope windows", "large", "lg", 0),
    ("ours LG-lookahead, large-slope windows", "large", "lg-lookahead", 0),
    ("LG-RHP, moderate", "moderate", "lg", 0),
)


def medium_rows(snapshot: Path | None) -> list[list[str]]:
    """Headline rows of a committed medium snapshot (`make results-medium`: its rhp-report's
    success.csv), on the test terrains no stage trained or chose on; [] without one. The baselines
    count only if its rollouts ran on the test split alone (their rows are then `all` of it)."""
    f = None if snapshot is None else Path(snapshot) / "rhp-report" / "success.csv"
    if f is None or not f.is_file():
        return []
    with open(f, newline="") as fh:
        succ = list(csv.DictReader(fh))
    try:
        excerpt = json.loads((Path(snapshot) / "rollouts" / "manifest_excerpt.json").read_text())
        baselines_on_test = excerpt["config"]["rollouts"]["split"] == "test"
    except (OSError, ValueError, KeyError, TypeError):
        baselines_on_test = False
    rows = []
    for label, fam, method, ps in MEDIUM_ROWS:
        r = pick(succ, fam, method, ps, "test")
        if r is None and method == "baseline" and baselines_on_test:
            r = pick(succ, fam, method, ps, "all")
        if r is not None:
            n = int(num(r["episodes"])) + int(num(r.get("failed_before_window") or 0))
            rows.append([f"medium experiment, {n} held-out test terrains: {label}: episodes %",
                         f"{fmt(r['ep_success_offline'])} ({r['episodes']} episodes)",
                         fmt(r["thesis_ep_success_offline"]), "docs/results/medium"])
    return rows


def headline(store: Store, bench: dict, medium: Path | None = None) -> list[list[str]]:
    """[result, ours, thesis, source] rows of the numbers a reader asks for first; `medium`: a
    committed medium snapshot folder whose test-terrain rows follow the demo's."""
    rows = []
    succ = success_rows(store)

    def ep(family, method, ps, ev=None, key="ep_success_offline"):
        r = pick(succ, family, method, ps, ev)
        return (r[key], r[f"thesis_{key}"], r["episodes"]) if r else (None, None, 0)

    for label, fam, method, ps, ev in (
        (
            "baseline, 1 prediction step, moderate: episodes succeeded %",
            "moderate",
            "baseline",
            1,
            None,
        ),
        (
            "baseline, 1 prediction step, large-slope windows: episodes %",
            "large",
            "baseline",
            1,
            None,
        ),
        (
            "baseline, 2 prediction steps, large-slope windows: episodes %",
            "large",
            "baseline",
            2,
            None,
        ),
        ("mf2 (thesis), moderate: episodes %", "moderate", "mf2", 1, None),
        ("mf3 (thesis), large-slope windows: episodes %", "large", "mf3", 1, None),
        ("LG-RHP, moderate, train terrains: episodes %", "moderate", "lg", 0, "train"),
        ("LG-RHP, large-slope windows, train terrains: episodes %", "large", "lg", 0, "train"),
        ("LG-RHP, large-slope windows, test terrains: episodes %", "large", "lg", 0, "test"),
        (
            "ours LG-fallback, large-slope windows, test terrains: episodes %",
            "large",
            "lg-fallback",
            0,
            "test",
        ),
        ("ours LG-lookahead, large-slope windows, test terrains: episodes %", "large", "lg-lookahead", 0, "test"),
    ):
        ours, th, n = ep(fam, method, ps, ev)
        if ours is not None:
            rows.append([label, f"{fmt(ours)} ({n} episodes)", fmt(th), "Tables 2 / 5"])
    r = pick(succ, "moderate", "baseline", 1)
    if r:
        rows.append(
            [
                "baseline, moderate: cycles solved within their time budget %",
                fmt(r["cy_success_online"]),
                fmt(r["thesis_cy_success_online"]),
                "Table 2",
            ]
        )
    for t in store.csv("rhp-report", "lg_timing.csv") or []:
        if t["method"] == "lg" and t["evaluated_on"] == "test" and "all_solve_time_median" in t:
            rows.append(
                [
                    f"LG-RHP cycle time, {t['family']}, test, all cycles: median / p90 [s]",
                    f"{fmt(t.get('all_solve_time_median', float('nan')), 3)} / "
                    f"{fmt(t.get('all_solve_time_p90', float('nan')), 3)}",
                    f"{THESIS_TABLE4[t['family']][0]:.2f} mean"
                    if t["family"] in THESIS_TABLE4
                    else "-",
                    "Table 4",
                ]
            )
    gm = (store.manifest("gait-map") or {}).get("metrics", {}).get("groups", {})
    for g, m in sorted(gm.items()):
        if not m.get("n_test"):  # a map without held-out tasks has no score to show
            continue
        rows.append(
            [
                f"gait map {g}: held-out tasks, same gait / within 1 %",
                f"{fmt(100 * num(m.get('test_accuracy')), 0)} / "
                f"{fmt(100 * num(m.get('test_accuracy_within_0.01')), 0)} % ({m.get('n_test')} tasks)",
                "Fig. 40-46 (maps)",
                "gait-map",
            ]
        )
    ev = evaluate_summary(store)
    for name, s in sorted((ev or {}).get("gait", {}).items()):
        if name == "all" and "knn" in s:
            k = s["knn"]
            rows.append(
                [
                    "gait map + warm-started TO on held-out tasks: k-NN (ours) median [s], consistent",
                    f"{fmt(k['median_s'], 3)}, {k['consistent']}/{k['n']}",
                    f"{THESIS_TABLE7_WARM} (region mean)",
                    "Table 7",
                ]
            )
    vm = (store.manifest("validate") or {}).get("metrics", {})
    if "no_fall_pct_plan" in vm:
        rows.append(
            [
                "Talos in PyBullet, planned episodes walked without a fall %",
                f"{fmt(vm['no_fall_pct_plan'])} ({vm.get('episodes')} episodes)",
                "-",
                "validate",
            ]
        )
    gv = (store.manifest("validate-gait") or {}).get("metrics", {})
    if "points" in gv:
        rows.append(
            [
                "ANYmal in PyBullet, map-selected gaits walked",
                f"{gv.get('success')}/{gv['points']}",
                "-",
                "validate-gait",
            ]
        )
    # the test seed's runs (bench-release): 25 terrains per family with both releases, and 100 with the demo's
    for name, families in (("release_fresh", ("large",)), ("release_fresh_100", ("large", "moderate"))):
        rf = bench.get(name, {}).get("results", {})
        variants = tuple(f"+{label}" for label in rf.get("rhp_variants") or {})
        for rel, modes in (rf.get("summary") or {}).items():
            if variants and rel.endswith(variants):  # the release's own settings only (variants: its file)
                continue
            for fam in families:
                fd = {m: d.get(fam, {}) for m, d in modes.items()}
                what = "past the large patch" if fam == "large" else "every cycle planned"
                rows.append(
                    [
                        f"release {rel} on {rf.get('terrains_per_family')} fresh {fam} terrains"
                        + (f" (seed {rf['seed']})" if rf.get("seed") is not None else "")
                        + f": {what}, " + ", ".join(fd) + " (Planner.plan_episode)",
                        ", ".join(f"{d.get('crossed', d.get('all_cycles'))}/{d.get('terrains')}" for d in fd.values()),
                        "-",
                        "bench-release",
                    ]
                )
    pl = bench.get("planner", {}).get("results", {})
    if pl:
        rows.append(
            [
                "planner (demo release): " + ", ".join(k for k, _ in planner_times(pl)) + " [s]",
                " / ".join(fmt(v, 3) for _, v in planner_times(pl)),
                "-",
                "bench-planner",
            ]
        )
    return rows + medium_rows(medium)


def planner_times(res: dict) -> list[tuple[str, float]]:
    """(name, seconds) of the planner bench's headline times that are present."""
    out = []
    for key, name in (
        ("import_s", "import"),
        ("load_s", "load"),
        ("later_plan_cycle_median_s", "later cycle median"),
        ("select_gait_2d_median_s", "select_gait 2-D median"),
        ("select_gait_3d_median_s", "select_gait 3-D median"),
    ):
        v = res.get(key)
        if v is not None and not math.isnan(num(v)):
            out.append((name, num(v)))
    return out


def evaluate_summary(store: Store) -> dict | None:
    f = store.file("evaluate", "summary.json")
    try:
        return json.loads(f.read_text()) if f else None
    except ValueError:
        return None
