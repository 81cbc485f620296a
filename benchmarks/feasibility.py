"""Feasibility benchmark of model options: do the authors' CoM-height and
L-rate bounds, the 0.05 m foot-polytope margin, or the inner friction pyramid break RHP episodes,
and how far do plans leave the TRUE friction cone? Fixed terrains (4 moderate, 3 large), 8 cycles,
N_k 6, every variant in one run.

    python -m benchmarks.feasibility [artifacts/bench/feasibility.json]
"""
from __future__ import annotations

import itertools
import sys
from pathlib import Path

import numpy as np

from benchmarks.common import write_bench
from pipeline.formulations.centroidal import FormulationConfig
from pipeline.kinematics import default_polytopes
from pipeline.rhp.cycle import clear_nlp_cache
from pipeline.rhp.loop import RHPConfig, run_episode
from pipeline.robots import talos_robot_model
from pipeline.solvers import SolverConfig
from pipeline.terrain import TerrainConfig, sample_terrain

VARIANTS = {  # name -> (formulation overrides, foot-polytope margin)
    "thesis-reference bounds (CoM height + L rate)": ({}, 0.0),
    "+ foot polytope margin 0.05": ({}, 0.05),
    "CoM height bound off": ({"bound_com_height": False}, 0.0),
    "L rate bound off": ({"bound_L_rate": False}, 0.0),
    "neither bound": ({"bound_com_height": False, "bound_L_rate": False}, 0.0),
    "inner pyramid (+ thesis-reference bounds)": ({"friction_pyramid": "inner"}, 0.0),
}
RUNS = {"moderate": [("baseline", 1), ("mf2-L", 1), ("mf3-L", 1)], "large": [("baseline", 2)]}
SEEDS = {"moderate": range(4), "large": range(3)}


def run(log=print) -> list[dict]:
    robot = talos_robot_model()
    out = []
    for vname, (over, margin) in VARIANTS.items():
        poly = default_polytopes(foot_margin=margin)
        clear_nlp_cache()
        for fam, runs in RUNS.items():
            for (m, ps), seed in itertools.product(runs, SEEDS[fam]):
                tc = TerrainConfig(counts={fam: 1}, n_steps=10, large_first_step=2, large_last_step=5)
                terr = sample_terrain(tc, fam, f"{fam}-{seed}", np.random.default_rng(100 + seed))
                cyc, ep, _ = run_episode(terr, RHPConfig(method=m, prediction_steps=ps, max_cycles=8),
                                         FormulationConfig(knots_per_phase=6, **over), SolverConfig(), robot, poly)
                ok = [r for r in cyc if r["success"]]
                out.append(dict(variant=vname, method=m, prediction_steps=ps, family=fam, seed=seed,
                                success=ep["success"], cycles=len(cyc),
                                median_solve_time=float(np.median([r["solve_time"] for r in cyc])),
                                median_iterations=float(np.median([r["iterations"] for r in cyc])),
                                true_cone_point_max=max([r["true_cone_point"] for r in ok] or [np.nan]),
                                true_cone_foot_max=max([r["true_cone_foot"] for r in ok] or [np.nan]),
                                failure=ep["failure_reason"][:80]))
                log(out[-1])
    return out


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    p = Path(argv[0] if argv else "artifacts/bench/feasibility.json")
    print(write_bench(p.stem, {"episodes": run()}, p.parent))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
