"""IPOPT vs fatrop (stage-wise form) on the RHP's cycle NLPs, same run, same terrains.

    python -m benchmarks.solvers [--out artifacts/bench/solvers.json] [--quick] [--cycles N]
                                 [--nk N_k] [--cases 1 3] [--fatrop-max-iter N] [--no-rhp-fatrop]

For each baseline case (prediction steps 1 and 3 by default, N_k 8, the bench terrains of
benchmarks.common.bench_terrains):
  * `ipopt_rhp`: the RHP loop with IPOPT (the project's default: warm starts, cold retry), as
    bench-rhp times it;
  * `fatrop_rhp`: the same loop with solver.name=fatrop (an episode stops at its first failure);
  * `paired`: every cycle IPOPT's loop verified, re-solved from the same cold guess by IPOPT and
    by fatrop: time, iterations, success (solver and verifier), the objective's relative gap to
    IPOPT's where both succeed, and each solver's own time split per iteration: function and
    derivative evaluation, the KKT solve (fatrop's search-direction time; for IPOPT what is left
    after evaluation, i.e. MUMPS plus IPOPT's own work), and the rest.
The floor row is the cheapest single iteration seen (one KKT factorisation + one evaluation):
no solver of this NLP that needs >= 1 iteration per cycle does better.
"""
from __future__ import annotations

import argparse
import os
import time
from dataclasses import asdict, replace
from dataclasses import replace as dc_replace
from pathlib import Path

import numpy as np

from benchmarks.common import bench_terrains, stats, write_bench
from benchmarks.rhp import DURATION_SLACK
from pipeline.formulations.centroidal import (FormulationConfig, HorizonShape, LocalObjective, initial_guess,
                                              pack_parameters, unpack)
from pipeline.kinematics import default_polytopes
from pipeline.rhp.cycle import GUIDED_SOLVER, get_nlp
from pipeline.rhp.loop import RHPConfig, run_episode
from pipeline.robots import talos_robot_model
from pipeline.solvers.nlp import SolverConfig, get_solver, solve
from pipeline.verification import verify_solution

_IPOPT_EVALS = ("nlp_f", "nlp_g", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l")
_FATROP_EVALS = ("eval_hess_time", "eval_jac_time", "eval_cv_time", "eval_grad_time", "eval_obj_time")


def _split(name: str, stats_: dict, wall: float) -> dict:
    """Per-solve time split (s) from the solver's own stats."""
    if name == "ipopt":
        ev = float(sum(stats_.get(f"t_wall_{k}", 0.0) for k in _IPOPT_EVALS))
        return {"function_evaluation": ev, "kkt_and_rest": max(wall - ev, 0.0), "kkt": None, "rest": None}
    fs = stats_.get("fatrop", {})
    ev = float(sum(fs.get(k, 0.0) for k in _FATROP_EVALS))
    kkt = float(fs.get("compute_sd_time", 0.0))
    return {"function_evaluation": ev, "kkt": kkt, "rest": max(wall - ev - kkt, 0.0),
            "kkt_and_rest": max(wall - ev, 0.0)}


def _verified(built, r, prob, landing, foot_patch, robot, poly, fcfg, lo=None) -> bool:
    if not r.success or r.x is None:
        return False
    sol = unpack(built, r.x, prob.x_init, r.f, initial_feet=prob.foot_pos, problem=prob)
    return bool(verify_solution(sol, landing, prob.foot_pos, foot_patch, robot, poly, fcfg, x_init=prob.x_init,
                                local_objective=lo).passed)


def _paired_summary(rows: list) -> dict:
    out = {}
    for name in ("ipopt", "fatrop"):
        rs = [r[name] for r in rows]
        its = [r["iterations"] for r in rs]
        per_it = [r["wall"] / max(r["iterations"], 1) for r in rs]
        sp = {k: [r["split"][k] / max(r["iterations"], 1) for r in rs if r["split"][k] is not None]
              for k in ("function_evaluation", "kkt", "rest", "kkt_and_rest")}
        out[name] = {"solve_time": stats([r["wall"] for r in rs]),
                     "iterations_median": float(np.median(its)) if its else None,
                     "iterations_p90": float(np.percentile(its, 90)) if its else None,
                     "success": float(np.mean([r["verified"] for r in rs])) if rs else None,
                     "solver_success": float(np.mean([r["success"] for r in rs])) if rs else None,
                     "time_per_iteration": stats(per_it),
                     "per_iteration_split_median": {k: (float(np.median(v)) if v else None) for k, v in sp.items()},
                     "floor_one_iteration_s": float(np.min(per_it)) if per_it else None}
    both = [r for r in rows if r["ipopt"]["verified"] and r["fatrop"]["verified"]]
    gaps = [abs(r["fatrop"]["f"] - r["ipopt"]["f"]) / max(abs(r["ipopt"]["f"]), 1e-12) for r in both]
    out["both_verified"] = len(both)
    out["objective_rel_gap"] = {"max": float(np.max(gaps)) if gaps else None,
                                "median": float(np.median(gaps)) if gaps else None,
                                "within_1e-6": int(sum(g <= 1e-6 for g in gaps))}
    m_i, m_f = out["ipopt"]["solve_time"]["median"], out["fatrop"]["solve_time"]["median"]
    out["median_ratio_ipopt_over_fatrop"] = (m_i / m_f) if (m_i and m_f) else None
    return out


def _paired(built, prob, P, landing, foot_patch, ip, fa, robot, poly, fcfg, lo=None) -> dict:
    """One NLP solved by IPOPT and by fatrop from the same cold guess."""
    x0 = initial_guess(built, prob, None)
    row = {}
    for name, cfg in (("ipopt", ip), ("fatrop", fa)):
        r = solve(built, cfg, P, x0, warm=False)
        st = get_solver(built, cfg, False).stats() if r.status != "build_error" else {}
        row[name] = {"wall": r.wall_time, "iterations": r.iterations, "success": bool(r.success),
                     "verified": _verified(built, r, prob, landing, foot_patch, robot, poly, fcfg, lo),
                     "f": float(r.f), "status": r.status, "split": _split(name, st, r.wall_time)}
    return row


def _rhp_summary(cycles: list, episodes: list, planned: int) -> dict:
    return {"solve_time": stats([r["solve_time"] for r in cycles]),
            "iterations_median": float(np.median([r["iterations"] for r in cycles])) if cycles else None,
            "cycles_run": len(cycles), "cycles_planned": planned,
            "cycles_succeeded": int(sum(r["success"] for r in cycles)),
            "cycle_success": float(sum(r["success"] for r in cycles) / planned) if planned else None,
            "episodes": len(episodes), "episodes_succeeded": int(sum(e["success"] for e in episodes)),
            "failures": [e["failure_reason"] for e in episodes if not e["success"]]}


def run(quick=False, cycles=None, knots=8, cases=(1, 3), fatrop_max_iter=200, rhp_fatrop=True,
        max_wall_time=5.0, paired_every=None, log=print) -> dict:
    paired_every = paired_every or {}
    cycles = cycles or (3 if quick else 8)
    n_mod, n_large = (1, 1) if quick else (3, 3)
    terrains = bench_terrains(n_mod, n_large, cycles + max(cases) + 1, cycles)
    fcfg = FormulationConfig(knots_per_phase=knots)
    robot, poly = talos_robot_model(), default_polytopes()
    ip = SolverConfig(max_wall_time=max_wall_time)
    from pipeline.config import compose, to_container

    # the solver=fatrop group's settings (its tolerance), with this bench's cap
    fa = replace(SolverConfig(**to_container(compose(["solver=fatrop"]).solver)), max_iter=fatrop_max_iter)
    ip_guided = replace(ip, **GUIDED_SOLVER)  # the loop's IPOPT settings for the guided NLP
    res = {"config": {"quick": quick, "cycles": cycles, "knots_per_phase": knots,
                      "terrains": [t.terrain_id for t in terrains], "ipopt": asdict(ip), "fatrop": asdict(fa),
                      "omp_num_threads": os.environ.get("OMP_NUM_THREADS")}, "cases": {}}
    t_all = time.perf_counter()
    for ps in cases:
        key = f"baseline_ps{ps}"
        rc = RHPConfig(method="baseline", prediction_steps=ps, max_cycles=cycles)
        cyc_i, eps_i, pending = [], [], []
        for t in terrains:
            got = []
            cyc, ep, _ = run_episode(t, rc, fcfg, ip, robot, poly, on_cycle=lambda *a: got.append(a + (t.family,)))
            cyc_i += cyc
            eps_i.append(ep)
            pending += got
        case = {"ipopt_rhp": _rhp_summary(cyc_i, eps_i, cycles * len(terrains))}
        if rhp_fatrop:
            cyc_f, eps_f = [], []
            for t in terrains:
                cyc, ep, _ = run_episode(t, replace(rc, retry_cold=False), fcfg, fa, robot, poly)
                cyc_f += cyc
                eps_f.append(ep)
            case["fatrop_rhp"] = _rhp_summary(cyc_f, eps_f, cycles * len(terrains))
        rows, guided = [], []
        every = int(paired_every.get(ps, 1))
        for n_done, (built, prob, P, r_loop, sol, landing, foot_patch, family) in enumerate(pending):
            if n_done % every:
                continue
            rows.append(_paired(built, prob, P, landing, foot_patch, ip, fa, robot, poly, fcfg))
            if ps == 1:  # the locally-guided 1-step NLP (eq. 25-26), this cycle's plan as a perfect oracle
                gshape = HorizonShape("baseline", 0, knots, built.shape.first_swing, terminal="local_objective")
                bg = get_nlp(gshape, fcfg, robot, poly)
                lo = LocalObjective.from_solution(sol, DURATION_SLACK.get(family, 0.15))
                pg = dc_replace(prob, landing_rot=prob.landing_rot[:1], landing_A=prob.landing_A[:1],
                                landing_b=prob.landing_b[:1], landing_d=prob.landing_d[:1], local_objective=lo)
                guided.append(_paired(bg, pg, pack_parameters(bg, pg), landing[:1], foot_patch, ip_guided, fa,
                                      robot, poly, fcfg, lo))
        case["paired_cold"] = _paired_summary(rows)
        case["paired_cold"]["solves"] = len(rows)
        case["paired_cold"]["every_nth_cycle"] = every
        if guided:
            case["guided_ps0_paired_cold"] = _paired_summary(guided)
            case["guided_ps0_paired_cold"]["solves"] = len(guided)
        res["cases"][key] = case
        pc = case["paired_cold"]
        log(f"{key}: ipopt loop median {case['ipopt_rhp']['solve_time']['median']:.3f} s "
            f"({case['ipopt_rhp']['cycles_succeeded']}/{case['ipopt_rhp']['cycles_planned']} cycles)"
            + (f"; fatrop loop median {case['fatrop_rhp']['solve_time']['median']} s "
               f"({case['fatrop_rhp']['cycles_succeeded']}/{case['fatrop_rhp']['cycles_planned']})" if rhp_fatrop else ""))
        for name in ("ipopt", "fatrop"):
            s = pc[name]
            log(f"  paired cold {name:6s}: median {s['solve_time']['median']:.3f} s  p90 {s['solve_time']['p90']:.3f} s  "
                f"it {s['iterations_median']}  verified {s['success']:.2f}  per-it {1e3 * s['time_per_iteration']['median']:.2f} ms "
                f"split {s['per_iteration_split_median']}")
        log(f"  objective gap where both verified ({pc['both_verified']}): {pc['objective_rel_gap']}")
        if "guided_ps0_paired_cold" in case:
            g = case["guided_ps0_paired_cold"]
            for name in ("ipopt", "fatrop"):
                log(f"  guided 1-step cold {name:6s}: median {g[name]['solve_time']['median']:.3f} s  "
                    f"it {g[name]['iterations_median']}  verified {g[name]['success']:.2f}")
            log(f"  guided objective gap ({g['both_verified']} both verified): {g['objective_rel_gap']}")
    res["total_wall_s"] = time.perf_counter() - t_all
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.solvers", description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=None, help="output JSON path (default artifacts/bench/solvers.json)")
    ap.add_argument("--quick", action="store_true", help="1 moderate + 1 large terrain, 3 cycles")
    ap.add_argument("--cycles", type=int, default=None)
    ap.add_argument("--nk", type=int, default=8)
    ap.add_argument("--cases", type=int, nargs="+", default=[1, 3], help="baseline prediction steps")
    ap.add_argument("--fatrop-max-iter", type=int, default=200)
    ap.add_argument("--paired-every", type=int, nargs="*", default=[3, 2],
                    help="PS N: re-solve every N-th verified cycle in the paired comparison (pairs PS N)")
    ap.add_argument("--no-rhp-fatrop", action="store_true", help="skip the RHP loop with fatrop")
    a = ap.parse_args(argv)
    pe = dict(zip(a.paired_every[0::2], a.paired_every[1::2]))
    res = run(a.quick, a.cycles, a.nk, tuple(a.cases), a.fatrop_max_iter, not a.no_rhp_fatrop, paired_every=pe)
    if a.out:
        out = Path(a.out)
        path = write_bench(out.stem, res, out.parent)
    else:
        path = write_bench("solvers", res)
    print(f"wrote {path} ({res['total_wall_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
