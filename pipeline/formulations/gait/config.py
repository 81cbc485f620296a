"""Config of the gait transcription (thesis ch. 9.4.2) and the objectives and modes it accepts."""
from __future__ import annotations

from dataclasses import dataclass

from pipeline.checks import ConfigError, check_range

OBJECTIVES = ("J1", "J2", "J3")
MODES = ("minlp", "fixed")


@dataclass
class GaitFormulationConfig:
    """Config section `gait.formulation` (thesis ch. 9.4.2: 4 phases, 10 knots, >= 10 % of T)."""

    n_phases: int = 4
    knots_per_phase: int = 10
    min_phase_fraction: float = 0.1
    # extends eq. 31 with c_dot_T = c_dot_0, Theta_dot_T = Theta_dot_0
    periodic_velocity: bool = True
    force_regularization: float = 1e-3  # relative weight of J1 added to J2/J3 (0: thesis costs)
    j2_scale: float = 1e6  # eq. 37: the thesis scales all J2 terms by 1e6 (reported cost)
    j3_w1: float = 1e-2  # eq. 38
    j3_w2: float = 1e6
    # MINLP only: linear cuts removing cyclic / mirror duplicates and infeasible patterns
    prune: bool = True

    def __post_init__(self):
        check_range("gait.formulation.n_phases", self.n_phases, lo=2, hi=8)
        check_range("gait.formulation.knots_per_phase", self.knots_per_phase, lo=2, hi=50)
        check_range("gait.formulation.min_phase_fraction", self.min_phase_fraction, lo=0.0,
                    hi=1.0 / self.n_phases)
        check_range("gait.formulation.force_regularization", self.force_regularization, lo=0.0)
        check_range("gait.formulation.j2_scale", self.j2_scale, lo=1e-12)
        check_range("gait.formulation.j3_w1", self.j3_w1, lo=1e-12)


def check_objective(objective: str) -> None:
    if objective not in OBJECTIVES:
        raise ConfigError(f"gait.objective: got {objective!r}; allowed: {list(OBJECTIVES)}")


def check_mode(mode: str) -> None:
    if mode not in MODES:
        raise ConfigError(f"gait mode: got {mode!r}; allowed: {list(MODES)}")
