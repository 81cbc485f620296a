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
The cycle's time is the wall time of all of it: oracle features and forward pass, NLP builds,
every solve and every verification.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, replace

from pipeline.formulations.centroidal import HorizonShape
from pipeline.rhp.cycle import GUIDED_SOLVER, NoLocalObjective, no_target_attempt, plan_cycle, predict_local_objective

FALLBACK_LINKS = ("lg-wide", "baseline-1", "baseline-2")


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

    @property
    def fallback_used(self) -> bool:
        return self.link != "lg"


def plan_guided_cycle(method, oracle, terrain, i, x, swing, foot_pos, foot_patch, rcfg, fcfg, scfg, robot,
                      polytopes, same_side, previous, prev_built, rti=None) -> GuidedCycle:
    """Cycle i of `lg` or `lg-fallback` (module docstring). `rti` (ours, pipeline.solvers.rti.RTIConfig;
    None = the thesis): the LG solve alone tries the warm-started real-time iteration first."""
    t0 = time.perf_counter()
    Nk = fcfg.knots_per_phase
    lg_scfg = replace(scfg, **GUIDED_SOLVER)
    shape = HorizonShape("baseline", 0, Nk, swing, terminal="local_objective")
    common = (terrain, i, x, foot_pos, foot_patch, rcfg, fcfg)
    try:
        lo, oracle_time = predict_local_objective(oracle, terrain, i, x, swing, foot_pos, foot_patch, rcfg)
    except NoLocalObjective as e:  # nothing to guide towards: the LG cycle fails unsolved
        lo, oracle_time, att = None, time.perf_counter() - t0, no_target_attempt(terrain, i, str(e))
    else:
        att = plan_cycle(shape, *common, lg_scfg, robot, polytopes, same_side, previous, prev_built,
                         local_objective=lo, rti=rti)
    rti_used, rti_accepted = att.rti_used, att.rti_accepted
    link, tried, iterations, lg_status = "lg", ["lg"], att.iterations, ""
    if not att.ok and method == "lg-fallback":
        lg_status = att.failure()
        for name in rcfg.fallback_chain:
            if name == "lg-wide":
                if lo is None or lo.duration_slack >= rcfg.lg_wide_slack:
                    continue
                nxt = plan_cycle(shape, *common, lg_scfg, robot, polytopes, same_side, previous, prev_built,
                                 local_objective=replace(lo, duration_slack=float(rcfg.lg_wide_slack)))
            else:
                ps = int(name.split("-")[1])
                if i + 1 + ps > terrain.n_steps:  # no patch for the longer horizon
                    continue
                nxt = plan_cycle(HorizonShape("baseline", ps, Nk, swing), *common, scfg, robot, polytopes,
                                 same_side, previous, prev_built)
            att, link = nxt, name
            tried.append(name)
            iterations += nxt.iterations
            if att.ok:
                break
    return GuidedCycle(att, lo, oracle_time, link, lg_status, tuple(tried), iterations,
                       time.perf_counter() - t0, rti_used, rti_accepted)
