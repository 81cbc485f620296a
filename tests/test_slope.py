"""Slope orientation of a patch and the friction-impulse bound of a single support on it
(pipeline.terrain.slope): a verified plan standing on a patch steeper than the friction angle
speeds its CoM up downhill by at least the bound, exactly as eq. 18's pyramid demands."""
import numpy as np
import pandas as pd
import pytest

from pipeline.formulations.centroidal import (CycleProblem, FormulationConfig, HorizonShape, build_nlp,
                                              initial_guess, pack_parameters, unpack)
from pipeline.kinematics import default_polytopes
from pipeline.robots import talos_robot_model
from pipeline.solvers import SolverConfig, solve
from pipeline.terrain import make_patch
from pipeline.terrain.slope import downhill_velocity_change, large_slopes, slope_orientation
from pipeline.verification import verify_solution

NK = 4


def test_orientation_of_each_tilt_and_side():
    seen = {}
    for axis in ("X+", "X-", "Y+", "Y-"):
        for side, y in (("L", (0.0, 1.0)), ("R", (-1.0, 0.0))):
            p = make_patch((0.0, 0.6), y, axis, np.deg2rad(20), side, 2)
            seen[axis, side] = slope_orientation(p.normal, side)
    # X+ raises the +y edge: on the left column it descends inward, on the right outward
    assert seen["X+", "L"] == "lateral-inward" and seen["X+", "R"] == "lateral-outward"
    assert seen["X-", "L"] == "lateral-outward" and seen["X-", "R"] == "lateral-inward"
    # Y+ raises the -x edge: the patch descends in the walking direction
    assert seen["Y+", "L"] == seen["Y+", "R"] == "pitch-down"
    assert seen["Y-", "L"] == seen["Y-", "R"] == "pitch-up"
    assert slope_orientation([0, 0, 1], "L") == "flat"
    with pytest.raises(ValueError, match="side"):
        slope_orientation([0, 0.3, 0.95], "left")


def test_bound_zero_inside_the_friction_angle_and_growing_beyond():
    mu, T = 0.3, 0.7
    a = np.arctan(mu)
    dv = downhill_velocity_change(np.array([0.1, a, a + 0.02, a + 0.1]), mu, T)
    assert dv[0] == 0 and dv[1] == 0 and 0 < dv[2] < dv[3]
    assert dv[3] == pytest.approx(9.81 * T * np.tan(0.1))


def test_large_slopes_table():
    rows = []
    for tid, axis, side in (("large-0", "X+", "R"), ("large-1", "Y-", "L")):
        for i, big in ((2, False), (3, True)):
            p = make_patch((0.0, 0.6), (-1.0, 0.0) if side == "R" else (0.0, 1.0), axis,
                           np.deg2rad(22 if big else 8), side, i, large_slope=big)
            rows.append({"terrain_id": tid, "side": side, "tilt_angle": p.tilt_angle, "normal": p.normal,
                         "large_slope": big})
    t = large_slopes(pd.DataFrame(rows), 0.3, 0.7)
    assert list(t.terrain_id) == ["large-0", "large-1"]
    assert list(t.large_orientation) == ["lateral-outward", "pitch-up"]
    np.testing.assert_allclose(t.large_tilt_deg, 22.0)
    assert (t.large_dv_min > 0.5).all()


@pytest.mark.parametrize("axis", ["X+", "X-", "Y-"])  # the left landing patch: inward, outward, up the walk
def test_verified_plan_on_a_steep_stance_patch_meets_the_impulse_bound(axis):
    """The left foot lands (step 0) on a patch 1.5 deg steeper than the friction angle and stands
    on it alone while the right swings (step 1, the prediction step, full centroidal model): over
    that single support the plan's CoM velocity change towards the downhill side is at least
    (g T + dv_z) tan(theta - atan mu), T the phase's duration (module docstring of
    pipeline.terrain.slope, exact with dv_z). A plan that broke eq. 18 would fail this."""
    cfg = FormulationConfig(knots_per_phase=NK)
    theta = np.arctan(cfg.mu) + np.deg2rad(1.5)
    robot, poly = talos_robot_model(), default_polytopes()
    left = make_patch((-0.2, 0.2), (0.0, 1.0), "flat", 0.0, "L", 0)
    right = make_patch((-0.2, 0.2), (-1.0, 0.0), "flat", 0.0, "R", 1)
    steep = make_patch((0.2, 0.8), (0.0, 1.0), axis, theta, "L", 2)
    landing = [steep, make_patch((0.2, 0.8), (-1.0, 0.0), "flat", 0.0, "R", 3)]
    feet = {"L": np.array([0.0, 0.1, 0.0]), "R": np.array([0.0, -0.1, 0.0])}
    fp = {"L": left, "R": right}
    b = build_nlp(HorizonShape("baseline", 1, NK, "L"), cfg, robot, poly)
    x0 = np.r_[0, 0, 0.75, np.zeros(6)]
    prob = CycleProblem.from_patches(x0, feet, fp, landing, cfg.goal)
    r = solve(b, SolverConfig(), pack_parameters(b, prob), initial_guess(b, prob))
    assert r.success, r.status
    sol = unpack(b, r.x, x0, r.f, initial_feet=feet, problem=prob)
    rep = verify_solution(sol, landing, feet, fp, robot, poly, cfg, x_init=x0)
    assert rep.passed, rep.summary()
    assert sol.step_models[1] == "centroidal"
    n = steep.normal
    d_h = n[:2] / np.linalg.norm(n[:2])  # downhill, horizontal
    s0, s1 = 4 * NK, 5 * NK  # the single support of step 1 (3 NK knots per step)
    dv = sol.states[s1, 3:6] - sol.states[s0, 3:6]
    T = float(sol.phase_durations[1, 1])
    need = (robot.gravity * T + dv[2]) * np.tan(theta - np.arctan(cfg.mu))
    assert need > 0.05
    assert dv[:2] @ d_h >= need - 1e-3, (dv, need)


def test_large_slope_table_scores_windows_per_orientation_and_run():
    from pipeline.rhp.report import LARGE_SLOPE_HEADING, large_slope_markdown, large_slope_table

    slopes = pd.DataFrame({"terrain_id": ["a", "b", "c"], "large_orientation": ["lateral-outward"] * 2 + ["pitch-up"],
                           "large_tilt_deg": [18.0, 24.0, 24.0], "large_dv_min": [0.15, 0.9, 0.9]})
    ep = pd.DataFrame({"terrain_id": ["a", "b", "c", "a", "b", "m"], "family": ["large"] * 5 + ["moderate"],
                       "method": ["lg"] * 3 + ["baseline"] * 2 + ["lg"], "prediction_steps": [0, 0, 0, 3, 3, 0],
                       "split": "test", "success": False,
                       "window_reached": [True, True, False, True, True, None],
                       "window_success": [True, False, None, True, True, None],
                       "window_online_success": False})
    tab = large_slope_table(ep, slopes).set_index(["orientation", "tilt_deg"])
    assert tab.loc[("lateral-outward", "all"), "lg PS0 (test)"] == "1/2"
    assert tab.loc[("lateral-outward", "all"), "baseline PS3 (test)"] == "2/2"
    assert tab.loc[("pitch-up", "all"), "lg PS0 (test)"] == "-"  # its window never reached
    assert tab.loc[("lateral-outward", "(23.0, 26.0]"), "lg PS0 (test)"] == "0/1"
    assert LARGE_SLOPE_HEADING in large_slope_markdown(tab.reset_index(), 0.3, 0.7)
    sized = ep[ep.family == "large"].assign(variant=["n120", "n30", "n120", "n30", "n30"])
    assert list(large_slope_table(sized, slopes).columns[3:]) == ["n30 (test)", "n120 (test)"]  # by size, not text


def test_large_slope_section_states_the_shortest_single_support_on_the_patch():
    from pipeline.rhp.report import large_slope_section

    th = np.deg2rad(24.0)
    patches = pd.DataFrame({"terrain_id": ["a"], "patch_index": [2], "large_slope": [True], "side": ["L"],
                            "tilt_angle": [th], "normal": [[0.0, np.sin(th), np.cos(th)]]})
    ep = pd.DataFrame({"terrain_id": ["a"], "family": ["large"], "method": ["lg"], "prediction_steps": [0],
                       "split": "test", "success": True, "window_reached": True, "window_success": True,
                       "window_online_success": True})
    form = {"mu": 0.3, "single_support": [0.7, 1.2], "steep_single_support": None}
    assert "single support of 0.7 s" in large_slope_section(ep, patches, form)
    steep = large_slope_section(ep, patches, dict(form, steep_single_support=0.3))
    assert "single support of 0.3 s" in steep
    assert f"{downhill_velocity_change(th, 0.3, 0.3):.2f}" in steep


def _two_step_plan(cfg, steep_axis, steep_deg):
    """2-step plan (N_k 4): the right foot stands on flat ground while the left swings onto a patch
    tilted `steep_deg`, then stands alone on it while the right swings (step 1)."""
    robot, poly = talos_robot_model(), default_polytopes()
    fp = {"L": make_patch((-0.2, 0.2), (0.0, 1.0), "flat", 0.0, "L", 0),
          "R": make_patch((-0.2, 0.2), (-1.0, 0.0), "flat", 0.0, "R", 1)}
    landing = [make_patch((0.2, 0.8), (0.0, 1.0), steep_axis, np.deg2rad(steep_deg), "L", 2),
               make_patch((0.2, 0.8), (-1.0, 0.0), "flat", 0.0, "R", 3)]
    feet = {"L": np.array([0.0, 0.1, 0.0]), "R": np.array([0.0, -0.1, 0.0])}
    b = build_nlp(HorizonShape("baseline", 1, NK, "L"), cfg, robot, poly)
    x0 = np.r_[0, 0, 0.75, np.zeros(6)]
    prob = CycleProblem.from_patches(x0, feet, fp, landing, cfg.goal)
    r = solve(b, SolverConfig(), pack_parameters(b, prob), initial_guess(b, prob))
    sol = unpack(b, r.x, x0, r.f, initial_feet=feet, problem=prob) if r.x is not None else None
    check = lambda s, c: verify_solution(s, landing, feet, fp, robot, poly, c, x_init=x0)  # noqa: E731
    return r, sol, check


def test_steep_single_support_shortens_only_the_swing_over_a_steep_stance():
    """formulation.steep_single_support (ours): an outward 24 deg patch, beyond what 0.7 s swings can
    hold (bound 0.88 m/s), is planned with a shorter single support on it while the flat-stance swing
    keeps the thesis's 0.7 s; the verifier holds each step to its own bound."""
    from dataclasses import replace

    thesis = FormulationConfig(knots_per_phase=NK)
    steep = replace(thesis, steep_single_support=0.3)
    r, sol, check = _two_step_plan(steep, "X-", 24.0)  # X- on the left column: lateral-outward
    assert r.success, r.status
    assert check(sol, steep).passed, check(sol, steep).summary()
    T = sol.phase_durations
    assert T[0, 1] >= 0.7 - 1e-6 and T[1, 1] < 0.7  # flat stance: thesis bound; steep stance: shorter
    assert "phase_durations" in check(sol, thesis).failed_checks  # the thesis's bounds reject the short swing
    bad = replace(sol, phase_durations=T.copy())
    bad.phase_durations[0, 1] = 0.5  # a short swing over the flat stance breaks the per-step bound
    rep = check(bad, steep)
    assert rep.violations["phase_durations"] == pytest.approx(0.7 - 0.5, abs=1e-9)


def test_steep_single_support_checked_before_work():
    from pipeline.checks import ConfigError

    with pytest.raises(ConfigError, match="formulation.steep_single_support"):
        FormulationConfig(steep_single_support=2.0)
