"""Published releases on fresh terrains, planned as a user would -> artifacts/bench/release_fresh.json.

    python -m benchmarks.release_fresh --release releases/demo [--release <store>/publish ...]
        [--terrains 12] [--cycles 10] [--modes lg lg-fallback baseline baseline:2] [--jobs 2]

Terrains: drawn by the project's own sampler (pipeline.terrain.sample_terrain, each family's
ranges) from seeds no config, test or stage uses (`--seed`, one stream per family and index),
with the large slope at a step whose window (thesis ch. 7.4: left at cycle large_step + 2) ends
inside `--cycles`. Every release plans every terrain through `Planner.plan_episode` (its own
formulation, oracle and eq. 26 slack), one episode per mode:
  lg, lg-fallback: the release's learned modes; baseline: its traditional RHP (the release's
  prediction steps), baseline:N the same with N prediction steps.
Per release and mode: large terrains crossed (every cycle up to the one that leaves the large
patch succeeded and verified), moderate terrains with every cycle planned, the cycles' wall time
(median / p90 over all cycles, failed ones included), and the fallback links used.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from benchmarks.common import machine_info, stats, write_bench

FAMILIES = ("moderate", "large")
DEFAULT_SEED = 20261224  # used by nothing else in the project


def fresh_terrains(n: int, cycles: int, seed: int, n_steps: int | None = None) -> list:
    """`n` terrains per family; the large slope at step 2..cycles-3, so its window fits."""
    from pipeline.terrain import TerrainConfig, sample_terrain

    n_steps = n_steps or cycles + 4  # the oracle's 4-patch preview / a 3-step horizon past the last cycle
    tc = TerrainConfig(counts={"moderate": 1, "large": 1}, n_steps=n_steps, large_first_step=2,
                       large_last_step=cycles - 3)
    return [sample_terrain(tc, fam, f"fresh-{fam}-{i:03d}", np.random.default_rng([seed, k, i]))
            for k, fam in enumerate(FAMILIES) for i in range(n)]


def parse_mode(mode: str) -> tuple[str, int | None]:
    name, _, ps = mode.partition(":")
    if name not in ("lg", "lg-fallback", "baseline") or (ps and (name != "baseline" or not ps.isdigit())):
        raise SystemExit(f"--modes: got {mode!r}; allowed: lg, lg-fallback, baseline, baseline:N (N prediction steps)")
    return name, int(ps) if ps else None


_PLANNERS: dict = {}


def episode(release: str, terrain, mode: str, cycles: int) -> dict:
    """One episode of `mode` on `terrain` through the release's Planner."""
    from pipeline.planner import Planner
    from pipeline.rhp.records import large_slope_window

    if release not in _PLANNERS:
        _PLANNERS[release] = Planner.load(release)
    planner = _PLANNERS[release]
    name, ps = parse_mode(mode)
    rows = list(planner.plan_episode(terrain, n_cycles=cycles, mode=name, prediction_steps=ps))
    ok = [bool(r.success and r.verified) for r in rows]
    n_ok = next((i for i, v in enumerate(ok) if not v), len(ok))
    win = large_slope_window(terrain.large_step, 1, cycles)  # thesis ch. 7.4: ends at the cycle leaving it
    need = cycles if win is None else win[1] + 1
    return {"release": release, "mode": mode, "terrain_id": terrain.terrain_id, "family": terrain.family,
            "large_step": terrain.large_step, "cycles_planned": len(rows), "cycles_ok": n_ok,
            "crossed": n_ok >= need, "cycle_times": [float(r.solve_time) for r in rows],
            "links": [r.fallback_link for r in rows if r.fallback_link],
            "failed_status": next((r.status for r in rows if not (r.success and r.verified)), "")}


def summarise(rows: list) -> dict:
    out = {}
    for (rel, mode) in sorted({(r["release"], r["mode"]) for r in rows}):
        sel = [r for r in rows if r["release"] == rel and r["mode"] == mode]
        d = {}
        for fam in FAMILIES:
            f = [r for r in sel if r["family"] == fam]
            key = "crossed" if fam == "large" else "all_cycles"
            d[fam] = {key: int(sum(r["crossed"] for r in f)), "terrains": len(f),
                      "cycle_time_s_all_cycles": stats([t for r in f for t in r["cycle_times"]]),
                      "fallback_links": {k: sum(r["links"].count(k) for r in f)
                                         for k in sorted({x for r in f for x in r["links"]})}}
        out.setdefault(rel, {})[mode] = d
    return out


def table(summary: dict) -> str:
    lines = ["| release | mode | large: past the large patch | moderate: every cycle | "
             "large: cycle median / p90 [s], all cycles |",
             "|---|---|---|---|---|"]
    for rel, modes in summary.items():
        for mode, d in modes.items():
            ct = d["large"]["cycle_time_s_all_cycles"]
            lines.append(f"| {rel} | {mode} | {d['large']['crossed']}/{d['large']['terrains']} | "
                         f"{d['moderate']['all_cycles']}/{d['moderate']['terrains']} | "
                         f"{ct['median'] or float('nan'):.3f} / {ct['p90'] or float('nan'):.3f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--release", action="append", required=True, help="release folder or publish artifact (repeatable)")
    ap.add_argument("--terrains", type=int, default=12, help="fresh terrains per family")
    ap.add_argument("--cycles", type=int, default=10)
    ap.add_argument("--seed", type=int, default=DEFAULT_SEED)
    ap.add_argument("--modes", nargs="+", default=["lg", "lg-fallback", "baseline", "baseline:2"])
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--out", default="artifacts/bench/release_fresh.json")
    a = ap.parse_args(argv)
    if a.terrains < 1 or a.cycles < 5:
        raise SystemExit(f"--terrains >= 1 and --cycles >= 5 (the large window needs 5); got {a.terrains}, {a.cycles}")
    for m in a.modes:
        parse_mode(m)
    from pipeline.planner import Planner

    names, info = {}, {}
    for rel in a.release:  # every hash checked before any work
        man = Planner.load(rel).manifest
        names[rel] = man.get("name") or Path(rel).name
        info[names[rel]] = {k: man.get(k) for k in ("created_at", "git", "lineage")}
    if len(set(names.values())) != len(names):
        raise SystemExit(f"--release: two releases share a name ({sorted(names.values())}); publish them under their own")
    terrains = fresh_terrains(a.terrains, a.cycles, a.seed)
    jobs = [(rel, t, m) for rel in a.release for t in terrains for m in a.modes]
    from joblib import Parallel, delayed
    from tqdm import tqdm

    rows = list(tqdm(Parallel(n_jobs=a.jobs, return_as="generator")(delayed(episode)(rel, t, m, a.cycles)
                                                                    for rel, t, m in jobs),
                     total=len(jobs), desc="episodes", file=sys.stderr))
    for r in rows:  # keyed by the release's name: the JSON names no local path
        r["release"] = names[r["release"]]
    summary = summarise(rows)
    results = {"releases": info, "seed": a.seed, "terrains_per_family": a.terrains, "cycles": a.cycles,
               "modes": a.modes, "summary": summary, "episodes": rows, "table_md": table(summary)}
    out = Path(a.out)
    path = write_bench(out.stem, results, out.parent)
    print(results["table_md"])
    print(f"machine: {machine_info()['cpu']}; wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
