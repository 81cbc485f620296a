"""The receding-horizon DDP controller (pipeline/sim/ddp_controller.py): its options fail before
work naming the field, its knot schedule follows the plan, its joint-limit bounds sit inside the
URDF's, and (with the `ddp` extra) one solve moves the predicted CoM towards the plan within the
limits; without the extra, selecting it fails naming the extra."""
import importlib.util

import numpy as np
import pytest

from pipeline.checks import ConfigError
from pipeline.sim.ddp_controller import DDPConfig, check_ddp, knot_schedule, limit_bounds, make_ddp_config
from pipeline.sim.plan import Plan, Swing
from pipeline.sim.talos_controller import ControllerGains, check_gains


def _plan(dx=0.0, with_swing=True):
    """2 s: double support, a left swing 0.5-1.1 s to x 0.2, double support; CoM at (dx, 0, 0.88)."""
    time = np.linspace(0.0, 2.0, 21)
    n = len(time) - 1
    contact = np.ones((n, 2), bool)
    swings = []
    feet = {"L": (np.array([0.0, 0.1, 0.0]), np.eye(3)), "R": (np.array([0.0, -0.1, 0.0]), np.eye(3))}
    if with_swing:
        contact[5:11, 0] = False
        swings = [Swing("L", 0.5, 1.1, feet["L"][0].copy(), np.array([0.2, 0.1, 0.0]), np.eye(3), np.eye(3), 1, 0.08)]
    com = np.tile([dx, 0.0, 0.88], (n + 1, 1))
    forces = np.zeros((n, 8, 3))
    forces[:, :, 2] = 90.0 * 9.81 / 8
    return Plan(time=time, com=com, com_vel=np.zeros((n + 1, 3)), com_acc=np.zeros((n, 3)),
                L=np.zeros((n + 1, 3)), contact=contact, swings=swings, initial_feet=feet, forces=forces)


def test_bad_options_fail_naming_the_field():
    with pytest.raises(ConfigError, match="validate.gains.controller.*'ddp'"):
        check_gains(ControllerGains(controller="mpc"))
    check_gains(ControllerGains(controller="ddp"))  # the name the episode selects it by
    with pytest.raises(ConfigError, match="validate.ddp.horizon"):
        make_ddp_config({"horizon": 0.4})
    with pytest.raises(ConfigError, match="validate.ddp.knot_dt"):
        check_ddp(DDPConfig(knot_dt=0.0))
    with pytest.raises(ConfigError, match="validate.ddp.resolve_every"):
        make_ddp_config({"knots": 4, "knot_dt": 0.01, "resolve_every": 0.1})  # past the horizon
    assert make_ddp_config({"knots": 8}).knots == 8


def test_knot_schedule_follows_the_plan():
    plan, cfg = _plan(), DDPConfig(knots=12, knot_dt=0.05)
    stance = {s: plan.initial_feet[s] for s in ("L", "R")}
    ks = knot_schedule(plan, 0.4, cfg, stance)
    assert len(ks) == 13 and np.isclose(ks[-1].t, 1.0)
    for k in ks:
        assert k.contact == plan.in_contact(k.t)
        if not k.contact[0]:  # the left sole on its spline, the right one where it stands
            p, R = plan.swings[0].pose(k.t)
            assert np.allclose(k.swing["L"][0], p) and np.allclose(k.stance["R"][0], [0.0, -0.1, 0.0])
            assert "L" not in k.stance
    assert ks[0].contact == (True, True) and ks[3].contact == (False, True)
    # after the landing (1.1 s) the left foot stands at the footstep, not where it lifted off
    after = knot_schedule(plan, 1.0, cfg, stance)
    landed = [k for k in after if k.t >= 1.1 + 1e-9]
    assert landed and all(np.allclose(k.stance["L"][0], [0.2, 0.1, 0.0]) for k in landed)
    assert np.allclose(landed[0].force["L"], [0.0, 0.0, 4 * 90.0 * 9.81 / 8])


def test_limit_bounds_inside_the_urdf_limits():
    from pipeline.sim.talos_controller import load_placo_talos

    m = load_placo_talos().model
    lb, ub = limit_bounds(m, 0.03)
    lo, hi = np.asarray(m.lowerPositionLimit), np.asarray(m.upperPositionLimit)
    for j in range(2, m.njoints):
        iq, iv = m.joints[j].idx_q, m.joints[j].idx_v
        assert lo[iq] + 0.03 - 1e-12 <= lb[iv] <= ub[iv] <= hi[iq] - 0.03 + 1e-12
    assert np.all(lb[:6] <= -1e2) and np.all(ub[m.nv:] >= 1e2)  # base and velocities free


def test_solve_tracks_the_plan_within_limits_or_fails_naming_the_extra():
    from pipeline.sim.talos_controller import initial_posture, load_placo_talos

    robot = load_placo_talos()
    flat = _plan(with_swing=False)
    q0 = initial_posture(robot, flat)
    c0 = np.asarray(robot.com_world()).copy()
    # the plan asks the CoM 4 cm forward of where the robot stands (inside the support polygon)
    plan = _plan(dx=float(c0[0]) + 0.04, with_swing=False)
    plan.com[:, 1:] = c0[1:]
    if importlib.util.find_spec("crocoddyl") is None:
        from pipeline.sim.ddp_controller import DDPController

        with pytest.raises(ConfigError, match="validate.gains.controller.*extra `ddp`"):
            DDPController(robot, plan, q0, 1e-3, ControllerGains(controller="ddp"))
        return
    import pinocchio as pin

    from pipeline.sim.ddp_controller import DDPController

    ctrl = DDPController(robot, plan, q0, 1e-3, ControllerGains(controller="ddp"),
                         DDPConfig(knots=10, knot_dt=0.04, init_iter=30))
    m, d = robot.model, robot.model.createData()
    xs = ctrl.xs
    c_end = pin.centerOfMass(m, d, xs[-1][:m.nq])
    assert np.linalg.norm(c_end - plan.com[0]) < 0.5 * np.linalg.norm(c0 - plan.com[0])
    lo, hi = np.asarray(m.lowerPositionLimit), np.asarray(m.upperPositionLimit)
    for x in xs:
        q = x[:m.nq]
        assert np.all(q[7:] >= lo[7:] - 1e-3) and np.all(q[7:] <= hi[7:] + 1e-3)
    tau = ctrl.torques(0.0, q0, np.zeros(m.nv))
    assert tau.shape == (m.nv,) and np.all(tau[:6] == 0.0) and np.all(np.abs(tau[6:]) <= m.effortLimit[6:] + 1e-9)
