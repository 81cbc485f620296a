"""The independent gait verifier (pipeline.gait.verify): every check fails on a plan that
violates it, and the cost of eq. 36-38 is recomputed from the trajectory.

Plans are real IPOPT solutions of tiny fixed-gait NLPs (3 phases x 4 knots, < 1 s together).
A bound check (force, friction, box, speeds, height, attitude) is violated by checking the plan
against a robot whose bound the plan exceeds (dataclasses.replace on the model): nothing else
changes, so exactly that check must fail. Checks coupled to the dynamics (a force on a swinging
foot also breaks Newton's law) are violated in the plan; the test lists the checks that the
physics makes fail with them and requires the target to be among the failures.
"""
from dataclasses import replace

import numpy as np
import pytest

from pipeline.formulations.gait import (GaitFormulationConfig, build_gait_nlp,
                                        random_initial_guess, solve)
from pipeline.gait.verify import CHECKS, CostWeights, gait_cost, verify_gait_trajectory
from pipeline.robots.half_cheetah import half_cheetah

NK = 4
CFG = GaitFormulationConfig(n_phases=3, knots_per_phase=NK)
G = np.array([[0, 1, 1], [1, 1, 0]])  # gallop-walk (thesis Fig. 41e)
V, T = 1.0, 0.6


def _solve(objective, slope, model=None):
    model = model or half_cheetah()
    prob = build_gait_nlp(model, objective, G, CFG)
    for s in range(5):
        r = solve(prob, V, T, slope, random_initial_guess(prob, V, T, slope, np.random.default_rng(s)),
                  gait_pattern=G)
        if r.success:
            return model, r
    raise AssertionError("tiny fixed-gait NLP did not converge")


@pytest.fixture(scope="module")
def j1():
    return _solve("J1", 0.0)


def _check(model, traj, cost, objective="J1", v=V, T_=T, slope=0.0, **kw):
    return verify_gait_trajectory(traj, model, v, T_, slope, NK, tol=1e-5, objective=objective,
                                  reported_cost=cost, weights=CostWeights.of(CFG), **kw)


def _copy(traj):
    return {k: np.array(v, copy=True) for k, v in traj.items()}


def test_solver_plans_pass_and_their_cost_is_recomputed(j1):
    model, r = j1
    chk = _check(model, r.trajectory, r.cost)
    assert chk["ok"], chk
    assert set(chk["max_violation"]) == set(CHECKS)
    assert chk["cost"]["cost"] == pytest.approx(r.cost, rel=1e-9)


@pytest.mark.parametrize("objective,slope_deg", [("J2", 0.0), ("J2", 20.0)])
def test_j2_cost_recomputed_and_the_minimised_deviation_named(objective, slope_deg):
    slope = np.deg2rad(slope_deg)
    model, r = _solve(objective, slope)
    chk = _check(model, r.trajectory, r.cost, objective=objective, slope=slope)
    assert chk["ok"], chk
    c = chk["cost"]
    assert c["cost"] == pytest.approx(r.cost, rel=1e-9)
    # the transcription minimises J2 plus a small force term (not in the thesis's eq. 37)
    reg = CFG.force_regularization * CFG.j2_scale * c["J1"] / (model.mass * model.g) ** 2
    assert c["minimised_cost"] == pytest.approx(c["cost"] + reg, rel=1e-12)
    assert c["minimised_cost"] > c["cost"]


G3 = np.array([[1, 0, 1], [0, 1, 1], [0, 1, 1], [1, 0, 1]])
CFG3 = GaitFormulationConfig(n_phases=3, knots_per_phase=3)


def _solve_3d(model):
    """A tiny ANYmal J3 fixed-gait plan (3 phases x 3 knots): (NLP, result)."""
    prob = build_gait_nlp(model, "J3", G3, CFG3)
    r = solve(prob, V, T, 0.0, random_initial_guess(prob, V, T, 0.0, np.random.default_rng(0)),
              gait_pattern=G3)
    assert r.success
    return prob, r


def test_j3_cost_recomputed_in_3d():
    from pipeline.robots.quadruped import anymal
    model = anymal()
    cfg = CFG3
    _, r = _solve_3d(model)
    chk = verify_gait_trajectory(r.trajectory, model, V, T, 0.0, 3, objective="J3",
                                 reported_cost=r.cost, weights=CostWeights.of(cfg))
    assert chk["ok"], chk
    assert chk["cost"]["cost"] == pytest.approx(r.cost, rel=1e-9)
    # the lateral-foot term of eq. 38 is in the recomputation: moving a foot sideways costs
    tr = _copy(r.trajectory)
    tr["p"][:, 0, 1] += 0.05
    assert gait_cost(tr, model, "J3", V, 0.0, 3, CostWeights.of(cfg))["cost"] > r.cost


def test_hip_reach_is_enforced_and_its_check_fails_alone():
    """ANYmal's hip-centred reach (ours, beside eq. 34's box): the NLP keeps every foothold within
    leg_reach of its hip; the verifier's `reach` check fails alone against a shorter reach, and a
    box-only model (reach_ratio 0, the thesis) has no such rows or check."""
    from pipeline.robots.quadruped import AnymalConfig, anymal
    from pipeline.formulations.gait import rotation
    model = anymal()
    assert model.hips is not None
    cfg = CFG3
    prob, r = _solve_3d(model)
    tr = r.trajectory
    dist = np.array([[np.linalg.norm(rotation(tr["Theta"][k], 3, np).T @ (tr["p"][k, l] - tr["c"][k]) - model.hips[l])
                      for l in range(4)] for k in range(len(tr["c"]) - 1)])
    assert dist.max() <= model.leg_reach.max() + 1e-6
    kw = dict(objective="J3", reported_cost=r.cost, weights=CostWeights.of(cfg))
    assert verify_gait_trajectory(tr, model, V, T, 0.0, 3, **kw)["ok"]
    short = replace(model, leg_reach=np.full(4, 0.9 * dist.max()))
    assert verify_gait_trajectory(tr, short, V, T, 0.0, 3, **kw)["failed"] == ["reach"]
    box_only = anymal(AnymalConfig(reach_ratio=0.0))
    assert box_only.hips is None and box_only.leg_reach is None
    assert "reach" not in build_gait_nlp(box_only, "J3", G3, cfg).row_groups
    assert "reach" in prob.row_groups


def test_cost_check_fails_above_1e6_relative(j1):
    model, r = j1
    assert _check(model, r.trajectory, r.cost * (1 + 5e-7))["ok"]
    chk = _check(model, r.trajectory, r.cost * (1 + 2e-6))
    assert chk["failed"] == ["cost"]
    assert chk["max_violation"]["cost"] == pytest.approx(2e-6, rel=1e-3)
    # a cost reported for another objective fails too
    assert _check(model, r.trajectory, r.cost, objective="J2")["failed"] == ["cost"]
    with pytest.raises(ValueError, match="objective"):
        verify_gait_trajectory(r.trajectory, model, V, T, 0.0, NK, reported_cost=r.cost)


def _bound_cases(model, tr):
    f, cd, thd = tr["f"], tr["c_dot"], tr["Theta_dot"]
    hn = tr["c"][:-1, 1]
    return {
        "force_bound": replace(model, f_max=0.9 * float(np.abs(f).max())),
        "friction": replace(model, mu=0.5 * float(np.max(np.abs(f[..., 0]) / np.maximum(f[..., 1], 1e-9)))),
        "kinematics": replace(model, box_half=0.5 * np.asarray(model.box_half)),
        "swing_speed": replace(model, foot_speed_max=0.1),
        "com_height": replace(model, com_height_bounds=(float(hn.min()) + 0.01, 3.0)),
        "attitude": replace(model, pitch_bound=0.5 * float(np.abs(tr["Theta"][:-1, 0]).max())),
        "speed_bounds": replace(model, com_speed_max=0.9 * float(np.abs(cd).max()),
                                ang_speed_max=float(np.abs(thd).max()) + 1.0),
    }


@pytest.mark.parametrize("check", ["force_bound", "friction", "kinematics", "swing_speed",
                                   "com_height", "attitude", "speed_bounds"])
def test_bound_checks_fail_alone(j1, check):
    model, r = j1
    bad_model = _bound_cases(model, r.trajectory)[check]
    assert _check(bad_model, r.trajectory, r.cost)["failed"] == [check]


def test_timing_checks_fail_alone(j1):
    model, r = j1
    tr = r.trajectory
    # a phase shorter than the minimum share of T (eq. 30c)
    frac_min = float(tr["phase_durations"].min() / T)
    assert _check(model, tr, r.cost, min_phase_fraction=frac_min + 0.05)["failed"] == ["timings"]
    # durations that do not sum to T (same stride v T, so periodicity still holds; J1 has no v)
    T2 = T * 1.01
    assert _check(model, tr, r.cost, v=V * T / T2, T_=T2)["failed"] == ["timings"]


def test_periodicity_fails_alone(j1):
    model, r = j1
    assert _check(model, r.trajectory, r.cost, v=V + 0.01)["failed"] == ["periodicity"]


def test_dynamics_checks_fail(j1):
    model, r = j1
    bad = _copy(r.trajectory)
    bad["c_dot"][5, 1] += 0.1  # eq. 32a broken (knot 5: both feet down, no swing-speed row)
    assert _check(model, bad, r.cost)["failed"] == ["dynamics_linear"]
    bad = _copy(r.trajectory)
    bad["Theta_dot"][3, 0] += 0.1  # eq. 32b broken
    assert _check(model, bad, r.cost)["failed"] == ["dynamics_angular"]


# (target check, mutation, the checks the physics makes fail with it)
def _swing_force(tr):
    l, q = np.argwhere(G == 0)[0]
    tr["f"][q * NK, l] = [0.0, 50.0]  # inside the cone, but on a swinging foot (eq. 35c)
    return {"swing_force", "dynamics_linear", "dynamics_angular", "cost"}


def _unilateral(tr):
    st = np.repeat(G, NK, axis=1).T.astype(bool)
    k, l = np.argwhere(st)[0]
    tr["f"][k, l] = [0.0, -20.0]  # pulling on the ground (eq. 35a)
    return {"unilateral", "friction", "dynamics_linear", "dynamics_angular", "cost"}


def _stance_on_ground(tr):
    st = np.repeat(G, NK, axis=1).T.astype(bool)
    l = 0
    ks = np.flatnonzero(st[:, l])
    tr["p"][ks[0]:ks[-1] + 2, l, 1] += 0.02  # the whole contact lifted (eq. 35d, sigma = 0)
    # the contact reaches the cycle's end knot, so eq. 31c sees it too
    return {"stance_on_ground", "dynamics_linear", "dynamics_angular", "kinematics", "periodicity"}


def _stance_motion(tr):
    st = np.repeat(G, NK, axis=1).T.astype(bool)
    k, l = np.argwhere(st)[1]
    tr["p_dot"][k, l, 0] = 0.2  # a sliding stance foot (eq. 35d, p_dot = 0)
    return {"stance_motion", "dynamics_linear"}


def _penetration(tr):
    st = np.repeat(G, NK, axis=1).T.astype(bool)
    k, l = np.argwhere(~st)[1]
    tr["p"][k, l, 1] = -0.05  # a swinging foot below the ground (eq. 35b)
    return {"penetration", "dynamics_linear", "kinematics", "swing_speed"}


@pytest.mark.parametrize("mutate", [_swing_force, _unilateral, _stance_on_ground, _stance_motion,
                                    _penetration], ids=lambda f: f.__name__.strip("_"))
def test_contact_checks_fail(j1, mutate):
    model, r = j1
    bad = _copy(r.trajectory)
    allowed = mutate(bad)
    target = mutate.__name__.strip("_")
    failed = _check(model, bad, r.cost)["failed"]
    assert target in failed and set(failed) <= allowed, failed


def test_non_finite_plan_fails_every_check(j1):
    model, r = j1
    bad = _copy(r.trajectory)
    bad["f"][2, 0, 0] = np.nan
    chk = _check(model, bad, r.cost)
    assert not chk["ok"] and "finite" in chk["failed"]


def test_wrong_shapes_are_value_errors(j1):
    model, r = j1
    bad = _copy(r.trajectory)
    bad["f"] = bad["f"][:-1]
    with pytest.raises(ValueError, match="'f'"):
        _check(model, bad, r.cost)


def test_published_model_json_keeps_the_hip_reach():
    """The release's model JSON (pipeline.publish -> the slim planner) round-trips hips and
    leg_reach, so the planner's warm-started TO has the same reach rows as the search; a model
    with one of them only is an error naming the fields."""
    import json

    from pipeline.checks import ConfigError
    from pipeline.planner.gait import model_from_json, model_to_json
    from pipeline.robots.quadruped import anymal
    m = anymal()
    back = model_from_json(json.loads(json.dumps(model_to_json(m))))
    np.testing.assert_allclose(back.hips, m.hips)
    np.testing.assert_allclose(back.leg_reach, m.leg_reach)
    with pytest.raises(ConfigError, match="hips and leg_reach"):
        replace(m, leg_reach=None).check()
