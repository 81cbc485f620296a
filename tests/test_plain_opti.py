"""The plain Opti peer solves the same problem as the project's NLP."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from pipeline.formulations.centroidal import CycleProblem, FormulationConfig
from pipeline.kinematics import default_polytopes
from pipeline.rhp.loop import RHPConfig, run_episode
from benchmarks.plain_opti import build_and_solve_plain, parse_ipopt_output, run_plain_episode
from pipeline.robots import talos_robot_model
from pipeline.solvers.nlp import SolverConfig
from pipeline.terrain import TerrainConfig, sample_terrain

NK = 4
COST_ATOL = 1e-4


@pytest.fixture(scope="module")
def setup():
    robot, poly = talos_robot_model(), default_polytopes()
    fcfg = FormulationConfig(knots_per_phase=NK)
    tc = TerrainConfig(counts={"moderate": 1}, n_steps=4)
    terrain = sample_terrain(tc, "moderate", "plain-moderate-11", np.random.default_rng(11))
    return robot, poly, fcfg, terrain


@pytest.fixture(scope="module")
def both(setup):
    """Two PS1 cycles (swing L, then R) of the project (cold, tight tolerance) and of the peer."""
    robot, poly, fcfg, terrain = setup
    scfg = SolverConfig(warm_start=False, tol=1e-9, constr_viol_tol=1e-9)
    proj, _, _ = run_episode(terrain, RHPConfig(prediction_steps=1, max_cycles=2), fcfg, scfg, robot, poly)
    plain, ep = run_plain_episode(terrain, fcfg, robot, poly, 1, 2)
    return proj, plain, ep


def test_same_optimum_as_project(both):
    proj, plain, ep = both
    assert [r["success"] for r in proj] == [True, True]
    assert ep["success"] and [r["success"] for r in plain] == [True, True]  # IPOPT success + verify_solution
    for a, b in zip(proj, plain):
        assert a["swing_side"] == b["swing_side"]
        np.testing.assert_allclose(b["x_init"], a["x_init"], atol=1e-4)  # same cycle (cycle 2: same start)
        assert abs(b["cost"] - a["cost"]) <= 1e-5 * abs(a["cost"])
        # the terminal cost (eq. 13, goal 30 m ahead) dominates: the running cost and the bounds
        # move the optimum by 1e-4 .. 1e-2 in absolute terms (test_bounds_...), measured 1e-5 apart
        assert abs(b["cost"] - a["cost"]) <= COST_ATOL
        np.testing.assert_allclose(b["footstep"], a["footstep"], atol=1e-4)
        np.testing.assert_allclose(b["phase_durations"], a["phase_durations"], atol=1e-4)
        np.testing.assert_allclose(b["x_terminal"], a["x_terminal"], atol=1e-3)


def test_bounds_and_pyramid_are_the_projects(setup):
    """A tighter CoM-height band and the inner pyramid with a lower mu, both active here
    (they move the optimum by > COST_ATOL): the peer still lands on the project's optimum."""
    robot, poly, fcfg, terrain = setup
    assert fcfg.bound_L_rate  # the L-rate bound is on by default (the CoM band is not)
    tight = replace(fcfg, bound_com_height=True, com_height=(0.66, 0.78), friction_pyramid="inner", mu=0.2)
    scfg = SolverConfig(warm_start=False, tol=1e-9, constr_viol_tol=1e-9)
    rc = RHPConfig(prediction_steps=1, max_cycles=1)
    proj_d, _, _ = run_episode(terrain, rc, fcfg, scfg, robot, poly)
    proj, _, _ = run_episode(terrain, rc, tight, scfg, robot, poly)
    plain, _ = run_plain_episode(terrain, tight, robot, poly, 1, 1, capture_timing=False)
    assert proj[0]["success"] and plain[0]["success"]
    assert abs(proj[0]["cost"] - proj_d[0]["cost"]) > 10 * COST_ATOL  # the settings are active
    assert abs(plain[0]["cost"] - proj[0]["cost"]) <= COST_ATOL
    np.testing.assert_allclose(plain[0]["footstep"], proj[0]["footstep"], atol=1e-4)
    np.testing.assert_allclose(plain[0]["phase_durations"], proj[0]["phase_durations"], atol=1e-4)


def test_timing_split_is_parsed(both):
    _, plain, _ = both
    t = plain[0]["timing"]
    assert t["iterations"] == plain[0]["iterations"] > 0
    assert t["function_evaluations"] > 0 and t["linear_solve"] > 0
    assert t["linear_solve"] + t["function_evaluations"] <= t["overall"] + 2e-3  # ms rounding
    # IPOPT's function-evaluation timer and CasADi's own call times agree
    casadi_fe = sum(t[k] for k in ("t_wall_nlp_f", "t_wall_nlp_g", "t_wall_nlp_grad_f", "t_wall_nlp_jac_g",
                                   "t_wall_nlp_hess_l"))
    assert abs(casadi_fe - t["function_evaluations"]) <= 0.1 * t["function_evaluations"] + 5e-3


def test_parse_ignores_text_without_timing():
    assert parse_ipopt_output("EXIT: Optimal Solution Found.\n") == []


def test_a_different_problem_is_detected(setup, both):
    """The comparison can fail: a goal 1 m further changes the optimum by far more than the test's
    tolerances (so matching costs above mean the same problem, not a loose check)."""
    robot, poly, fcfg, terrain = setup
    proj, _, _ = both
    landing = [terrain.step_patch(j) for j in range(2)]
    foot_pos = {"L": np.array(proj[0]["swing_foot"]), "R": np.array(proj[0]["stance_foot"])}
    prob = CycleProblem.from_patches(np.array(proj[0]["x_init"]), foot_pos,
                                     {"L": terrain.initial_left, "R": terrain.initial_right}, landing,
                                     np.asarray(fcfg.goal) + np.array([1.0, 0.0, 0.0]))
    r = build_and_solve_plain(prob, replace(fcfg), robot, poly, 1, "L", capture_timing=False)
    assert r.success
    assert abs(r.cost - proj[0]["cost"]) > 1e-3 * abs(proj[0]["cost"])


def test_bad_inputs_fail_early(setup):
    robot, poly, fcfg, terrain = setup
    prob = CycleProblem.from_patches(np.zeros(9), {"L": np.zeros(3), "R": np.zeros(3)},
                                     {"L": terrain.initial_left, "R": terrain.initial_right},
                                     [terrain.step_patch(0)], fcfg.goal)
    with pytest.raises(ValueError, match="first_swing"):
        build_and_solve_plain(prob, fcfg, robot, poly, 0, "left")
    with pytest.raises(ValueError, match="prediction_steps"):
        build_and_solve_plain(prob, fcfg, robot, poly, -1, "L")


def test_failed_solve_is_recorded_and_ends_the_episode(setup):
    robot, poly, fcfg, terrain = setup
    cycles, ep = run_plain_episode(terrain, fcfg, robot, poly, 1, 2, ipopt_options={"max_iter": 3})
    assert len(cycles) == 1 and not cycles[0]["success"]
    assert cycles[0]["status"] == "Maximum_Iterations_Exceeded" and not ep["success"]
    assert ep["failure_reason"].startswith("solver:")
