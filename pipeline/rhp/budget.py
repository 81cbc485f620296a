"""The time budget of a cycle whose fallback chain runs online (ours, `rhp.fallback_budget`).

Online, a plan that comes after the motion it must follow has ended is no plan (thesis ch. 7.1:
a cycle's budget is the duration of the execution horizon being executed meanwhile). With
`rhp.fallback_budget` f set, a cycle of lg-fallback, lg-gated or lg-lookahead has f x that
duration from its start: every solve of it (each link of the chain, the cold retry within a link)
is capped by IPOPT's `max_wall_time` at what remains, and a solve that has nothing left is not
started; its attempt has the status BUDGET_SPENT and the chain stops there. Unset (the default),
the chain runs every link to its own caps, as offline.

The cap is rounded down to a grid (powers of 2^(1/2) from 1 ms): IPOPT reads its options when the
solver is built, so each cap is a solver instance (pipeline.solvers.nlp.get_solver caches them per
options), and a grid bounds how many are built. Building one (about 60 ms at N_k 8, once per cap and
NLP in a process) happens before IPOPT's own clock starts, so a cycle's first solves with a new cap
can overrun the budget by that much.
"""
from __future__ import annotations

import copy
import math
import time

BUDGET_SPENT = "Budget_Spent"  # the status of a solve the cycle's budget left no time for
# the statuses of a solve the budget stopped: not started, or cut at its cap (max_wall_time)
OUT_OF_TIME = (BUDGET_SPENT, "Maximum_WallTime_Exceeded")
CAP_FLOOR = 1e-3  # s: the smallest cap; less than this left counts as nothing left
CAP_STEP = 2 ** 0.5
clock = time.perf_counter  # the budget's clock (s); one name, so a test can drive it


def wall_cap(remaining: float) -> float | None:
    """The largest grid value (CAP_FLOOR x CAP_STEP^k) not above `remaining` seconds; None when
    less than CAP_FLOOR remains."""
    if not remaining >= CAP_FLOOR:  # NaN included
        return None
    k = math.floor(math.log(remaining / CAP_FLOOR) / math.log(CAP_STEP) + 1e-12)
    cap = CAP_FLOOR * CAP_STEP ** k
    return cap if cap <= remaining else CAP_FLOOR * CAP_STEP ** (k - 1)


def time_left(deadline: float | None) -> bool:
    """Whether a solve may still start before `deadline` (None: no budget, always)."""
    return deadline is None or wall_cap(deadline - clock()) is not None


def solver_within(scfg, deadline: float | None):
    """`scfg` with `max_wall_time` capped at what remains until `deadline` (a clock() value; None:
    no budget, `scfg` unchanged); None when nothing remains."""
    if deadline is None:
        return scfg
    cap = wall_cap(deadline - clock())
    if cap is None:
        return None
    if 0 < scfg.max_wall_time <= cap:
        return scfg
    # a copy, not dataclasses.replace: SolverConfig's checks build a test NLP (~14 ms), and a
    # positive cap below a checked one needs none
    capped = copy.copy(scfg)
    capped.max_wall_time = cap
    return capped


def cycle_deadline(rcfg, method: str, time_budget: float | None) -> float | None:
    """The clock() time by which a cycle starting now must be planned: now + rhp.fallback_budget x
    `time_budget` (s, the previous execution duration) for the methods with a fallback chain; None
    without a budget (the option unset, `lg`, or the first cycle, which has none)."""
    f = rcfg.fallback_budget
    if f is None or method == "lg" or time_budget is None or not math.isfinite(time_budget):
        return None
    return clock() + float(f) * float(time_budget)
