"""The per-stage sections of docs/results.md: RHP, diagnosis, augmentation, gaits, evaluation, validation."""

from __future__ import annotations

from pipeline.results.headline import success_rows
from pipeline.results.store import (THESIS_TABLE4, Store, beside, cell, demote, fmt, num, provenance,
                                    source, table)


def rhp_section(store: Store) -> list[str]:
    m = store.manifest("rhp-report")
    out = [
        "## Receding-horizon planning (thesis Tables 2-5)",
        "",
        source("rhp-report", m, "From"),
        "",
    ]
    succ = success_rows(store)
    if not succ:
        return out + []
    out += [
        "Episodic and cycle-wise success in %, ours with the thesis's number in brackets where it "
        "reports one. Offline: every cycle converged and verified; online: also within its time budget. "
        "Large slopes are scored over their window (thesis ch. 7.4). `terrains`: the learned methods' "
        "train / test split, `all` for methods that learn nothing.",
        "",
    ]
    rows = [
        [
            r["family"],
            r["method"],
            r["prediction_steps"],
            r["evaluated_on"],
            r["episodes"],
            beside(r["ep_success_offline"], r["thesis_ep_success_offline"]),
            beside(r["ep_success_online"], r["thesis_ep_success_online"]),
            beside(r["cy_success_offline"], r["thesis_cy_success_offline"]),
            beside(r["cy_success_online"], r["thesis_cy_success_online"]),
        ]
        for r in succ
    ]
    out += table(
        [
            "terrain",
            "method",
            "PH steps",
            "terrains",
            "episodes",
            "episodes offline",
            "episodes online",
            "cycles offline",
            "cycles online",
        ],
        rows,
    ) + [""]
    timing = store.csv("rhp-report", "timing.csv") or []
    if timing:
        out += [
            "Solve time of the converged, budgeted cycles (thesis Table 3), mean +/- std and median [s]; "
            "'all cycles' counts every budgeted cycle, failed ones included:",
            "",
        ]
        out += table(
            [
                "terrain",
                "method",
                "PH steps",
                "terrains",
                "cycles",
                "solve time",
                "median",
                "median / p90, all cycles",
                "time budget",
            ],
            [
                [
                    t["family"],
                    t["method"],
                    t["prediction_steps"],
                    t["evaluated_on"],
                    t["cycles"],
                    f"{fmt(t['solve_time_mean'], 3)} +/- {fmt(t['solve_time_std'], 3)}",
                    fmt(t["solve_time_median"], 3),
                    f"{fmt(t.get('all_solve_time_median', float('nan')), 3)} / "
                    f"{fmt(t.get('all_solve_time_p90', float('nan')), 3)} ({t.get('all_cycles', '-')})",
                    f"{fmt(t['time_budget_mean'], 2)} +/- {fmt(t['time_budget_std'], 2)}",
                ]
                for t in timing
            ],
        ) + [""]
    lg = store.csv("rhp-report", "lg_timing.csv") or []
    if lg:
        out += [
            "LG-RHP cycle time (thesis Table 4: solve time / time budget of the cycles that converged online, "
            "mean +/- std, in brackets) [s]; 'all cycles' counts every cycle run, failed and late ones included:",
            "",
        ]
        rows = []
        for t in lg:
            th = THESIS_TABLE4.get(t["family"])
            rows.append(
                [
                    t["family"],
                    t["method"],
                    t["evaluated_on"],
                    t["cycles"],
                    f"{fmt(t['solve_time_mean'], 3)} +/- {fmt(t['solve_time_std'], 3)}"
                    + (f" ({th[0]:.2f} +/- {th[1]:.2f})" if th else ""),
                    f"{fmt(t['solve_time_median'], 3)} / {fmt(t['solve_time_p90'], 3)}",
                    f"{fmt(t.get('all_solve_time_median', float('nan')), 3)} / "
                    f"{fmt(t.get('all_solve_time_p90', float('nan')), 3)} ({t.get('all_cycles', '-')})",
                    f"{fmt(t['time_budget_mean'], 2)} +/- {fmt(t['time_budget_std'], 2)}"
                    + (f" ({th[2]:.2f} +/- {th[3]:.2f})" if th else ""),
                ]
            )
        out += table(
            [
                "terrain",
                "method",
                "terrains",
                "cycles converged online",
                "solve time, converged online",
                "median / p90, converged online",
                "median / p90, all cycles (cycles)",
                "time budget",
            ],
            rows,
        ) + [""]
    return out


def augment_section(store: Store) -> list[str]:
    m = store.manifest("augment")
    out = [
        "## Oracle and its augmentation (thesis Table 6)",
        "",
        source("augment", m, "From"),
        "",
    ]
    f = store.file("augment", "table6.md")
    out += (demote(f.read_text(), 2) + [""]) if f else []
    h = store.file("lg-rollouts", "by_iteration.md")  # the same table on the test terrains (ours)
    out += (demote(h.read_text(), 2) + [""]) if h else []
    t = store.manifest("train-oracle")
    fams = (t or {}).get("metrics", {}).get("families", {})
    if fams:
        out += [f"Initial oracle per family (`train-oracle` {provenance(t)}):", ""]
        out += table(
            ["family", "rows", "validation rows", "terrains", "best epoch", "best validation loss"],
            [
                [
                    k,
                    v.get("n_rows"),
                    v.get("n_validation_rows"),
                    v.get("n_terrains"),
                    v.get("best_epoch"),
                    fmt(v.get("best_validation_loss"), 4),
                ]
                for k, v in sorted(fams.items())
            ],
        ) + [""]
    return out


def gait_section(store: Store) -> list[str]:
    m = store.manifest("gait-map")
    out = ["## Gait maps (thesis ch. 9, Fig. 40-46)", "", source("gait-map", m, "From"), ""]
    groups = (m or {}).get("metrics", {}).get("groups", {})
    if not groups:
        return out + []
    out += [
        "Each map is scored on tasks drawn at random in its (v, T) box, unseen by the map. The thesis shows "
        "its maps as figures, without held-out scores.",
        "",
    ]
    out += table(
        ["map", "train tasks", "test tasks", "same gait", "within 1 %", "temperature"],
        [
            [
                g,
                v.get("n_train"),
                v.get("n_test"),
                fmt(100 * num(v.get("test_accuracy")), 0, " %"),
                fmt(100 * num(v.get("test_accuracy_within_0.01")), 0, " %"),
                fmt(v.get("temperature"), 2),
            ]
            for g, v in sorted(groups.items())
        ],
    ) + [""]
    return out


def evaluate_section(store: Store) -> list[str]:
    m = store.manifest("evaluate")
    out = [
        "## The published planner on held-out tasks (thesis Tables 7, 8 and 2, 4, 5)",
        "",
        source("evaluate", m, "From"),
        "",
    ]
    f = store.file("evaluate", "report.md")
    return out + ((demote(f.read_text(), 2)[1:] + [""]) if f else [])


def diagnosis_section(store: Store) -> list[str]:
    """rhp-diagnosis (not part of make all): failure anatomy and the perfect-oracle ceiling."""
    f = store.file("rhp-diagnosis", "report.md")
    if f is None:
        return []
    out = ["## Why LG-RHP fails: failure anatomy and the perfect-oracle ceiling", "",
           source("rhp-diagnosis", store.manifest("rhp-diagnosis"), "From"), ""]
    return out + demote(f.read_text(), 2)[1:] + [""]


def learning_curve_section(store: Store) -> list[str]:
    """learning-curve (not part of make all): LG-RHP success against the oracle's train terrains."""
    f = store.file("learning-curve", "report.md")
    if f is None:
        return []
    out = ["## LG-RHP against the oracle's data: the learning curve", "",
           source("learning-curve", store.manifest("learning-curve"), "From"), ""]
    return out + demote(f.read_text(), 2)[1:] + [""]


def validate_section(store: Store) -> list[str]:
    m = store.manifest("validate")
    out = [
        "## Whole-body validation in PyBullet",
        "",
        source("validate", m, "Talos from"),
        "",
    ]
    rows = store.csv("validate", "summary.csv")
    if rows:
        cols = list(rows[0])
        out += table(cols, [[cell(r[c]) for c in cols] for r in rows]) + [""]
    else:
        out += []
    g = store.manifest("validate-gait")
    out += [source("validate-gait", g, "ANYmal from"), ""]
    f = store.file("validate-gait", "report.md")
    out += (demote(f.read_text(), 2)[1:] + [""]) if f else []
    return out
