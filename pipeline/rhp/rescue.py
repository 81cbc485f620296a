"""Re-solves of one failed RHP cycle: what a failure anatomy tries, and what a ground truth that
must cross escalates through (offline time is unlimited).

A cycle that failed (solver status, or a last iterate the independent verifier rejects) is
re-solved from its own start state with each of
    cold               the cold initial guess (no warm start)
    perturbed          3 cold guesses with 5 % seeded noise (deterministic per terrain and cycle)
    iterations_x3      the cold guess with 3x the iteration (and wall-time) cap
    more_prediction    one more prediction step: baseline n -> n + 1; the locally-guided
                       execution-horizon NLP (eq. 25-26) -> the baseline with 1 prediction step
A failure is a "solver" failure if some re-solve is verified, else "not found".
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass, replace

import numpy as np

from pipeline.formulations.centroidal import HorizonShape, initial_guess
from pipeline.rhp.cycle import GUIDED_SOLVER, CycleAttempt, prepare_cycle, unpack_and_verify
from pipeline.solvers.nlp import solve

RESOLVES = ("cold", "perturbed", "iterations_x3", "more_prediction")
N_PERTURBED = 3
PERTURBATION = 0.05  # relative noise on the cold guess (absolute floor 1e-2 per entry)


@dataclass
class CycleStart:
    """Everything one cycle is planned from (a cycle row holds it all)."""

    terrain: object
    cycle: int
    x: np.ndarray  # (9,) c, c_dot, L
    foot_pos: dict  # side -> (3,) m
    foot_patch: dict  # side -> Patch
    local_objective: object = None  # LocalObjective of a locally-guided cycle

    @property
    def swing(self) -> str:
        return "L" if self.cycle % 2 == 0 else "R"


def _seed(terrain_id: str, cycle: int, k: int) -> int:
    return int.from_bytes(hashlib.sha256(f"{terrain_id}/{cycle}/{k}".encode()).digest()[:8], "little")


def escalated_shape(shape: HorizonShape) -> HorizonShape | None:
    """The shape with one more prediction step (None past the formulation's 5)."""
    if shape.terminal == "local_objective":
        return HorizonShape("baseline", 1, shape.knots_per_phase, shape.first_swing)
    if shape.prediction_steps >= 5:
        return None
    return replace(shape, prediction_steps=shape.prediction_steps + 1)


def resolve(kind: str, shape: HorizonShape, start: CycleStart, rcfg, fcfg, scfg, robot, polytopes,
            k: int = 0) -> CycleAttempt | None:
    """One cold re-solve of the cycle (see the module docstring); None when `kind` does not apply
    (no more prediction steps, or the terrain has no patch for the longer horizon)."""
    if kind not in RESOLVES:
        raise ValueError(f"re-solve kind: got {kind!r}; allowed: {list(RESOLVES)}")
    lo = start.local_objective
    if kind == "more_prediction":
        shape = escalated_shape(shape)
        if shape is None or start.cycle + shape.n_steps > start.terrain.n_steps:
            return None
        lo = None if shape.terminal != "local_objective" else lo
    if shape.terminal == "local_objective":  # the locally-guided NLP's own solver settings
        scfg = replace(scfg, **GUIDED_SOLVER)
    if kind == "iterations_x3":
        scfg = replace(scfg, max_iter=3 * scfg.max_iter, max_wall_time=3 * scfg.max_wall_time)
    pc = prepare_cycle(shape, start.terrain, start.cycle, start.x, start.foot_pos, start.foot_patch, fcfg, robot,
                       polytopes, lo)
    x0 = initial_guess(pc.built, pc.prob, None)
    if kind == "perturbed":
        rng = np.random.default_rng(_seed(start.terrain.terrain_id, start.cycle, k))
        x0 = x0 + PERTURBATION * np.maximum(np.abs(x0), 1e-2) * rng.standard_normal(x0.shape)
        x0 = np.clip(x0, pc.built.lbx, pc.built.ubx)
    res = solve(pc.built, scfg, pc.P, x0, warm=False)
    sol, rep = unpack_and_verify(pc, res, start.x, start.foot_pos, start.foot_patch, rcfg, robot, lo)
    return CycleAttempt(pc.built, pc.prob, pc.P, pc.landing, res, sol, rep, res.wall_time, res.iterations,
                        False, False)


def rescue_attempts(shape, start: CycleStart, rcfg, fcfg, scfg, robot, polytopes, kinds=RESOLVES):
    """Yield (label, attempt) for every re-solve of `kinds`, in order ("perturbed" yields 3)."""
    for kind in kinds:
        for k in range(N_PERTURBED if kind == "perturbed" else 1):
            att = resolve(kind, shape, start, rcfg, fcfg, scfg, robot, polytopes, k)
            if att is not None:
                yield (f"{kind}_{k}" if kind == "perturbed" else kind), att


def rescue(shape, start: CycleStart, rcfg, fcfg, scfg, robot, polytopes, kinds) -> tuple:
    """The first verified re-solve of `kinds` (in order): (label, attempt, time spent, iterations)
    or (None, None, time, iterations) when none verifies."""
    spent, iters = 0.0, 0
    for label, att in rescue_attempts(shape, start, rcfg, fcfg, scfg, robot, polytopes, kinds):
        spent, iters = spent + att.time, iters + att.iterations
        if att.ok:
            return label, att, spent, iters
    return None, None, spent, iters
