"""One RHP cycle as the online planner runs it: the offline loop's own pieces
(pipeline.rhp.loop: `plan_cycle` builds/caches the NLP, warm-starts from the solve two cycles
back with the same swing foot and shape, retries cold, verifies with pipeline.verification;
`predict_local_objective` turns the oracle's outputs into eq. 25-26 targets), so the same inputs give
the same plan as the rollouts, with no copy of the formulation."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from pipeline.formulations.centroidal import CentroidalSolution
    from pipeline.planner.inputs import PlannerState


def switching_times_of(phase_durations) -> np.ndarray:
    return np.cumsum(np.asarray(phase_durations, float))


@dataclass
class CycleResult:
    """One planned cycle (world frame; SI units). `mode`: the mode it was planned in, "lg"
    (locally guided, oracle), "lg-fallback" (LG, then the fallback chain on a failed LG cycle:
    `fallback_link` names the link that planned it, "" when the LG cycle itself did), "lg-gated"
    (lg-fallback; a `gated` cycle was planned by rhp.gate_chain first), "lg-lookahead" (lg-fallback;
    `fallback_link` "lookahead:<link>": the next cycle's LG solve failed from the LG plan, so that
    link of rhp.gate_chain planned it) or "baseline" (no oracle asked)."""

    step: int
    swing_side: str
    mode: str
    method: str
    prediction_steps: int
    status: str
    success: bool  # solver success and verified
    verified: bool
    verification: str
    solve_time: float  # s, wall time of the whole cycle: oracle, NLP builds, every solve and verification
    iterations: int
    time: np.ndarray  # (K+1,) knot times of the execution step, s
    com: np.ndarray  # (K+1, 3) m
    com_vel: np.ndarray  # (K+1, 3) m/s
    L: np.ndarray  # (K+1, 3) kg m^2/s, angular momentum about the CoM
    forces_patch: np.ndarray  # (K, 8, 3) N per contact slot (L0..L3, R0..R3), each patch's frame [t_x t_y n]
    active: np.ndarray  # (K, 8) bool
    footstep: np.ndarray  # (3,) landing position of the swing foot, m
    phase_durations: np.ndarray  # (3,) s
    cost: float
    local_objective: dict | None = None  # the oracle's targets (LG / fallback cycles)
    lg_status: str = ""  # status of the failed LG solve of a fallback cycle
    fallback_used: bool = False
    fallback_link: str = ""  # lg-fallback: the link of the fallback chain that planned the cycle
    oracle_time: float = 0.0  # s: oracle features + forward pass (part of solve_time)
    gated: bool = False  # lg-gated: the ensemble disagreed, so rhp.gate_chain planned the cycle first
    oracle_spread: float = float("nan")  # lg-gated: the ensemble's spread (standardised outputs)
    warm_start: bool = False
    retried_cold: bool = False
    start_shift: float = 0.0  # m: how far rhp.start_projection (ours) moved the start CoM into eq. 16's polytopes
    next_state: "PlannerState | None" = None  # the state after executing this cycle (None if failed)
    solution: "CentroidalSolution | None" = field(default=None, repr=False)  # the whole horizon's plan

    @property
    def switching_times(self) -> np.ndarray:
        return switching_times_of(self.phase_durations)

    def summary(self) -> dict:
        return {"step": self.step, "swing": self.swing_side, "mode": self.mode, "status": self.status,
                "success": self.success, "verified": self.verified, "solve_time_s": round(self.solve_time, 4),
                "iterations": self.iterations, "footstep": np.round(self.footstep, 4).tolist(),
                "phase_durations": np.round(self.phase_durations, 4).tolist(),
                "fallback_used": self.fallback_used, "fallback_link": self.fallback_link, "gated": self.gated}


@dataclass
class Memory:
    """Warm-start memory of one episode, as run_episode keeps it."""

    terrain_key: tuple = ()
    last_step: int = -1
    previous: object = None
    prev_built: object = None
    same_side: dict = field(default_factory=dict)  # (swing, method, prediction steps, terminal) -> (sol, feet)
    ahead: dict = field(default_factory=dict)  # lg-lookahead: the next cycle's LG solve (pipeline.rhp.guided)
