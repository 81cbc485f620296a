"""Per-process cache of the built gait problems: restarts and tasks only re-solve with a new x0
and (v, T, gamma), which are NLP parameters."""
from __future__ import annotations

import numpy as np

from pipeline.formulations.gait.build import build_gait_nlp, build_gait_problem
from pipeline.formulations.gait.config import GaitFormulationConfig
from pipeline.formulations.gait.problem import GaitNLP, GaitProblem
from pipeline.robots.srb import SingleRigidBodyModel

_CACHE: dict = {}


def cached_problem(model: SingleRigidBodyModel, objective: str, mode: str,
                   cfg: GaitFormulationConfig | None = None, solver_opts: dict | None = None,
                   pattern_cuts: list | None = None, cut_key=None) -> GaitProblem:
    cfg = cfg or GaitFormulationConfig()
    key = (model.name, objective, mode, repr(cfg), repr(sorted((solver_opts or {}).items())),
           cut_key)
    if key not in _CACHE:
        _CACHE[key] = build_gait_problem(model, objective, mode, cfg, solver_opts, pattern_cuts)
    return _CACHE[key]


def parametric_gait_nlp(model: SingleRigidBodyModel, objective: str,
                        cfg: GaitFormulationConfig | None = None,
                        solver_opts: dict | None = None) -> GaitProblem:
    """One NLP per robot, objective and phase count with the contact pattern as a parameter:
    the full transcription of eq. 30-38 where Lambda enters only through variable and row bounds
    (GaitProblem.bounds_for_gait: f = 0 on a swinging foot, p_dot = 0 and sigma = 0 on a stance
    foot, the swing-speed rows relaxed), so every pattern re-solves the same IPOPT instance.
    Built once per process (cached); the gait searches (pipeline.gait.local_search) use it."""
    return cached_problem(model, objective, "fixed", cfg, solver_opts)


def cached_gait_nlp(model: SingleRigidBodyModel, objective: str, gait_pattern,
                    cfg: GaitFormulationConfig | None = None,
                    solver_opts: dict | None = None) -> GaitNLP:
    """Per-process cache of the fixed-gait NLP per (model, objective, gait pattern, options);
    (v, T, gamma) stay parameters, so tasks and restarts re-solve it without rebuilding."""
    cfg = cfg or GaitFormulationConfig()
    G = np.asarray(gait_pattern, int)
    key = (model.name, objective, "gait", repr(cfg), repr(sorted((solver_opts or {}).items())),
           G.shape, tuple(G.ravel()))
    if key not in _CACHE:
        _CACHE[key] = build_gait_nlp(model, objective, G, cfg, solver_opts)
    return _CACHE[key]
