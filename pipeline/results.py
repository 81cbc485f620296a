"""docs/results.md, rendered from an artifact store and the bench JSON (``make results``).

    python -m pipeline.results [--out docs/results.md] [--bench DIR] [--readme README.md]
                               [--link-prefix ../artifacts] [key=value ...]

Reads each stage's LATEST artifact (``<store>/<stage>/LATEST``, see pipeline.artifacts.store):
rhp-report's success.csv / timing.csv / lg_timing.csv (thesis Tables 2-5, the thesis's numbers
are columns of those tables), augment's table6.md, train-oracle's and gait-map's manifest
metrics, evaluate's and validate-gait's report.md, validate's summary.csv, and every
``<bench>/*.json`` (artifacts/bench/ by default). Nothing is typed in: a table whose source is
missing says so. Every section names the artifact version, commit and date it came from. With
``--readme``, the block between ``<!-- results:begin -->`` and ``<!-- results:end -->`` of that
file is replaced by the headline table. Only the standard library: it runs wherever the store is.
"""

from __future__ import annotations

import csv
import json
import math
import os
import platform
import re
import sys
from datetime import datetime, timezone
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
BEGIN, END = "<!-- results:begin -->", "<!-- results:end -->"

# thesis Table 4 (LG-RHP, moderate / large): solve time mean, std; time budget mean, std [s]
THESIS_TABLE4 = {"moderate": (0.37, 0.19, 1.97, 0.23), "large": (0.36, 0.23, 2.01, 0.48)}
# thesis Table 7 (2-D, gait map + region-mean warm start): TO solve time [s]
THESIS_TABLE7_WARM = 0.115
FIGURES = {  # stage -> figure files linked when present (glob patterns)
    "rhp-report": ("episode.png", "solve_time_vs_budget.png", "augment_success_per_iteration.png"),
    "evaluate": ("gait_times.png",),
    "gait-map": ("gait_map_*.png", "reliability_*.png"),
    "terrains": ("terrains.png",),
    "train-oracle": ("*.png",),
}


# --- reading the store ---------------------------------------------------------------------------
class Store:
    """The LATEST artifact of each stage of a store folder (read-only; missing stages are None)."""

    def __init__(self, root: Path, link_prefix: str | None = None):
        self.root = Path(root)
        self.link_prefix = link_prefix

    def latest(self, stage: str) -> Path | None:
        f = self.root / stage / "LATEST"
        if not f.is_file():
            return None
        p = self.root / stage / f.read_text().strip()
        return p if (p / "manifest.json").is_file() else None

    def manifest(self, stage: str) -> dict | None:
        p = self.latest(stage)
        if p is None:
            return None
        try:
            return json.loads((p / "manifest.json").read_text())
        except (OSError, ValueError):
            return None

    def file(self, stage: str, name: str) -> Path | None:
        p = self.latest(stage)
        return p / name if p is not None and (p / name).is_file() else None

    def csv(self, stage: str, name: str) -> list[dict] | None:
        f = self.file(stage, name)
        if f is None:
            return None
        with open(f, newline="") as fh:
            return list(csv.DictReader(fh))

    def link(self, path: Path, out_dir: Path) -> str:
        """A markdown link target for a file of the store, from the folder of the rendered file."""
        if self.link_prefix is not None:
            return f"{self.link_prefix.rstrip('/')}/{path.relative_to(self.root).as_posix()}"
        return os.path.relpath(path, out_dir)


def source(stage: str, m: dict | None, what: str = "From") -> str:
    """'From `stage` <provenance>.' or, for a stage the store lacks, that it is not built."""
    return (
        f"{what} `{stage}` {provenance(m)}." if m else f"{what} `{stage}`: not built in this store."
    )


def provenance(m: dict | None) -> str:
    """'version v, commit c (dirty), 2026-12-23 17:02 UTC' of a manifest."""
    if not m:
        return "not built"
    git = m.get("git") or {}
    commit = str(git.get("commit") or "?")[:8] + ("+dirty" if git.get("dirty") else "")
    when = str(m.get("created_at", ""))[:16].replace("T", " ")
    return f"`{m.get('version', '?')}`, commit {commit}, {when} UTC"


# --- formatting ----------------------------------------------------------------------------------
def num(x) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return math.nan
    return v


def fmt(x, digits: int = 1, unit: str = "") -> str:
    v = num(x)
    return "-" if math.isnan(v) else f"{v:.{digits}f}{unit}"


def beside(ours, thesis, digits: int = 1) -> str:
    """'ours (thesis t)', or ours alone where the thesis gives no number."""
    t = num(thesis)
    return fmt(ours, digits) + ("" if math.isnan(t) else f" ({fmt(t, digits)})")


def table(header: list[str], rows: list[list]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)] + [
        "| " + " | ".join(str(c) for c in r) + " |" for r in rows
    ]


def demote(markdown: str, levels: int = 2) -> list[str]:
    """A stage's report.md inside this document: its headings `levels` deeper."""
    return [
        ("#" * levels + line) if line.startswith("#") else line for line in markdown.splitlines()
    ]


# --- sections ------------------------------------------------------------------------------------
def _success_rows(store: Store) -> list[dict]:
    return store.csv("rhp-report", "success.csv") or []


def _pick(rows, family, method, ps, evaluated_on=None) -> dict | None:
    for r in rows:
        if (r["family"], r["method"], str(r["prediction_steps"])) == (family, method, str(ps)) and (
            evaluated_on is None or r["evaluated_on"] == evaluated_on
        ):
            return r
    return None


def headline(store: Store, bench: dict) -> list[list[str]]:
    """[result, ours, thesis, source] rows of the numbers a reader asks for first."""
    rows = []
    succ = _success_rows(store)

    def ep(family, method, ps, ev=None, key="ep_success_offline"):
        r = _pick(succ, family, method, ps, ev)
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
    ):
        ours, th, n = ep(fam, method, ps, ev)
        if ours is not None:
            rows.append([label, f"{fmt(ours)} ({n} episodes)", fmt(th), "Tables 2 / 5"])
    r = _pick(succ, "moderate", "baseline", 1)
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
    ev = _evaluate_summary(store)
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
    pl = bench.get("planner", {}).get("results", {})
    if pl:
        rows.append(
            [
                "planner (demo release): " + ", ".join(k for k, _ in _planner_times(pl)) + " [s]",
                " / ".join(fmt(v, 3) for _, v in _planner_times(pl)),
                "-",
                "bench-planner",
            ]
        )
    return rows


def _planner_times(res: dict) -> list[tuple[str, float]]:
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


def _evaluate_summary(store: Store) -> dict | None:
    f = store.file("evaluate", "summary.json")
    try:
        return json.loads(f.read_text()) if f else None
    except ValueError:
        return None


def rhp_section(store: Store) -> list[str]:
    m = store.manifest("rhp-report")
    out = [
        "## Receding-horizon planning (thesis Tables 2-5)",
        "",
        source("rhp-report", m, "From"),
        "",
    ]
    succ = _success_rows(store)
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
            "Solve time of the converged, budgeted cycles (thesis Table 3), mean +/- std and median [s]:",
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
        out += table(cols, [[_cell(r[c]) for c in cols] for r in rows]) + [""]
    else:
        out += []
    g = store.manifest("validate-gait")
    out += [source("validate-gait", g, "ANYmal from"), ""]
    f = store.file("validate-gait", "report.md")
    out += (demote(f.read_text(), 2)[1:] + [""]) if f else []
    return out


def _cell(v: str) -> str:
    """A CSV cell for a table: numbers rounded, text as it is."""
    try:
        x = float(v)
    except ValueError:
        return v
    return v if x.is_integer() and "." not in v else f"{x:.3g}"


def load_bench(folder: Path) -> dict:
    out = {}
    for f in sorted(Path(folder).glob("*.json")) if Path(folder).is_dir() else []:
        try:
            d = json.loads(f.read_text())
        except (OSError, ValueError):
            continue
        if isinstance(d, dict) and "results" in d:
            out[f.stem] = dict(d, path=f)
    return out


def bench_section(bench: dict, out_dir: Path, store: Store | None = None) -> list[str]:
    out = [
        "## Benchmarks (artifacts/bench/)",
        "",
        "Each benchmark's JSON records the machine it ran on and the commit; the full numbers are in "
        "the file.",
        "",
    ]
    if not bench:
        return out + ["No benchmark JSON found: `make bench` writes them.", ""]
    rows = []
    for name, d in sorted(bench.items()):
        mach = d.get("machine") or {}
        git = d.get("git") or {}
        rows.append(
            [
                f"[{name}]({_bench_link(d['path'], out_dir, store)})",
                str(d.get("created_at", ""))[:10],
                str(git.get("commit") or "?")[:8] + ("+dirty" if git.get("dirty") else ""),
                f"{mach.get('cores', '?')} cores, {mach.get('cpu', '?')}",
                bench_summary(name, d["results"]),
            ]
        )
    return out + table(["benchmark", "date", "commit", "machine", "headline"], rows) + [""]


def _bench_link(path: Path, out_dir: Path, store: Store | None) -> str:
    """Through the store's link prefix when the bench folder is the store's, else relative."""
    if store is not None and store.link_prefix is not None and Path(path).is_relative_to(store.root):
        return store.link(Path(path), out_dir)
    return os.path.relpath(path, out_dir)


def bench_summary(name: str, res: dict) -> str:
    """One line of a bench's results where its layout is known; else its top-level keys."""
    if name == "planner":
        return "; ".join(f"{k} {v:.3f} s" for k, v in _planner_times(res)) or _keys(res)
    if name.startswith(("gait_maps_", "gait_map_3d")) and isinstance(res.get("maps"), dict):
        parts = []
        for g, m in sorted(res["maps"].items()):
            acc = m.get("test_accuracy", m.get("accuracy"))
            parts.append(f"{g}: same gait {fmt(100 * num(acc), 0)} %" if acc is not None else g)
        return "; ".join(parts)
    if name == "oracle" and isinstance(res.get("oracles"), list):
        return "; ".join(
            f"{o.get('family', '?')}: predict median {1e6 * num(o['predict_single']['median']):.0f} us"
            for o in res["oracles"]
            if isinstance(o.get("predict_single"), dict)
        )
    return _keys(res)


def _keys(res) -> str:
    keys = list(res)[:6] if isinstance(res, dict) else []
    return (
        "keys: "
        + ", ".join(f"`{k}`" for k in keys)
        + (" ..." if isinstance(res, dict) and len(res) > 6 else "")
    )


def figures_section(store: Store, out_dir: Path) -> list[str]:
    out = ["## Figures", ""]
    found = []
    for stage, patterns in FIGURES.items():
        p = store.latest(stage)
        if p is None:
            continue
        for pat in patterns:
            for f in sorted(p.glob(pat)):
                found.append(f"- `{stage}`: [{f.name}]({store.link(f, out_dir)})")
    return out + (found or ["None: the store has no figures yet."]) + [""]


def provenance_section(store: Store, bench: dict, stages: list[str]) -> list[str]:
    rows, total = [], 0.0
    for s in stages:
        m = store.manifest(s)
        if m is None:
            continue
        wall = num(m.get("wall_s"))
        total += 0.0 if math.isnan(wall) else wall
        rows.append([s, provenance(m), fmt(wall, 0)])
    out = [
        "## Where these numbers come from",
        "",
        f"Store `{store.root}` (each stage's LATEST version). Stage manifests record the commit and "
        "date; the machine and its load are not recorded per stage, so the render's own machine is given "
        "below, and every benchmark names its machine.",
        "",
    ]
    if rows:
        out += table(["stage", "version, commit, date", "compute wall [s]"], rows)
        out += [
            "",
            f"Sum of the stages' compute wall time: {total / 60:.1f} min (cache hits and setup not "
            "included).",
            "",
        ]
    else:
        out += ["No stage is published in this store.", ""]
    return out


STAGES = (
    "terrains",
    "kinematics",
    "rollouts",
    "ground-truth",
    "oracle-dataset",
    "train-oracle",
    "augment",
    "lg-rollouts",
    "rhp-report",
    "gait-tasks",
    "gait-search",
    "gait-map",
    "publish",
    "evaluate",
    "validate",
    "validate-gait",
)


def render(
    store_root: Path,
    bench_dir: Path,
    out: Path,
    link_prefix: str | None = None,
    now: datetime | None = None,
) -> tuple[str, list[list[str]]]:
    """The text of docs/results.md and its headline rows."""
    store = Store(store_root, link_prefix)
    bench = load_bench(bench_dir)
    out_dir = Path(out).resolve().parent
    now = now or datetime.now(timezone.utc)
    try:
        load = " / ".join(f"{float(x):.2f}" for x in Path("/proc/loadavg").read_text().split()[:3])
    except (OSError, ValueError):
        load = "unknown"
    head = headline(store, bench)
    lines = [
        "# Results",
        "",
        "<!-- generated by `make results` (python -m pipeline.results); edits are overwritten -->",
        "",
        f"Rendered {now:%Y-%m-%d %H:%M} UTC on {platform.node() or 'this machine'} ({os.cpu_count()} cores, "
        f"load average {load} at render time). Thesis numbers (Tables 2-8) are in brackets or their own "
        "column; the thesis ran 3852 + 6245 terrains with KNITRO, the demo experiment runs 40 + 40. "
        "Dated history of the measurements: [history.md](history.md).",
        "",
        "## Headline",
        "",
    ]
    lines += (
        table(["result", "ours", "thesis", "source"], head) if head else ["Nothing built yet."]
    ) + [""]
    lines += provenance_section(store, bench, list(STAGES))
    lines += (
        rhp_section(store) + diagnosis_section(store) + augment_section(store) + gait_section(store)
        + evaluate_section(store)
    )
    lines += (
        validate_section(store) + bench_section(bench, out_dir, store) + figures_section(store, out_dir)
    )
    return "\n".join(lines).rstrip() + "\n", head


def update_readme(
    readme: Path, head: list[list[str]], results_link: str = "docs/results.md"
) -> bool:
    """Replace the README's results block by the headline table; False when it has no markers."""
    if not readme.is_file():
        return False
    text = readme.read_text()
    if BEGIN not in text or END not in text:
        return False
    rows = [r[:3] for r in head[:8]]
    block = table(["result", "ours", "thesis"], rows) if rows else ["No results rendered yet."]
    block += [
        "",
        f"All tables, where each number comes from, and the figures: [{results_link}]({results_link}).",
    ]
    new = re.sub(
        re.escape(BEGIN) + ".*?" + re.escape(END),
        lambda _: "\n".join([BEGIN, *block, END]),
        text,
        flags=re.S,
    )
    readme.write_text(new)
    return True


def main(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(
        prog="python -m pipeline.results",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--out", default=str(REPO / "docs" / "results.md"))
    ap.add_argument("--bench", default=None, help="bench JSON folder (default: <store>/bench)")
    ap.add_argument("--readme", default=None, help="also update this file's results block")
    ap.add_argument(
        "--link-prefix",
        default=None,
        help="link store files as PREFIX/<stage>/<version>/<file> (default: relative paths)",
    )
    ap.add_argument(
        "overrides", nargs="*", help="config overrides; paths.artifacts=DIR picks the store"
    )
    a = ap.parse_args(argv)
    store_root = REPO / "artifacts"
    for o in a.overrides:
        if o.startswith("paths.artifacts="):
            store_root = Path(o.split("=", 1)[1])
            store_root = store_root if store_root.is_absolute() else REPO / store_root
    out = Path(a.out)
    text, head = render(
        store_root, Path(a.bench) if a.bench else store_root / "bench", out, a.link_prefix
    )
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    print(out)
    if a.readme and not update_readme(Path(a.readme), head):
        print(
            f"warning: {a.readme} has no {BEGIN} ... {END} block; left unchanged", file=sys.stderr
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
