"""Benchmark of the slim planner against the issue's targets -> artifacts/bench/planner.json.

    python -m benchmarks.planner --release artifacts/publish [--cycles 8] [--gait-tasks 10]

Measures, each import / load in a fresh interpreter (median of --repeats):
  import pipeline.planner (and which blocked modules it pulled in), Planner.load (every hash),
  first plan_cycle after load (NLP build + IPOPT instances), later plan_cycle median / p90 over
  an RHP run on the sample terrain, Planner.warm_up (every gait region's NLP), then select_gait +
  warm-started TO median per gait map (2-D / 3-D),
  and the largest footstep / phase-duration difference to the offline loop (run_episode) on the
  same inputs.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
SAMPLE = Path(__file__).with_name("sample_terrain.json")
BLOCKED = ("pandas", "pyarrow", "torch", "sklearn", "hydra", "omegaconf", "joblib", "pinocchio")
TARGETS = {"import_s": 1.0, "load_s": 1.0, "first_plan_cycle_s": 2.0, "later_plan_cycle_median_s": 0.05,
           "later_plan_cycle_p90_s": 0.10, "select_gait_2d_median_s": 0.02, "select_gait_3d_median_s": 0.06,
           "offline_max_abs_diff": 1e-6}


def _fresh(code: str) -> dict:
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=600,
                       env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin", "OMP_NUM_THREADS": "1"})
    if r.returncode != 0:
        raise RuntimeError(r.stderr[-2000:])
    return json.loads(r.stdout.strip().splitlines()[-1])


def measure(release: str, n_cycles: int, n_gait: int, repeats: int, mode: str | None) -> dict:
    imp = [_fresh(f"""
import json, sys, time
t = time.perf_counter(); import pipeline.planner; t = time.perf_counter() - t
print(json.dumps({{"s": t, "blocked": [m for m in {BLOCKED!r} if m in sys.modules]}}))""") for _ in range(repeats)]
    first = [_fresh(f"""
import json, time
from pipeline.planner import Planner
t0 = time.perf_counter(); p = Planner.load({release!r}); t1 = time.perf_counter()
t = p.check_terrain({str(SAMPLE)!r}); s = p.initial_state(t)
t2 = time.perf_counter(); c = p.plan_cycle(s, t, mode={mode!r}); t3 = time.perf_counter()
print(json.dumps({{"load_s": t1 - t0, "first_plan_cycle_s": t3 - t2, "solve_s": c.solve_time, "ok": c.success,
                  "nk": p.fcfg.knots_per_phase, "mode": c.mode}}))""") for _ in range(repeats)]
    from pipeline.planner import Planner

    p = Planner.load(release)
    t = p.check_terrain(SAMPLE)
    wall, solve, ok = [], [], []
    st = p.initial_state(t)
    from pipeline.planner.inputs import PlannerInputError

    for i in range(n_cycles):
        t0 = time.perf_counter()
        try:
            c = p.plan_cycle(st, t, mode=mode)
        except PlannerInputError as e:  # the sample terrain ends (the oracle needs its preview patches)
            print(f"bench: {n_cycles} cycles asked, the sample terrain allows {i}: {e}", file=sys.stderr)
            n_cycles = i
            break
        wall.append(time.perf_counter() - t0)
        solve.append(c.solve_time)
        ok.append(c.success)
        if not c.success or c.next_state is None:
            break
        st = c.next_state
    later = wall[1:]
    # the same inputs through the offline loop
    from pipeline.rhp.loop import RHPConfig, run_episode

    pb = list(p.plan_episode(t, n_cycles, mode="baseline"))
    rows, _, _ = run_episode(t, RHPConfig(method=p.rhp_cfg["method"], prediction_steps=p.rhp_cfg["prediction_steps"],
                                          max_cycles=n_cycles), p.fcfg, p.scfg, p.robot, p.polytopes)
    diffs = [max(np.abs(c.footstep - r["footstep"]).max(), np.abs(c.phase_durations - r["phase_durations"]).max())
             for c, r in zip(pb, rows)]
    gait = {}
    rng = np.random.default_rng(0)
    warm_up_s = p.warm_up()  # every gait region's NLP built: the queries below time solves only
    for g in p.gait_groups:
        times, okg = [], []
        for _ in range(n_gait):
            v, T = rng.uniform(*g.v_range), rng.uniform(*g.T_range)
            t0 = time.perf_counter()
            r = p.select_gait(g.model, g.objective, g.slope_deg, v, T)
            times.append(time.perf_counter() - t0)
            okg.append(r.success)
        gait[g.name] = {"dim": p.gait_models[g.model].dim, "median_s": float(np.median(times[1:] or times)),
                        "first_s": times[0], "success": int(sum(okg)), "n": len(okg)}
    med = lambda xs: float(np.median(xs)) if xs else None
    d2 = [v["median_s"] for v in gait.values() if v["dim"] == 2]
    d3 = [v["median_s"] for v in gait.values() if v["dim"] == 3]
    res = {"import_s": med([x["s"] for x in imp]), "blocked_modules_after_import": sorted({m for x in imp for m in x["blocked"]}),
           "load_s": med([x["load_s"] for x in first]), "first_plan_cycle_s": med([x["first_plan_cycle_s"] for x in first]),
           "later_plan_cycle_median_s": med(later), "later_plan_cycle_p90_s": float(np.percentile(later, 90)) if later else None,
           "later_plan_cycle_solve_median_s": med(solve[1:]), "cycles": len(wall), "cycles_ok": int(sum(ok)),
           "knots_per_phase": p.fcfg.knots_per_phase, "mode": first[0]["mode"],
           "warm_up_s": warm_up_s, "select_gait_2d_median_s": med(d2), "select_gait_3d_median_s": med(d3), "gait_maps": gait,
           "offline_max_abs_diff": float(max(diffs)) if diffs else None, "offline_cycles_compared": len(diffs),
           "release": str(p.folder), "release_name": p.name}
    res["targets"] = {k: {"target": v, "value": res.get(k),
                          "met": None if res.get(k) is None else bool(res[k] <= v)} for k, v in TARGETS.items()}
    return res


def main(argv=None):
    from benchmarks.common import write_bench

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--release", default=str(REPO / "artifacts" / "publish"))
    ap.add_argument("--out", default=str(REPO / "artifacts" / "bench" / "planner.json"))
    ap.add_argument("--cycles", type=int, default=5)
    ap.add_argument("--gait-tasks", type=int, default=10)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--mode", default=None, help="plan_cycle mode (default: lg-fallback with an oracle, else baseline)")
    a = ap.parse_args(argv)
    res = measure(a.release, a.cycles, a.gait_tasks, a.repeats, a.mode)
    out = Path(a.out)
    write_bench(out.stem, res, out.parent)
    print(json.dumps({k: v for k, v in res.items() if k != "gait_maps"}, indent=1, default=str))
    return res


if __name__ == "__main__":
    main()
