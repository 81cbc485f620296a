"""Published releases on fresh terrains, planned as a user would -> artifacts/bench/release_fresh.json.

    python -m benchmarks.release_fresh --release releases/demo [--release <store>/publish ...]
        [--terrains 12] [--cycles 10] [--modes lg lg-fallback lg-gated lg-gated:random lg-lookahead baseline
        baseline:2] [--jobs 2]
        [--rhp-variant LABEL:key=value[,key=value]]

Terrains: drawn by the project's own sampler (pipeline.terrain.sample_terrain, each family's
ranges) from seeds no config, test or stage uses (`--seed`, one stream per family and index),
with the large slope at a step whose window (thesis ch. 7.4: left at cycle large_step + 2) ends
inside `--cycles`. Every release plans every terrain through `Planner.plan_episode` (its own
formulation, oracle and eq. 26 slack), one episode per mode:
  lg, lg-fallback, lg-gated, lg-lookahead: the release's learned modes (lg-gated needs ensemble oracles);
  lg-gated:random, the control: cycles gated at random at the rate lg-gated gated them in this
  run; baseline: its traditional RHP (the release's prediction steps), baseline:N the same with N
  prediction steps.
Per release and mode: large terrains crossed (every cycle up to the one that leaves the large
patch succeeded and verified), moderate terrains with every cycle planned, the cycles' wall time
(median / p90 over all cycles, failed ones included), and the fallback links used.
`--rhp-variant` plans every release a second time (a third, ...) with its planner's rhp settings
overridden (e.g. `oracle-guess:lg_guess=oracle,lg_retry_cold=false`), in the same run and on the
same terrains; its rows are keyed `<release>+<LABEL>`.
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


RANDOM_GATE = "lg-gated:random"


def parse_mode(mode: str) -> tuple[str, int | None]:
    if mode == RANDOM_GATE:
        return "lg-gated", None
    name, _, ps = mode.partition(":")
    if name not in ("lg", "lg-fallback", "lg-gated", "lg-lookahead", "baseline") or (ps and (name != "baseline" or not ps.isdigit())):
        raise SystemExit(f"--modes: got {mode!r}; allowed: lg, lg-fallback, lg-gated, {RANDOM_GATE}, lg-lookahead, baseline, "
                         f"baseline:N (N prediction steps)")
    return name, int(ps) if ps else None


class RandomGate:
    """The control of lg-gated's spread: the same oracle, but a cycle is gated with probability
    `rate` whatever the members say (drawn from a hash of the inputs, so a rerun gates the same
    cycles). At lg-gated's own gated fraction it says what the spread adds over chance."""

    def __init__(self, network, rate: float):
        self.network, self.rate = network, float(rate)
        self.ensemble_spread = network.ensemble_spread

    def predict(self, X):
        return self.network.predict(X)

    def predict_with_spread(self, X):
        import hashlib

        u = int(hashlib.sha256(np.asarray(X, dtype=np.float64).tobytes()).hexdigest()[:12], 16) / 16 ** 12
        return self.network.predict(X), (np.inf if u < self.rate else -np.inf)


_PLANNERS: dict = {}


def parse_variant(text: str, flag: str = "--rhp-variant") -> tuple[str, dict]:
    """`LABEL:key=value[,key=value]` -> (label, {key: value}); values read as YAML (a list as
    `key=[a, b]`); a malformed one exits naming `flag`."""
    import yaml

    label, _, spec = text.partition(":")
    items, depth, cur = [], 0, ""
    for ch in spec:  # commas inside [...] or {...} belong to a value (a list such as gate_chain)
        depth += (ch in "[{") - (ch in "]}")
        if ch == "," and depth == 0:
            items.append(cur)
            cur = ""
        else:
            cur += ch
    items.append(cur)
    pairs = [kv.partition("=") for kv in items if kv]
    if not label or not label.replace("-", "").replace("_", "").isalnum() or not pairs or any(not k or not e for k, e, _ in pairs):
        raise SystemExit(f"{flag}: got {text!r}; give LABEL:key=value[,key=value] (LABEL letters, digits, - or _)")
    return label, {k.strip(): _number(yaml.safe_load(v)) for k, _, v in pairs}


def _number(v):
    """YAML reads `1e-4` (no dot) as a string: a numeric string becomes the int or float it spells."""
    for kind in (int, float):
        if isinstance(v, str):
            try:
                return kind(v)
            except ValueError:
                pass
    return v


def _planner(release: str, gate_rates: dict | None, variant: tuple | None = None):

    from pipeline.planner import Planner

    key = (release, tuple(sorted((gate_rates or {}).items())), variant and variant[0])
    if key not in _PLANNERS:
        p = Planner.load(release, rhp=variant[1] if variant is not None else None)
        if gate_rates is not None:
            p.oracle.networks = {f: RandomGate(n, gate_rates.get(f, 0.0)) for f, n in p.oracle.networks.items()}
        _PLANNERS[key] = p
    return _PLANNERS[key]


def episode(release: str, terrain, mode: str, cycles: int, gate_rates: dict | None = None,
            variant: tuple | None = None) -> dict:
    """One episode of `mode` on `terrain` through the release's Planner (`lg-gated:random`: its
    oracles wrapped in RandomGate at `gate_rates`, family -> probability; `variant`: (label, rhp
    overrides) applied to the planner's rhp settings)."""
    from pipeline.rhp.records import large_slope_window

    planner = _planner(release, gate_rates if mode == RANDOM_GATE else None, variant)
    name, ps = parse_mode(mode)
    rows = list(planner.plan_episode(terrain, n_cycles=cycles, mode=name, prediction_steps=ps))
    ok = [bool(r.success and r.verified) for r in rows]
    n_ok = next((i for i, v in enumerate(ok) if not v), len(ok))
    win = large_slope_window(terrain.large_step, 1, cycles)  # thesis ch. 7.4: ends at the cycle leaving it
    need = cycles if win is None else win[1] + 1
    return {"release": release, "variant": variant[0] if variant else "", "mode": mode, "terrain_id": terrain.terrain_id, "family": terrain.family,
            "large_step": terrain.large_step, "cycles_planned": len(rows), "cycles_ok": n_ok,
            "crossed": n_ok >= need, "cycle_times": [float(r.solve_time) for r in rows],
            "links": [r.fallback_link for r in rows if r.fallback_link],
            "gated": [bool(r.gated) for r in rows], "oracle_spread": [float(r.oracle_spread) for r in rows],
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
                                         for k in sorted({x for r in f for x in r["links"]})},
                      "cycles": sum(len(r["cycle_times"]) for r in f),
                      "gated_cycles": sum(sum(r.get("gated", [])) for r in f)}
        out.setdefault(rel, {})[mode] = d
    return out


def table(summary: dict) -> str:
    lines = ["| release | mode | large: past the large patch | moderate: every cycle | "
             "large: cycle median / p90 [s], all cycles | cycles gated, large / moderate |",
             "|---|---|---|---|---|---|"]
    for rel, modes in summary.items():
        for mode, d in modes.items():
            ct = d["large"]["cycle_time_s_all_cycles"]
            gated = " / ".join(f"{d[f].get('gated_cycles', 0)}/{d[f].get('cycles', 0)}" for f in ("large", "moderate"))
            lines.append(f"| {rel} | {mode} | {d['large']['crossed']}/{d['large']['terrains']} | "
                         f"{d['moderate']['all_cycles']}/{d['moderate']['terrains']} | "
                         f"{ct['median'] or float('nan'):.3f} / {ct['p90'] or float('nan'):.3f} | "
                         f"{gated if mode.startswith('lg-gated') else '-'} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--release", action="append", required=True, help="release folder or publish artifact (repeatable)")
    ap.add_argument("--terrains", type=int, default=12, help="fresh terrains per family")
    ap.add_argument("--cycles", type=int, default=10)
    ap.add_argument("--seed", type=int, default=DEFAULT_SEED)
    ap.add_argument("--modes", nargs="+", default=["lg", "lg-fallback", "lg-gated", RANDOM_GATE, "lg-lookahead",
                                                   "baseline", "baseline:2"],
                    help="lg-gated modes run only for releases whose oracles are ensembles")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--rhp-variant", action="append", default=[], metavar="LABEL:key=value[,key=value]",
                    help="also plan every release with these rhp settings (repeatable; rows keyed <release>+LABEL)")
    ap.add_argument("--out", default="artifacts/bench/release_fresh.json")
    a = ap.parse_args(argv)
    if a.terrains < 1 or a.cycles < 5:
        raise SystemExit(f"--terrains >= 1 and --cycles >= 5 (the large window needs 5); got {a.terrains}, {a.cycles}")
    for m in a.modes:
        parse_mode(m)
    variants = [None] + [parse_variant(v) for v in a.rhp_variant]
    if len({v[0] for v in variants[1:]}) != len(variants) - 1:
        raise SystemExit(f"--rhp-variant: two variants share a label ({[v[0] for v in variants[1:]]})")
    from dataclasses import replace

    from pipeline.checks import ConfigError
    from pipeline.planner import Planner
    from pipeline.rhp.loop import RELEASED_KEYS

    names, info, gated_ok = {}, {}, {}
    for rel in a.release:  # every hash checked before any work
        p = Planner.load(rel)
        man = p.manifest
        names[rel] = man.get("name") or Path(rel).name
        info[names[rel]] = {k: man.get(k) for k in ("created_at", "git", "lineage")}
        gated_ok[rel] = p.oracle is not None and all(
            getattr(p.oracle.network_for(f), "ensemble_spread", None) is not None for f in p.oracle.families)
        if not gated_ok[rel] and any(m.startswith("lg-gated") for m in a.modes):
            print(f"release {names[rel]}: its oracles are single networks; lg-gated modes skipped", file=sys.stderr)
        for v in variants[1:]:  # a bad key or value fails here, naming it, before any work
            unknown = sorted(set(v[1]) - set(RELEASED_KEYS))
            if unknown:
                raise SystemExit(f"--rhp-variant {v[0]}: rhp.{unknown[0]}: not a planner setting; "
                                 f"allowed: {list(RELEASED_KEYS)}")
            try:
                replace(p.rcfg, **v[1])
            except (ConfigError, TypeError) as e:
                raise SystemExit(f"--rhp-variant {v[0]}: {e}") from None
    if len(set(names.values())) != len(names):
        raise SystemExit(f"--release: two releases share a name ({sorted(names.values())}); publish them under their own")
    if RANDOM_GATE in a.modes and "lg-gated" not in a.modes:
        raise SystemExit(f"--modes: {RANDOM_GATE} gates at lg-gated's measured rate; give lg-gated too")
    terrains = fresh_terrains(a.terrains, a.cycles, a.seed)
    from joblib import Parallel, delayed
    from tqdm import tqdm

    def run(jobs, desc):
        return list(tqdm(Parallel(n_jobs=a.jobs, return_as="generator")(
            delayed(episode)(rel, t, m, a.cycles, rates.get((rel, v and v[0])), v) for rel, v, t, m in jobs),
            total=len(jobs), desc=desc, file=sys.stderr))

    def key(rel, label):  # the release's name (the JSON names no local path), + the variant's label
        return names[rel] + (f"+{label}" if label else "")

    rates: dict = {}
    rows = run([(rel, v, t, m) for rel in a.release for v in variants for t in terrains for m in a.modes
                if m != RANDOM_GATE and (gated_ok[rel] or m != "lg-gated")], "episodes")
    if RANDOM_GATE in a.modes:  # the control second: at the rate lg-gated gated each family's cycles
        for rel, v in ((r, v) for r in a.release if gated_ok[r] for v in variants):
            g = [r for r in rows if r["release"] == rel and r["variant"] == (v[0] if v else "") and r["mode"] == "lg-gated"]
            rates[rel, v and v[0]] = {f: sum(sum(r["gated"]) for r in g if r["family"] == f) /
                                      max(1, sum(len(r["gated"]) for r in g if r["family"] == f)) for f in FAMILIES}
        rows += run([(rel, v, t, RANDOM_GATE) for rel in a.release if gated_ok[rel] for v in variants
                     for t in terrains], "control episodes")
    for r in rows:
        r["release"] = key(r["release"], r["variant"])
    summary = summarise(rows)
    results = {"releases": info, "seed": a.seed, "terrains_per_family": a.terrains, "cycles": a.cycles,
               "modes": a.modes, "rhp_variants": {lab: ov for lab, ov in variants[1:]},
               "random_gate_rates": {key(*k): v for k, v in rates.items()}, "summary": summary,
               "episodes": rows, "table_md": table(summary)}
    out = Path(a.out)
    path = write_bench(out.stem, results, out.parent)
    print(results["table_md"])
    print(f"machine: {machine_info()['cpu']}; wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
