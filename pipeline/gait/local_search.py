"""A gait search that does not enumerate: seeds, neighbourhood moves, random restarts (not in
the thesis, which solves the MINLP with 50 random restarts of KNITRO's branch and bound).

Every contact pattern is scored by one solve of the parametric NLP
(formulations.gait.parametric_gait_nlp: one IPOPT instance per robot, objective and phase count, the
pattern entering through bounds), and only solutions that pass the independent numpy check
(verify.py, constraints and recomputed cost) count. Patterns are compared up to cyclic phase
shift (and the quadruped's left-right mirror): each class is solved once.

1. Seeds: the thesis's discovered gaits as N_ph-phase patterns (Fig. 41 / 47,
   patterns.thesis_gaits) and, when given, the gait map's most likely gaits for the task,
   each from `local_seed_inits` random guesses (the cheapest verified kept): the tie rule
   compares the seeds, so one stuck at a poor local minimum would relabel the task.
2. Descent: from each of the `local_beam` cheapest verified seeds, steepest descent over the
   neighbourhood of the incumbent: flip one leg's contact in one phase, shift one leg's contact
   sequence by one phase (either way), swap two legs' sequences; move while a neighbour is
   cheaper.
3. Restarts: `local_restarts` random feasible patterns (not yet solved), each followed by a
   descent.
4. Polish (`local_polish_top` > 0): the search's solves are screening solves (iteration cap
   `local_max_iter`); the few cheapest verified classes are re-solved from fresh random guesses
   with the enumeration's cap, keeping a cheaper verified result (NLP local minima).
The answer is the search's tie-broken cheapest verified pattern (search.tie_broken), as for the
exhaustive search; a budget of NLP solves (`local_max_evals`) and of wall time bounds the work.
"""
from __future__ import annotations

import itertools
import time
import zlib

import numpy as np

from pipeline.formulations.gait import parametric_gait_nlp, random_initial_guess, solve
from pipeline.gait.patterns import canonical, prune_reasons, thesis_gaits
from pipeline.gait.verify import verify_result


def _key(P, mirror):
    return tuple(canonical(P, mirror=mirror).ravel())


def feasible_by_rule(P, v, T) -> bool:
    """The pruning rules of patterns.prune_reasons that need no solve (no contact at all; a foot
    in stance the whole cycle while the task moves)."""
    return not [r for r in prune_reasons(P, v, T, 0.0) if r != "duplicate"]


def neighbours(P) -> list:
    """Flip one contact, shift one leg's sequence by +-1 phase, swap two legs' sequences."""
    P = np.asarray(P, int)
    L, Nph = P.shape
    out = []
    for l, q in itertools.product(range(L), range(Nph)):
        Q = P.copy()
        Q[l, q] ^= 1
        out.append(Q)
    for l in range(L):
        for s in (1, -1):
            Q = P.copy()
            Q[l] = np.roll(P[l], s)
            out.append(Q)
    for a, b in itertools.combinations(range(L), 2):
        if not np.array_equal(P[a], P[b]):
            Q = P.copy()
            Q[[a, b]] = P[[b, a]]
            out.append(Q)
    return out


class PatternScorer:
    """Solves (once per pattern class) the parametric NLP for a task and verifies the result."""

    def __init__(self, model, objective, v, T, slope_rad, cfg, seed=0):
        self.model, self.objective, self.cfg = model, objective, cfg
        self.v, self.T, self.slope = v, T, slope_rad
        self.mirror = model.n_legs == 4
        self.fcfg = cfg.formulation()
        self.prob = parametric_gait_nlp(model, objective, self.fcfg,
                                        {"ipopt": {"max_iter": int(cfg.local_max_iter)}})
        self.seed = int(seed)
        self._verify = verify_result
        self.results: dict = {}  # key -> (pattern, result, verified)
        self.order: list = []  # keys in evaluation order
        self.n_polish = 0  # polish solves (not counted in n_evals)

    def score(self, P, warm_from=None, n_inits: int | None = None) -> float:
        """Verified cost of the pattern's class (inf: not converged or not verified).

        warm_from: the key of a solved class whose solution is the first initial guess (clipped
        to this pattern's bounds: forces of new swing feet and velocities of new stance feet
        zeroed); P must then be written in that solution's phase order (a neighbour of its
        solved pattern). Otherwise a random guess that depends on the task seed and the class
        only (not on the visit order); n_inits such guesses (default exhaustive_inits), the
        cheapest verified result kept. The pattern is solved as given and stored under its
        class key with the solved phase order (`solved_pattern`)."""
        P = np.asarray(P, int)
        k = _key(P, self.mirror)
        if k not in self.results:
            C = canonical(P, mirror=self.mirror)
            rng = np.random.default_rng([self.seed, zlib.crc32(bytes(C.ravel().astype(np.uint8)))])
            warm = None
            if warm_from is not None and self.results[warm_from][2]:
                warm = self.results[warm_from][1].x
            else:
                P = C
            best, ok_best = None, False
            n_inits = int(n_inits or self.cfg.exhaustive_inits)
            retry = warm is not None and bool(getattr(self.cfg, "local_retry_random", False))
            for i in range(n_inits + int(retry)):
                if ok_best and i >= n_inits:
                    break  # the retry is only for a warm start that failed
                x0 = warm if (warm is not None and i == 0) else \
                    random_initial_guess(self.prob, self.v, self.T, self.slope, rng)
                r = solve(self.prob, self.v, self.T, self.slope, x0, gait_pattern=P)
                ok = bool(r.success and self._verify(r, self.model, self.objective, self.v,
                                                     self.T, self.slope, self.cfg, self.fcfg)["ok"])
                if not ok:
                    r.cost = float("inf")
                if best is None or (ok and (not ok_best or r.cost < best.cost)):
                    best, ok_best = r, ok
            self.results[k] = (P, best, ok_best)
            self.order.append(k)
        return self.results[k][1].cost if self.results[k][2] else float("inf")

    def polish(self, top: int, n_inits: int, max_iter: int) -> int:
        """Re-solve the `top` cheapest verified classes from `n_inits` new random guesses with a
        larger iteration cap (a second parametric NLP instance); keep a cheaper verified result.
        Returns the number of classes whose cost went down."""
        if top <= 0:
            return 0
        prob = parametric_gait_nlp(self.model, self.objective, self.fcfg, {"ipopt": {"max_iter": int(max_iter)}})
        ok = sorted((k for k, (_, r, v) in self.results.items() if v), key=lambda k: self.results[k][1].cost)
        improved = 0
        for k in ok[:top]:
            P, best, _ = self.results[k]
            rng = np.random.default_rng([self.seed, zlib.crc32(bytes(np.asarray(k, np.uint8))), 7])
            for _ in range(n_inits):
                x0 = random_initial_guess(prob, self.v, self.T, self.slope, rng)
                r = solve(prob, self.v, self.T, self.slope, x0, gait_pattern=P)
                if r.success and r.cost < best.cost * (1 - 1e-9) and self._verify(
                        r, self.model, self.objective, self.v, self.T, self.slope, self.cfg, self.fcfg)["ok"]:
                    best = r
            if best is not self.results[k][1]:
                self.results[k] = (P, best, True)
                improved += 1
            self.n_polish += n_inits
        return improved

    def solved_pattern(self, P) -> np.ndarray:
        return self.results[_key(P, self.mirror)][0]

    @property
    def n_evals(self) -> int:
        return len(self.results)

    def verified(self) -> list:
        return [r for _, r, ok in self.results.values() if ok]


def local_search(model, objective: str, v: float, T: float, slope_rad: float, cfg,
                 seed: int = 0, seed_patterns=(), scorer: PatternScorer | None = None) -> dict:
    """Run the search of the module docstring; returns {'scorer', 'wall_time', 'stats'}."""
    t0 = time.perf_counter()
    sc = scorer or PatternScorer(model, objective, v, T, slope_rad, cfg, seed)
    mirror = sc.mirror
    rng = np.random.default_rng([int(seed), 104729])
    budget = int(cfg.local_max_evals)
    deadline = t0 + float(cfg.local_time_limit)
    stats = {"n_seeds": 0, "n_moves": 0, "n_descents": 0, "n_restarts": 0, "stopped": "converged"}

    def out_of_budget():
        if sc.n_evals >= budget:
            stats["stopped"] = "max_evals"
            return True
        if time.perf_counter() > deadline:
            stats["stopped"] = "time_limit"
            return True
        return False

    warm = cfg.local_init == "incumbent"

    def descend(P):
        stats["n_descents"] += 1
        cur_cost = sc.score(P)
        cur = sc.solved_pattern(P)
        while not out_of_budget():
            best_q, best_c = None, cur_cost
            ck = _key(cur, mirror)
            for Q in neighbours(cur):
                if not feasible_by_rule(Q, v, T):
                    continue
                if out_of_budget():
                    break
                c = sc.score(Q, warm_from=ck if warm else None)
                if c < best_c * (1 - 1e-9):
                    best_q, best_c = Q, c
            if best_q is None:
                return
            cur, cur_cost = sc.solved_pattern(best_q), best_c
            stats["n_moves"] += 1

    seeds = [np.asarray(P, int) for P in seed_patterns] + thesis_gaits(model.name, cfg.n_phases,
                                                                      cfg.local_all_expansions)
    seen = set()
    uniq = []
    for P in seeds:
        k = _key(P, mirror)
        if P.shape == (model.n_legs, cfg.n_phases) and k not in seen and feasible_by_rule(P, v, T):
            seen.add(k)
            uniq.append(P)
    stats["n_seeds"] = len(uniq)
    n_seed_inits = max(int(cfg.exhaustive_inits), int(getattr(cfg, "local_seed_inits", 1)))
    for P in uniq:
        if out_of_budget():
            break
        sc.score(P, n_inits=n_seed_inits)
    ranked = sorted((sc.score(P), i) for i, P in enumerate(uniq) if _key(P, mirror) in sc.results)
    starts = [uniq[i] for c, i in ranked if np.isfinite(c)][:int(cfg.local_beam)]
    for P in starts:
        if out_of_budget():
            break
        descend(P)
    for _ in range(int(cfg.local_restarts)):
        if out_of_budget():
            break
        for _try in range(200):  # a random pattern of a class not solved yet
            P = (rng.random((model.n_legs, cfg.n_phases)) < 0.5).astype(int)
            if feasible_by_rule(P, v, T) and _key(P, mirror) not in sc.results:
                break
        else:
            break
        stats["n_restarts"] += 1
        descend(P)
    if int(getattr(cfg, "local_polish_top", 0)) > 0:
        stats["n_polished_better"] = sc.polish(int(cfg.local_polish_top), int(cfg.exhaustive_refine_inits),
                                               int(cfg.exhaustive_max_iter))
        stats["n_polish_solves"] = sc.n_polish
    stats["n_evals"] = sc.n_evals
    return {"scorer": sc, "wall_time": time.perf_counter() - t0, "stats": stats}
