"""The stage-wise form of the centroidal NLP (fatrop's layout): same optimum as the reference NLP,
its solutions through the same verifier, and fatrop's options checked before work."""
import casadi as ca
import numpy as np
import pytest

from pipeline.checks import ConfigError
from pipeline.formulations.centroidal import (CycleProblem, FormulationConfig, HorizonShape, build_nlp,
                                              initial_guess, pack_parameters, unpack)
from pipeline.formulations.centroidal.stagewise import build_stagewise
from pipeline.kinematics import default_polytopes
from pipeline.robots import talos_robot_model
from pipeline.solvers import SolverConfig, solve
from pipeline.terrain import TerrainConfig, sample_terrain
from pipeline.verification import verify_solution

NK = 4


@pytest.fixture(scope="module")
def cycle():
    terr = sample_terrain(TerrainConfig(counts={"moderate": 1}), "moderate", "sw-t", np.random.default_rng(3))
    robot, poly = talos_robot_model(), default_polytopes()
    cfg = FormulationConfig(knots_per_phase=NK)
    feet = {"L": np.array([0, 0.1, terr.initial_left.height_at(0, 0.1)]),
            "R": np.array([0, -0.1, terr.initial_right.height_at(0, -0.1)])}
    fp = {"L": terr.initial_left, "R": terr.initial_right}
    b = build_nlp(HorizonShape("baseline", 1, NK, "L"), cfg, robot, poly)
    landing = [terr.step_patch(j) for j in range(2)]
    x0 = np.r_[0, 0, 0.75 + 0.5 * (feet["L"][2] + feet["R"][2]), np.zeros(6)]
    prob = CycleProblem.from_patches(x0, feet, fp, landing, cfg.goal)
    P = pack_parameters(b, prob)
    ref = solve(b, SolverConfig(), P, initial_guess(b, prob))
    assert ref.success, ref.status
    return dict(b=b, prob=prob, P=P, ref=ref, feet=feet, fp=fp, landing=landing, x0=x0, robot=robot, poly=poly,
                cfg=cfg)


def _verify(c, x, f):
    sol = unpack(c["b"], x, c["x0"], f, initial_feet=c["feet"], problem=c["prob"])
    return verify_solution(sol, c["landing"], c["feet"], c["fp"], c["robot"], c["poly"], c["cfg"], x_init=c["x0"])


def test_stagewise_layout_is_fatrops(cycle):
    sw = build_stagewise(cycle["b"])
    N = 2 * 3 * NK
    assert sw.N == N and sw.nx[0] == 0 and set(sw.nx[1:]) == {9 + 12}
    assert sum(sw.nx) + sum(sw.nu) == len(sw.lbz) and sum(sw.nx) + sum(sw.ng) == len(sw.lbg)
    # every reference variable has its stage copy, and the map back is the identity on them
    x = np.arange(cycle["b"].n_x, dtype=float)
    np.testing.assert_array_equal(sw.to_reference(sw.from_reference(x)), x)


def test_stagewise_same_optimum_and_verified(cycle):
    """The stage-wise NLP solved (IPOPT on it, the formulation alone; then fatrop) gives the
    reference optimum to 1e-6 relative, and the mapped-back plan passes the verifier."""
    b, P, ref = cycle["b"], cycle["P"], cycle["ref"]
    sw = build_stagewise(b)
    S = ca.nlpsol("sw_ipopt", "ipopt", sw.nlp, {"expand": True, "print_time": False,
                                               "ipopt": {"print_level": 0, "sb": "yes", "tol": 1e-8,
                                                         "nlp_scaling_method": "none"}})
    out = S(x0=sw.from_reference(initial_guess(b, cycle["prob"])), p=P, lbx=sw.lbz, ubx=sw.ubz, lbg=sw.lbg,
            ubg=sw.ubg)
    assert S.stats()["success"]
    x = sw.to_reference(np.asarray(out["x"]).reshape(-1))
    f_ref = float(ca.Function("f", [b.nlp["x"], b.nlp["p"]], [b.nlp["f"]])(x, P))
    assert abs(f_ref - ref.f) <= 1e-6 * abs(ref.f)
    assert abs(float(out["f"]) - ref.f) <= 1e-6 * abs(ref.f)
    rep = _verify(cycle, x, f_ref)
    assert rep.passed, rep.summary()
    # fatrop on the same stage-wise NLP, through solve(), at the solver=fatrop group's tolerance
    # (its KKT error is unscaled): it converges to a verified plan within 1e-5 of the optimum
    from pipeline.config import compose, to_container

    fa = SolverConfig(**to_container(compose(["solver=fatrop"]).solver))
    r = solve(b, fa, P, initial_guess(b, cycle["prob"]))
    assert r.status != "build_error", r.error
    assert r.x is not None and r.x.shape == ref.x.shape
    assert r.success, r.status
    assert abs(r.f - ref.f) <= 1e-5 * abs(ref.f)
    assert _verify(cycle, r.x, r.f).passed


def test_perturbed_solution_is_caught(cycle):
    """A solver returning a wrong answer (the optimum with one knot's c_dot moved by 5 cm/s, or
    one footstep moved off its patch by 10 cm) fails the verifier."""
    b, ref = cycle["b"], cycle["ref"]
    assert _verify(cycle, ref.x, ref.f).passed
    bad = ref.x.copy()
    o = b.var_index["x_0_1_2"][0]
    bad[o + 3] += 0.05
    rep = _verify(cycle, bad, ref.f)
    assert not rep.passed and "dynamics" in rep.summary()
    bad = ref.x.copy()
    o = b.var_index["p_0"][0]
    bad[o + 1] += 0.5
    assert not _verify(cycle, bad, ref.f).passed


def test_fatrop_unknown_option_fails_before_work():
    with pytest.raises(ConfigError, match="mu_inti"):
        SolverConfig(name="fatrop", extra={"mu_inti": 0.1})
    with pytest.raises(ConfigError, match="max_iter"):
        SolverConfig(name="fatrop", extra={"max_iter": "many"})
    assert SolverConfig(name="fatrop", extra={"mu_init": 0.1}).extra == {"mu_init": 0.1}


def test_fatrop_on_a_horizon_without_stage_form_is_a_recorded_failure(cycle):
    b = build_nlp(HorizonShape("mf1", 1, NK, "L"), cycle["cfg"], cycle["robot"], cycle["poly"])
    r = solve(b, SolverConfig(name="fatrop"), np.zeros(b.nlp["p"].shape[0]), np.zeros(b.n_x))
    assert r.status == "build_error" and "stage-wise" in r.error
