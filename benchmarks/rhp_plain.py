"""The project's RHP against the plain peer, side by side in one process.

    python -m benchmarks.rhp_plain [--moderate 3] [--cycles 6] [--nk 8] [--ps 1 3] [--out PATH]

For each prediction-step count, every terrain is rolled out twice, interleaved (project, plain on
terrain 1; plain, project on terrain 2; ...): by the project's `run_episode` (SX NLP built once per
horizon shape, warm starts, its IPOPT options) and by `plain_opti.run_plain_episode` (a fresh
`ca.Opti` build every cycle, IPOPT defaults, cold starts). Both stop at a failed or unverified
cycle. Reported per cycle and as medians:

* project `solve_time`: the timed nlpsol call(s) of the cycle (warm solve plus a cold retry when
  one happened), as in `bench-rhp`;
* plain `ipopt_time` (the nlpsol call alone, comparable to the above) and `wall_time` (what the
  script spends per cycle: building the Opti problem + `Opti.solve`, whose derivative generation
  the project does once per shape);
* ratios plain / project of the medians;
* "the line on the floor": time per IPOPT iteration split into function evaluations (IPOPT's
  "Function Evaluations" timer = CasADi's nlp_f/g/grad_f/jac_g/hess_l calls), linear solve
  (StdAugSystemSolverMultiSolve: MUMPS factorisations and back-solves of the KKT system) and the
  rest of IPOPT, from IPOPT's own timing statistics (print_timing_statistics yes, parsed from its
  output), for both. The timing options are set on both sides; they do not change the iterates.

Run it alone (wall-clock times; on the shared VM under the heavy-work lock).
"""
from __future__ import annotations

import argparse
import contextlib
import time
from dataclasses import asdict

import numpy as np

from benchmarks.common import bench_terrains, stats, write_bench
from pipeline.formulations.centroidal import FormulationConfig
from pipeline.rhp.loop import RHPConfig, run_episode
from benchmarks.plain_opti import captured_ipopt_output, parse_ipopt_output, run_plain_episode, timing_options
from pipeline.solvers.nlp import SolverConfig

SPLIT_KEYS = ("function_evaluations", "linear_solve", "other", "overall")


def _sum_timing(blocks: list[dict]) -> dict:
    return {k: float(sum(b.get(k, 0.0) for b in blocks)) for k in SPLIT_KEYS}


def _project_episode(terrain, rcfg, fcfg, scfg, robot, polytopes):
    """run_episode with IPOPT's summary captured; each cycle row gets its solves' timing sums."""
    with captured_ipopt_output() as buf:
        cycles, episode, _ = run_episode(terrain, rcfg, fcfg, scfg, robot, polytopes)
    blocks = parse_ipopt_output(buf.getvalue())
    n_solves = [2 if r["retried_cold"] else 1 for r in cycles]
    if sum(n_solves) == len(blocks):
        i = 0
        for r, n in zip(cycles, n_solves):
            r["timing"] = _sum_timing(blocks[i:i + n])
            i += n
    else:  # a solve without IPOPT output (build error / exception): no per-cycle split
        for r in cycles:
            r["timing"] = None
    return cycles, episode


def _split(cycles: list, iters_key: str = "iterations") -> dict:
    """Per-iteration time [s] of each SPLIT_KEYS part: median over cycles of part / iterations,
    and the pooled value sum(part) / sum(iterations)."""
    rows = [r for r in cycles if r.get("timing") and r[iters_key] > 0]
    out = {"cycles": len(rows)}
    if not rows:
        return out
    it = np.array([r[iters_key] for r in rows], float)
    for k in SPLIT_KEYS:
        v = np.array([r["timing"].get(k, np.nan) for r in rows], float)
        out[f"{k}_per_iter_median"] = float(np.median(v / it))
        out[f"{k}_per_iter_pooled"] = float(np.nansum(v) / it.sum())
    tot = sum(float(np.nansum([r["timing"].get(k, 0.0) for r in rows])) for k in ("function_evaluations", "linear_solve", "other"))
    for k in ("function_evaluations", "linear_solve", "other"):
        out[f"{k}_share"] = float(np.nansum([r["timing"].get(k, 0.0) for r in rows]) / tot) if tot > 0 else None
    return out


def _median(cycles, key):
    v = [r[key] for r in cycles if r.get(key) is not None and np.isfinite(r[key])]
    return float(np.median(v)) if v else None


def _same_optimum(proj: list, plain: list) -> dict:
    """Cycles where both started from the same state: how far the two optima are apart."""
    rel_cost, d_step, d_T, n = [], [], [], 0
    for a, b in zip(proj, plain):
        if not (a["success"] and b["success"]):
            break
        if np.max(np.abs(np.asarray(a["x_init"]) - np.asarray(b["x_init"]))) > 1e-4:
            break  # the rollouts have drifted apart: later cycles are different problems
        n += 1
        rel_cost.append(abs(a["cost"] - b["cost"]) / max(1.0, abs(a["cost"])))
        d_step.append(float(np.max(np.abs(np.asarray(a["footstep"]) - np.asarray(b["footstep"])))))
        d_T.append(float(np.max(np.abs(np.asarray(a["phase_durations"]) - np.asarray(b["phase_durations"])))))
    return {"cycles_compared": n, "max_rel_cost_diff": max(rel_cost) if rel_cost else None,
            "max_footstep_diff_m": max(d_step) if d_step else None,
            "max_duration_diff_s": max(d_T) if d_T else None}


def run_plain_vs_project(terrains, knots_per_phase: int = 8, prediction_steps=(1, 3), n_cycles: int = 6,
                         max_wall_time: float = 5.0, max_iter: int = 500, plain_max_wall_time: float = 120.0,
                         robot=None, polytopes=None, log=print) -> dict:
    """Roll out the project's RHP and the plain peer on the same `terrains` (interleaved), for
    each prediction-step count in `prediction_steps` (an int or a sequence), `n_cycles` cycles per
    episode. Returns {"config", "by_ps": {"1": {...}, ...}} with per-cycle rows, medians, ratios
    (plain / project) and the per-iteration split of both. The project solves with the bench's
    limits (max_wall_time, max_iter); the plain solves with IPOPT's defaults and only a wall-clock
    guard `plain_max_wall_time` (0 = none)."""
    from pipeline.kinematics import default_polytopes
    from pipeline.robots import talos_robot_model

    robot = robot or talos_robot_model()
    polytopes = polytopes or default_polytopes()
    ps_list = [prediction_steps] if np.isscalar(prediction_steps) else list(prediction_steps)
    fcfg = FormulationConfig(knots_per_phase=knots_per_phase)
    t_opts = timing_options()
    scfg = SolverConfig(max_wall_time=max_wall_time, max_iter=max_iter, print_level=t_opts["print_level"],
                        extra={"print_timing_statistics": "yes"})
    out = {"config": {"knots_per_phase": knots_per_phase, "prediction_steps": ps_list, "n_cycles": n_cycles,
                      "terrains": [t.terrain_id for t in terrains], "formulation": asdict(fcfg),
                      "project_solver": asdict(scfg), "plain_solver": {"ipopt": t_opts, "max_wall_time": plain_max_wall_time,
                                                                       "note": "IPOPT defaults otherwise"},
                      "interleaving": "per terrain, alternating which of the two goes first"},
           "by_ps": {}}
    for ps in ps_list:
        t0 = time.perf_counter()
        rcfg = RHPConfig(method="baseline", prediction_steps=ps, max_cycles=n_cycles)
        proj_c, proj_e, plain_c, plain_e, same = [], [], [], [], []
        for ti, terrain in enumerate(terrains):
            runs = {}
            order = ("project", "plain") if ti % 2 == 0 else ("plain", "project")
            for who in order:
                if who == "project":
                    runs[who] = _project_episode(terrain, rcfg, fcfg, scfg, robot, polytopes)
                else:
                    runs[who] = run_plain_episode(terrain, fcfg, robot, polytopes, ps, n_cycles,
                                                  initial_com=rcfg.initial_com, initial_foot_y=rcfg.initial_foot_y,
                                                  max_wall_time=plain_max_wall_time or None)
            (pc, pe), (qc, qe) = runs["project"], runs["plain"]
            proj_c += pc
            proj_e.append(pe)
            plain_c += qc
            plain_e.append(qe)
            same.append({"terrain_id": terrain.terrain_id, **_same_optimum(pc, qc)})
            log(f"PS{ps} {terrain.terrain_id}: project {pe['cycles_succeeded']}/{pe['cycles_planned']} cycles, "
                f"median {np.median([r['solve_time'] for r in pc]):.3f} s; plain {qe['cycles_succeeded']}/"
                f"{qe['cycles_planned']}, median ipopt {np.median([r['ipopt_time'] for r in qc]):.3f} s, "
                f"wall {np.median([r['wall_time'] for r in qc]):.3f} s")
        proj_med, plain_ipopt, plain_wall = (_median(proj_c, "solve_time"), _median(plain_c, "ipopt_time"),
                                             _median(plain_c, "wall_time"))
        keep = ("terrain_id", "cycle", "status", "success", "iterations", "cost", "footstep", "phase_durations")
        res = {
            "project": {"cycles": [{**{k: r[k] for k in keep}, "solve_time": r["solve_time"], "retried_cold": r["retried_cold"],
                                    "warm_start": r["warm_start"], "timing": r["timing"]} for r in proj_c],
                        "episodes_succeeded": int(sum(e["success"] for e in proj_e)), "episodes": len(proj_e),
                        "cycles_succeeded": int(sum(r["success"] for r in proj_c)),
                        "cycles_planned": int(sum(e["cycles_planned"] for e in proj_e)),
                        "solve_time": stats([r["solve_time"] for r in proj_c]),
                        "iterations_median": _median(proj_c, "iterations"), "per_iteration": _split(proj_c)},
            "plain": {"cycles": [{**{k: r[k] for k in keep}, **{k: r[k] for k in ("wall_time", "build_time", "solve_call_time",
                                                                                   "ipopt_time", "n_x", "n_g", "timing")}}
                                 for r in plain_c],
                      "episodes_succeeded": int(sum(e["success"] for e in plain_e)), "episodes": len(plain_e),
                      "cycles_succeeded": int(sum(r["success"] for r in plain_c)),
                      "cycles_planned": int(sum(e["cycles_planned"] for e in plain_e)),
                      "failures": [e["failure_reason"] for e in plain_e if not e["success"]],
                      "ipopt_time": stats([r["ipopt_time"] for r in plain_c]),
                      "wall_time": stats([r["wall_time"] for r in plain_c]),
                      "build_time": stats([r["build_time"] for r in plain_c]),
                      "solve_call_time": stats([r["solve_call_time"] for r in plain_c]),
                      "iterations_median": _median(plain_c, "iterations"), "per_iteration": _split(plain_c)},
            "same_optimum": same,
            "ratio_plain_ipopt_to_project_solve": (plain_ipopt / proj_med) if (plain_ipopt and proj_med) else None,
            "ratio_plain_wall_to_project_solve": (plain_wall / proj_med) if (plain_wall and proj_med) else None,
            "wall_s": time.perf_counter() - t0,
        }
        pi, qi = res["project"]["per_iteration"], res["plain"]["per_iteration"]
        if pi.get("cycles") and qi.get("cycles"):
            res["ratio_per_iteration"] = {k: qi[f"{k}_per_iter_median"] / pi[f"{k}_per_iter_median"]
                                          for k in SPLIT_KEYS if pi[f"{k}_per_iter_median"] > 0}
        out["by_ps"][str(ps)] = res
        log(f"PS{ps}: project median {proj_med:.3f} s ({res['project']['iterations_median']:.0f} it), plain ipopt "
            f"{plain_ipopt:.3f} s / wall {plain_wall:.3f} s ({res['plain']['iterations_median']:.0f} it): "
            f"x{res['ratio_plain_ipopt_to_project_solve']:.1f} / x{res['ratio_plain_wall_to_project_solve']:.1f}")
    return out


def summary_markdown(res: dict) -> str:
    """The comparison as a Markdown table (one row per side and PS) plus the per-iteration split."""
    lines = ["| PS | side | cycles ok | median solve [s] | median wall / cycle [s] | iterations | per iteration [ms]: "
             "function eval / linear solve / rest of IPOPT |", "|---|---|---|---|---|---|---|"]
    for ps, r in res["by_ps"].items():
        for side in ("project", "plain"):
            s = r[side]
            solve = s["solve_time"]["median"] if side == "project" else s["ipopt_time"]["median"]
            wall = s["solve_time"]["median"] if side == "project" else s["wall_time"]["median"]
            pi = s["per_iteration"]
            split = (" / ".join(f"{1e3 * pi[f'{k}_per_iter_median']:.2f}" for k in ("function_evaluations", "linear_solve", "other"))
                     if pi.get("cycles") else "n/a")
            lines.append(f"| {ps} | {side} | {s['cycles_succeeded']}/{s['cycles_planned']} | {solve:.3f} | {wall:.3f} | "
                         f"{s['iterations_median']:.0f} | {split} |")
        lines.append(f"| {ps} | plain / project | | x{r['ratio_plain_ipopt_to_project_solve']:.2f} | "
                     f"x{r['ratio_plain_wall_to_project_solve']:.2f} | | |")
    return "\n".join(lines)


def main(argv=None) -> int:

    ap = argparse.ArgumentParser(prog="python -m benchmarks.rhp_plain", description=__doc__.split("\n")[0])
    ap.add_argument("--moderate", type=int, default=3, help="moderate bench terrains (seeds of bench-rhp)")
    ap.add_argument("--large", type=int, default=0, help="large bench terrains")
    ap.add_argument("--cycles", type=int, default=6)
    ap.add_argument("--nk", type=int, default=8, help="knots per phase N_k")
    ap.add_argument("--ps", type=int, nargs="+", default=[1, 3], help="prediction steps")
    ap.add_argument("--out", default=None, help="output JSON (default artifacts/bench/rhp_plain.json)")
    args = ap.parse_args(argv)
    terrains = bench_terrains(args.moderate, args.large, args.cycles + max(args.ps) + 1, args.cycles)
    t0 = time.perf_counter()
    res = run_plain_vs_project(terrains, args.nk, args.ps, args.cycles)
    res["total_wall_s"] = time.perf_counter() - t0
    if args.out:
        from pathlib import Path
        out = Path(args.out)
        path = write_bench(out.stem, res, out.parent)
    else:
        path = write_bench("rhp_plain", res)
    with contextlib.suppress(Exception):
        print(summary_markdown(res))
    print(f"wrote {path} ({res['total_wall_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
