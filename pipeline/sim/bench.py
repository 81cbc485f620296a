"""`make bench-sim`: simulation speed vs real time, falls and CoM tracking (issue 13 targets).

Plans come from the real RHP (baseline, 1 prediction step, N_k 6) on freshly sampled flat,
moderate and large terrains; each is simulated in DIRECT mode at the configured control rate in
this one process (one core). Writes artifacts/bench/sim.json.

    python -m pipeline.sim.bench [--out PATH] [--cycles 6] [--terrains 2] [--control-rate 1000]
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from pipeline.bench import stats, write_bench


def _plans(family: str, n: int, cycles: int, seed: int):
    from pipeline.formulations.centroidal import FormulationConfig
    from pipeline.kinematics import default_polytopes
    from pipeline.rhp.loop import RHPConfig, run_episode
    from pipeline.robots import talos_robot_model
    from pipeline.solvers import SolverConfig
    from pipeline.terrain import TerrainConfig, sample_terrain

    out = []
    for i in range(n):
        terr = sample_terrain(TerrainConfig(counts={family: 1}, n_steps=cycles + 2, large_last_step=min(cycles, 25)), family, f"{family}-b{i}",
                              np.random.default_rng(seed + i))
        cyc, ep, trajs = run_episode(terr, RHPConfig(method="baseline", prediction_steps=1, max_cycles=cycles),
                                     FormulationConfig(knots_per_phase=6), SolverConfig(), talos_robot_model(),
                                     default_polytopes())
        if trajs:
            out.append((terr, cyc, trajs))
    return out


def main(argv=None) -> int:
    from pipeline.sim.episode import SimConfig, simulate_episode
    from pipeline.sim.plan import plan_from_rows

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=None, help="a path ending in sim.json (default artifacts/bench/sim.json)")
    ap.add_argument("--cycles", type=int, default=6)
    ap.add_argument("--terrains", type=int, default=2)
    ap.add_argument("--control-rate", type=float, default=1000.0)
    ap.add_argument("--families", default="flat,moderate,large")
    args = ap.parse_args(argv)
    cfg = SimConfig(control_rate_hz=args.control_rate)
    results = {"control_rate_hz": args.control_rate, "sim_rate_hz": cfg.sim_rate_hz, "cycles": args.cycles,
               "families": {}}
    for fam in args.families.split(","):
        rows = []
        for terr, cyc, trajs in _plans(fam, args.terrains, args.cycles, seed=100):
            plan = plan_from_rows(trajs, terr)
            t0 = time.perf_counter()
            m, _, _ = simulate_episode(plan, terr, cfg)
            m["wall_total"] = time.perf_counter() - t0
            rows.append(m)
            print(f"{fam} {terr.terrain_id}: fell={m['fell']} ({m['fall_reason'] or '-'}) steps "
                  f"{m['steps_landed']}/{m['steps_planned']} CoM RMS {m['com_rms']:.3f} m, "
                  f"RTF {m['real_time_factor']:.2f}", flush=True)
        results["families"][fam] = {
            "episodes": len(rows), "falls": int(sum(r["fell"] for r in rows)),
            "success": int(sum(r["success"] for r in rows)),
            "steps_landed": int(sum(r["steps_landed"] for r in rows)),
            "steps_planned": int(sum(r["steps_planned"] for r in rows)),
            "com_rms": stats([r["com_rms"] for r in rows]),
            "real_time_factor": stats([r["real_time_factor"] for r in rows]),
            "sim_time_s": float(sum(r["sim_time"] for r in rows)),
            "episodes_detail": [{k: r[k] for k in ("fell", "fall_reason", "fall_time", "com_rms", "steps_landed",
                                                  "steps_planned", "real_time_factor", "qp_failures")}
                                for r in rows],
        }
    path = write_bench("sim", results, root=None if args.out is None else Path(args.out).parent)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
