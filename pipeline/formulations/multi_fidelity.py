"""Multi-fidelity prediction horizons (thesis ch. 5): the candidate models.

The step models are assembled by `pipeline.formulations.centroidal.build_nlp`; this module names
them and their properties (Table 1) so that callers do not depend on string literals.
  * mf1: linear CoM dynamics only (eq. 17a-b), running cost eq. 19, rectangular feet.
  * mf2: linear CoM dynamics + convex relaxation of the angular dynamics (eq. 20-21) with
         trust-region bounds psi in [0, psi_max]; rectangular feet; cost adds tau * sum psi^2.
  * mf3: as mf2 with point feet (one 3-D force per foot).
In all three the prediction-horizon phase durations are fixed (`prediction_phase_durations`),
and the CoM height in the stance-foot frame is bounded by `mf_com_height`.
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
    "mf2": CandidateModel("mf2", "c, c_dot", "convex relaxation eq. 20-21", "rectangle (4 points)"),
    "mf3": CandidateModel("mf3", "c, c_dot", "convex relaxation eq. 20-21", "point"),
}
