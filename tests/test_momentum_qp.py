"""Our whole-body QP with a centroidal momentum task (pipeline/sim/momentum_qp.py): it
walks the flat plan, tracks the plan's angular momentum better than placo's solver, calls the
infeasible plan a failure, and every solved step satisfies the dynamics, the friction pyramids and
the torque limits it was given."""
import numpy as np
import pytest

from pipeline.checks import ConfigError
from pipeline.sim.episode import EpisodeSim, SimConfig, simulate_episode
from pipeline.sim.plan import plan_from_rows
from pipeline.sim.validate import ValidateConfig
from tests.test_sim import _flat_plan

MQP = SimConfig(settle_time=0.3, gains={"controller": "momentum_qp"})


def test_momentum_qp_walks_the_flat_plan_and_tracks_its_angular_momentum():
    terr, cyc, trajs = _flat_plan()
    m, _, _ = simulate_episode(plan_from_rows(trajs, terr), terr, MQP)
    assert not m["fell"], m["fall_reason"]
    assert m["steps_landed"] == 2 and m["success"] and m["qp_failures"] == 0
    placo, _, _ = simulate_episode(plan_from_rows(trajs, terr), terr, SimConfig(settle_time=0.3))
    assert m["L_rms"] < 0.5 * placo["L_rms"], (m["L_rms"], placo["L_rms"])  # measured 0.2x


def test_momentum_qp_calls_the_infeasible_plan_a_failure():
    terr, cyc, trajs = _flat_plan()
    m, _, _ = simulate_episode(plan_from_rows(trajs, terr, force_scale=0.5), terr, MQP)
    assert not m["success"]
    assert m["fell"] or m["com_rms"] > MQP.thresholds.com_rms_max


def _single_support_step(com_offset=None):
    """The controller after 0.2 s into the first swing of the flat plan, with its last QP solution;
    with `com_offset` (m, world) that step is solved again towards a CoM reference moved by it."""
    terr, cyc, trajs = _flat_plan()
    plan = plan_from_rows(trajs, terr)
    sim = EpisodeSim(plan, terr, SimConfig(settle_time=0.0, gains={"controller": "momentum_qp"}))
    w = plan.swings[0]
    try:
        sim.run(w.t0 + 0.2)
    finally:
        sim.scene.disconnect()
    if com_offset is not None:
        ctrl = sim.ctrl
        ctrl.set_plan(plan_from_rows(trajs, terr, com_offset=com_offset))
        ctrl.torques(sim.t - sim.dt, ctrl.robot.state.q.copy(), ctrl.robot.state.qd.copy())
    return sim.ctrl, plan, w


@pytest.mark.parametrize("com_offset", [None, (0.5, 0.0, 0.0)])
def test_a_solved_step_satisfies_dynamics_friction_and_torque_limits(com_offset):
    """Also with the CoM reference 0.5 m ahead: the CoM task then asks for more tangential
    force than the stance sole's pyramids allow, so the friction rows bind (checked below)."""
    import pinocchio as pin

    ctrl, plan, w = _single_support_step(com_offset)
    qdd, f, tau = ctrl.last_solution
    m, d = ctrl.model, ctrl.model.createData()
    q, v = ctrl.robot.state.q, ctrl.robot.state.qd
    M = pin.crba(m, d, q)
    M = np.triu(M) + np.triu(M, 1).T
    h = pin.nonLinearEffects(m, d, q, v)
    pin.forwardKinematics(m, d, q)
    pin.updateFramePlacements(m, d)
    gen = np.zeros(m.nv)  # J_c^T f, corner by corner (point Jacobians, independent of the QP's W map)
    pin.computeJointJacobians(m, d, q)
    for j, side in enumerate(("L", "R")):
        for c, fid in enumerate(ctrl.corner_fid[side]):
            Jc = pin.getFrameJacobian(m, d, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3]
            gen += Jc.T @ f[12 * j + 3 * c:12 * j + 3 * c + 3]
    S_tau = np.concatenate([np.zeros(6), tau[6:]])
    assert np.abs(M @ qdd + h - S_tau - gen).max() < 1e-5  # Newton-Euler, all 38 rows
    assert np.all(np.abs(tau[6:]) <= ctrl.tau_max + 1e-6)
    swing_j = ("L", "R").index(w.side)
    assert np.abs(f[12 * swing_j:12 * swing_j + 12]).max() < 1e-9  # no force on the swing sole
    stance = ("R", "L")[swing_j]
    R = ctrl.stance_R[stance]
    fs = f[12 * (1 - swing_j):12 * (1 - swing_j) + 12].reshape(4, 3) @ R  # patch frame (t1, t2, n)
    assert np.all(fs[:, 2] >= -1e-6)
    assert np.all(np.abs(fs[:, :2]) <= ctrl.g.mu * fs[:, 2:3] + 1e-6)
    if com_offset is not None:  # the pyramids bind: a loaded corner's tangential force is at mu f_n
        loaded = fs[:, 2] > 10.0
        assert loaded.any() and np.max(np.abs(fs[loaded, :2]) / fs[loaded, 2:3]) > ctrl.g.mu - 1e-4
    assert fs[:, 2].sum() > 0.8 * ctrl.mass * 9.81  # it carries the robot


def test_joint_limit_bounds_stop_a_joint_at_its_limit_except_in_a_stance_leg():
    ctrl, plan, w = _single_support_step()
    T = ctrl.g.joint_limit_horizon
    q, qd = ctrl.robot.state.q.copy(), ctrl.robot.state.qd.copy()
    n = ctrl.nv
    iv = int(np.flatnonzero(ctrl.side_v[w.side])[3])  # a knee of the swing leg
    q[ctrl.q_idx[iv]] = ctrl.q_hi[iv] - 0.01
    qd[6 + iv] = 1.0
    lbx, ubx = np.full(n + ctrl.nf, -np.inf), np.full(n + ctrl.nf, np.inf)
    contact = tuple(s != w.side for s in ("L", "R"))
    ctrl._joint_limit_bounds(q, qd, lbx, ubx, contact)
    # the largest allowed acceleration brings it to the limit in T, no further
    assert q[ctrl.q_idx[iv]] + qd[6 + iv] * T + 0.5 * ubx[6 + iv] * T * T == pytest.approx(ctrl.q_hi[iv])
    stance = ("R" if w.side == "L" else "L")
    assert np.all(np.isinf(ubx[6:n][ctrl.side_v[stance]]))  # the stance leg is left to its contact
    assert np.all(lbx[6:n] <= ubx[6:n])


def test_controller_choice_is_checked_before_work():
    from benchmarks.sim import parse_gains

    with pytest.raises(ConfigError, match="validate.gains.controller"):
        ValidateConfig(gains={"controller": "tsid"})
    with pytest.raises(ConfigError, match="needs 'corners'"):
        ValidateConfig(gains={"controller": "momentum_qp", "contact_model": "planar"})
    assert parse_gains("controller=momentum_qp,momentum_kp=20") == {"controller": "momentum_qp", "momentum_kp": 20}
    with pytest.raises(ConfigError, match="allowed keys"):
        parse_gains("controler=momentum_qp")
