"""One locally-guided RHP cycle (thesis ch. 6.2.3) and our fallback chain, shared by the offline
loop (pipeline.rhp.loop) and the online planner (pipeline.planner), so both plan the same cycle
from the same inputs.

`lg` (thesis): the oracle predicts the local objective (eq. 22-23) and the execution horizon alone
is solved towards it (eq. 25-26). `lg-fallback` (ours): when that cycle fails to converge or
verify, the links of `rhp.fallback_chain` are tried in order, each from the same start state:
    lg-wide      the same NLP with the eq. 26 slack widened to `rhp.lg_wide_slack` (skipped when
                 the family's slack is already as wide)
    baseline-1   the traditional RHP with 1 prediction step, warm-started as the loop does
    baseline-2   the traditional RHP with 2 prediction steps (when the terrain has the patches)
`lg-gated` (ours): `lg-fallback`, except that a cycle on which the oracle's ensemble disagrees
more than on most held-out training rows (its spread above the `rhp.gate_quantile[family]` quantile
of the validation rows' spread, pipeline.oracle.network.EnsembleSpread) is not guided: the links of
`rhp.gate_chain` plan it first, and only if all of them fail the LG solve and the fallback chain.
The oracle is trusted where it has seen data like this, and the traditional RHP plans the rest.
`lg-lookahead` (ours): `lg-fallback`, except that a cycle the LG NLP planned is kept only if the
next cycle's LG solve, from the state the plan ends in and towards the oracle's target there,
converges and verifies; else the links of `rhp.gate_chain` re-plan this cycle (recorded as
`lookahead:<link>`). LG-RHP's failures on large slopes start from states that earlier, verified LG
cycles reached; one LG solve ahead sees such a state before the robot is in it.
With `rhp.fallback_budget` (ours, pipeline.rhp.budget) the three of them plan each cycle within
that fraction of its time budget: every solve is capped at what remains, and the chain stops at
the first link the budget leaves no time for (its attempt's status BUDGET_SPENT).
The cycle's time is the wall time of all of it: oracle features and forward pass, NLP builds,
every solve and every verification.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from pipeline.formulations.centroidal import HorizonShape, other
from pipeline.rhp.budget import BUDGET_SPENT, OUT_OF_TIME, cycle_deadline, time_left
from pipeline.rhp.cycle import (N_PREVIEW, NoLocalObjective, no_target_attempt, guided_solver, plan_cycle,
                                predict_local_objective)

FALLBACK_LINKS = ("lg-wide", "baseline-1", "baseline-2")
GATE_LINKS = ("baseline-1", "baseline-2", "baseline-3")
GUIDED_METHODS = ("lg", "lg-fallback", "lg-gated", "lg-lookahead")
LOOKAHEAD = "lookahead:"  # prefix of the link that re-planned a cycle whose next LG cycle failed


@dataclass
class GuidedCycle:
    attempt: object  # the CycleAttempt that is kept (the last one tried)
    local_objective: object  # the oracle's LocalObjective (eq. 22); None when it had none
    oracle_time: float  # s: features + forward pass + back to the world frame
    link: str  # "lg" or the fallback link that produced the kept attempt
    lg_status: str  # why the LG solve failed ("" when it did not)
    links_tried: tuple  # in order, "lg" first
    iterations: int  # over every solve of the cycle
    wall_time: float  # s, the whole cycle (see the module docstring)
    rti_used: bool = False  # ours (lg-rti): the LG solve tried the real-time iteration first
    rti_accepted: bool = False  # ... and kept its verified plan (no IPOPT solve of the LG NLP)
    oracle_spread: float = float("nan")  # lg-gated: the ensemble's spread on this cycle's inputs
    gated: bool = False  # lg-gated: the spread was above the gate, so rhp.gate_chain planned first

    @property
    def fallback_used(self) -> bool:
        return self.link != "lg"


def link_shape(link: str) -> tuple[str, int]:
    """(method, prediction steps) of the NLP a link plans: "baseline-k" (also "lookahead:baseline-k")
    the k-step baseline; "lg", "lg-wide" and "" (the LG cycle) the guided execution horizon."""
    last = link.split(":")[-1]
    return ("baseline", int(last.split("-")[1])) if last.startswith("baseline-") else ("baseline", 0)


def gate_threshold(oracle, rcfg, family: str) -> float:
    """lg-gated's spread threshold: the oracle's validation quantile `rhp.gate_quantile[family]`
    (an oracle without ensemble members is refused, naming what it needs)."""
    es = getattr(oracle, "ensemble_spread", None)
    if es is None:
        raise ValueError("lg-gated: the oracle has no ensemble members to compare (train it with "
                         "oracle.ensemble >= 2; a single network or a perfect oracle cannot be gated)")
    q = dict(rcfg.gate_quantile)
    if family not in q:
        raise ValueError(f"rhp.gate_quantile: no quantile for family {family!r}; it has {sorted(q)}")
    return es.threshold(q[family])


def _start_key(i, x, foot_pos, foot_patch) -> tuple:
    return (i, np.asarray(x, float).tobytes(), tuple(np.asarray(foot_pos[s], float).tobytes() for s in ("L", "R")),
            tuple(foot_patch[s].index for s in ("L", "R")))


def look_ahead(oracle, terrain, i, swing, foot_pos, foot_patch, att, rcfg, fcfg, lg_scfg, robot, polytopes,
               same_side, deadline=None):
    """lg-lookahead: (cycle i+1's LG attempt, its local objective, its start's key) from the end of
    `att`'s plan of cycle i (the swing foot landed, the state advanced, as the loop executes it),
    warm-started as the loop would; None when the terrain has no cycle i+1 for the oracle or the
    oracle has no target there."""
    if 2 + (i + 1) + N_PREVIEW > len(terrain.patches):  # cycle i+1's landing patch and preview
        return None
    sol = att.sol
    feet, patches = dict(foot_pos), dict(foot_patch)
    feet[swing], patches[swing] = sol.footsteps[0].copy(), att.landing[0]
    x, nxt_swing = sol.execution_terminal_state, other(swing)
    try:
        lo, _ = predict_local_objective(oracle, terrain, i + 1, x, nxt_swing, feet, patches, rcfg)
    except NoLocalObjective:
        return None
    shape = HorizonShape("baseline", 0, fcfg.knots_per_phase, nxt_swing, terminal="local_objective")
    nxt = plan_cycle(shape, terrain, i + 1, x, feet, patches, rcfg, fcfg, lg_scfg, robot, polytopes, same_side,
                     sol, att.built, local_objective=lo, deadline=deadline)
    return nxt, lo, _start_key(i + 1, x, feet, patches)


def plan_guided_cycle(method, oracle, terrain, i, x, swing, foot_pos, foot_patch, rcfg, fcfg, scfg, robot,
                      polytopes, same_side, previous, prev_built, rti=None, ahead: dict | None = None,
                      time_budget: float | None = None) -> GuidedCycle:
    """Cycle i of `lg`, `lg-fallback`, `lg-gated` or `lg-lookahead` (module docstring). `rti` (ours,
    pipeline.solvers.rti.RTIConfig; None = the thesis): the LG solve alone tries the warm-started
    real-time iteration first. `ahead` (lg-lookahead): the episode's dict in which the solve ahead
    is kept; the next cycle reuses it when it starts where that solve started, from the same warm
    start (the same inputs give the same plan: its solve and iterations were counted in this cycle).
    `time_budget` (s; None: none): the cycle's budget, the previous execution duration; used with
    `rhp.fallback_budget` only (pipeline.rhp.budget)."""
    t0 = time.perf_counter()
    deadline = cycle_deadline(rcfg, method, time_budget)
    Nk = fcfg.knots_per_phase
    lg_scfg = guided_solver(scfg, rcfg)
    shape = HorizonShape("baseline", 0, Nk, swing, terminal="local_objective")
    common = (terrain, i, x, foot_pos, foot_patch, rcfg, fcfg)
    gate = method == "lg-gated"
    threshold = gate_threshold(oracle, rcfg, terrain.family) if gate else None
    spread, no_target = float("nan"), ""
    kept = (ahead or {}).pop("next", None) if method == "lg-lookahead" else None
    reuse = kept is not None and kept[0] == _start_key(i, x, foot_pos, foot_patch) and kept[1].sol is previous
    if reuse:
        lo, oracle_time = kept[2], 0.0
    else:
        try:
            pred = predict_local_objective(oracle, terrain, i, x, swing, foot_pos, foot_patch, rcfg, with_spread=gate)
        except NoLocalObjective as e:  # nothing to guide towards: the LG cycle fails unsolved
            lo, oracle_time, no_target = None, time.perf_counter() - t0, str(e)
        else:
            (lo, oracle_time), spread = pred[:2], (pred[2] if gate else spread)
    gated = bool(gate and lo is not None and spread > threshold)

    def run(name):
        if name == "lg":
            return plan_cycle(shape, *common, lg_scfg, robot, polytopes, same_side, previous, prev_built,
                              local_objective=lo, rti=rti, deadline=deadline)
        if name == "lg-wide":
            if lo is None or lo.duration_slack >= rcfg.lg_wide_slack:
                return None
            return plan_cycle(shape, *common, lg_scfg, robot, polytopes, same_side, previous, prev_built,
                              local_objective=replace(lo, duration_slack=float(rcfg.lg_wide_slack)),
                              deadline=deadline)
        ps = link_shape(name)[1]
        if i + 1 + ps > terrain.n_steps:  # no patch for the longer horizon
            return None
        return plan_cycle(HorizonShape("baseline", ps, Nk, swing), *common, scfg, robot, polytopes,
                          same_side, previous, prev_built, deadline=deadline)

    if lo is None:
        att = no_target_attempt(terrain, i, no_target)
        order = list(rcfg.fallback_chain) if method != "lg" else []
    elif gated:
        att, order = None, list(rcfg.gate_chain) + ["lg"] + [n for n in rcfg.fallback_chain if n not in rcfg.gate_chain]
    else:
        att = kept[3] if reuse else run("lg")
        order = list(rcfg.fallback_chain) if method != "lg" else []
    rti_used, rti_accepted = (att.rti_used, att.rti_accepted) if att is not None else (False, False)
    # a reused solve ahead was counted in the cycle that ran it
    link, tried, lg_status = "lg", ([] if att is None else ["lg"]), ""
    iterations = 0 if att is None or reuse else att.iterations
    if order and (att is None or not (att.ok or att.res.status == BUDGET_SPENT)):
        lg_status = "" if att is None else att.failure()
        for name in order:
            nxt = run(name)
            if nxt is None:
                continue
            att, link = nxt, name
            tried.append(name)
            iterations += nxt.iterations
            if name == "lg":
                rti_used, rti_accepted = att.rti_used, att.rti_accepted
            if att.ok or att.res.status == BUDGET_SPENT:
                break
            if name == "lg" and not lg_status:
                lg_status = att.failure()
    if method == "lg-lookahead" and att is not None and att.ok and link in ("lg", "lg-wide") and time_left(deadline):
        got = look_ahead(oracle, terrain, i, swing, foot_pos, foot_patch, att, rcfg, fcfg, lg_scfg, robot,
                         polytopes, same_side, deadline)
        if got is not None:
            nxt_att, nxt_lo, key = got
            iterations += nxt_att.iterations
            tried.append("lookahead")
            if nxt_att.ok and ahead is not None:  # the next cycle starts there if this plan is executed
                ahead["next"] = (key, att, nxt_lo, nxt_att)
            # the plan leads where the next LG cycle fails: re-plan this one (if the budget has time,
            # and the solve ahead failed on its own, not at the budget's cap)
            cut = deadline is not None and nxt_att.res.status in OUT_OF_TIME
            if not nxt_att.ok and not cut and time_left(deadline):
                lg_status = lg_status or f"lookahead: {nxt_att.failure()}"
                for name in rcfg.gate_chain:
                    nxt = run(name)
                    if nxt is None:
                        continue
                    if nxt.res.status == BUDGET_SPENT:
                        break
                    tried.append(LOOKAHEAD + name)
                    iterations += nxt.iterations
                    if nxt.ok:
                        att, link = nxt, LOOKAHEAD + name
                        break
    return GuidedCycle(att, lo, oracle_time, link, lg_status, tuple(tried), iterations,
                       time.perf_counter() - t0, rti_used, rti_accepted, spread, gated)
