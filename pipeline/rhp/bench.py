"""RHP solve-time benchmark (thesis ch. 7, Tables 2-3 and 5): baseline vs. multi-fidelity candidates.

    python -m pipeline.rhp.bench [--out artifacts/bench/rhp.json] [--quick] [--cycles N] [--nk N_k]

A fixed terrain set (moderate and large slopes sampled with `pipeline.terrain.sample_terrain` from
fixed seeds) and a fixed number of cycles per episode. For every case (method, prediction steps)
it reports, over all cycles that were run: median / p90 solve time (s, warm + cold retry when one
happened), median IPOPT iterations, cycle success (succeeded / planned), episode success, and the
median as a ratio to the baseline PS=1 median of the same run. Two more cases time the execution
horizon alone (PS=0) on the cycles of the baseline PS=1 episodes (a PS=0 RHP episode with the
far goal fails after a cycle: it is the greedy planner that ch. 6 replaces by a learned terminal
cost): `ps0_cold` solves each cycle's 1-step NLP from the cold guess, and `ps0_warm_resolve`
re-solves it from its own solution and multipliers after a small perturbation of the initial
state (the MPC-style warm re-solve situation).

Per-solve limits (`max_wall_time`, `max_iter`) keep failing cases from dominating the runtime; they
are recorded in the output. Run it alone on an idle core: the numbers are wall-clock times.
"""
from __future__ import annotations

import argparse
import os
import time
from dataclasses import asdict, replace

import numpy as np

from pipeline.bench import stats, write_bench
from pipeline.formulations.centroidal import FormulationConfig, HorizonShape, initial_guess, pack_parameters
from pipeline.kinematics import default_polytopes
from pipeline.rhp.loop import RHPConfig, get_nlp, run_episode
from pipeline.robots import talos_robot_model
from pipeline.solvers.nlp import SolverConfig, solve
from pipeline.terrain import TerrainConfig, sample_terrain

MODERATE_SEEDS = (11, 12, 13)
LARGE_SEEDS = (21, 22, 23)
CASES = (("baseline", 1), ("baseline", 2), ("mf1", 1), ("mf2", 1), ("mf3", 1), ("baseline", 3))


def bench_terrains(n_moderate: int, n_large: int, n_steps: int) -> list:
    tc = TerrainConfig(counts={"moderate": 1, "large": 1}, n_steps=n_steps)
    out = [sample_terrain(tc, "moderate", f"bench-moderate-{s}", np.random.default_rng(s))
           for s in MODERATE_SEEDS[:n_moderate]]
    out += [sample_terrain(tc, "large", f"bench-large-{s}", np.random.default_rng(s)) for s in LARGE_SEEDS[:n_large]]
    return out


def _summary(cycles: list, episodes: list, planned: int) -> dict:
    times = [r["solve_time"] for r in cycles]
    return {"solve_time": stats(times),
            "iterations_median": float(np.median([r["iterations"] for r in cycles])) if cycles else None,
            "cycles_run": len(cycles), "cycles_planned": planned,
            "cycles_succeeded": int(sum(r["success"] for r in cycles)),
            "cycle_success": float(sum(r["success"] for r in cycles) / planned) if planned else None,
            "episodes": len(episodes), "episodes_succeeded": int(sum(e["success"] for e in episodes)),
            "episode_success": float(np.mean([e["success"] for e in episodes])) if episodes else None,
            "failures": [e["failure_reason"] for e in episodes if not e["success"]],
            "by_family": {f: {"episode_success": float(np.mean([e["success"] for e in episodes if e["family"] == f])),
                              "median_solve_time": stats([r["solve_time"] for r in cycles if r["family"] == f])["median"]}
                          for f in sorted({e["family"] for e in episodes})}}


class _PS0Probe:
    """on_cycle hook for the baseline PS=1 episodes: every verified cycle's execution step alone
    (the 1-step NLP, PS=0) is solved cold, then re-solved warm (primal + multipliers of that
    solution) after moving the initial CoM position / velocity by up to `perturb` (m, m/s)."""

    def __init__(self, fcfg, scfg, robot, poly, perturb: float = 0.01):
        self.fcfg, self.scfg, self.robot, self.poly, self.perturb = fcfg, scfg, robot, poly, perturb
        self.rng = np.random.default_rng(0)
        self.cold, self.warm = [], []  # (time, iterations, success)

    def __call__(self, built, prob, P, res, sol):
        shape = HorizonShape("baseline", 0, self.fcfg.knots_per_phase, built.shape.first_swing)
        b0 = get_nlp(shape, self.fcfg, self.robot, self.poly)
        p0 = replace(prob, landing_rot=prob.landing_rot[:1], landing_A=prob.landing_A[:1],
                     landing_b=prob.landing_b[:1], landing_d=prob.landing_d[:1])
        r = solve(b0, self.scfg, pack_parameters(shape, p0), initial_guess(b0, p0, None), warm=False)
        self.cold.append((r.wall_time, r.iterations, r.success))
        if not r.success:
            return
        p1 = replace(p0, x_init=p0.x_init + np.r_[self.rng.uniform(-self.perturb, self.perturb, 6), np.zeros(3)])
        r2 = solve(b0, self.scfg, pack_parameters(shape, p1), r.x, r.lam_g, r.lam_x, warm=True)
        self.warm.append((r2.wall_time, r2.iterations, r2.success))

    def results(self) -> dict:
        def mk(rows):
            t, it, ok = (list(c) for c in zip(*rows)) if rows else ([], [], [])
            return {"method": "baseline", "prediction_steps": 0, "solve_time": stats(t),
                    "iterations_median": float(np.median(it)) if it else None, "solves": len(t),
                    "solve_success": float(np.mean(ok)) if ok else None}
        return {"ps0_cold": mk(self.cold), "ps0_warm_resolve": mk(self.warm)}


def run(quick: bool = False, cycles: int | None = None, knots: int = 8, cases=CASES,
        max_wall_time: float = 5.0, max_iter: int = 500, log=print) -> dict:
    cycles = cycles or (3 if quick else 8)
    n_mod, n_large = (1, 1) if quick else (3, 3)
    if quick:
        cases = tuple(c for c in cases if c != ("baseline", 3)) + (("baseline", 3),)
    max_ps = max(ps for _, ps in cases)
    terrains = bench_terrains(n_mod, n_large, cycles + max_ps + 1)
    fcfg = FormulationConfig(knots_per_phase=knots)
    if quick:
        max_iter = min(max_iter, 300)
    scfg = SolverConfig(max_wall_time=max_wall_time, max_iter=max_iter)
    robot, poly = talos_robot_model(), default_polytopes()
    results = {"config": {"quick": quick, "cycles": cycles, "knots_per_phase": knots,
                          "terrains": [t.terrain_id for t in terrains], "formulation": asdict(fcfg),
                          "solver": asdict(scfg), "omp_num_threads": os.environ.get("OMP_NUM_THREADS")},
               "cases": {}}
    t_all = time.perf_counter()
    probe = _PS0Probe(fcfg, scfg, robot, poly)
    for method, ps in cases:
        t0 = time.perf_counter()
        n_cyc = min(cycles, 2) if (quick and ps >= 3) else cycles
        rc = RHPConfig(method=method, prediction_steps=ps, max_cycles=n_cyc)
        cyc_all, eps = [], []
        hook = probe if (method, ps) == ("baseline", 1) else None
        for t in terrains:
            cyc, ep, _ = run_episode(t, rc, fcfg, scfg, robot, poly, on_cycle=hook)
            cyc_all += cyc
            eps.append(ep)
        key = f"{method}_ps{ps}"
        results["cases"][key] = {"method": method, "prediction_steps": ps, **_summary(cyc_all, eps, n_cyc * len(terrains)),
                                 "wall_s": time.perf_counter() - t0}
        s = results["cases"][key]
        log(f"{key:12s} episodes {s['episodes_succeeded']}/{s['episodes']}  cycles {s['cycles_succeeded']}/"
            f"{s['cycles_planned']}  median {s['solve_time']['median']:.3f} s  p90 {s['solve_time']['p90']:.3f} s  "
            f"it {s['iterations_median']:.0f}  ({s['wall_s']:.0f} s)")
    for k, v in probe.results().items():
        if not v["solves"]:
            continue
        results["cases"][k] = v
        log(f"{k:18s} solves {v['solves']}  median {v['solve_time']['median']:.3f} s  "
            f"p90 {v['solve_time']['p90']:.3f} s  it {v['iterations_median']:.0f}")
    ref = results["cases"].get("baseline_ps1", {}).get("solve_time", {}).get("median")
    for v in results["cases"].values():
        m = v["solve_time"]["median"]
        v["median_ratio_to_baseline_ps1"] = (m / ref) if (ref and m is not None) else None
    results["total_wall_s"] = time.perf_counter() - t_all
    return results


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pipeline.rhp.bench", description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=None, help="output JSON path (default artifacts/bench/rhp.json)")
    ap.add_argument("--quick", action="store_true", help="1 moderate + 1 large terrain, 3 cycles (~1 min)")
    ap.add_argument("--cycles", type=int, default=None)
    ap.add_argument("--nk", type=int, default=8, help="knots per phase (N_k)")
    args = ap.parse_args(argv)
    res = run(quick=args.quick, cycles=args.cycles, knots=args.nk)
    if args.out:
        from pathlib import Path
        out = Path(args.out)
        path = write_bench(out.stem, res, out.parent)
    else:
        path = write_bench("rhp", res)
    print(f"wrote {path} ({res['total_wall_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
