"""Gait-pattern search (thesis ch. 9.3.2-9.3.3): Bonmin (B-BB) restarts and exhaustive IPOPT search.

Stage worker: `gait_search_task(task, seed)` solves one gait task (one row of `gait-tasks`,
optionally restricted to a subset of restarts) and returns rows for two tables:
  * "restarts"  (RESTART_SCHEMA): one row per restart, the raw outcome;
  * "solutions" (SOLUTION_SCHEMA): the best restart of this call (gait pattern, cost, phase
    durations, trajectories). When restarts of a task are split over several calls, the parent
    keeps the lowest-cost row per task_id (`select_best`).
The built MINLP/NLP is cached per process (pipeline.formulations.gait.cached_problem), so
restarts only re-solve with a new x0 and new (v, T, gamma) parameters.
"""
from __future__ import annotations

import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, fields

import numpy as np
import pyarrow as pa

from pipeline.checks import ConfigError, check_range
from pipeline.formulations.gait import (GaitFormulationConfig, cached_gait_nlp,
                                        cached_problem, random_initial_guess, solve)
from pipeline.gait.patterns import (all_patterns, candidate_patterns, contact_fraction,
                                    gait_name, minlp_pattern_cuts, pattern_key)
from pipeline.gait.verify import verify_result

MODELS = ("half_cheetah", "anymal")
METHODS = ("bonmin", "exhaustive", "local")
TRAJ_FIELDS = ("c", "c_dot", "Theta", "Theta_dot", "p", "p_dot", "f")


@dataclass
class GaitSearchConfig:
    """Config section `gait_search` (thesis ch. 9.4: 50 restarts per task; Bonmin B-BB: docs/thesis-reference.md)."""

    n_restarts: int = 50
    method: str = "bonmin"  # or "exhaustive" (2-D: every contact pattern as an NLP, IPOPT)
    knots_per_phase: int = 10
    n_phases: int = 4
    time_limit: float = 600.0  # Bonmin time limit per restart (s)
    allowable_fraction_gap: float = 0.01  # Bonmin B&B relative gap
    node_limit: int = 100000
    prune: bool = True  # symmetry/feasibility cuts on the binaries (MINLP) / pattern filter
    exhaustive_workers: int = 1  # processes for the exhaustive search (thesis: "in parallel")
    exhaustive_inits: int = 1  # random initial guesses per pattern
    # IPOPT iteration cap per pattern in the exhaustive search: a feasible pattern converges from
    # a random guess in < 100 iterations here; infeasible ones otherwise spend up to 3000
    exhaustive_max_iter: int = 400
    # second pass against local minima: the `exhaustive_refine_top` cheapest converged patterns
    # are re-solved from `exhaustive_refine_inits` further random guesses each (0: off)
    exhaustive_refine_top: int = 0
    exhaustive_refine_inits: int = 2
    # method "local" (pipeline.gait.local_search, not in the thesis): seeds, steepest descent
    # over one-contact flips / leg shifts / leg swaps from the `local_beam` best seeds, then
    # `local_restarts` random feasible patterns; at most `local_max_evals` NLP solves and
    # `local_time_limit` s per task. `seed_map`: a published gait map directory whose two most
    # likely gaits for the task are seeded too ("" = none)
    local_beam: int = 2
    local_restarts: int = 1
    local_max_evals: int = 400
    local_time_limit: float = 600.0
    seed_map: str = ""
    # IPOPT iteration cap per pattern in the local search: feasible patterns converged in <= 90
    # iterations from a random guess in the measurements; infeasible ones ran to 200-400
    local_max_iter: int = 150
    # initial guess of a neighbour: "random" (as the seeds) or "incumbent" (the solution of the
    # pattern it was moved from, clipped to the new contact bounds)
    local_init: str = "incumbent"
    local_all_expansions: bool = False  # seed every N_ph-phase expansion of the thesis gaits
    # screening + polish (ours): the search's solves are screening solves (local_max_iter); at
    # the end the `local_polish_top` cheapest verified classes are re-solved from
    # `exhaustive_refine_inits` random guesses with `exhaustive_max_iter` (a lower cost replaces)
    local_polish_top: int = 0
    # a neighbour whose incumbent warm start does not converge (cap or infeasible) is solved
    # once more from the class's random guess (measured: a warm start clipped from a
    # double-pronk hit the cap on the double-bound, which converges from random in ~25 iterations)
    local_retry_random: bool = False
    # random initial guesses per seed class (thesis gait or map prediction; the cheapest
    # verified result kept). Measured on the J1 paper maps (one guess): walk had no verified
    # cost on 3 of the 33 flat grid tasks labelled walk or gallop-walk, where its neighbours tie
    # the two, so the tie rule did not see it and those labels read gallop-walk; from one guess
    # walk can also stop ~60 % above its optimum (docs/history.md, 2026-12-22)
    local_seed_inits: int = 1
    verify_tol: float = 1e-4
    # the task's answer when gaits (nearly) tie: among the verified solutions within this relative
    # cost of the cheapest, the gait class with the largest contact fraction (then the cheaper);
    # 0: the plain argmin. The argmin's gait and cost are kept in the solution row.
    tie_tolerance: float = 1e-3
    # per robot model, fields that replace the ones above for that model's tasks (ours): e.g. the
    # demo enumerates the 2-D half-cheetah's patterns but runs the 3-D ANYmal's local search,
    # {anymal: {method: local, knots_per_phase: 6}}; {} = the same settings for every model
    per_model: dict = field(default_factory=dict)

    def __post_init__(self):
        check_range("gait_search.n_restarts", self.n_restarts, lo=1)
        check_range("gait_search.method", self.method, choices=METHODS)
        check_range("gait_search.knots_per_phase", self.knots_per_phase, lo=2, hi=50)
        check_range("gait_search.n_phases", self.n_phases, lo=2, hi=8)
        check_range("gait_search.time_limit", self.time_limit, lo=1.0)
        check_range("gait_search.node_limit", self.node_limit, lo=1)
        check_range("gait_search.allowable_fraction_gap", self.allowable_fraction_gap, lo=0.0, hi=1.0)
        check_range("gait_search.exhaustive_workers", self.exhaustive_workers, lo=1, hi=64)
        check_range("gait_search.exhaustive_inits", self.exhaustive_inits, lo=1)
        check_range("gait_search.exhaustive_max_iter", self.exhaustive_max_iter, lo=10)
        check_range("gait_search.exhaustive_refine_top", self.exhaustive_refine_top, lo=0)
        check_range("gait_search.exhaustive_refine_inits", self.exhaustive_refine_inits, lo=1)
        check_range("gait_search.tie_tolerance", self.tie_tolerance, lo=0.0, hi=0.1)
        check_range("gait_search.local_beam", self.local_beam, lo=1)
        check_range("gait_search.local_restarts", self.local_restarts, lo=0)
        check_range("gait_search.local_max_evals", self.local_max_evals, lo=1)
        check_range("gait_search.local_max_iter", self.local_max_iter, lo=10)
        check_range("gait_search.local_polish_top", self.local_polish_top, lo=0)
        check_range("gait_search.local_seed_inits", self.local_seed_inits, lo=1, hi=20)
        check_range("gait_search.local_init", self.local_init, choices=("random", "incumbent"))
        check_range("gait_search.local_time_limit", self.local_time_limit, lo=0.1)
        check_range("gait_search.verify_tol", self.verify_tol, lo=1e-12, hi=1.0)
        for model, over in dict(self.per_model or {}).items():
            check_range("gait_search.per_model", model, choices=MODELS)
            self.for_model(model)  # validates the merged fields (names and ranges)

    def for_model(self, model: str) -> "GaitSearchConfig":
        """The settings for one model's tasks: these fields with per_model[model] on top."""
        over = dict((self.per_model or {}).get(model) or {})
        if not over:
            return self
        base = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "per_model"}
        unknown = sorted(set(over) - set(base))
        if unknown:
            raise ConfigError(f"gait_search.per_model.{model}: unknown field(s) {unknown}; allowed: {sorted(base)}")
        try:
            return GaitSearchConfig(**{**base, **over})
        except ConfigError as e:
            raise ConfigError(f"gait_search.per_model.{model}: {e}") from None

    def formulation(self) -> GaitFormulationConfig:
        return GaitFormulationConfig(n_phases=self.n_phases, knots_per_phase=self.knots_per_phase,
                                     prune=self.prune)


RESTART_SCHEMA = pa.schema([
    ("task_id", pa.string()),
    ("restart", pa.int32()),
    ("method", pa.string()),
    ("status", pa.string()),
    ("success", pa.bool_()),
    ("verified", pa.bool_()),
    ("cost", pa.float64()),
    ("gait_pattern", pa.list_(pa.int8())),  # n_legs x n_phases, row-major
    ("gait_key", pa.string()),
    ("gait_name", pa.string()),
    ("phase_durations", pa.list_(pa.float64())),
    ("wall_time", pa.float64()),
    ("iterations", pa.int64()),
    ("n_nlp", pa.int64()),  # NLPs solved (exhaustive: patterns tried)
])

SOLUTION_SCHEMA = pa.schema([
    ("task_id", pa.string()),
    ("model", pa.string()),
    ("objective", pa.string()),
    ("v", pa.float64()),
    ("T", pa.float64()),
    ("slope_deg", pa.float64()),
    ("method", pa.string()),
    ("found", pa.bool_()),
    ("cost", pa.float64()),
    ("gait_pattern", pa.list_(pa.int8())),
    ("n_legs", pa.int32()),
    ("n_phases", pa.int32()),
    ("knots_per_phase", pa.int32()),
    ("gait_key", pa.string()),
    ("gait_name", pa.string()),
    ("phase_durations", pa.list_(pa.float64())),
    ("best_restart", pa.int32()),
    ("n_restarts", pa.int32()),
    ("n_success", pa.int32()),
    ("wall_time_total", pa.float64()),
    # the cheapest verified cost found per gait class (exhaustive: every pattern; Bonmin: every
    # restart), cheapest first: near-ties between gaits are visible in the answer
    ("class_keys", pa.list_(pa.string())),
    ("class_costs", pa.list_(pa.float64())),
    ("argmin_gait_key", pa.string()),  # the cheapest verified gait (differs from gait_key on a tie)
    ("argmin_cost", pa.float64()),
] + [(k, pa.list_(pa.float64())) for k in TRAJ_FIELDS])

SCHEMAS = {"restarts": RESTART_SCHEMA, "solutions": SOLUTION_SCHEMA}


def robot_model(name: str):
    if name == "half_cheetah":
        from pipeline.robots.half_cheetah import half_cheetah
        return half_cheetah()
    if name == "anymal":
        from pipeline.robots.quadruped import anymal
        return anymal()
    raise ConfigError(f"gait task model: got {name!r}; allowed: {list(MODELS)}")


_MODELS: dict = {}


def gait_model(name):
    """The (cached, per process) single-rigid-body model named `name`."""
    if name not in _MODELS:
        _MODELS[name] = robot_model(name)
    return _MODELS[name]


def _cfg_from_task(task: dict) -> GaitSearchConfig:
    base = task.get("search") or {}
    if isinstance(base, GaitSearchConfig):
        return base
    kw = {k: task[k] for k in ("n_restarts", "method", "knots_per_phase", "time_limit")
          if k in task and task[k] is not None}
    merged = {**dict(base), **kw}
    cfg = GaitSearchConfig(**merged)
    return cfg.for_model(task["model"]) if "model" in task else cfg


def bonmin_problem(model, objective: str, cfg: GaitSearchConfig, v: float, T: float):
    """The cached MINLP; the task-dependent 'stance-too-long' cut gives a second cached variant."""
    mirror = model.n_legs == 4
    box_len = 2 * float(model.box_half[0])
    long_stride = v * T > 1e-9  # the task-dependent 'stance-always' cuts apply
    cuts = minlp_pattern_cuts(model.n_legs, cfg.n_phases, v, T, box_len, mirror) if cfg.prune else None
    opts = {"bonmin": {"time_limit": float(cfg.time_limit), "node_limit": int(cfg.node_limit),
                       "allowable_fraction_gap": float(cfg.allowable_fraction_gap)}}
    return cached_problem(model, objective, "minlp", cfg.formulation(), opts, cuts,
                          cut_key=("prune", cfg.prune, long_stride))


def _restart_row(task_id, restart, method, res, model, verified, n_nlp):
    found = res.success and res.gait_pattern is not None
    G = np.asarray(res.gait_pattern).astype(int) if found else None
    return {
        "task_id": task_id, "restart": int(restart), "method": method, "status": res.status,
        "success": bool(res.success), "verified": bool(verified),
        "cost": float(res.cost) if found else float("inf"),
        "gait_pattern": G.ravel().tolist() if found else [],
        "gait_key": pattern_key(G, mirror=model.n_legs == 4) if found else "",
        "gait_name": gait_name(G, model.name) if found else "",
        "phase_durations": np.asarray(res.phase_durations).tolist() if found else [],
        "wall_time": float(res.wall_time), "iterations": int(res.iterations), "n_nlp": int(n_nlp),
    }


def tie_broken(results, model, tol: float):
    """The answer among verified results: within (1 + tol) of the cheapest, the gait class with
    the largest contact fraction, then the cheaper (tol = 0: the argmin)."""
    if not results:
        return None
    c0 = min(r.cost for r in results)
    near = [r for r in results if r.cost <= c0 * (1 + tol)]
    mirror = model.n_legs == 4
    return min(near, key=lambda r: (-contact_fraction(pattern_key(r.gait_pattern, mirror)), r.cost))


def class_costs(results, model) -> tuple[list, list]:
    """(gait keys, cheapest cost per key), cheapest first, over successful results."""
    best: dict = {}
    for r in results:
        if r.success and r.gait_pattern is not None and np.isfinite(r.cost):
            k = pattern_key(r.gait_pattern, mirror=model.n_legs == 4)
            best[k] = min(best.get(k, np.inf), float(r.cost))
    keys = sorted(best, key=best.get)
    return keys, [best[k] for k in keys]


def _solution_row(task, method, best, best_restart, model, cfg, n_restarts, n_success, wall,
                  classes=((), ())):
    found = best is not None
    row = {
        "task_id": str(task["task_id"]), "model": model.name, "objective": task["objective"],
        "v": float(task["v"]), "T": float(task["T"]), "slope_deg": float(task.get("slope_deg", 0.0)),
        "method": method, "found": found, "cost": float(best.cost) if found else float("inf"),
        "gait_pattern": np.asarray(best.gait_pattern).astype(int).ravel().tolist() if found else [],
        "n_legs": model.n_legs, "n_phases": cfg.n_phases, "knots_per_phase": cfg.knots_per_phase,
        "gait_key": pattern_key(best.gait_pattern, mirror=model.n_legs == 4) if found else "",
        "gait_name": gait_name(best.gait_pattern, model.name) if found else "",
        "phase_durations": np.asarray(best.phase_durations).tolist() if found else [],
        "best_restart": int(best_restart), "n_restarts": int(n_restarts),
        "n_success": int(n_success), "wall_time_total": float(wall),
        "class_keys": list(classes[0]), "class_costs": [float(c) for c in classes[1]],
        "argmin_gait_key": classes[0][0] if len(classes[0]) else "",
        "argmin_cost": float(classes[1][0]) if len(classes[1]) else float("inf"),
    }
    for k in TRAJ_FIELDS:
        row[k] = np.asarray(best.trajectory[k]).ravel().tolist() if found else []
    return row


def trajectory_from_row(row: dict, model) -> dict:
    """Rebuild the trajectory dict (arrays) from a SOLUTION_SCHEMA row."""
    Nph, Nk = int(row["n_phases"]), int(row["knots_per_phase"])
    N, d, L, nr = Nph * Nk, model.dim, model.n_legs, model.n_rot
    shapes = {"c": (N + 1, d), "c_dot": (N + 1, d), "Theta": (N + 1, nr), "Theta_dot": (N + 1, nr),
              "p": (N + 1, L, d), "p_dot": (N, L, d), "f": (N, L, d)}
    tr = {k: np.asarray(row[k], float).reshape(s) for k, s in shapes.items()}
    tr["gait_pattern"] = np.asarray(row["gait_pattern"], int).reshape(L, Nph)
    tr["phase_durations"] = np.asarray(row["phase_durations"], float)
    tr["phase_fractions"] = tr["phase_durations"] / float(row["T"])
    return tr


def run_bonmin_restarts(task: dict, restarts, cfg: GaitSearchConfig, seed: np.random.SeedSequence):
    """Bonmin (B-BB) from random initial points; returns (restart rows, best result, best index)."""
    model = gait_model(task["model"])
    v, T = float(task["v"]), float(task["T"])
    slope = np.deg2rad(float(task.get("slope_deg", 0.0)))
    prob = bonmin_problem(model, task["objective"], cfg, v, T)
    rows, best, best_i = [], None, -1
    verified_results = []
    children = seed.spawn(max(restarts) + 1)
    for r in restarts:
        rng = np.random.default_rng(children[r])
        x0 = random_initial_guess(prob, v, T, slope, rng)
        res = solve(prob, v, T, slope, x0)
        verified = False
        if res.gait_pattern is not None and res.trajectory:
            chk = verify_result(res, model, task["objective"], v, T, slope, cfg, prob.cfg)
            verified = chk["ok"]
            # a time/node limit returns Bonmin's incumbent: keep it when it passes the check
            if not res.success and "LIMIT" in res.status and verified:
                res.success = True
        if not res.success:
            res.cost = float("inf")
        rows.append(_restart_row(str(task["task_id"]), r, "bonmin", res, model, verified, 0))
        # only an independently verified solution may become the task's answer
        if res.success and verified:
            verified_results.append(res)
        if res.success and verified and (best is None or res.cost < best.cost):
            best, best_i = res, r
    return rows, best, best_i, verified_results


# ------------------------------------------------------------------------------------------
# exhaustive search: every (pruned) contact pattern as a fixed-gait NLP (IPOPT)


def _solve_patterns(args):
    model_name, objective, fcfg, v, T, slope, patterns, seed_entropy, n_inits, max_iter = args
    model = gait_model(model_name)
    out = []
    for i, G in enumerate(patterns):
        # the fixed-gait NLP specialised to G (no big-M / swing-force / stance-velocity machinery),
        # built once per process and pattern; (v, T, gamma) are its parameters
        prob = cached_gait_nlp(model, objective, G, fcfg, {"ipopt": {"max_iter": int(max_iter)}})
        rng = np.random.default_rng([seed_entropy, i])
        best = None
        for _ in range(n_inits):
            x0 = random_initial_guess(prob, v, T, slope, rng)
            res = solve(prob, v, T, slope, x0, gait_pattern=G)
            if not res.success:
                res.cost = float("inf")
            if res.success and (best is None or res.cost < best.cost):
                best = res
            if best is None:
                best = res
        out.append((np.asarray(G).tolist(), best))
    return out


def exhaustive_search(model_name: str, objective: str, v: float, T: float, slope_rad: float,
                      cfg: GaitSearchConfig, seed: int = 0, patterns=None):
    """Solve every candidate pattern; returns (list of (pattern, result), wall time)."""
    model = gait_model(model_name)
    if patterns is None:
        patterns = candidate_patterns(model.n_legs, cfg.n_phases, v, T, 2 * float(model.box_half[0]),
                                      mirror=model.n_legs == 4, dedupe=cfg.prune) if cfg.prune else \
            list(all_patterns(model.n_legs, cfg.n_phases))
    fcfg = cfg.formulation()
    t0 = time.perf_counter()
    nw = max(1, min(cfg.exhaustive_workers, len(patterns)))
    chunks = [patterns[i::nw] for i in range(nw)]
    args = [(model_name, objective, fcfg, v, T, slope_rad, ch, seed + 7919 * i, cfg.exhaustive_inits,
             cfg.exhaustive_max_iter)
            for i, ch in enumerate(chunks)]
    if nw == 1:
        results = _solve_patterns(args[0])
    else:
        with ProcessPoolExecutor(nw) as ex:
            results = [r for part in ex.map(_solve_patterns, args) for r in part]
    if cfg.exhaustive_refine_top > 0:
        ok = sorted((i for i, (_, r) in enumerate(results) if r.success), key=lambda i: results[i][1].cost)
        top = ok[:cfg.exhaustive_refine_top]
        again = _solve_patterns((model_name, objective, fcfg, v, T, slope_rad,
                                 [results[i][0] for i in top], seed + 104729,
                                 cfg.exhaustive_refine_inits, cfg.exhaustive_max_iter))
        for i, (_, r) in zip(top, again):
            if r.success and r.cost < results[i][1].cost:
                r.iterations += results[i][1].iterations
                results[i] = (results[i][0], r)
    return results, time.perf_counter() - t0


def run_exhaustive(task: dict, cfg: GaitSearchConfig, seed: np.random.SeedSequence):
    model = gait_model(task["model"])
    v, T = float(task["v"]), float(task["T"])
    slope = np.deg2rad(float(task.get("slope_deg", 0.0)))
    results, wall = exhaustive_search(task["model"], task["objective"], v, T, slope, cfg,
                                      seed=int(seed.generate_state(1)[0]))
    # every converged pattern goes through the independent numpy check (a few ms each): the
    # answer is the cheapest verified one, and only verified costs enter the per-class costs
    verified = [r for _, r in results if r.success and verify_result(
        r, model, task["objective"], v, T, slope, cfg)["ok"]]
    best = tie_broken(verified, model, cfg.tie_tolerance)
    res_like = best if best is not None else results[0][1]
    row = _restart_row(str(task["task_id"]), 0, "exhaustive", res_like, model, best is not None, len(results))
    row["wall_time"] = float(wall)
    row["iterations"] = int(sum(r.iterations for _, r in results))
    return [row], best, 0, verified


_SEED_MAPS: dict = {}


def map_seed_patterns(directory: str, model, v: float, T: float, k: int = 2) -> list:
    """The published gait map's k most likely gaits for (v, T), as n_phases patterns."""
    if not directory:
        return []
    from pipeline.gait.export import load_gait_map
    from pipeline.gait.patterns import key_to_matrix
    if directory not in _SEED_MAPS:
        _SEED_MAPS[directory] = load_gait_map(directory)
    return [key_to_matrix(key) for key, _ in _SEED_MAPS[directory].predict_ranked([[v, T]], k)[0]]


def run_local(task: dict, cfg: GaitSearchConfig, seed: np.random.SeedSequence):
    """The non-enumerating search (pipeline.gait.local_search) on one task."""
    from pipeline.gait.local_search import local_search
    from pipeline.gait.patterns import as_n_phases
    model = gait_model(task["model"])
    v, T = float(task["v"]), float(task["T"])
    slope = np.deg2rad(float(task.get("slope_deg", 0.0)))
    seeds = [C for G in map_seed_patterns(cfg.seed_map, model, v, T)
             for C in as_n_phases(G, cfg.n_phases, model.n_legs == 4)]
    out = local_search(model, task["objective"], v, T, slope, cfg,
                       seed=int(seed.generate_state(1)[0]), seed_patterns=seeds)
    verified = out["scorer"].verified()  # verified in the scorer (constraints and cost)
    best = tie_broken(verified, model, cfg.tie_tolerance)
    any_res = next(iter(out["scorer"].results.values()))[1] if out["scorer"].results else None
    res_like = best if best is not None else any_res
    row = _restart_row(str(task["task_id"]), 0, "local", res_like, model, best is not None,
                       out["stats"]["n_evals"])
    row["wall_time"] = float(out["wall_time"])
    row["iterations"] = int(sum(r.iterations for _, r, _ in out["scorer"].results.values()))
    return [row], best, 0, verified


def gait_search_task(task: dict, seed: np.random.SeedSequence) -> dict[str, list[dict]]:
    """Stage worker for `gait-search`: one gait task (x restarts).

    task: task_id, model ('half_cheetah'|'anymal'), v, T, slope_deg, objective ('J1'|'J2'|'J3');
    optional: restarts (list of restart indices; default range(n_restarts)), n_restarts, method,
    knots_per_phase, time_limit, search (dict of GaitSearchConfig fields).
    """
    cfg = _cfg_from_task(task)
    t0 = time.perf_counter()
    model = gait_model(task["model"])
    if cfg.method in ("exhaustive", "local"):
        run = run_exhaustive if cfg.method == "exhaustive" else run_local
        rows, best, best_i, results = run(task, cfg, seed)  # results: verified ones
        n_restarts = 1
    else:
        restarts = list(task.get("restarts") or range(cfg.n_restarts))
        rows, best, best_i, results = run_bonmin_restarts(task, restarts, cfg, seed)
        if results:
            best = tie_broken(results, model, cfg.tie_tolerance)
            best_i = next(r["restart"] for r, res in zip(
                [x for x in rows if x["success"] and x["verified"]], results) if res is best)
        n_restarts = len(restarts)
    n_success = sum(r["success"] for r in rows)
    sol = _solution_row(task, cfg.method, best, best_i, model, cfg, n_restarts,
                        n_success, time.perf_counter() - t0, class_costs(results, model))
    return {"restarts": rows, "solutions": [sol]}


def select_best(solution_rows: list[dict], tie_tolerance: float = 1e-3) -> list[dict]:
    """Parent side (restarts split over calls): per task_id, the found rows within
    (1 + tie_tolerance) of the cheapest, the gait class with the largest contact fraction, then
    the cheaper (GaitSearchConfig.tie_tolerance); per-class costs merged over the task's rows."""
    by_task: dict = {}
    classes: dict = {}
    for r in solution_rows:
        k = r["task_id"]
        by_task.setdefault(k, []).append(r)
        cl = classes.setdefault(k, {})
        for key, c in zip(r.get("class_keys") or [], r.get("class_costs") or []):
            cl[key] = min(cl.get(key, np.inf), float(c))
    out = []
    for k, rows in by_task.items():
        found = [r for r in rows if r["found"]]
        if found:
            c0 = min(r["cost"] for r in found)
            near = [r for r in found if r["cost"] <= c0 * (1 + tie_tolerance)]
            best = min(near, key=lambda r: (-contact_fraction(r["gait_key"]), r["cost"]))
        else:
            best = rows[0]
        cl = classes[k]
        keys = sorted(cl, key=cl.get)
        out.append(dict(best, class_keys=keys, class_costs=[cl[q] for q in keys],
                        argmin_gait_key=keys[0] if keys else "",
                        argmin_cost=cl[keys[0]] if keys else float("inf")))
    return out
