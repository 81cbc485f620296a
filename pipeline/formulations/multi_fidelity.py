"""Multi-fidelity prediction horizons (thesis ch. 5): the candidate models.

The step models are assembled by `pipeline.formulations.centroidal.build_nlp`; this module names
them and their properties (Table 1) so that callers do not depend on string literals.
  * mf1: linear CoM dynamics only (eq. 17a-b), running cost eq. 19, rectangular feet.
  * mf2: linear CoM dynamics + convex relaxation of the angular dynamics (eq. 20-21) with
         trust-region bounds psi in [0, psi_max]; rectangular feet; cost adds tau * sum psi^2.
  * mf3: as mf2 with point feet (one 3-D force per foot).
In all three the prediction-horizon phase durations are fixed (`prediction_phase_durations`),
and the CoM height in the stance-foot frame is bounded by `mf_com_height`.

What makes the relaxed prediction usable in RHP (FormulationConfig):
  * `psi_weight` (1000): eq. 21b-c are inequalities, so psi+ - psi- equals the bilinear term only
    when both sit on their lower bounds; the psi cost has to be strong enough against the terminal
    cost for that (weight 1: the relaxation gives a free torque and mf2 fails like mf1).
  * `mf_relaxed_L` (True): mf2/mf3 integrate the relaxed torque (eq. 21a) into an angular momentum
    starting from the execution horizon's terminal L, bounded by L_max and penalised as in eq. 12.
    The thesis keeps the state at (c, c_dot); these auxiliary L variables are outside the state.
  * `mf_junction_L` ("zero"): before a prediction step with no angular model (mf1, or mf2/3 with
    mf_relaxed_L off) the execution horizon ends with L = 0.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class CandidateModel:
    name: str
    state: str
    angular: str
    feet: str


CANDIDATES = {
    "mf1": CandidateModel("mf1", "c, c_dot", "none", "rectangle (4 points)"),
    "mf2": CandidateModel("mf2", "c, c_dot (+ relaxed L)", "convex relaxation eq. 20-21", "rectangle (4 points)"),
    "mf3": CandidateModel("mf3", "c, c_dot (+ relaxed L)", "convex relaxation eq. 20-21", "point"),
}
