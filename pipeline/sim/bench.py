"""`make bench-sim`: falls, tracking and simulation speed of Talos walking planned episodes (issue 13).

Plans: baseline (`rollouts`) and LG-RHP (`lg-rollouts`: `lg`, `lg-fallback`) episodes read from a
published artifact store (`--plans`, e.g. artifacts/ after `make all`), per family the first
`--episodes` by terrain id; flat plans (the rollouts stage has none) are solved here with the real
RHP (baseline, 1 prediction step, N_k 6). Each episode is simulated in DIRECT mode, in this one
process (one core), at every rate of `--control-rates` (same episodes, same run: the 1 kHz vs
500 Hz comparison). Writes artifacts/bench/sim.json (machine, git commit, packages included).

`--replan key=value[,key=value]`: the baseline episodes are also re-solved on the same terrains
with these formulation overrides (the published rollouts' config, polytopes and robot otherwise;
e.g. `lateral_patch_margin=0.05`, ours) and simulated as method `baseline[key=value]`, beside
the published plans. Repeat `--replan` to compare several override sets in the same run.

    python -m pipeline.sim.bench --plans artifacts [--episodes 5] [--max-cycles -1] [--control-rates 1000,500]
"""
from __future__ import annotations

import argparse
import glob
import time
from pathlib import Path

import numpy as np

from pipeline.bench import stats, write_bench

METRICS = ("fell", "fall_reason", "fall_time", "body_contact", "body_contact_detail", "success", "com_rms", "com_max", "L_rms", "steps_landed",
           "steps_planned", "landing_error_max", "slip_max", "torque_ratio_max", "torque_ratio_joint",
           "friction_violation_fraction", "real_time_factor", "qp_failures", "sim_time")


def _flat_plans(n: int, cycles: int, seed: int):
    from pipeline.formulations.centroidal import FormulationConfig
    from pipeline.kinematics import default_polytopes
    from pipeline.rhp.loop import RHPConfig, run_episode
    from pipeline.robots import talos_robot_model
    from pipeline.solvers import SolverConfig
    from pipeline.terrain import TerrainConfig, sample_terrain

    out = []
    for i in range(n):
        terr = sample_terrain(TerrainConfig(counts={"flat": 1}, n_steps=cycles + 2), "flat", f"flat-b{i}",
                              np.random.default_rng(seed + i))
        _, _, trajs = run_episode(terr, RHPConfig(method="baseline", prediction_steps=1, max_cycles=cycles),
                                  FormulationConfig(knots_per_phase=6), SolverConfig(), talos_robot_model(),
                                  default_polytopes())
        if trajs:
            out.append(("baseline", "flat", terr, trajs))
    return out


def _published_plans(root: str, families, methods, n: int, max_cycles: int, split: str = "test"):
    """(method, family, terrain, trajectory rows) from the newest published rollouts / lg-rollouts,
    episodes of `split` (test: the held-out terrains, as `rollouts` plans them; lg-rollouts also
    holds train terrains) or all."""
    import pandas as pd

    from pipeline.terrain import terrain_from_rows

    def newest(stage):
        dirs = sorted(glob.glob(f"{root}/{stage}/*/trajectories.parquet") if stage != "terrains" else
                      glob.glob(f"{root}/{stage}/*/patches.parquet"), key=lambda p: Path(p).stat().st_mtime)
        return Path(dirs[-1]).parent if dirs else None

    tdir = newest("terrains")
    if tdir is None:
        raise SystemExit(f"--plans {root}: no published terrains (run `make all` or pass another store)")
    patches = pd.read_parquet(tdir / "patches.parquet")
    out, sources = [], {}
    for stage in ("rollouts", "lg-rollouts"):
        d = newest(stage)
        if d is None:
            print(f"{stage}: not published under {root}; skipped", flush=True)
            continue
        sources[stage] = str(d)
        eps = pd.read_parquet(d / "episodes.parquet")
        if split != "all":
            eps = eps[eps.split == split]
        trs = pd.read_parquet(d / "trajectories.parquet")
        for (method, fam), g in eps[eps.method.isin(methods) & eps.family.isin(families)].sort_values(
                "terrain_id").groupby(["method", "family"]):
            ps = int(g.prediction_steps.min())  # baseline: 1 prediction step (thesis default); LG: 0
            g = g[g.prediction_steps == ps]
            k = 0
            for tid in g.terrain_id:
                tr = trs[(trs.terrain_id == tid) & (trs.method == method)
                         & (trs.prediction_steps == ps)].sort_values("cycle")
                if max_cycles > 0:
                    tr = tr[tr.cycle < max_cycles]
                if tr.empty:
                    continue
                terr = terrain_from_rows(patches[patches.terrain_id == tid].to_dict("records"))
                out.append((method, fam, terr, tr.to_dict("records")))
                k += 1
                if k >= n:
                    break
    return out, sources


def parse_overrides(text: str) -> dict:
    """'a=0.05,b=true,c=[0.7,0.85],robot.foot_length=0.19' -> {'a': 0.05, 'b': True, 'c': [0.7, 0.85],
    'robot.foot_length': 0.19}: keys are FormulationConfig fields, or RobotModel fields after
    `robot.` (the planner's contact rectangle, mass); checked before any work."""
    import dataclasses
    import re

    import yaml

    from pipeline.checks import ConfigError
    from pipeline.formulations.centroidal import FormulationConfig
    from pipeline.robots.talos import RobotModel

    fields = {f.name for f in dataclasses.fields(FormulationConfig)}
    robot_fields = {"robot." + f.name for f in dataclasses.fields(RobotModel) if f.type in ("float", float)}
    out = {}
    for item in filter(None, (t.strip() for t in re.split(r",(?![^\[]*\])", text))):  # not inside [...]
        key, eq, value = item.partition("=")
        if not eq or key not in fields | robot_fields:
            raise ConfigError(f"--replan: {item!r} is not key=value with key a formulation field or robot.<field>; "
                              f"allowed keys: {', '.join(sorted(fields | robot_fields))}")
        out[key] = yaml.safe_load(value)
        if key in robot_fields and not (isinstance(out[key], (int, float)) and out[key] > 0):
            raise ConfigError(f"--replan: {key} must be a positive number; got {value!r}")
    FormulationConfig(**{k: v for k, v in out.items() if k in fields})  # range checks before any work
    return out


def _replanned(root: str, sources: dict, plans: list, overrides: dict) -> list:
    """The published baseline episodes re-solved with formulation `overrides` (same terrains,
    config, polytopes and robot as the rollouts artifact)."""
    import json

    import pandas as pd

    from pipeline.rhp.rollout import rollout_episode_task

    rdir = Path(sources["rollouts"])
    man = json.loads((rdir / "manifest.json").read_text())
    kdir = Path(root) / "kinematics" / man["inputs"]["kinematics"]
    poly_rows = pd.read_parquet(kdir / "polytopes.parquet").to_dict("records")  # rollout tasks take rows
    robot = json.loads((kdir / "robot.json").read_text())
    robot.update({k[len("robot."):]: v for k, v in overrides.items() if k.startswith("robot.")})
    form = {k: v for k, v in overrides.items() if not k.startswith("robot.")}
    patches = pd.read_parquet(Path(root) / "terrains" / man["inputs"]["terrains"] / "patches.parquet")
    cfg = man["config"]
    label = "baseline[" + ",".join(f"{k}={v}" for k, v in overrides.items()) + "]"
    out = []
    for method, fam, terr, trajs in plans:
        if method != "baseline":
            continue
        task = {"patches": patches[patches.terrain_id == terr.terrain_id].to_dict("records"),
                "method": "baseline", "prediction_steps": int(trajs[0]["prediction_steps"]),
                "rhp": {**cfg["rhp"], "max_cycles": len(trajs)}, "formulation": {**cfg["formulation"], **form},
                "solver": cfg["solver"], "polytopes": poly_rows,
                "robot": robot, "terrain_id": terr.terrain_id, "family": fam}
        res = rollout_episode_task(task)
        print(f"{label} {fam} {terr.terrain_id}: {len(res['trajectories'])} executed cycles "
              f"(published {len(trajs)})", flush=True)
        if res["trajectories"]:
            out.append((label, fam, terr, res["trajectories"]))
    return out


def main(argv=None) -> int:
    from pipeline.sim.episode import SimConfig, simulate_episode
    from pipeline.sim.plan import plan_from_rows

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=None, help="a path ending in sim.json (default artifacts/bench/sim.json)")
    ap.add_argument("--plans", default="artifacts", help="artifact store with published rollouts / lg-rollouts")
    ap.add_argument("--episodes", type=int, default=5, help="per method and family")
    ap.add_argument("--max-cycles", type=int, default=-1, help="executed cycles simulated per episode (-1: all)")
    ap.add_argument("--flat", type=int, default=2, help="flat episodes solved here (max-cycles cycles; 4 with -1)")
    ap.add_argument("--control-rates", default="1000,500")
    ap.add_argument("--families", default="flat,moderate,large")
    ap.add_argument("--methods", default="baseline,baseline-wb,lg,lg-fallback")
    ap.add_argument("--replan", action="append", default=[],
                    help="formulation overrides key=value[,...]: baseline re-solved with them (repeatable)")
    ap.add_argument("--replan-only", action="store_true", help="simulate only the re-solved plans")
    ap.add_argument("--split", default="test", choices=("test", "train", "all"),
                    help="terrain split of the published episodes (test: held out, as rollouts plans them)")
    args = ap.parse_args(argv)
    fams, methods = args.families.split(","), args.methods.split(",")
    rates = [float(r) for r in args.control_rates.split(",")]
    variants = [o for o in (parse_overrides(text) for text in args.replan) if o]  # all checked before work
    if args.replan_only and not variants:
        raise SystemExit("--replan-only: give at least one --replan key=value[,...]")
    plans, sources = _published_plans(args.plans, fams, methods, args.episodes, args.max_cycles, args.split)
    if variants:
        if "rollouts" not in sources:
            raise SystemExit("--replan: no published rollouts to re-solve")
        plans = ([] if args.replan_only else plans) + [p for o in variants
                                                       for p in _replanned(args.plans, sources, plans, o)]
    if "flat" in fams and args.flat > 0:
        plans = _flat_plans(args.flat, args.max_cycles if args.max_cycles > 0 else 4, seed=100) + plans
    if not plans:
        raise SystemExit("bench-sim: no plan to simulate")
    results = {"sim_rate_hz": SimConfig().sim_rate_hz, "control_rates_hz": rates, "max_cycles": args.max_cycles,
               "split": args.split,
               "plans": sources, "replan": variants, "groups": {}}
    rows = {}
    for method, fam, terr, trajs in plans:
        for rate in rates:
            cfg = SimConfig(control_rate_hz=rate)
            plan = plan_from_rows(trajs, terr, landing_margin=cfg.landing_margins)
            t0 = time.perf_counter()
            m, _, _ = simulate_episode(plan, terr, cfg)
            m["wall_total"] = time.perf_counter() - t0
            m["terrain_id"] = terr.terrain_id
            rows.setdefault((method, fam, rate), []).append(m)
            print(f"{method} {fam} {terr.terrain_id} {rate:.0f} Hz: fell={m['fell']} ({m['fall_reason'] or '-'}) "
                  f"steps {m['steps_landed']}/{m['steps_planned']} CoM RMS {m['com_rms']:.3f} m, "
                  f"RTF {m['real_time_factor']:.2f}", flush=True)
    for (method, fam, rate), rs in sorted(rows.items()):
        results["groups"][f"{method}/{fam}/{rate:.0f}Hz"] = {
            "method": method, "family": fam, "control_rate_hz": rate,
            "episodes": len(rs), "falls": int(sum(r["fell"] for r in rs)),
            "no_fall_pct": 100.0 * float(np.mean([not r["fell"] for r in rs])),
            "no_body_contact_pct": 100.0 * float(np.mean([not r["body_contact"] for r in rs])),
            "success": int(sum(r["success"] for r in rs)),
            "steps_landed": int(sum(r["steps_landed"] for r in rs)),
            "steps_planned": int(sum(r["steps_planned"] for r in rs)),
            "com_rms": stats([r["com_rms"] for r in rs]),
            "landing_error_max": float(np.nanmax([r["landing_error_max"] for r in rs])),
            "slip_max": float(max(r["slip_max"] for r in rs)),
            "torque_ratio_max": float(max(r["torque_ratio_max"] for r in rs)),
            "real_time_factor": stats([r["real_time_factor"] for r in rs]),
            "sim_time_s": float(sum(r["sim_time"] for r in rs)),
            "episodes_detail": [{k: r[k] for k in ("terrain_id",) + METRICS} for r in rs],
        }
    path = write_bench("sim", results, root=None if args.out is None else Path(args.out).parent)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
