"""The numpy verifier accepts a solved horizon and rejects perturbed ones (not vacuous)."""
import copy

import numpy as np
import pytest

from pipeline.formulations.centroidal import (CycleProblem, FormulationConfig, HorizonShape, build_nlp,
                                              initial_guess, pack_parameters, unpack)
from pipeline.kinematics import default_polytopes
from pipeline.robots import talos_robot_model
from pipeline.solvers import SolverConfig, solve
from pipeline.terrain import TerrainConfig, sample_terrain
from pipeline.verification import verify_solution


@pytest.fixture(scope="module")
def solved():
    robot, poly = talos_robot_model(), default_polytopes()
    cfg = FormulationConfig(knots_per_phase=4)
    terr = sample_terrain(TerrainConfig(counts={"moderate": 1}), "moderate", "v-1", np.random.default_rng(3))
    sh = HorizonShape("baseline", 1, 4, "L")
    b = build_nlp(sh, cfg, robot, poly)
    feet = {"L": np.array([0, 0.1, 0.0]), "R": np.array([0, -0.1, 0.0])}
    fp = {"L": terr.patches[0], "R": terr.patches[1]}
    landing = [terr.step_patch(0), terr.step_patch(1)]
    x0 = np.r_[0, 0, 0.75, np.zeros(6)]
    prob = CycleProblem.from_patches(x0, feet, fp, landing, cfg.goal)
    r = solve(b, SolverConfig(), pack_parameters(b, prob), initial_guess(b, prob))
    assert r.success, r.status
    sol = unpack(b, r.x, x0, r.f)
    return sol, dict(patches_by_step=landing, foot_pos=feet, foot_patch=fp, robot=robot,
                     polytopes=poly, cfg=cfg, x_init=x0)


def test_solution_passes(solved):
    sol, kw = solved
    rep = verify_solution(sol, **kw)
    assert rep.passed, rep.summary()
    assert rep.violations["dynamics_L"] < 1e-6


def test_perturbed_force_rejected(solved):
    sol, kw = solved
    bad = copy.deepcopy(sol)
    k = 3 * sol.knots_per_phase + 1  # an interval of step 1
    slot = int(np.flatnonzero(bad.active[k])[0])
    bad.forces_patch[k, slot, 0] += 5.0  # 5 N tangential
    rep = verify_solution(bad, **kw)
    assert not rep.passed
    assert "dynamics_cdot" in rep.failed_checks and "dynamics_L" in rep.failed_checks


def test_friction_violation_rejected(solved):
    sol, kw = solved
    bad = copy.deepcopy(sol)
    slot = int(np.flatnonzero(bad.active[0])[0])
    bad.forces_patch[0, slot, 0] = bad.forces_patch[0, slot, 2]  # tangential = normal > mu * normal
    assert "friction" in verify_solution(bad, **kw).failed_checks


def test_footstep_off_patch_and_com_rejected(solved):
    sol, kw = solved
    bad = copy.deepcopy(sol)
    bad.footsteps[0] += np.array([0.0, 0.0, 0.05])
    rep = verify_solution(bad, **kw)
    assert "footstep_plane" in rep.failed_checks
    bad = copy.deepcopy(sol)
    bad.states[5, 2] += 0.5  # CoM 0.5 m higher at one knot
    rep = verify_solution(bad, **kw)
    assert "com_polytope" in rep.failed_checks and "dynamics_c" in rep.failed_checks


def test_duration_bounds_rejected(solved):
    sol, kw = solved
    bad = copy.deepcopy(sol)
    bad.phase_durations[0, 1] = 2.0
    assert "phase_durations" in verify_solution(bad, **kw).failed_checks
