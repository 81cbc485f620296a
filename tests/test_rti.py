"""The warm-started real-time iteration for the LG solve (ours, pipeline.solvers.rti): iterated to
convergence it reaches IPOPT's optimum of the same NLP; a wrong plan is caught by the verifier and
the full solve plans the cycle; a bad `rti` section fails before work; rti=None is today's loop."""
from dataclasses import replace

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


def test_rti_to_convergence_reaches_the_ipopt_optimum_both_verified(setting):
    _, _, robot, poly = setting
    kept = []
    cyc, ep, _ = _lg(setting, RTIConfig(enabled=True, iterations=12),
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


def test_a_wrong_rti_plan_is_rejected_and_the_full_solve_plans_the_cycle(setting, monkeypatch):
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
    cyc, ep, _ = _lg(setting, RTIConfig(enabled=True, iterations=3))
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
    cfg = make_cfg("rti.qpsol=nope", store=tmp_path / "store")
    with pytest.raises(ConfigError, match=r"rti\.qpsol"):
        st.run_by_name("terrains", cfg)
    assert not (tmp_path / "store").exists()


def test_rti_none_or_disabled_gives_todays_rows(setting):
    today, ep0, _ = _lg(setting)
    for rti, kw in ((None, {"pass_none": True}), (RTIConfig(enabled=False), {})):
        rows, ep, _ = _lg(setting, rti, **kw)
        assert len(rows) == len(today) and ep["success"] == ep0["success"]
        for a, b in zip(rows, today):
            assert {k: v for k, v in a.items() if k not in TIMED} == {k: v for k, v in b.items() if k not in TIMED}
