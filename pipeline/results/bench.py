"""The benchmark, figure and provenance sections of docs/results.md."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

from pipeline.results.headline import planner_times
from pipeline.results.store import FIGURES, Store, fmt, num, provenance, table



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
        return "; ".join(f"{k} {v:.3f} s" for k, v in planner_times(res)) or _keys(res)
    if name.startswith(("gait_maps_", "gait_map_3d")) and isinstance(res.get("maps"), dict):
        parts = []
        for g, m in sorted(res["maps"].items()):
            acc = m.get("test_accuracy", m.get("accuracy"))
            parts.append(f"{g}: same gait {fmt(100 * num(acc), 0)} %" if acc is not None else g)
        return "; ".join(parts)
    if name.startswith("release_fresh") and isinstance(res.get("summary"), dict):
        return "; ".join(f"{rel}: " + ", ".join(f"{m} {c}" for m, c in release_fresh_counts(modes))
                         for rel, modes in res["summary"].items())
    if name.startswith("solvers") and isinstance(res.get("cases"), dict):
        return "; ".join(f"{case}: " + ", ".join(f"{solver} {solver_loop(loop)}" for solver, loop in solver_loops(d))
                         for case, d in sorted(res["cases"].items())) or _keys(res)
    if name.startswith("sim_") and isinstance(res.get("groups"), dict):
        return "; ".join(sim_group_summary(g, d) for g, d in sorted(res["groups"].items())) or _keys(res)
    if name == "oracle" and isinstance(res.get("oracles"), list):
        return "; ".join(
            f"{o.get('family', '?')}: predict median {1e6 * num(o['predict_single']['median']):.0f} us"
            for o in res["oracles"]
            if isinstance(o.get("predict_single"), dict)
        )
    return _keys(res)


def solver_loops(case: dict) -> list[tuple[str, dict]]:
    """(solver, its RHP-loop summary) of one bench-solvers case: ipopt, fatrop, then each IPOPT variant."""
    loops = [(s, case[f"{s}_rhp"]) for s in ("ipopt", "fatrop") if isinstance(case.get(f"{s}_rhp"), dict)]
    return loops + [(k, v) for k, v in (case.get("ipopt_rhp_variants") or {}).items() if isinstance(v, dict)]


def solver_loop(loop: dict) -> str:
    """"k/n cycles, median T s" of one RHP loop of bench-solvers."""
    median = (loop.get("solve_time") or {}).get("median")
    return (f"{loop.get('cycles_succeeded')}/{loop.get('cycles_planned')} cycles"
            + (f", median {fmt(num(median), 3)} s" if median is not None else ""))


def release_fresh_counts(modes: dict) -> list[tuple[str, str]]:
    """(mode, "large k/n, moderate k/n") of one release in the bench-release summary."""
    out = []
    for mode, d in modes.items():
        lg, md = d.get("large", {}), d.get("moderate", {})
        out.append((mode, f"large {lg.get('crossed', '?')}/{lg.get('terrains', '?')}, "
                          f"moderate {md.get('all_cycles', '?')}/{md.get('terrains', '?')}"))
    return out


def sim_group_summary(group: str, d: dict) -> str:
    """"GROUP: no fall k/n[, past the large slope k/n][, cycles in time k/n]" of one bench-sim group."""
    eps = [e for e in d.get("episodes_detail") or [] if isinstance(e, dict)]
    if not eps:
        return group
    parts = [f"no fall {sum(not e.get('fell') for e in eps)}/{len(eps)}"]
    if any(e.get("large_step") is not None for e in eps):
        parts.append(f"past the large slope {sum(bool(e.get('past_large_slope')) for e in eps)}/{len(eps)}")
    if d.get("cycles_in_time") is not None and d.get("cycles"):
        parts.append(f"cycles in time {d['cycles_in_time']}/{d['cycles']}")
    return f"{group}: " + ", ".join(parts)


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


def _store_name(store: Store) -> str:
    """The store as a reader can find it: its path inside the repository, else only its name (a
    store elsewhere is one machine's folder; the stages' commits below say what built it)."""
    from pipeline.stage_config import REPO_ROOT

    root = Path(store.root).resolve()
    if root.is_relative_to(REPO_ROOT.resolve()):
        return f"Store `{root.relative_to(REPO_ROOT.resolve())}` in the repository"
    return "A store outside the repository"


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
        f"{_store_name(store)} (each stage's LATEST version). Stage manifests record the commit and "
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
