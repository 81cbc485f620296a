"""Multi-step centroidal trajectory optimisation (thesis ch. 4.4, eq. 11-18) and its multi-fidelity
prediction horizons (ch. 5, eq. 19-21), built once per horizon shape as a CasADi NLP.

Horizon vocabulary (our reading of the issue / thesis):
  * execution_horizon: always ONE step (3 phases) modelled with the full centroidal dynamics.
  * prediction_horizon: `prediction_steps` further steps. "baseline with 1 prediction step" is a
    2-step NLP (execution step + 1 predicted step); "the execution horizon alone" is
    prediction_steps = 0, a 1-step NLP.
  * method: "baseline" (centroidal model everywhere, phase durations free), "mf1" (prediction
    horizon with linear CoM dynamics only, eq. 17a-b + 19), "mf2" (linear CoM dynamics plus the
    convex relaxation of the angular dynamics eq. 20-21, rectangular feet), "mf3" (as mf2 with point
    feet). In mf1-3 the prediction-horizon phase durations are fixed constants.
  * execution -> prediction junction: in mf2/mf3 the relaxed torque (eq. 21a) drives a bounded,
    penalised angular momentum that starts from the execution horizon's terminal L
    (`_relaxed_angular_momentum`); before a step without any L model (mf1) the execution horizon
    ends with L = 0 (`_junction_angular_momentum`). Without either, the terminal L of the execution
    horizon was free and the next cycle started from a state it could not recover from.

Each step = 3 phases: pre-swing double support, swing (single support), post-landing double
support (Fig. 12). A phase has N_k Euler intervals of length tau = duration / N_k (eq. 17). The
state at knot 0 is the parameter x_init (eq. 11b); states x_1..x_K are variables.

Pieces, one module per concept (TOWR-like): `config` (FormulationConfig, HorizonShape), `variables`,
`dynamics` (eq. 17), `contacts` (eq. 18), `kinematics` (eq. 14-16), `relaxation` (eq. 20-21),
`costs` (eq. 12, 19, 25-26), `build` (BuiltNLP, build_nlp), `problem` (per-solve data and
parameters), `solution` (unpack), `warm_start` (initial guesses). Parameters of the NLP (so a
cycle only re-solves): x_init, the two initial foot positions and patch rotations, per step the
landing patch (rotation, 4 edge half-spaces, plane offset), the goal, and the kinematic polytopes.

Feet by role, not by side: the symbolic NLP is built once per horizon shape with the execution
step swinging foot "L" of the NLP, and the polytopes (eq. 15-16) are parameters, so the same NLP,
its derivatives and IPOPT instances serve both swing sides; `BuiltNLP.for_swing("R")` is a view
that maps the world's feet onto the NLP's (names, step info, parameter packing). Halving the
builds matters because each worker process builds every shape it meets (~1 s each).

Forces are decision variables in each contact patch's own frame (f_hat), world force = R f_hat, so
the linearised friction cone (eq. 18) and unilaterality are linear in the variables.
"""
from __future__ import annotations

from pipeline.formulations.centroidal.build import BuiltNLP, build_nlp, contacts_of_phase
from pipeline.formulations.centroidal.config import (METHODS, N_PHASES, NX_FULL, NX_LIN, SIDES, STEP_MODELS,
                                                     TERMINALS, FormulationConfig, HorizonShape, other)
from pipeline.formulations.centroidal.contacts import friction_generators, generator_weights
from pipeline.formulations.centroidal.problem import CycleProblem, LocalObjective, pack_parameters
from pipeline.formulations.centroidal.solution import CONTACT_SLOTS, CentroidalSolution, unpack
from pipeline.formulations.centroidal.warm_start import guide_towards, initial_guess

__all__ = ["BuiltNLP", "build_nlp", "contacts_of_phase", "METHODS", "N_PHASES", "NX_FULL", "NX_LIN", "SIDES",
           "STEP_MODELS", "TERMINALS", "FormulationConfig", "HorizonShape", "other", "friction_generators",
           "generator_weights", "CycleProblem", "LocalObjective", "pack_parameters", "CONTACT_SLOTS",
           "CentroidalSolution", "unpack", "initial_guess", "guide_towards"]
