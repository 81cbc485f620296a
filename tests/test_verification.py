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


def _solve(method="baseline", **cfg_kw):
    robot, poly = talos_robot_model(), default_polytopes()
    cfg = FormulationConfig(knots_per_phase=4, **cfg_kw)
    terr = sample_terrain(TerrainConfig(counts={"moderate": 1}), "moderate", "v-1", np.random.default_rng(3))
    sh = HorizonShape(method, 1, 4, "L")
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


@pytest.fixture(scope="module")
def solved():
    return _solve("baseline")


@pytest.fixture(scope="module", params=["mf2", "mf2-L", "mf1-L0"])
def solved_mf(request):
    return _solve(request.param)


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


# --- every check of the verifier can fail: a plan (or its constraint data) violating it -------
def _fails(check, sol, kw, **changes):
    kw = dict(kw, **changes)
    rep = verify_solution(sol, **kw)
    assert check in rep.failed_checks, (check, rep.summary())
    return rep


def _first_active(sol, k):
    return int(np.flatnonzero(sol.active[k])[0])


def test_each_full_model_check_can_fail(solved):
    from dataclasses import replace

    from pipeline.kinematics.polytopes import KinematicPolytopes, Polytope
    sol, kw = solved
    assert verify_solution(sol, **kw).passed
    cfg, poly = kw["cfg"], kw["polytopes"]
    # continuity: the previous cycle ended with another angular momentum (x_init[6:9])
    x = kw["x_init"].copy()
    x[7] += 1e-3
    _fails("continuity", sol, kw, x_init=x)
    for check, edit in [
        ("dynamics_c", lambda b: b.states[5].__setitem__(0, b.states[5, 0] + 1e-3)),
        ("dynamics_L", lambda b: b.states[5].__setitem__(7, b.states[5, 7] + 1e-2)),
        ("unilateral", lambda b: b.forces_patch[2].__setitem__((_first_active(b, 2), slice(None)), [0, 0, -1.0])),
        ("force_bound", lambda b: b.forces_patch[2].__setitem__((_first_active(b, 2), 2), 450.0)),
        ("inactive_force", lambda b: b.forces_patch[5].__setitem__(
            (int(np.flatnonzero(~b.active[5])[0]), 2), 1.0)),
        ("footstep_patch", lambda b: b.footsteps.__setitem__(0, b.footsteps[0] + 2.0 * kw["patches_by_step"][0].rotation[:, 1])),
    ]:
        bad = copy.deepcopy(sol)
        edit(bad)
        _fails(check, bad, kw)
    # data-side: tighter polytopes / bounds than the plan satisfies
    shrink = lambda P: Polytope(P.A, P.b - 1.0, P.name)  # noqa: E731
    arr = {n: getattr(poly, n) for n in ("com_in_left", "com_in_right", "right_in_left", "left_in_right")}
    _fails("footstep_polytope", sol, kw, polytopes=KinematicPolytopes(**{**arr, "right_in_left": shrink(arr["right_in_left"]),
                                                                      "left_in_right": shrink(arr["left_in_right"])}))
    _fails("com_polytope", sol, kw, polytopes=KinematicPolytopes(**{**arr, "com_in_left": shrink(arr["com_in_left"]),
                                                                 "com_in_right": shrink(arr["com_in_right"])}))
    _fails("com_height", sol, kw, cfg=replace(cfg, bound_com_height=True, com_height=(0.9, 1.0)))
    _fails("step_width", sol, kw, cfg=replace(cfg, max_step_width=0.01))  # the feet start 0.2 m apart
    _fails("L_rate", sol, kw, cfg=replace(cfg, L_rate_max=1e-3))
    _fails("state_bounds", sol, kw, cfg=replace(cfg, com_vel_yz=1e-4))
    _fails("friction", sol, kw, cfg=replace(cfg, mu=0.01))


def test_step_width_bound_binds(solved):
    """formulation.max_step_width (ours) moves the footstep inside the bound, and the plan verifies."""
    sol, kw = solved
    lateral = lambda s, k: abs(s.footsteps[0][1] - k["foot_pos"]["R"][1])  # noqa: E731 (flat start, L swings)
    w = lateral(sol, kw) - 0.03
    capped, kw2 = _solve("baseline", max_step_width=w)
    assert lateral(capped, kw2) <= w + 1e-6
    rep = verify_solution(capped, **kw2)
    assert rep.passed and rep.violations["step_width"] <= 1e-6, rep.summary()


def test_each_prediction_horizon_check_can_fail(solved_mf):
    from dataclasses import replace
    sol, kw = solved_mf
    rep = verify_solution(sol, **kw)
    assert rep.passed, rep.summary()
    cfg = kw["cfg"]
    K = 3 * sol.knots_per_phase  # first interval of the prediction step
    if sol.method == "mf2":  # eq. 21b-c recomputed from the plan
        assert rep.violations["relaxation"] <= 1e-5
        bad = copy.deepcopy(sol)
        bad.psi[K + 1][:, :] = 0.0
        _fails("relaxation", bad, kw)
        bad = copy.deepcopy(sol)
        bad.psi[K + 1][0, 0] = cfg.psi_max + 0.1
        _fails("psi_bounds", bad, kw)
        _fails("com_height_mf", sol, kw, cfg=replace(cfg, mf_com_height=(0.9, 1.0)))
    elif sol.method == "mf2-L":
        bad = copy.deepcopy(sol)
        bad.relaxed_L[K + 2] = bad.relaxed_L[K + 2] + 0.01
        _fails("dynamics_L_relaxed", bad, kw)
        _fails("com_height_mf", sol, kw, cfg=replace(cfg, ext_com_height=(0.9, 1.0)))
    else:  # mf1-L0: the execution horizon ends with L = 0
        bad = copy.deepcopy(sol)
        bad.states[K, 6] += 0.01
        _fails("junction_L", bad, kw)


def test_unknown_tolerance_key_is_an_error(solved):
    sol, kw = solved
    with pytest.raises(ValueError, match="dynamics_cdot"):
        verify_solution(sol, **kw, tolerances={"dynamics_cdott": 1.0})


def test_true_cone_is_reported_per_point_and_per_foot(solved):
    sol, kw = solved
    rep = verify_solution(sol, **kw)
    bad = copy.deepcopy(sol)
    k = _first_active(bad, 1)
    fn = bad.forces_patch[1, k, 2]
    bad.forces_patch[1, k, :2] = 0.3 * fn  # on the pyramid's corner: |f_t| = 0.42 f_n
    cone = verify_solution(bad, **kw).cone["point"]
    assert cone == pytest.approx((np.sqrt(2) - 1) * 0.3 * fn, rel=1e-9) and cone > rep.cone["point"]
