"""`make bench-sim`: falls, tracking and simulation speed of Talos walking planned episodes.

Plans: baseline (`rollouts`) and LG-RHP (`lg-rollouts`: `lg`, `lg-fallback`) episodes read from a
published artifact store (`--plans`, e.g. artifacts/ after `make all`), per family the first
`--episodes` by terrain id; flat plans (the rollouts stage has none) are solved here with the real
RHP (baseline, 1 prediction step, N_k 6). Each episode is simulated in DIRECT mode, in this one
process (one core), at every rate of `--control-rates` (same episodes, same run: the 1 kHz vs
500 Hz comparison). Writes artifacts/bench/sim.json (machine, git commit, packages included).

`--replan key=value[,key=value]`: the baseline and baseline-wb episodes are also re-solved (each by
its own method) on the same terrains with these formulation overrides (the published rollouts'
config, polytopes and robot otherwise; e.g. `lateral_patch_margin=0.05` or `tilt_polytopes=true`,
ours) and simulated as method `<method>[key=value]`, beside
the published plans. Repeat `--replan` to compare several override sets in the same run.

`--online`: the same terrains planned *online in closed loop* (ours, pipeline/sim/online.py) by
the published release (`--plans`' publish artifact): every cycle from the simulated state
(`--feedback`, repeatable: which measured quantities; one group per set), for each of
`--online-methods` (baseline methods plan with 1 prediction step, `lg` / `lg-fallback` with the
oracle), as method `online[<feedback>]/<method>`; `--online-cycles` cycles (default: the
rollouts' rhp.max_cycles).

    python -m benchmarks.sim --plans artifacts [--episodes 5] [--max-cycles -1] [--control-rates 1000,500]
"""
from __future__ import annotations

import argparse
import glob
import time
from pathlib import Path

import numpy as np

from benchmarks.common import stats, write_bench
from pipeline.sim.metrics import FALL_CAUSES, past_large_slope

METRICS = ("terrain_change", "cycles_in_time", "cycles_late", "cycles_failed", "cycles_on_prediction",
           "realtime_lag_max", "large_step", "past_large_slope", "plan_success", "cycles_from_prediction", "fell", "fall_reason", "fall_time", "fall_cause", "joint_limit_fraction", "joint_limit_joint", "body_contact", "body_contact_detail", "success", "com_rms", "com_max", "L_rms", "steps_landed",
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
    'robot.foot_length': 0.19}: keys are FormulationConfig fields, RobotModel fields after
    `robot.` (the planner's contact rectangle, mass), or `prediction_steps` (the RHP's, 1-4);
    checked before any work."""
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
        if not eq or key not in fields | robot_fields | {"prediction_steps"}:
            raise ConfigError(f"--replan: {item!r} is not key=value with key a formulation field, robot.<field> or "
                              f"prediction_steps; allowed keys: {', '.join(sorted(fields | robot_fields))}, prediction_steps")
        out[key] = yaml.safe_load(value)
        if key == "prediction_steps" and out[key] not in (1, 2, 3, 4):
            raise ConfigError(f"--replan: prediction_steps must be 1, 2, 3 or 4; got {value!r}")
        if key in robot_fields and not (isinstance(out[key], (int, float)) and out[key] > 0):
            raise ConfigError(f"--replan: {key} must be a positive number; got {value!r}")
    FormulationConfig(**{k: v for k, v in out.items() if k in fields})  # range checks before any work
    return out


def _key_values(text: str, flag: str, what: str, allowed) -> dict:
    """'a=1,b=x' -> {'a': 1, 'b': 'x'} (values as YAML), every key one of `allowed`, else a
    ConfigError naming `flag`, the item and the allowed keys."""
    import yaml

    from pipeline.checks import ConfigError

    out = {}
    for item in filter(None, (t.strip() for t in text.split(","))):
        key, eq, value = item.partition("=")
        if not eq or key not in allowed:
            raise ConfigError(f"{flag}: {item!r} is not key=value with key {what}; "
                              f"allowed keys: {', '.join(sorted(allowed))}")
        out[key] = yaml.safe_load(value)
    return out


def parse_gains(text: str) -> dict:
    """'controller=momentum_qp,momentum_kp=20' -> {'controller': 'momentum_qp', 'momentum_kp': 20}:
    keys are ControllerGains fields (pipeline/sim/talos_controller.py), checked before any work."""
    import dataclasses

    from pipeline.sim.talos_controller import ControllerGains, check_gains

    out = _key_values(text, "--gains", "a controller gain", {f.name for f in dataclasses.fields(ControllerGains)})
    check_gains(ControllerGains(**out))
    return out


SIM_KEYS = ("swing_height", "swing_outward", "landing_margin", "landing_margin_lateral", "settle_time")


def parse_sim(text: str) -> dict:
    """'landing_margin_lateral=0.03' -> {'landing_margin_lateral': 0.03}: SimConfig fields
    (pipeline/sim/episode.py) applied to every simulation of the bench, checked before any work."""
    from pipeline.sim.episode import SimConfig

    out = {k: float(v) for k, v in _key_values(text, "--sim", "a simulation setting", SIM_KEYS).items()}
    SimConfig(**out)
    return out


def _replanned(root: str, sources: dict, plans: list, overrides: dict, max_cycles: int = -1) -> list:
    """The published baseline and baseline-wb episodes re-solved, each by its own method, with
    formulation `overrides` (same terrains, config, polytopes and robot as the rollouts artifact),
    for the rollouts' rhp.max_cycles (`max_cycles` > 0: that many): a re-solved episode may go on
    where the published one failed."""
    import json

    import pandas as pd

    from pipeline.rhp.rollout import rollout_episode_task

    rdir = Path(sources["rollouts"])
    man = json.loads((rdir / "manifest.json").read_text())
    kdir = Path(root) / "kinematics" / man["inputs"]["kinematics"]
    poly_rows = pd.read_parquet(kdir / "polytopes.parquet").to_dict("records")  # rollout tasks take rows
    robot = json.loads((kdir / "robot.json").read_text())
    robot.update({k[len("robot."):]: v for k, v in overrides.items() if k.startswith("robot.")})
    form = {k: v for k, v in overrides.items() if not k.startswith("robot.") and k != "prediction_steps"}
    patches = pd.read_parquet(Path(root) / "terrains" / man["inputs"]["terrains"] / "patches.parquet")
    cfg = man["config"]
    out = []
    for method, fam, terr, trajs in plans:
        if method not in ("baseline", "baseline-wb"):
            continue
        label = method + "[" + ",".join(f"{k}={v}" for k, v in overrides.items()) + "]"
        task = {"patches": patches[patches.terrain_id == terr.terrain_id].to_dict("records"),
                "method": method, "prediction_steps": int(overrides.get("prediction_steps", trajs[0]["prediction_steps"])),
                "rhp": {**cfg["rhp"], **({"max_cycles": max_cycles} if max_cycles > 0 else {})}, "formulation": {**cfg["formulation"], **form},
                "solver": cfg["solver"], "polytopes": poly_rows,
                "robot": robot, "terrain_id": terr.terrain_id, "family": fam}
        res = rollout_episode_task(task)
        print(f"{label} {fam} {terr.terrain_id}: {len(res['trajectories'])} executed cycles "
              f"(published {len(trajs)})", flush=True)
        if res["trajectories"]:
            out.append((label, fam, terr, res["trajectories"]))
    return out


def _online_runs(root: str, sources: dict, plans: list, fams, n: int, split: str, methods, feedbacks,
                 n_cycles: int, rate: float, sim: dict | None = None):
    """(label, family, terrain, metrics) for the closed-loop online episodes: the terrains of the
    published plans of each family (the first `n` of `split` by terrain id where none)."""
    import json

    import pandas as pd

    from pipeline.planner import Planner
    from pipeline.sim.episode import SimConfig
    from pipeline.sim.online import method_args, simulate_online
    from pipeline.terrain import terrain_from_rows

    planner = Planner.load(Path(root) / "publish")
    if n_cycles <= 0 and "rollouts" in sources:
        man = json.loads((Path(sources["rollouts"]) / "manifest.json").read_text())
        n_cycles = int(man["config"]["rhp"].get("max_cycles", -1))
    terrains = {}
    for _, fam, terr, _ in plans:
        if fam in fams and fam != "flat":
            terrains.setdefault(fam, {})[terr.terrain_id] = terr
    tfiles = sorted(glob.glob(f"{root}/terrains/*/patches.parquet"), key=lambda q: Path(q).stat().st_mtime)
    patches = pd.read_parquet(tfiles[-1]) if tfiles else None
    for fam in fams:
        if fam == "flat" or fam in terrains or patches is None:
            continue
        sel = patches[(patches.family == fam) & ((patches.split == split) | (split == "all"))]
        for tid in sorted(sel.terrain_id.unique())[:n]:
            terrains.setdefault(fam, {})[tid] = terrain_from_rows(sel[sel.terrain_id == tid].to_dict("records"))
    out = []
    for fb in feedbacks:
        for method in methods:
            label = f"online[{','.join(fb) or 'none'}]/{method}"
            for fam in sorted(terrains):
                for tid, terr in sorted(terrains[fam].items()):
                    t0 = time.perf_counter()
                    m, _, _, _ = simulate_online(planner, terr, SimConfig(control_rate_hz=rate, **(sim or {})), **method_args(method),
                                                 n_cycles=n_cycles if n_cycles > 0 else None, feedback=fb)
                    m["wall_total"] = time.perf_counter() - t0
                    out.append((label, fam, terr, m))
                    print(f"{label} {fam} {tid}: fell={m['fell']} ({m.get('fall_reason') or '-'}) steps "
                          f"{m['steps_landed']}/{m['steps_planned']} planned {m['cycles_succeeded']}/"
                          f"{m['cycles_planned']} ({m['cycles_from_prediction']} from the prediction), "
                          f"{m['wall_total']:.0f} s", flush=True)
    return out, planner.name


def planner_settings(text: str) -> tuple:
    """`key=value[,key=value]` (bench-release's --rhp-variant syntax, lists as [a, b]) -> sorted
    (key, value) pairs, lists as tuples (the planner cache's key); the planner checks the values
    when it loads."""
    if not text:
        return ()
    from benchmarks.release_fresh import parse_variant
    from pipeline.sim import rhp_pairs

    _, settings = parse_variant(f"planner-rhp:{text}")
    return rhp_pairs(settings)


def _realtime_runs(root: str, terrains: list, methods, feedback, n_cycles: int, factor: float, budget_s,
                   change_cycle: int | None, sim: dict | None = None, rhp: tuple = ()):
    """(label, family, terrain, metrics) of the real-time closed loop (pipeline.sim.realtime): the
    release's planner in its own process, the simulation on the wall clock; with `change_cycle`
    each terrain once more with the patch two steps ahead re-tilted at that cycle."""
    import os
    import zlib

    from pipeline.sim.episode import SimConfig
    from pipeline.sim.online import n_cycles_available
    from pipeline.sim.realtime import realtime_client, simulate_realtime
    from pipeline.sim.terrain_change import TerrainChange

    release = str(Path(root) / "publish")
    out = []
    for method in methods:
        client = realtime_client(release, method, rhp)
        try:
            for fam, terr in terrains:
                for change in ([None] if change_cycle is None else [None, change_cycle]):
                    label = f"realtime{'-change' if change is not None else ''}[x{factor:g}]/{method}"
                    tc = None if change is None else TerrainChange(at_cycle=change,
                                                                   seed=zlib.crc32(terr.terrain_id.encode()))
                    n = n_cycles_available(None, terr, client.mode, client.prediction_steps)
                    n = min(n, n_cycles) if n_cycles > 0 else n
                    load0 = os.getloadavg()[0]
                    t0 = time.perf_counter()
                    m, _, _, _ = simulate_realtime(client, terr, SimConfig(**(sim or {})), label=method, n_cycles=n,
                                                   realtime_factor=factor, budget_s=budget_s, feedback=feedback,
                                                   terrain_change=tc)
                    m["wall_total"], m["load_average"] = time.perf_counter() - t0, [load0, os.getloadavg()[0]]
                    m["terrain_change"] = tc.summary() if tc is not None else ""
                    out.append((label, fam, terr, m))
                    print(f"{label} {fam} {terr.terrain_id}: fell={m['fell']} ({m.get('fall_reason') or '-'}) steps "
                          f"{m['steps_landed']}/{m['steps_planned']} in time {m['cycles_in_time']}/{n} late "
                          f"{m['cycles_late']} failed {m['cycles_failed']} lag {m['realtime_lag_max']:.2f} s "
                          f"RTF {m['real_time_factor']:.2f} load {load0:.1f} {m['terrain_change']}", flush=True)
        finally:
            client.close()
    return out


def main(argv=None) -> int:
    from pipeline.sim.episode import SimConfig, simulate_episode
    from pipeline.sim.plan import plan_from_rows

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=None, help="a .json path (default artifacts/bench/sim.json); its stem names the bench")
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
    ap.add_argument("--online", action="store_true",
                    help="also plan the same terrains online in closed loop with the published release")
    ap.add_argument("--online-methods", default="baseline-wb,baseline,lg-fallback")
    ap.add_argument("--feedback", action="append", default=[],
                    help="measured quantities the online planner starts each cycle from, e.g. com,feet "
                         "(repeatable; 'none': the prediction, default com,com_vel,L,feet)")
    ap.add_argument("--online-cycles", type=int, default=-1, help="online cycles (-1: the rollouts' max_cycles)")
    ap.add_argument("--online-only", action="store_true", help="simulate only the online episodes")
    ap.add_argument("--realtime", action="store_true",
                    help="also walk the terrains in the real-time closed loop (ours, pipeline/sim/realtime.py): "
                         "planner in its own process, simulation on the wall clock")
    ap.add_argument("--realtime-factor", type=float, default=1.0, help="simulated s per wall-clock s")
    ap.add_argument("--realtime-budget", type=float, default=-1.0,
                    help="s: a plan must also be ready this long after its request (the authors' cap 0.8); -1 off")
    ap.add_argument("--realtime-feedback", default=None,
                    help="with --realtime: the measured quantities whose offset at a cycle's start is carried to "
                         "the next ('none': the prediction; default pipeline.sim.realtime.REALTIME_FEEDBACK)")
    ap.add_argument("--terrain-change", type=int, default=-1,
                    help="with --realtime: each terrain once more with the patch two steps ahead re-tilted at "
                         "the start of this cycle (-1: off)")
    ap.add_argument("--realtime-only", action="store_true", help="simulate only the real-time episodes")
    ap.add_argument("--planner-rhp", default="", metavar="key=value[,key=value]",
                    help="released RHP settings the real-time planner plans with instead (e.g. lg_max_iter=60)")
    ap.add_argument("--gains", action="append", default=[],
                    help="controller variant key=value[,...] (ControllerGains fields, e.g. controller=momentum_qp): "
                         "every published / re-solved plan is also simulated with it, as method "
                         "<method>{<overrides>} (repeatable; the default controller always runs too)")
    ap.add_argument("--sim", default="",
                    help=f"simulation settings key=value[,...] for every episode ({', '.join(SIM_KEYS)}; "
                         "SimConfig's defaults otherwise), e.g. landing_margin_lateral=0.03")
    ap.add_argument("--gains-only", action="store_true", help="simulate only with the --gains variants")
    ap.add_argument("--split", default="test", choices=("test", "train", "all"),
                    help="terrain split of the published episodes (test: held out, as rollouts plans them)")
    args = ap.parse_args(argv)
    fams, methods = args.families.split(","), args.methods.split(",")
    rates = [float(r) for r in args.control_rates.split(",")]
    variants = [o for o in (parse_overrides(text) for text in args.replan) if o]  # all checked before work
    gain_sets = ([] if args.gains_only else [{}]) + [parse_gains(text) for text in args.gains]
    sim = parse_sim(args.sim)
    if not gain_sets:
        raise SystemExit("--gains-only: give at least one --gains key=value[,...]")
    if args.replan_only and not variants:
        raise SystemExit("--replan-only: give at least one --replan key=value[,...]")
    plans, sources = _published_plans(args.plans, fams, methods, args.episodes, args.max_cycles, args.split)
    if variants:
        if "rollouts" not in sources:
            raise SystemExit("--replan: no published rollouts to re-solve")
        plans = ([] if args.replan_only else plans) + [p for o in variants
                                                       for p in _replanned(args.plans, sources, plans, o,
                                                                                   args.max_cycles)]
    if "flat" in fams and args.flat > 0:
        plans = _flat_plans(args.flat, args.max_cycles if args.max_cycles > 0 else 4, seed=100) + plans
    from pipeline.sim.online import FEEDBACK, check_feedback
    from pipeline.sim.realtime import REALTIME_FEEDBACK

    def feedback(text: str) -> tuple:  # 'com,feet' / 'none' (the prediction), checked before any work
        return check_feedback([] if text == "none" else [x for x in text.split(",") if x])

    feedbacks = [feedback(t) for t in (args.feedback or [",".join(FEEDBACK)])]
    rt_feedback = feedback(args.realtime_feedback or ",".join(REALTIME_FEEDBACK))
    planner_rhp = planner_settings(args.planner_rhp)
    online = []
    if args.online:
        online, release = _online_runs(args.plans, sources, plans, fams, args.episodes, args.split,
                                       args.online_methods.split(","), feedbacks, args.online_cycles, rates[0], sim)
    realtime = []
    if args.realtime:
        seen, terrs = set(), []
        for _, fam, terr, _ in plans:
            if fam != "flat" and terr.terrain_id not in seen:
                seen.add(terr.terrain_id)
                terrs.append((fam, terr))
        realtime = _realtime_runs(args.plans, terrs, args.online_methods.split(","), rt_feedback,
                                  args.online_cycles, args.realtime_factor,
                                  None if args.realtime_budget <= 0 else args.realtime_budget,
                                  None if args.terrain_change < 0 else args.terrain_change, sim, planner_rhp)
        online += realtime
    if args.online_only or args.realtime_only:
        plans = []
    if not plans and not online and not realtime:
        raise SystemExit("bench-sim: no plan to simulate")
    results = {"sim_rate_hz": SimConfig().sim_rate_hz, "control_rates_hz": rates, "max_cycles": args.max_cycles,
               "sim": {**{k: getattr(SimConfig(), k) for k in SIM_KEYS}, **sim},
               "split": args.split, "gains": gain_sets,
               "plans": sources, "replan": variants, "groups": {},
               "online": {"release": release, "feedback": [list(f) for f in feedbacks],
                          "methods": args.online_methods.split(","), "control_rate_hz": rates[0],
                          "latency": "none (the simulation waits while the planner solves)"} if args.online else None,
               "realtime": {"factor": args.realtime_factor, "budget_s": args.realtime_budget,
                            "terrain_change_cycle": args.terrain_change, "methods": args.online_methods.split(","),
                            "feedback": list(rt_feedback), "planner_rhp": dict(planner_rhp),
                            "note": "planner in its own process; a plan not ready when its cycle ends is late"}
               if args.realtime else None}
    rows = {}
    for label, fam, terr, m in online:
        m["terrain_id"], m["large_step"] = terr.terrain_id, terr.large_step
        m["past_large_slope"] = past_large_slope(m["fell"], m["steps_landed"], terr.large_step)
        rows.setdefault((label, fam, rates[0]), []).append(m)
    for (method0, fam, terr, trajs), gains, rate in ((p, gs, r) for p in plans for gs in gain_sets for r in rates):
        method = method0 + ("{" + ",".join(f"{k}={v}" for k, v in gains.items()) + "}" if gains else "")
        cfg = SimConfig(control_rate_hz=rate, gains=dict(gains), **sim)
        plan = plan_from_rows(trajs, terr, **cfg.plan_settings)
        t0 = time.perf_counter()
        m, _, _ = simulate_episode(plan, terr, cfg)
        m["wall_total"] = time.perf_counter() - t0
        m["terrain_id"], m["large_step"] = terr.terrain_id, terr.large_step
        m["past_large_slope"] = past_large_slope(m["fell"], m["steps_landed"], terr.large_step)
        m["plan_success"], m["cycles_from_prediction"] = None, None
        rows.setdefault((method, fam, rate), []).append(m)
        print(f"{method} {fam} {terr.terrain_id} {rate:.0f} Hz: fell={m['fell']} ({m['fall_reason'] or '-'}) "
              f"steps {m['steps_landed']}/{m['steps_planned']} CoM RMS {m['com_rms']:.3f} m, "
              f"RTF {m['real_time_factor']:.2f}", flush=True)
    for (method, fam, rate), rs in sorted(rows.items()):
        results["groups"][f"{method}/{fam}/{rate:.0f}Hz"] = {
            "method": method, "family": fam, "control_rate_hz": rate,
            "episodes": len(rs), "falls": int(sum(r["fell"] for r in rs)),
            "falls_by_cause": {c: int(sum(r["fell"] and r.get("fall_cause") == c for r in rs))
                               for c in FALL_CAUSES},
            "past_large_slope": (None if all(r["past_large_slope"] is None for r in rs) else
                                 int(sum(bool(r["past_large_slope"]) for r in rs))),
            "no_fall_pct": 100.0 * float(np.mean([not r["fell"] for r in rs])),
            "no_body_contact_pct": 100.0 * float(np.mean([not r["body_contact"] for r in rs])),
            "success": int(sum(r["success"] for r in rs)),
            "steps_landed": int(sum(r["steps_landed"] for r in rs)),
            "steps_planned": int(sum(r["steps_planned"] for r in rs)),
            "com_rms": stats([r["com_rms"] for r in rs if "com_rms" in r]),
            "landing_error_max": float(np.nanmax([r.get("landing_error_max", np.nan) for r in rs] + [0.0])),
            "slip_max": float(max(r.get("slip_max", 0.0) for r in rs)),
            "torque_ratio_max": float(max(r.get("torque_ratio_max", 0.0) for r in rs)),
            "real_time_factor": stats([r["real_time_factor"] for r in rs if "real_time_factor" in r]),
            **({"cycles_in_time": int(sum(r["cycles_in_time"] for r in rs)),
                "cycles": int(sum(r["cycles_in_time"] + r["cycles_late"] + r["cycles_failed"] for r in rs)),
                "cycles_late": int(sum(r["cycles_late"] for r in rs)),
                "cycles_failed": int(sum(r["cycles_failed"] for r in rs)),
                "realtime_lag_max_s": float(max(r["realtime_lag_max"] for r in rs)),
                "load_average": [float(min(r["load_average"][0] for r in rs)),
                                 float(max(r["load_average"][1] for r in rs))]}
               if all("cycles_in_time" in r for r in rs) else {}),
            "sim_time_s": float(sum(r.get("sim_time", 0.0) for r in rs)),
            "episodes_detail": [{k: r.get(k) for k in ("terrain_id",) + METRICS} for r in rs],
        }
    # --out's file name names the bench (artifacts/bench/sim_ddp.json: benchmark "sim_ddp")
    path = write_bench("sim" if args.out is None else Path(args.out).stem, results,
                       root=None if args.out is None else Path(args.out).parent)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
