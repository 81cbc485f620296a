"""The warm-started real-time iteration for the LG solve (ours, pipeline.solvers.rti): iterated to
convergence it reaches IPOPT's optimum of the same NLP (reference and stage-wise QP layouts); a
wrong plan is caught by the verifier and the full solve plans the cycle; a bad `rti` section fails
before work; rti=None is today's loop. The stage-wise QP (pipeline.solvers.rti_qp): its projected
Hessians are PSD per stage, and HPIPM's step on it is piqp's step on the same QP."""
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from pipeline.checks import ConfigError
from pipeline.formulations.centroidal import FormulationConfig, initial_guess, unpack
from pipeline.kinematics import default_polytopes
from pipeline.rhp.cycle import GUIDED_SOLVER
from pipeline.rhp.loop import RHPConfig, run_episode
from pipeline.rhp.perfect_oracle import PerfectOracle
from pipeline.robots import talos_robot_model
from pipeline.solvers import SolverConfig
from pipeline.solvers import rti as rti_mod
from pipeline.solvers import rti_qp
from pipeline.solvers.nlp import solve
from pipeline.solvers.rti import RTI_STATUS, RTIConfig, RTIResult
from pipeline.terrain import TerrainConfig, sample_terrain
from pipeline.verification import verify_solution

NK = 4
FCFG = FormulationConfig(knots_per_phase=NK)
CYCLES = 4
TIMED = ("solve_time", "oracle_time", "online")  # wall-clock decided: never compared


@pytest.fixture(scope="module")
def setting():
    t = sample_terrain(TerrainConfig(counts={"moderate": 1}, n_steps=7), "moderate", "mod-rti3",
                       np.random.default_rng(3))
    robot, poly = talos_robot_model(), default_polytopes()
    gt, ep, _ = run_episode(t, RHPConfig(method="baseline", prediction_steps=2, max_cycles=CYCLES), FCFG,
                            SolverConfig(), robot, poly)
    assert ep["success"]
    return t, gt, robot, poly


def _lg(setting, rti=None, on_cycle=None, **kw):
    t, gt, robot, poly = setting
    return run_episode(t, RHPConfig(method="lg", prediction_steps=0, max_cycles=CYCLES), FCFG, SolverConfig(),
                       robot, poly, oracle=PerfectOracle("replay", ground_truth_rows=gt), on_cycle=on_cycle,
                       **({"rti": rti} if rti is not None or kw.get("pass_none") else {}))


@pytest.mark.parametrize("layout,com_rows", [("reference", "all"), ("stagewise", "all"), ("reference", "near")])
def test_rti_to_convergence_reaches_the_ipopt_optimum_both_verified(setting, layout, com_rows):
    _, _, robot, poly = setting
    kept = []
    cyc, ep, _ = _lg(setting, RTIConfig(enabled=True, iterations=12, layout=layout, com_rows=com_rows),
                     on_cycle=lambda *a: kept.append(a) if isinstance(a[3], RTIResult) else None)
    assert ep["success"]
    assert kept and sum(r["status"] == RTI_STATUS for r in cyc) == len(kept)  # accepted after verification
    tight = replace(SolverConfig(), **GUIDED_SOLVER, tol=1e-10, constr_viol_tol=1e-10, max_iter=1000)
    for built, prob, P, res, sol, landing, foot_patch in kept:
        # IPOPT's tol 1e-6 stops ~1e-5 relative above the optimum (barrier bias): compare with a
        # tight solve of the same NLP, from the cold guess (nothing shared with the RTI's path)
        ref = solve(built, tight, P, initial_guess(built, prob, None), warm=False)
        assert ref.success
        s = unpack(built, ref.x, prob.x_init, ref.f, ref.lam_g, ref.lam_x, initial_feet=prob.foot_pos, problem=prob)
        assert verify_solution(s, landing, prob.foot_pos, foot_patch, robot, poly, FCFG, x_init=prob.x_init,
                               local_objective=prob.local_objective).passed
        assert res.iterations == 12 and all(st == "solved" for st in res.qp_statuses)
        assert abs(res.f - ref.f) <= 1e-6 * abs(ref.f), (res.f, ref.f)


@pytest.mark.parametrize("rti", [RTIConfig(enabled=True, iterations=3),
                                 RTIConfig(enabled=True, iterations=3, layout="stagewise", hessian="projected",
                                           qpsol="hpipm")], ids=["reference-piqp", "stagewise-projected-hpipm"])
def test_a_wrong_rti_plan_is_rejected_and_the_full_solve_plans_the_cycle(setting, monkeypatch, rti):
    real, calls = rti_mod.solve_rti, []

    def wrong(built, cfg, p, x0, lam_g0=None, lam_x0=None, iterations=None):
        r = real(built, cfg, p, x0, lam_g0, lam_x0, iterations)
        if r.success:  # move one mid-swing CoM knot by 3 cm: the dynamics no longer hold (eq. 17)
            o = built.var_index["x_0_1_1"][0]
            r.x = r.x.copy()
            r.x[o:o + 3] += 0.03
        calls.append((r.success, r.iterations))
        return r

    monkeypatch.setattr(rti_mod, "solve_rti", wrong)
    cyc, ep, _ = _lg(setting, rti)
    assert ep["success"] and len(cyc) == CYCLES
    assert any(ok for ok, _ in calls)  # the RTI ran and returned a plan on the warm cycles ...
    assert len(calls) == sum(r["warm_start"] for r in cyc)
    assert all(r["status"] == "Solve_Succeeded" for r in cyc)  # ... none was kept: IPOPT planned them
    ref, _, _ = _lg(setting)
    its = iter(n for _, n in calls)
    for a, b in zip(cyc, ref):  # the fallback is the normal solve from the same warm start
        assert a["iterations"] == b["iterations"] + (next(its) if a["warm_start"] else 0)
        np.testing.assert_allclose(a["footstep"], b["footstep"], atol=1e-9)


def test_bad_rti_settings_fail_before_work_naming_the_field(make_cfg, tmp_path):
    from pipeline import stage as st

    with pytest.raises(ConfigError, match=r"rti\.qpsol: got 'nope'; allowed: \['piqp'"):
        RTIConfig(qpsol="nope")
    with pytest.raises(ConfigError, match=r"rti\.iterations"):
        RTIConfig(iterations=0)
    with pytest.raises(ConfigError, match=r"rti\.qpsol_options.*bogus"):
        RTIConfig(qpsol_options={"piqp": {"bogus": 1}})
    with pytest.raises(ConfigError, match=r"rti\.hessian: got 'gn'; allowed: \['exact', 'projected', 'cost'\]"):
        RTIConfig(layout="stagewise", hessian="gn")
    with pytest.raises(ConfigError, match=r"rti\.layout: got 'banded'; allowed: \['reference', 'stagewise'\]"):
        RTIConfig(layout="banded")
    # hpipm and a projected Hessian need the stage-wise order: named, with what is allowed
    with pytest.raises(ConfigError, match=r"rti\.layout: got 'reference'; rti\.qpsol 'hpipm'.*allowed: \['stagewise'\]"):
        RTIConfig(qpsol="hpipm")
    with pytest.raises(ConfigError, match=r"rti\.layout: got 'reference'; rti\.hessian 'cost'.*allowed: \['stagewise'\]"):
        RTIConfig(hessian="cost")
    with pytest.raises(ConfigError, match=r"rti\.hessian_reg"):
        RTIConfig(layout="stagewise", hessian="projected", hessian_reg=-1.0)
    with pytest.raises(ConfigError, match=r"rti\.qpsol_options.*hpipm rejects"):
        RTIConfig(layout="stagewise", qpsol="hpipm", qpsol_options={"hpipm": {"bogus": 1}})
    with pytest.raises(ConfigError, match=r"rti\.com_rows: got 'few'; allowed: \['all', 'near'\]"):
        RTIConfig(com_rows="few")
    with pytest.raises(ConfigError, match=r"rti\.com_row_margin"):
        RTIConfig(com_rows="near", com_row_margin=-0.1)
    with pytest.raises(ConfigError, match=r"rti\.layout: got 'stagewise'; rti\.com_rows 'near'.*allowed: \['reference'\]"):
        RTIConfig(layout="stagewise", com_rows="near")
    for bad, field in (("rti.qpsol=nope", r"rti\.qpsol"), ("rti.hessian=nope", r"rti\.hessian: got 'nope'"),
                       ("rti.qpsol=hpipm", r"rti\.layout"), ("rti.com_rows=nope", r"rti\.com_rows: got 'nope'")):
        cfg = make_cfg(bad, store=tmp_path / "store")
        with pytest.raises(ConfigError, match=field):
            st.run_by_name("terrains", cfg)
        assert not (tmp_path / "store").exists()


def test_rti_none_or_disabled_gives_todays_rows(setting):
    today, ep0, _ = _lg(setting)
    for rti, kw in ((None, {"pass_none": True}), (RTIConfig(enabled=False), {})):
        rows, ep, _ = _lg(setting, rti, **kw)
        assert len(rows) == len(today) and ep["success"] == ep0["success"]
        for a, b in zip(rows, today):
            assert {k: v for k, v in a.items() if k not in TIMED} == {k: v for k, v in b.items() if k not in TIMED}


@pytest.fixture(scope="module")
def warm_cycle(setting):
    """(built, p, x0, lam_g0) of the first warm-started LG cycle of the smoke episode."""
    got = []
    real = rti_mod.solve_rti

    def grab(built, cfg, p, x0, lam_g0=None, lam_x0=None, iterations=None):
        got.append((built, p, x0, lam_g0))
        return real(built, cfg, p, x0, lam_g0, lam_x0, iterations)

    rti_mod.solve_rti = grab
    try:
        _lg(setting, RTIConfig(enabled=True, iterations=1))
    finally:
        rti_mod.solve_rti = real
    assert got
    return got[-1]


def _first_qp(prob, x0, lam_g0, p):
    sw = prob["sw"]
    z = sw.from_reference(x0)
    lam = np.zeros(len(prob["sign"]))
    sel = sw.g_ref_rows >= 0
    if lam_g0 is not None:
        lam[sel] = np.asarray(lam_g0)[sw.g_ref_rows[sel]]
    grad_f, g, jac_nz, hess_nz = (np.asarray(v).reshape(-1) for v in prob["eval"](z, p, lam * prob["sign"]))
    return z, grad_f, g, jac_nz, hess_nz


def _blocks(prob, H):
    sizes = np.asarray(prob["nx"]) + np.asarray(prob["nu"])
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    return [H[a:a + n, a:a + n] for a, n in zip(starts, sizes)], starts, sizes


def test_projected_hessians_are_psd_per_stage_and_block_diagonal(warm_cycle):
    built, p, x0, lam_g0 = warm_cycle
    reg = 1e-3
    exact = rti_qp.stagewise_problem(built, "exact")
    z, _, _, _, h_exact = _first_qp(exact, x0, lam_g0, p)
    He = np.asarray(ca.DM(exact["h_sp"], h_exact))
    assert np.linalg.eigvalsh(He).min() < -1e-3  # the exact Lagrangian Hessian is indefinite here ...
    for hessian in ("projected", "cost"):
        prob = rti_qp.stagewise_problem(built, hessian)
        _, _, _, _, h = _first_qp(prob, x0, lam_g0, p)
        Hp = np.asarray(ca.DM(prob["h_sp"], rti_qp.convexify(prob, h, reg)))
        np.testing.assert_allclose(Hp, Hp.T, atol=1e-9)
        blocks, starts, sizes = _blocks(prob, Hp)
        off = Hp.copy()
        for a, n in zip(starts, sizes):
            off[a:a + n, a:a + n] = 0.0
        assert not off.any()  # ... the projection keeps the stage structure HPIPM factorises
        for B in blocks:  # ... and is PSD, every eigenvalue at least the floor
            assert np.linalg.eigvalsh(B).min() >= reg * (1 - 1e-6)
        if hessian == "projected":  # a block that was PSD already is left as it was
            eb, _, _ = _blocks(prob, He)
            psd = [i for i, B in enumerate(eb) if np.linalg.eigvalsh(B).min() >= reg]
            for i in psd:
                np.testing.assert_allclose(blocks[i], eb[i], atol=1e-8 * max(1.0, np.abs(eb[i]).max()))


def test_hpipm_step_is_piqps_step_on_the_same_stagewise_qp(warm_cycle):
    built, p, x0, lam_g0 = warm_cycle
    prob = rti_qp.stagewise_problem(built, "projected")
    sw = prob["sw"]
    z, grad_f, g, jac_nz, h = _first_qp(prob, x0, lam_g0, p)
    # a floor of 0.1 makes the QP strongly convex, so its step is unique (at 1e-6 the force
    # directions, which no cost term curves, leave the step ill-determined to ~1e-2)
    hp = rti_qp.convexify(prob, h, 0.1)
    qp = dict(h=ca.DM(prob["h_sp"], hp), g=grad_f, a=ca.DM(prob["a_sp"], jac_nz), lba=prob["lbg"] - g,
              uba=prob["ubg"] - g, lbx=sw.lbz - z, ubx=sw.ubz - z)
    tight = {"piqp": {"piqp": {"eps_abs": 1e-10, "eps_rel": 1e-12}},
             "hpipm": {"hpipm": {k: 1e-10 for k in ("res_g_max", "res_b_max", "res_d_max", "res_m_max")} | {"iter_max": 100}}}
    steps = {}
    for qpsol in ("piqp", "hpipm"):
        S = rti_qp.qp_solver(prob, qpsol, rti_mod._qp_options(qpsol, tight[qpsol]))
        out = S(**qp)
        assert S.stats()["success"], (qpsol, S.stats()["return_status"])
        steps[qpsol] = (np.asarray(out["x"]).reshape(-1), np.asarray(out["lam_a"]).reshape(-1))
    dz, lam = steps["piqp"]
    assert np.abs(dz).max() > 1.0  # a real step, not a trivial one
    np.testing.assert_allclose(steps["hpipm"][0], dz, atol=1e-6 * np.abs(dz).max())
    np.testing.assert_allclose(steps["hpipm"][1], lam, atol=1e-5 * max(1.0, np.abs(lam).max()))


def test_the_near_com_rows_qp_step_solves_the_full_qp(warm_cycle):
    """com_rows 'near': the QP without the CoM rows far from their bound (eq. 16) returns a step
    feasible for every row of the full QP, at the full QP's optimal value."""
    built, p, x0, lam_g0 = warm_cycle
    fn = rti_mod.rti_functions(built)
    _, grad_f, g, J, H = fn["eval"](x0, p, lam_g0)
    g = np.asarray(g).reshape(-1)
    tight = {"piqp": {"eps_abs": 1e-10, "eps_rel": 1e-12}}
    full_cfg = RTIConfig(enabled=True, qpsol_options=tight)
    S = rti_mod.get_qp_solver(built, full_cfg)
    lam_x = np.zeros(built.n_x)
    full = rti_mod.qp_step(S, h=H, g=grad_f, a=J, lba=built.lbg - g, uba=built.ubg - g, lbx=built.lbx - x0,
                           ubx=built.ubx - x0, x0=np.zeros_like(x0), lam_a0=lam_g0, lam_x0=lam_x)
    assert full[4], full[3]
    near = rti_mod.reduced_qp_step(built, replace(full_cfg, com_rows="near"), H, grad_f, J, g, x0, lam_g0, lam_x)
    d, lam, _, status, ok, _, n_rows, _ = near
    assert ok, status
    com = rti_mod.com_row_mask(built)
    assert n_rows < built.n_g - com.sum() // 2  # most CoM rows left the QP ...
    lin = np.asarray(J @ d).reshape(-1)
    assert np.all(lin <= built.ubg - g + 1e-7) and np.all(lin >= built.lbg - g - 1e-7)  # ... yet every row holds
    assert np.all(d <= built.ubx - x0 + 1e-7) and np.all(d >= built.lbx - x0 - 1e-7)
    Hd = np.asarray(H)
    obj = lambda s: 0.5 * s @ Hd @ s + float(ca.dot(grad_f, s))  # noqa: E731
    d_full = full[0]
    assert np.abs(d_full).max() > 1e-3  # a real step
    assert abs(obj(d) - obj(d_full)) <= 1e-6 * abs(obj(d_full)), (obj(d), obj(d_full))
    assert lam.shape == (built.n_g,) and np.all(lam[com & (lam != 0)] != 0)
