"""RHP solve-time benchmark (thesis ch. 7, Tables 2-3 and 5): baseline vs. multi-fidelity candidates.

    python -m benchmarks.rhp [--out artifacts/bench/rhp.json] [--quick] [--cycles N] [--nk N_k ...]
                                 [--no-throughput | --throughput-only] [--throughput-repeats R]
                                 [--throughput-overrides k=v ...]
                                 [--oracle DIR] [--lg-only] [--rti-iterations N ...] [--rti-qpsol NAME]
                                 [--rti-variants NAME:K=V,... ...]

A fixed terrain set (moderate and large slopes sampled with `pipeline.terrain.sample_terrain` from
fixed seeds) and a fixed number of cycles per episode. For every case (method, prediction steps)
it reports, over all cycles that were run: median / p90 solve time (s, warm + cold retry when one
happened), median IPOPT iterations, cycle success (succeeded / planned), episode success, and the
median as a ratio to the baseline PS=1 median of the same run, for each N_k given. Four more
cases time the execution horizon alone (PS=0) on the cycles of the baseline PS=1 episodes (see
`_PS0Probe`): towards the far goal cold / warm re-solved, and the locally-guided 1-step NLP
(eq. 25-26) cold / warm-started as in the RHP loop. `throughput` times the `rollouts` stage with
1 and 2 workers. With a trained oracle, `lg-rti_trained` (ours) runs the `lg` loop with the
warm-started real-time iteration (pipeline.solvers.rti) on the same terrains, reporting how often
its verified plan was enough and its time against the IPOPT `lg` row of the same run.

Per-solve limits (`max_wall_time`, `max_iter`) keep failing cases from dominating the runtime; they
are recorded in the output. Run it alone on an idle core: the numbers are wall-clock times.
"""
from __future__ import annotations

import argparse
import os
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from benchmarks.common import bench_terrains, stats, write_bench
from pipeline.formulations.centroidal import (FormulationConfig, HorizonShape, LocalObjective, initial_guess, other,
                                              pack_parameters, unpack)
from pipeline.kinematics import default_polytopes
from pipeline.rhp.cycle import clear_nlp_cache, get_nlp
from pipeline.rhp.loop import RHPConfig, run_episode
from pipeline.robots import talos_robot_model
from pipeline.solvers.nlp import SolverConfig, solve
from pipeline.solvers.rti import RTIConfig
from pipeline.verification import verify_solution

GUIDED_WARM_MU_INIT, GUIDED_WARM_BOUND_PUSH = 1e-5, 1e-6
# the guided NLP's warm re-solve keeps IPOPT's gradient-based scaling: 13.5 iterations against
# 16.5 unscaled (14 with mu_init 1e-4), measured at N_k 8 on the bench terrains; its cold solve
# prefers no scaling (26 vs 31) but the warm solve is the one the learned planner runs
GUIDED_SCALING = "gradient-based"
CASES = (("baseline", 1), ("baseline", 2), ("mf1", 1), ("mf2", 1), ("mf3", 1),
         ("mf1-L0", 1), ("mf2-L", 1), ("mf3-L", 1), ("baseline", 3))
# eq. 26 slack of the locally-guided NLP per terrain family (thesis ch. 7.3 / 7.4)
RTI_DEFAULT_ITERATIONS = RTIConfig().iterations
DURATION_SLACK = {"moderate": 0.6, "large": 0.15, "flat": 0.6}


def _window(cycles: list, episodes: list) -> dict | None:
    """Large-slope episodes scored over their window (thesis ch. 7.4), cycles of the window only."""
    eps = [e for e in episodes if e["large_step"] >= 0]
    short = [e for e in eps if e["window_end"] >= e["cycles_planned"]]  # episode shorter than its window
    eps = [e for e in eps if e["window_end"] < e["cycles_planned"]]
    if not eps:
        return None
    reached = [e for e in eps if e["window_reached"]]
    cyc = [r for r in cycles if r["in_window"]]
    return {"episodes": len(eps), "episodes_shorter_than_window": len(short), "reached_window": len(reached),
            "window_success": float(np.mean([e["window_success"] for e in reached])) if reached else None,
            "window_cycles": len(cyc), "window_cycle_success": float(np.mean([r["success"] for r in cyc])) if cyc else None,
            "window_solve_time": stats([r["solve_time"] for r in cyc]),
            "large_steps": [e["large_step"] for e in eps]}


def _summary(cycles: list, episodes: list, planned: int) -> dict:
    times = [r["solve_time"] for r in cycles]
    return {"solve_time": stats(times), "large_slope_window": _window(cycles, episodes),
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
    (the 1-step NLP, PS=0) is solved

    * `ps0_cold`: towards the far goal (eq. 13) from the cold guess, then `ps0_warm_resolve`:
      re-solved warm (primal + multipliers of that solution) after moving the initial CoM
      position / velocity by up to `perturb` (m, m/s);
    * `guided_ps0`: the locally-guided 1-step NLP (eq. 25-26) that the learned planner solves, with
      the PS=1 solution's execution horizon as a perfect oracle's local objective, warm-started as
      in the RHP loop (the guided solve of the same swing foot two cycles back, translated, with
      its multipliers); `guided_ps0_cold` the same from the cold guess. Both are verified."""

    def __init__(self, fcfg, scfg, robot, poly, perturb: float = 0.01, guided_scfg=None):
        self.fcfg, self.scfg, self.robot, self.poly, self.perturb = fcfg, scfg, robot, poly, perturb
        self.guided_scfg = guided_scfg or scfg
        self.rng = np.random.default_rng(0)
        self.rows = {k: [] for k in ("ps0_cold", "ps0_warm_resolve", "guided_ps0", "guided_ps0_cold")}
        self.start_episode()

    def start_episode(self, family: str = "moderate"):
        self.same_side = {}
        self.duration_slack = DURATION_SLACK.get(family, 0.15)

    def _record(self, key, r, verified=None):
        self.rows[key].append((r.wall_time, r.iterations, bool(r.success and (verified is None or verified))))

    def __call__(self, built, prob, P, res, sol, landing, foot_patch):
        self.landing, self.foot_patch = landing, foot_patch
        swing = built.shape.first_swing
        shape = HorizonShape("baseline", 0, self.fcfg.knots_per_phase, swing)
        b0 = get_nlp(shape, self.fcfg, self.robot, self.poly)
        p0 = replace(prob, landing_rot=prob.landing_rot[:1], landing_A=prob.landing_A[:1],
                     landing_b=prob.landing_b[:1], landing_d=prob.landing_d[:1])
        r = solve(b0, self.scfg, pack_parameters(b0, p0), initial_guess(b0, p0, None), warm=False)
        self._record("ps0_cold", r)
        if r.success:
            p1 = replace(p0, x_init=p0.x_init + np.r_[self.rng.uniform(-self.perturb, self.perturb, 6), np.zeros(3)])
            r2 = solve(b0, self.scfg, pack_parameters(b0, p1), r.x, r.lam_g, r.lam_x, warm=True)
            self._record("ps0_warm_resolve", r2)
        # locally-guided 1-step NLP with the ground truth's local objective
        gshape = HorizonShape("baseline", 0, self.fcfg.knots_per_phase, swing, terminal="local_objective")
        bg = get_nlp(gshape, self.fcfg, self.robot, self.poly)
        lo = LocalObjective.from_solution(sol, self.duration_slack)
        pg = replace(p0, local_objective=lo)
        Pg = pack_parameters(bg, pg)
        x_cold = initial_guess(bg, pg, None)
        rc = solve(bg, self.guided_scfg, Pg, x_cold, warm=False)
        sol_c = self._verified(bg, rc, pg, lo)
        self._record("guided_ps0_cold", rc, sol_c is not None)
        best = sol_c
        if swing in self.same_side:
            old = self.same_side[swing]
            stance = other(swing)
            delta = pg.foot_pos[stance] - old.initial_feet[stance]
            x0 = initial_guess(bg, pg, old, translate=delta)
            rw = solve(bg, self.guided_scfg, Pg, x0, old.lam_g, old.lam_x, warm=True)
            sol_w = self._verified(bg, rw, pg, lo)
            self._record("guided_ps0", rw, sol_w is not None)
            best = sol_w or sol_c
        if best is not None:  # the next same-side cycle warm-starts from it
            self.same_side[swing] = best

    def _verified(self, bg, r, pg, lo):
        """The solution of a successful solve that passes verification (with eq. 26), else None."""
        if not r.success or r.x is None:
            return None
        s = unpack(bg, r.x, pg.x_init, r.f, r.lam_g, r.lam_x, initial_feet=pg.foot_pos, problem=pg)
        ok = verify_solution(s, [self.landing[0]], pg.foot_pos, self.foot_patch, self.robot, self.poly,
                             self.fcfg, x_init=pg.x_init, local_objective=lo).passed
        return s if ok else None

    def results(self) -> dict:
        def mk(rows, key):
            t, it, ok = (list(c) for c in zip(*rows)) if rows else ([], [], [])
            return {"method": "baseline", "prediction_steps": 0, "terminal": "local_objective" if key.startswith("guided") else "goal",
                    "solve_time": stats(t), "iterations_median": float(np.median(it)) if it else None,
                    "solves": len(t), "solve_success": float(np.mean(ok)) if ok else None}
        return {k: mk(v, k) for k, v in self.rows.items()}


def _lg_trained(terrains, oracle_dir: Path, cycles: int, fcfg, scfg, robot, poly, log=print,
                rti_runs=()) -> dict:
    """LG-RHP (`lg` and `lg-fallback`) with a trained oracle (`oracle_<family>.safetensors` in
    oracle_dir, e.g. an augment artifact's final/) on the bench terrains; the oracle call's time
    (features + forward pass + back to the world frame) is reported apart. rti_runs: (key, RTIConfig)
    pairs, each an `lg` run with the warm-started real-time iteration (ours, `_rti_summary`)."""
    from pipeline.oracle.network import OracleNetwork

    out = {}
    for method, key, rti in [(m, f"{m}_trained", None) for m in ("lg", "lg-fallback")] + \
            [("lg", k, r) for k, r in rti_runs]:
        cyc_all, eps = [], []
        before = _rti_counters(fcfg, robot, poly, rti) if rti is not None else None
        for t in terrains:
            path = oracle_dir / f"oracle_{t.family}.safetensors"
            if not path.is_file():
                continue
            cyc, ep, _ = run_episode(t, RHPConfig(method=method, prediction_steps=0, max_cycles=cycles), fcfg, scfg,
                                     robot, poly, oracle=OracleNetwork.load(path), rti=rti)
            cyc_all += cyc
            eps.append(ep)
        if not eps:
            return {}
        out[key] = {"method": method, "prediction_steps": 0, "oracle": str(oracle_dir),
                    **_summary(cyc_all, eps, cycles * len(eps)),
                    "oracle_call": stats([r["oracle_time"] for r in cyc_all]),
                    "fallback_cycles": int(sum(r["fallback_used"] for r in cyc_all)),
                    "online_cycles": int(sum(bool(r["online"]) for r in cyc_all if r["online"] is not None))}
        s = out[key]
        if rti is not None:
            s["rti"] = _rti_summary(rti, cyc_all, before, _rti_counters(fcfg, robot, poly, rti), out.get("lg_trained"))
        log(f"{key:18s} episodes {s['episodes_succeeded']}/{s['episodes']}  cycles {s['cycles_succeeded']}/"
            f"{s['cycles_planned']}  median {s['solve_time']['median']:.3f} s  p90 {s['solve_time']['p90']:.3f} s  "
            f"oracle {1e3 * s['oracle_call']['median']:.3f} ms"
            + (f"  RTI accepted {s['rti']['accepted']}/{s['rti']['used']} used ({s['rti']['cycles']} cycles), "
               f"QP {s['rti']['qp_time_per_call']:.4f} s / eval {s['rti']['eval_time_per_call']:.4f} s per RTI, "
               f"median x{s['rti']['median_ratio_to_lg']:.2f} of lg" if rti is not None and s["rti"]["used"] else ""))
    return out


def _rti_counters(fcfg, robot, poly, rti=None) -> dict:
    """This process's RTI counters of the guided 1-step NLP (both swing sides share them; a
    stage-wise `rti`: those of its stage-wise problem)."""
    from pipeline.solvers.rti import rti_totals

    return rti_totals(get_nlp(HorizonShape("baseline", 0, fcfg.knots_per_phase, "L", terminal="local_objective"),
                              fcfg, robot, poly), rti)


def _rti_summary(rti, cycles: list, before: dict, after: dict, lg: dict | None) -> dict:
    """How often the real-time iteration's plan was enough (verified, no IPOPT solve) and where its
    time went. `used`: cycles on which it ran (the warm-started ones; counted by the solver);
    `accepted`: rows whose plan it produced (status RTI_Done). Times over every cycle run, a
    failed cycle with its time; the ratio is to the IPOPT `lg` row of the same run."""
    from pipeline.solvers.rti import RTI_STATUS

    d = {k: after[k] - before[k] for k in after}
    used, acc = int(d["calls"]), int(sum(r["status"] == RTI_STATUS for r in cycles))
    med = stats([r["solve_time"] for r in cycles])["median"]
    lg_med = lg["solve_time"]["median"] if lg else None
    return {"config": asdict(rti), "cycles": len(cycles), "used": used, "accepted": acc,
            "accepted_fraction_of_cycles": acc / len(cycles) if cycles else None,
            "accepted_fraction_of_used": acc / used if used else None, "qp_failed": int(d["qp_failed"]),
            "sqp_iterations_per_call": d["iterations"] / used if used else None,
            "eval_time_per_call": d["eval_time"] / used if used else None,
            "qp_time_per_call": d["qp_time"] / used if used else None,
            # com_rows near: rows of the last QP of each SQP step, and re-solves with violated rows added
            "qp_rows_per_step": d["qp_rows"] / d["iterations"] if d.get("qp_rows") and d["iterations"] else None,
            "qp_resolves": int(d.get("qp_resolves", 0)),
            "convexify_time_per_call": d.get("convexify_time", 0.0) / used if used else None,
            # the QP's share of the RTI's own time, and of all cycle time (fallback solves included)
            "qp_share_of_rti_time": d["qp_time"] / (d["qp_time"] + d["eval_time"] + d.get("convexify_time", 0.0))
            if d["qp_time"] > 0 else None,
            "qp_share_of_cycle_time": d["qp_time"] / sum(r["solve_time"] for r in cycles) if cycles else None,
            "accepted_cycle_time": stats([r["solve_time"] for r in cycles if r["status"] == RTI_STATUS]),
            "fallback_cycle_time": stats([r["solve_time"] for r in cycles
                                          if r["warm_start"] and r["status"] != RTI_STATUS]),
            "median_ratio_to_lg": (med / lg_med) if (med is not None and lg_med) else None,
            "p90_ratio_to_lg": (stats([r["solve_time"] for r in cycles])["p90"] / lg["solve_time"]["p90"])
            if lg and lg["solve_time"]["p90"] else None}


def default_oracle_dir(store: Path | None = None) -> Path | None:
    """The final oracles of the store's (default: the repository's artifacts/) LATEST augment
    artifact, if any."""
    from pipeline.artifacts.latest import read_latest

    root = (store or Path(__file__).resolve().parents[1] / "artifacts") / "augment"
    v = read_latest(root, ValueError)
    d = root / v / "final" if v else None
    return d if d is not None and d.is_dir() else None


def run(quick: bool = False, cycles: int | None = None, knots: int = 8, cases=CASES,
        max_wall_time: float = 5.0, max_iter: int = 500, log=print, oracle_dir: Path | None = None,
        rti_runs=()) -> dict:
    cycles = cycles or (3 if quick else 8)
    n_mod, n_large = (1, 1) if quick else (3, 3)
    if quick and cases:
        cases = tuple(c for c in cases if c != ("baseline", 3)) + (("baseline", 3),)
    max_ps = max(ps for _, ps in (cases or CASES))  # the same terrains with or without the cases
    terrains = bench_terrains(n_mod, n_large, cycles + max_ps + 1, cycles)
    fcfg = FormulationConfig(knots_per_phase=knots)
    if quick:
        max_iter = min(max_iter, 300)
    scfg = SolverConfig(max_wall_time=max_wall_time, max_iter=max_iter)
    robot, poly = talos_robot_model(), default_polytopes()
    results = {"config": {"quick": quick, "cycles": cycles, "knots_per_phase": knots,
                          "terrains": [t.terrain_id for t in terrains], "formulation": asdict(fcfg),
                          "solver": asdict(scfg), "guided_solver_warm": {"warm_mu_init": GUIDED_WARM_MU_INIT,
                                                                         "warm_bound_push": GUIDED_WARM_BOUND_PUSH,
                                                                         "nlp_scaling_method": GUIDED_SCALING},
                          "polytopes": "default_polytopes(): 3000 samples, kinematics defaults", "omp_num_threads": os.environ.get("OMP_NUM_THREADS"),
                          "load_average_at_start": list(os.getloadavg())},
               "cases": {}}
    t_all = time.perf_counter()
    # the guided 1-step NLP starts close to its optimum: a small barrier and bound push (measured
    # 12 vs 17.5 iterations at N_k 8; the same setting costs iterations in the multi-step RHP)
    guided_scfg = replace(scfg, warm_mu_init=GUIDED_WARM_MU_INIT, warm_bound_push=GUIDED_WARM_BOUND_PUSH,
                          nlp_scaling_method=GUIDED_SCALING)
    probe = _PS0Probe(fcfg, scfg, robot, poly, guided_scfg=guided_scfg)
    for method, ps in cases:
        t0 = time.perf_counter()
        n_cyc = min(cycles, 2) if (quick and ps >= 3) else cycles
        rc = RHPConfig(method=method, prediction_steps=ps, max_cycles=n_cyc)
        cyc_all, eps = [], []
        probed = (method, ps) == ("baseline", 1)
        for t in terrains:
            # the probe's solves run after the episode, in cycle order, so the timed RHP cycles
            # run back to back as in a rollout (same iterations either way)
            pending = []
            cyc, ep, _ = run_episode(t, rc, fcfg, scfg, robot, poly,
                                     on_cycle=(lambda *a: pending.append(a)) if probed else None)
            probe.start_episode(t.family)
            for args in pending:
                probe(*args)
            cyc_all += cyc
            eps.append(ep)
        key = f"{method}_ps{ps}"
        results["cases"][key] = {"method": method, "prediction_steps": ps, **_summary(cyc_all, eps, n_cyc * len(terrains)),
                                 "wall_s": time.perf_counter() - t0}
        s = results["cases"][key]
        log(f"{key:12s} episodes {s['episodes_succeeded']}/{s['episodes']}  cycles {s['cycles_succeeded']}/"
            f"{s['cycles_planned']}  median {s['solve_time']['median']:.3f} s  p90 {s['solve_time']['p90']:.3f} s  "
            f"it {s['iterations_median']:.0f}  ({s['wall_s']:.0f} s)")
    if oracle_dir is not None:
        results["cases"].update(_lg_trained(terrains, Path(oracle_dir), cycles, fcfg, scfg, robot, poly, log,
                                            rti_runs))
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
    results["config"]["load_average_at_end"] = list(os.getloadavg())
    return results


def throughput(jobs=(1, 2), experiment: str = "demo", overrides=(), repeats: int = 5, log=print) -> dict:
    """Wall time of the `rollouts` stage of `experiment` with 1 and 2 workers (same tasks, fresh
    temporary artifact store; terrains and kinematics are produced first and not timed), and the
    per-cycle solve-time median of each run (it rises when both cores solve at once).

    This VM's speed with both cores busy drifts by tens of percent within minutes, so the runs are
    interleaved (1, 2, 1, 2, ...) `repeats` times; the speed-up is the median over the adjacent
    pairs, and each pair also reports how much the per-cycle solve slowed with two workers.
    Every run starts cold, as a fresh `make rollouts` does: this process's NLP cache is cleared
    (1 worker runs in-process) and joblib's reusable worker processes are shut down (else the
    2-worker runs after the first would reuse their built NLPs)."""
    import shutil
    import tempfile

    import pandas as pd
    from joblib.externals.loky import get_reusable_executor

    from pipeline.config import compose
    from pipeline.stage import run_by_name

    root = Path(tempfile.mkdtemp(prefix="bench-throughput-"))
    out = {"experiment": experiment, "overrides": list(overrides), "repeats": repeats, "pairs": []}
    try:
        for rep in range(repeats):
            pair = {}
            for n in jobs:
                cfg = compose([f"experiment={experiment}", f"paths.artifacts={root}", "progress=false",
                               f"parallel.n_jobs={n}", *overrides])
                run_by_name("terrains", cfg), run_by_name("kinematics", cfg)
                shutil.rmtree(root / "rollouts", ignore_errors=True)
                clear_nlp_cache()
                get_reusable_executor().shutdown(wait=True)
                t0 = time.perf_counter()
                art = run_by_name("rollouts", cfg)
                wall = time.perf_counter() - t0
                cyc = pd.read_parquet(art.file("cycles.parquet"))
                pair[str(n)] = {"n_jobs": n, "wall_s": wall, "cycles": int(len(cyc)),
                                "solve_time_median": float(cyc["solve_time"].median()),
                                "solve_time_sum": float(cyc["solve_time"].sum())}
                log(f"[{rep + 1}/{repeats}] rollouts ({experiment}) with {n} worker(s): {wall:.1f} s, "
                    f"{len(cyc)} cycles, median solve {cyc['solve_time'].median():.3f} s")
            if "1" in pair and "2" in pair:
                pair["speedup_2_vs_1"] = pair["1"]["wall_s"] / pair["2"]["wall_s"]
                pair["solve_median_ratio_2_vs_1"] = pair["2"]["solve_time_median"] / pair["1"]["solve_time_median"]
            out["pairs"].append(pair)
    finally:
        shutil.rmtree(root, ignore_errors=True)
    pairs = [p for p in out["pairs"] if "speedup_2_vs_1" in p]
    if pairs:
        mid = sorted(pairs, key=lambda p: p["speedup_2_vs_1"])[(len(pairs) - 1) // 2]
        out["runs"] = {k: mid[k] for k in ("1", "2")}  # the median pair
        out["speedup_2_vs_1"] = mid["speedup_2_vs_1"]
        out["speedup_2_vs_1_all"] = [p["speedup_2_vs_1"] for p in pairs]
        out["solve_median_ratio_2_vs_1"] = mid["solve_median_ratio_2_vs_1"]
        out["solve_median_ratio_2_vs_1_all"] = [p["solve_median_ratio_2_vs_1"] for p in pairs]
    return out


LABELS = {"baseline_ps1": "baseline, 1 prediction step", "baseline_ps2": "baseline, 2 prediction steps",
          "baseline_ps3": "baseline, 3 prediction steps (ground truth)", "mf1_ps1": "mf1 (linear CoM)",
          "mf2_ps1": "mf2 (convex, rectangle feet)", "mf3_ps1": "mf3 (convex, point feet)",
          "mf1-L0_ps1": "ours: mf1-L0 (mf1, execution horizon ends at L = 0)",
          "mf2-L_ps1": "ours: mf2-L (mf2 + relaxed L, psi weight 1000)", "mf3-L_ps1": "ours: mf3-L (mf3 + relaxed L)",
          "ps0_cold": "execution horizon, far goal, cold", "ps0_warm_resolve": "execution horizon, far goal, warm re-solve",
          "lg_trained": "LG-RHP, trained oracle (the `lg` loop)", "lg-fallback_trained": "ours: LG-fallback, trained oracle",
          "lg-rti_trained": "ours: LG-RTI, trained oracle (SQP steps, verified, else IPOPT; every cycle run, failed ones with their time)",
          "guided_ps0": "locally-guided execution horizon (eq. 25-26), warm", "guided_ps0_cold": "locally-guided execution horizon, cold"}


def summary_markdown(res: dict) -> str:
    """The benchmark as Markdown tables (one per N_k), for the README and the closing notes."""
    out = []
    for nk, r in res.get("by_knots", {}).items():
        out += [f"N_k = {nk}:", "", "| case | success | median / p90 solve [s] | iterations | median vs baseline PS1 |",
                "|---|---|---|---|---|"]
        order = [k for k in LABELS if k in r["cases"]] + [k for k in r["cases"] if k not in LABELS]
        for key in order:
            c = r["cases"][key]
            if "episodes" in c:
                ok = f"{c['episodes_succeeded']}/{c['episodes']} episodes, {c['cycles_succeeded']}/{c['cycles_planned']} cycles"
                w = c.get("large_slope_window")
                if w and w["window_success"] is not None:
                    ok += (f"; large-slope windows {round(w['window_success'] * w['reached_window'])}/"
                           f"{w['reached_window']} ({w['episodes'] - w['reached_window']} failed before)")
            else:
                ok = f"{round(c['solve_success'] * c['solves'])}/{c['solves']} solves verified"
            if c.get("rti"):  # ours, lg-rti: how often its plan was kept, and its time against lg's
                rt = c["rti"]
                cf = rt["config"]
                ok += (f"; RTI plan kept on {rt['accepted']}/{rt['used']} warm cycles ({cf['iterations']} SQP steps, "
                       f"{cf.get('qpsol', 'piqp')}, {cf.get('layout', 'reference')} layout, {cf.get('hessian', 'exact')} Hessian)")
                if rt["median_ratio_to_lg"] is not None:
                    ok += f", median x{rt['median_ratio_to_lg']:.2f} of `lg`"
            st = c["solve_time"]
            ratio = c["median_ratio_to_baseline_ps1"]
            its = c["iterations_median"]
            out.append(f"| {LABELS.get(key, key)} | {ok} | {st['median']:.3f} / {st['p90']:.3f} | "
                       f"{'-' if its is None else f'{its:.0f}'} | {'-' if ratio is None else f'{ratio:.2f}'} |")
        out.append("")
    tp = res.get("throughput")
    if tp and "speedup_2_vs_1" in tp:
        r1, r2 = tp["runs"]["1"], tp["runs"]["2"]
        out.append(f"Rollouts stage ({tp['experiment']} {' '.join(tp.get('overrides', []))}, {r1['cycles']} cycles), "
                   f"median of {len(tp.get('speedup_2_vs_1_all', [1]))} interleaved pairs: 1 worker {r1['wall_s']:.1f} s, "
                   f"2 workers {r2['wall_s']:.1f} s: {tp['speedup_2_vs_1']:.2f}x; per-cycle solve median "
                   f"{r1['solve_time_median']:.3f} -> {r2['solve_time_median']:.3f} s.")
        if len(tp.get("speedup_2_vs_1_all", [])) > 1:
            out.append("All pairs: " + ", ".join(
                f"{a:.2f}x (solve median x{b:.2f})" for a, b in zip(tp["speedup_2_vs_1_all"], tp["solve_median_ratio_2_vs_1_all"])) + ".")
    return "\n".join(out)


# the QP solvers tried on the captured lg-rti QPs (casadi conic plugin, options, warm inputs given):
# the active-set ones (qpoases hot-starts from its previous call by itself; daqp and qrqp take the
# multipliers as the initial working set), the first-order ones warm-started with x0 / lam_a0 / lam_x0
REPLAY_SOLVERS = {
    "piqp": ("piqp", {}),
    "qpoases-dense": ("qpoases", {"printLevel": "none"}),
    "qpoases-sparse": ("qpoases", {"printLevel": "none", "sparse": True}),
    "qpoases-schur": ("qpoases", {"printLevel": "none", "schur": True}),
    "daqp": ("daqp", {}),
    "qrqp": ("qrqp", {"max_iter": 300}),
    "osqp-warm": ("osqp", {"osqp": {"eps_abs": 1e-8, "eps_rel": 1e-8, "max_iter": 20000, "polish": True, "verbose": False}}),
    "proxqp-warm": ("proxqp", {"proxqp": {"eps_abs": 1e-8}}),
    "highs": ("highs", {}),
    # the same QPs shifted, H + 200 I (convex on most of them: the sampled QPs' most negative
    # eigenvalues are -0.4 to -370, see hessian_inertia_sample): whether an active-set solver is
    # fast once convexity is not the obstacle (a modified QP, its step not compared)
    "piqp-shift200": ("piqp", {}, 200.0),
    "qpoases-sparse-shift200": ("qpoases", {"printLevel": "none", "sparse": True}, 200.0),
    "daqp-shift200": ("daqp", {}, 200.0),
    "highs-shift200": ("highs", {}, 200.0),
}
REPLAY_REFERENCE = ("piqp", {"piqp": {"eps_abs": 1e-10, "eps_rel": 1e-12}})


def _capture_rti_qps(terrains, oracle_dir: Path, cycles: int, fcfg, scfg, robot, poly) -> tuple:
    """Every QP the default lg-rti (piqp, reference layout, exact Hessian) solves on the bench
    terrains, as (built, [dict of the QP's inputs and piqp's step]), in the loop's order."""
    import casadi as ca

    from pipeline.oracle.network import OracleNetwork
    from pipeline.solvers import rti as rti_mod

    rec, real = [], rti_mod.qp_step

    def grab(S, **a):
        out = real(S, **a)
        rec.append({"h": np.asarray(ca.DM(a["h"]).nonzeros()), "a": np.asarray(ca.DM(a["a"]).nonzeros()),
                    **{k: np.asarray(a[k], float).reshape(-1) for k in ("g", "lba", "uba", "lbx", "ubx", "lam_a0", "lam_x0")},
                    "dx": out[0], "ok": out[4]})
        return out

    rti_mod.qp_step = grab
    try:
        for t in terrains:
            path = oracle_dir / f"oracle_{t.family}.safetensors"
            if path.is_file():
                run_episode(t, RHPConfig(method="lg", prediction_steps=0, max_cycles=cycles), fcfg, scfg, robot, poly,
                            oracle=OracleNetwork.load(path), rti=RTIConfig(enabled=True))
    finally:
        rti_mod.qp_step = real
    return get_nlp(HorizonShape("baseline", 0, fcfg.knots_per_phase, "L", terminal="local_objective"), fcfg, robot,
                   poly), rec


def _replay_child(qpsol, opts, h_sp, a_sp, qps, queue, shift=0.0):
    import casadi as ca

    from pipeline.solvers.rti import _qp_options
    n = h_sp.size1()
    hq_sp = h_sp + ca.Sparsity.diag(n) if shift else h_sp
    eye = ca.DM(ca.Sparsity.diag(n), shift)
    try:
        S = ca.conic("replay", qpsol, {"h": hq_sp, "a": a_sp}, _qp_options(qpsol, opts))
    except Exception as e:  # noqa: BLE001 - recorded
        queue.put(("build_error", str(e).strip().splitlines()[-1]))
        return
    for i, q in enumerate(qps):
        t0 = time.perf_counter()
        try:
            h = ca.project(ca.DM(h_sp, q["h"]) + eye, hq_sp) if shift else ca.DM(h_sp, q["h"])
            out = S(h=h, g=q["g"], a=ca.DM(a_sp, q["a"]), lba=q["lba"], uba=q["uba"], lbx=q["lbx"],
                    ubx=q["ubx"], x0=np.zeros(h_sp.size1()), lam_a0=q["lam_a0"], lam_x0=q["lam_x0"])
            st = S.stats()
            ok, status, dx = bool(st.get("success")), str(st.get("return_status")), np.asarray(out["x"]).reshape(-1)
        except Exception as e:  # noqa: BLE001 - a failed QP
            ok, status, dx = False, "exception: " + str(e).strip().splitlines()[-1][:100], None
        queue.put((i, time.perf_counter() - t0, ok and dx is not None and bool(np.all(np.isfinite(dx))), status, dx))


def qp_replay(terrains, oracle_dir: Path, cycles: int, fcfg, scfg, robot, poly, solvers=tuple(REPLAY_SOLVERS),
              cap_s: float = 30.0, log=print) -> dict:
    """Ours, lg-rti's QP floor: the captured QPs of the default lg-rti run (_capture_rti_qps), each
    solver of REPLAY_SOLVERS on all of them in the loop's order (a forked process each, stopped
    after cap_s: the times are over the QPs it reached), against a tight piqp solve of the same QP:
    the step within 1e-6 (relative, max norm) and the QP's objective within 1e-6 relative (the
    step is not unique: most force directions have no curvature). Also the Hessian's inertia on a
    sample and how many CoM-polytope rows (eq. 16) are ever near their bound at piqp's step."""
    import multiprocessing as mp

    import casadi as ca

    from pipeline.solvers.rti import com_row_mask, rti_functions

    built, qps = _capture_rti_qps(terrains, oracle_dir, cycles, fcfg, scfg, robot, poly)
    qps = [q for q in qps if q["ok"]]
    fn = rti_functions(built)
    h_sp, a_sp = fn["h_sp"], fn["a_sp"]
    ctx = mp.get_context("fork")

    def run_one(qpsol, opts, shift=0.0):
        queue = ctx.Queue()
        proc = ctx.Process(target=_replay_child, args=(qpsol, opts, h_sp, a_sp, qps, queue, shift), daemon=True)
        proc.start()
        rows, t_end = [], time.perf_counter() + cap_s
        while len(rows) < len(qps) and time.perf_counter() < t_end:
            try:
                item = queue.get(timeout=max(0.05, t_end - time.perf_counter()))
            except Exception:  # noqa: BLE001 - queue.Empty: the cap was reached
                break
            if item[0] == "build_error":
                proc.join(5)
                return None, item[1]
            rows.append(item)
        if proc.is_alive():
            proc.terminate()
        proc.join(5)
        return rows, None

    ref_rows, _ = run_one(*REPLAY_REFERENCE)
    ref = {i: dx for i, _, ok, _, dx in ref_rows if ok}
    Hs = [np.asarray(ca.DM(h_sp, q["h"])) for q in qps]

    def obj(i, d):
        return 0.5 * d @ Hs[i] @ d + qps[i]["g"] @ d

    out = {"qps": len(qps), "n_x": built.n_x, "n_g": built.n_g, "h_nnz": h_sp.nnz(), "a_nnz": a_sp.nnz(),
           "reference": {"qpsol": REPLAY_REFERENCE[0], "options": REPLAY_REFERENCE[1], "solved": len(ref)},
           "cap_s": cap_s, "solvers": {}}
    for name in solvers:
        qpsol, opts, shift = (REPLAY_SOLVERS[name] + (0.0,))[:3]
        rows, err = run_one(qpsol, opts, shift)
        if rows is None:
            out["solvers"][name] = {"qpsol": qpsol, "options": opts, "build_error": err}
            log(f"qp replay {name:15s} build error: {err}")
            continue
        t = [r[1] for r in rows]
        cmp = [r for r in rows if r[2] and r[0] in ref and not shift]
        step = [np.max(np.abs(r[4] - ref[r[0]])) / np.max(np.abs(ref[r[0]])) for r in cmp]
        fval = [abs(obj(r[0], r[4]) - obj(r[0], ref[r[0]])) / max(1e-12, abs(obj(r[0], ref[r[0]]))) for r in cmp]
        st = {}
        for r in rows:
            st[r[3]] = st.get(r[3], 0) + 1
        out["solvers"][name] = {
            "qpsol": qpsol, "options": opts, "hessian_shift": shift, "qps_reached": len(rows),
            "stopped_at_cap": len(rows) < len(qps), "solve_time": stats(t), "solved": int(sum(r[2] for r in rows)),
            "step_within_1e-6": None if shift else int(sum(e <= 1e-6 for e in step)),
            "objective_within_1e-6": None if shift else int(sum(e <= 1e-6 for e in fval)),
            "statuses": dict(sorted(st.items(), key=lambda kv: -kv[1])[:6])}
        s = out["solvers"][name]
        log(f"qp replay {name:15s} reached {s['qps_reached']}/{len(qps)}  solved {s['solved']}  median "
            f"{1e3 * (s['solve_time']['median'] or np.nan):.1f} ms  p90 {1e3 * (s['solve_time']['p90'] or np.nan):.1f} ms  "
            f"step 1e-6 {s['step_within_1e-6']}  objective 1e-6 {s['objective_within_1e-6']}  {s['statuses']}")
    sample = range(0, len(qps), max(1, len(qps) // 8))
    eig = [np.linalg.eigvalsh(Hs[i]) for i in sample]
    out["hessian_inertia_sample"] = [{"qp": i, "min_eig": float(w.min()), "negative": int((w < -1e-6).sum()),
                                      "zero": int((np.abs(w) <= 1e-8).sum())} for i, w in zip(sample, eig)]
    com = com_row_mask(built)
    near = {tol: np.zeros(built.n_g, bool) for tol in (1e-6, 1e-3, 1e-2, 5e-2)}
    per_qp = {tol: [] for tol in near}
    for i, q in enumerate(qps):
        lin = np.asarray(ca.DM(a_sp, q["a"]) @ q["dx"]).reshape(-1)
        slack = np.minimum(q["uba"] - lin, lin - q["lba"])
        for tol in near:
            near[tol] |= slack < tol
            per_qp[tol].append(int((slack[com] < tol).sum()))
    out["com_rows"] = {"rows": int(com.sum()), "of_n_g": built.n_g,
                       "ever_within": {f"{tol:g}": int(near[tol][com].sum()) for tol in near},
                       "per_qp_mean_within": {f"{tol:g}": float(np.mean(per_qp[tol])) for tol in near}}
    log(f"qp replay CoM rows: {out['com_rows']}")
    return out


def _rti_variant(spec: str) -> tuple:
    """'NAME:k=v,k=v' -> (`lg-rti-NAME_trained`, an enabled RTIConfig with those fields)."""
    name, _, body = spec.partition(":")
    kw = {}
    for item in filter(None, body.split(",")):
        k, _, v = item.partition("=")
        kw[k] = int(v) if k == "iterations" else float(v) if k in ("hessian_reg", "com_row_margin") else v
    return f"lg-rti-{name}_trained", RTIConfig(enabled=True, **kw)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.rhp", description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=None, help="output JSON path (default artifacts/bench/rhp.json)")
    ap.add_argument("--quick", action="store_true", help="1 moderate + 1 large terrain, 3 cycles (~1 min)")
    ap.add_argument("--cycles", type=int, default=None)
    ap.add_argument("--nk", type=int, nargs="+", default=[8, 6],
                    help="knots per phase N_k; several run the whole case set for each (default 8 = REFERENCE, 6 = demo)")
    ap.add_argument("--no-throughput", action="store_true", help="skip the 1 vs 2 worker rollouts timing")
    ap.add_argument("--no-plain", action="store_true",
                    help="skip the plain CasADi Opti peer (benchmarks.rhp_plain) run beside the project")
    ap.add_argument("--throughput-only", action="store_true",
                    help="only the 1 vs 2 worker rollouts timing (needs both cores idle), to --out")
    ap.add_argument("--throughput-repeats", type=int, default=5,
                    help="interleaved 1/2-worker pairs (median reported; on a 2-core VM a pair moves by +-0.15x)")
    ap.add_argument("--oracle", default=None,
                    help="folder with oracle_<family>.safetensors for the trained-oracle LG rows "
                         "(default: the latest augment artifact's final/; 'none' skips them)")
    ap.add_argument("--rti-iterations", type=int, nargs="*", default=[RTI_DEFAULT_ITERATIONS],
                    help="ours, lg-rti: SQP steps of the warm-started real-time iteration; one `lg-rti_trained` "
                         "row (several values: `lg-rti<n>_trained` each); none given: no lg-rti rows")
    ap.add_argument("--rti-qpsol", default="piqp", help="casadi conic plugin of the lg-rti QPs")
    ap.add_argument("--rti-variants", nargs="*", default=[], metavar="NAME:K=V,...",
                    help="ours, lg-rti: more rows `lg-rti-NAME_trained`, each with RTIConfig fields K=V over the "
                         "default, e.g. sw-proj-hpipm:layout=stagewise,hessian=projected,qpsol=hpipm,iterations=6")
    ap.add_argument("--rti-qp-replay", nargs="*", default=None, metavar="SOLVER",
                    help="ours, lg-rti: capture the default lg-rti run's QPs and time each QP solver on them "
                         f"(default all of {list(REPLAY_SOLVERS)}), in `qp_replay`")
    ap.add_argument("--rti-qp-cap", type=float, default=30.0, help="seconds per solver in --rti-qp-replay")
    ap.add_argument("--lg-only", action="store_true",
                    help="only the trained-oracle LG rows (lg, lg-fallback, lg-rti): no baseline / mf cases, no probe")
    ap.add_argument("--throughput-overrides", nargs="*", default=[],
                    help="config overrides of the throughput run, e.g. terrain.counts.moderate=6")
    args = ap.parse_args(argv)
    res = {"by_knots": {}}
    t0 = time.perf_counter()
    for nk in ([] if args.throughput_only else args.nk):
        print(f"--- N_k = {nk}")
        oracle = None if args.oracle == "none" else (Path(args.oracle) if args.oracle else default_oracle_dir())
        its = args.rti_iterations
        rti_runs = [("lg-rti_trained" if len(its) == 1 else f"lg-rti{n}_trained",
                     RTIConfig(enabled=True, iterations=n, qpsol=args.rti_qpsol)) for n in its]
        rti_runs += [_rti_variant(v) for v in args.rti_variants]
        res["by_knots"][str(nk)] = run(quick=args.quick, cycles=args.cycles, knots=nk, oracle_dir=oracle,
                                       cases=() if args.lg_only else CASES, rti_runs=rti_runs)
        if args.rti_qp_replay is not None and oracle is not None:
            cyc = args.cycles or (3 if args.quick else 8)
            n_mod, n_large = (1, 1) if args.quick else (3, 3)
            robot, poly = talos_robot_model(), default_polytopes()
            # the terrains of run(): sized for its largest prediction horizon (3)
            res["by_knots"][str(nk)]["qp_replay"] = qp_replay(
                bench_terrains(n_mod, n_large, cyc + 3 + 1, cyc), oracle, cyc, FormulationConfig(knots_per_phase=nk),
                SolverConfig(max_wall_time=5.0, max_iter=300 if args.quick else 500), robot, poly,
                solvers=tuple(args.rti_qp_replay) or tuple(REPLAY_SOLVERS), cap_s=args.rti_qp_cap)
    if not args.no_plain and not args.throughput_only:
        # the peer a user would otherwise write, on the same terrains in the same run
        from benchmarks.rhp_plain import run_plain_vs_project
        n_cyc = args.cycles or (3 if args.quick else 6)
        res["plain_peer"] = run_plain_vs_project(bench_terrains(1 if args.quick else 3, 0, n_cyc + 4, n_cyc),
                                                 knots_per_phase=args.nk[0], prediction_steps=(1, 3), n_cycles=n_cyc)
    if not args.no_throughput:
        res["throughput"] = throughput(experiment="smoke" if args.quick else "demo",
                                       overrides=args.throughput_overrides,
                                       repeats=1 if args.quick else args.throughput_repeats)
    res["total_wall_s"] = time.perf_counter() - t0
    if args.out:
        out = Path(args.out)
        path = write_bench(out.stem, res, out.parent)
    else:
        path = write_bench("rhp", res)
    print(summary_markdown(res))
    if "plain_peer" in res:
        from benchmarks.rhp_plain import summary_markdown as plain_markdown
        print(plain_markdown(res["plain_peer"]))
    print(f"wrote {path} ({res['total_wall_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
