"""Gait-pattern MINLP and fixed-gait TO for single-rigid-body legged models (thesis ch. 9.3.2).

One transcription serves both problems:
  * mode "minlp": the gait pattern Lambda (n_legs x N_ph binaries, eq. 28) is a decision variable;
    the contact complementarity (eq. 35c-d) is written with big-M rows; solved with Bonmin (B-BB).
  * mode "fixed": Lambda is given; the same constraints are imposed through variable / row bounds
    that depend on Lambda, so one IPOPT solver serves every gait pattern (exhaustive search and
    the warm-started TO of ch. 9.4.3) without rebuilding.
The NLP specialised to one pattern (`build_gait_nlp`, `GaitNLP`) solves the contact logic by
construction: no force on a swing foot, one foothold on the slope per contact.

Transcription (ch. 9.3.2, "Transcription to a MINLP"): N_ph phases with the same number of knots,
variable time step h_q = T * s_q / N_k with phase fractions s_q >= s_min (30c), explicit Euler.
Task parameters (v, T, gamma) are NLP parameters: restarts and tasks re-solve the cached solver.

Pieces, one module per concept: `config` (GaitFormulationConfig), `geometry` (rotations, body
rate, slope frame), `variables` (variable blocks, constraint rows, the `Knots` view), `dynamics`
(eq. 30c, 31, 32), `contacts` (eq. 33, 35a-d, the pattern's foot structure), `kinematics` (posture,
eq. 34 box and reach, swing-foot speed), `costs` (eq. 36-38), `build` (the two transcriptions),
`problem` (GaitProblem, GaitNLP), `solution` (solve, GaitSolveResult), `initial_guess`, `cache`.
"""
from __future__ import annotations

from pipeline.formulations.gait.build import build_gait_nlp, build_gait_problem
from pipeline.formulations.gait.cache import cached_gait_nlp, cached_problem, parametric_gait_nlp
from pipeline.formulations.gait.config import MODES, OBJECTIVES, GaitFormulationConfig
from pipeline.formulations.gait.contacts import foot_structure
from pipeline.formulations.gait.geometry import (aligned_pitch, body_rate, cross, rotation,
                                                 terrain_frame)
from pipeline.formulations.gait.initial_guess import random_initial_guess
from pipeline.formulations.gait.problem import GaitNLP, GaitProblem
from pipeline.formulations.gait.solution import SUCCESS_STATUSES, GaitSolveResult, solve
from pipeline.formulations.gait.variables import full_layout

__all__ = ["build_gait_nlp", "build_gait_problem", "cached_gait_nlp", "cached_problem",
           "parametric_gait_nlp", "MODES", "OBJECTIVES", "GaitFormulationConfig", "foot_structure",
           "aligned_pitch", "body_rate", "cross", "rotation", "terrain_frame",
           "random_initial_guess", "GaitNLP", "GaitProblem", "SUCCESS_STATUSES", "GaitSolveResult",
           "solve", "full_layout"]
