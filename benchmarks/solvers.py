"""IPOPT vs fatrop (stage-wise form) on the RHP's cycle NLPs, same run, same terrains.

    python -m benchmarks.solvers [--out artifacts/bench/solvers.json] [--quick] [--cycles N]
                                 [--nk N_k] [--cases 1 3] [--fatrop-max-iter N] [--no-rhp-fatrop]
                                 [--no-fatrop] [--ipopt-variants LABEL:key=value,... ...]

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

`--ipopt-variants` adds IPOPT settings beside the default, on the same cycles in the same run:
each LABEL gets its own RHP loop (`ipopt_rhp_variants`) and its own column in the paired cold
solves, with its objective gap to the default's. Keys that are SolverConfig fields set them
(e.g. `tol=1e-4`); any other key is an IPOPT option (e.g. `linear_solver=spral`, the other
sparse LDL^T solver built into this IPOPT), checked by IPOPT before any work.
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


def ipopt_variant(text: str, base: SolverConfig) -> tuple[str, SolverConfig]:
    """`LABEL:key=value,...` -> (LABEL, `base` with those settings): SolverConfig fields are set,
    any other key goes to `extra` as an IPOPT option; a bad name or value fails here, before work
    (SolverConfig checks every IPOPT option by building a one-variable NLP with it)."""
    from benchmarks.release_fresh import parse_variant

    label, kv = parse_variant(text, flag="--ipopt-variants")
    if label in ("ipopt", "fatrop"):
        raise SystemExit(f"--ipopt-variants: label {label!r} is taken; name the variant otherwise")
    fields = {f for f in asdict(base) if f not in ("name", "extra")}
    extra = dict(base.extra, **{k: v for k, v in kv.items() if k not in fields})
    return label, replace(base, **{k: v for k, v in kv.items() if k in fields}, extra=extra)


def _paired_summary(rows: list, names=("ipopt", "fatrop")) -> dict:
    out = {}
    for name in names:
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
    for name in names[1:]:  # each against the default IPOPT, on the cycles both verified
        both = [r for r in rows if r["ipopt"]["verified"] and r[name]["verified"]]
        gaps = [abs(r[name]["f"] - r["ipopt"]["f"]) / max(abs(r["ipopt"]["f"]), 1e-12) for r in both]
        gap = {"max": float(np.max(gaps)) if gaps else None, "median": float(np.median(gaps)) if gaps else None,
               "within_1e-6": int(sum(g <= 1e-6 for g in gaps))}
        m_i, m_f = out["ipopt"]["solve_time"]["median"], out[name]["solve_time"]["median"]
        ratio = (m_i / m_f) if (m_i and m_f) else None
        if name == "fatrop":  # the keys the fatrop comparison always had
            out["both_verified"], out["objective_rel_gap"], out["median_ratio_ipopt_over_fatrop"] = len(both), gap, ratio
        else:
            out[name].update(both_verified=len(both), objective_rel_gap=gap, median_ratio_ipopt_over_this=ratio)
    return out


def _paired(built, prob, P, landing, foot_patch, solvers, robot, poly, fcfg, lo=None) -> dict:
    """One NLP solved by each of `solvers` ((name, SolverConfig) pairs) from the same cold guess."""
    x0 = initial_guess(built, prob, None)
    row = {}
    for name, cfg in solvers:
        r = solve(built, cfg, P, x0, warm=False)
        st = get_solver(built, cfg, False).stats() if r.status != "build_error" else {}
        row[name] = {"wall": r.wall_time, "iterations": r.iterations, "success": bool(r.success),
                     "verified": _verified(built, r, prob, landing, foot_patch, robot, poly, fcfg, lo),
                     "f": float(r.f), "status": r.status, "split": _split(cfg.name, st, r.wall_time)}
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
        max_wall_time=5.0, paired_every=None, log=print, fatrop=True, ipopt_variants=()) -> dict:
    """`ipopt_variants`: `LABEL:key=value,...` texts (see `ipopt_variant`); `fatrop=False` drops
    fatrop from the loop and the paired solves."""
    paired_every = paired_every or {}
    rhp_fatrop = rhp_fatrop and fatrop
    cycles = cycles or (3 if quick else 8)
    n_mod, n_large = (1, 1) if quick else (3, 3)
    terrains = bench_terrains(n_mod, n_large, cycles + max(cases) + 1, cycles)
    fcfg = FormulationConfig(knots_per_phase=knots)
    robot, poly = talos_robot_model(), default_polytopes()
    ip = SolverConfig(max_wall_time=max_wall_time)
    from pipeline.config import compose, to_container

    # the solver=fatrop group's settings (its tolerance), with this bench's cap
    fa = replace(SolverConfig(**to_container(compose(["solver=fatrop"]).solver)), max_iter=fatrop_max_iter)
    variants = [ipopt_variant(v, ip) for v in ipopt_variants]  # every setting checked before work
    solvers = [("ipopt", ip)] + ([("fatrop", fa)] if fatrop else []) + variants
    names = [n for n, _ in solvers]
    if len(set(names)) != len(names):
        raise SystemExit(f"--ipopt-variants: labels must differ; got {names[1:]}")
    # the loop's settings for the guided NLP (GUIDED_SOLVER over each IPOPT variant)
    guided_solvers = [(n, c if c.name == "fatrop" else replace(c, **GUIDED_SOLVER)) for n, c in solvers]
    res = {"config": {"quick": quick, "cycles": cycles, "knots_per_phase": knots,
                      "terrains": [t.terrain_id for t in terrains], "ipopt": asdict(ip),
                      "fatrop": asdict(fa) if fatrop else None,
                      "ipopt_variants": {n: asdict(c) for n, c in variants},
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
        if variants:
            case["ipopt_rhp_variants"] = {}
        for name, cfg in variants:
            cyc_v, eps_v = [], []
            for t in terrains:
                cyc, ep, _ = run_episode(t, rc, fcfg, cfg, robot, poly)
                cyc_v += cyc
                eps_v.append(ep)
            case["ipopt_rhp_variants"][name] = _rhp_summary(cyc_v, eps_v, cycles * len(terrains))
        rows, guided = [], []
        every = int(paired_every.get(ps, 1))
        for n_done, (built, prob, P, r_loop, sol, landing, foot_patch, family) in enumerate(pending):
            if n_done % every:
                continue
            rows.append(_paired(built, prob, P, landing, foot_patch, solvers, robot, poly, fcfg))
            if ps == 1:  # the locally-guided 1-step NLP (eq. 25-26), this cycle's plan as a perfect oracle
                gshape = HorizonShape("baseline", 0, knots, built.shape.first_swing, terminal="local_objective")
                bg = get_nlp(gshape, fcfg, robot, poly)
                lo = LocalObjective.from_solution(sol, DURATION_SLACK.get(family, 0.15))
                pg = dc_replace(prob, landing_rot=prob.landing_rot[:1], landing_A=prob.landing_A[:1],
                                landing_b=prob.landing_b[:1], landing_d=prob.landing_d[:1], local_objective=lo)
                guided.append(_paired(bg, pg, pack_parameters(bg, pg), landing[:1], foot_patch, guided_solvers,
                                      robot, poly, fcfg, lo))
        case["paired_cold"] = _paired_summary(rows, names)
        case["paired_cold"]["solves"] = len(rows)
        case["paired_cold"]["every_nth_cycle"] = every
        if guided:
            case["guided_ps0_paired_cold"] = _paired_summary(guided, names)
            case["guided_ps0_paired_cold"]["solves"] = len(guided)
        res["cases"][key] = case
        pc = case["paired_cold"]
        log(f"{key}: ipopt loop median {case['ipopt_rhp']['solve_time']['median']:.3f} s "
            f"({case['ipopt_rhp']['cycles_succeeded']}/{case['ipopt_rhp']['cycles_planned']} cycles)"
            + (f"; fatrop loop median {case['fatrop_rhp']['solve_time']['median']} s "
               f"({case['fatrop_rhp']['cycles_succeeded']}/{case['fatrop_rhp']['cycles_planned']})" if rhp_fatrop else ""))
        for name, v in case.get("ipopt_rhp_variants", {}).items():
            log(f"  {name} loop median {v['solve_time']['median']:.3f} s, {v['iterations_median']} iterations "
                f"({v['cycles_succeeded']}/{v['cycles_planned']} cycles)")
        for name in names:
            s = pc[name]
            log(f"  paired cold {name:6s}: median {s['solve_time']['median']:.3f} s  p90 {s['solve_time']['p90']:.3f} s  "
                f"it {s['iterations_median']}  verified {s['success']:.2f}  per-it {1e3 * s['time_per_iteration']['median']:.2f} ms "
                f"split {s['per_iteration_split_median']}")
        if fatrop:
            log(f"  objective gap where both verified ({pc['both_verified']}): {pc['objective_rel_gap']}")
        for name, _ in variants:
            log(f"  {name} objective gap to ipopt ({pc[name]['both_verified']} both verified): {pc[name]['objective_rel_gap']}")
        if "guided_ps0_paired_cold" in case:
            g = case["guided_ps0_paired_cold"]
            for name in names:
                log(f"  guided 1-step cold {name:6s}: median {g[name]['solve_time']['median']:.3f} s  "
                    f"it {g[name]['iterations_median']}  verified {g[name]['success']:.2f}")
            if fatrop:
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
    ap.add_argument("--no-fatrop", action="store_true", help="no fatrop at all (loop and paired solves)")
    ap.add_argument("--ipopt-variants", nargs="*", default=[], metavar="LABEL:key=value,...",
                    help="IPOPT settings beside the default on the same cycles: SolverConfig fields (tol=1e-4) "
                         "or IPOPT options (linear_solver=spral); each gets its own loop and paired column")
    a = ap.parse_args(argv)
    pe = dict(zip(a.paired_every[0::2], a.paired_every[1::2]))
    from pipeline.checks import ConfigError

    try:
        res = run(a.quick, a.cycles, a.nk, tuple(a.cases), a.fatrop_max_iter, not a.no_rhp_fatrop, paired_every=pe,
                  fatrop=not a.no_fatrop, ipopt_variants=tuple(a.ipopt_variants))
    except ConfigError as e:  # a variant IPOPT or SolverConfig rejects, before any work
        raise SystemExit(f"--ipopt-variants: {e}") from None
    if a.out:
        out = Path(a.out)
        path = write_bench(out.stem, res, out.parent)
    else:
        path = write_bench("solvers", res)
    print(f"wrote {path} ({res['total_wall_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
