"""Whole-body validation: the scene matches the terrain, a planned flat walk is walked,
a deliberately infeasible plan is called a failure, bad configs fail naming the field."""
import functools

import numpy as np
import pytest

from pipeline.checks import ConfigError
from pipeline.formulations.centroidal import FormulationConfig
from pipeline.kinematics import default_polytopes
from pipeline.rhp.loop import RHPConfig, run_episode
from pipeline.robots import talos_robot_model
from pipeline.sim.episode import SimConfig, simulate_episode
from pipeline.sim.metrics import Thresholds, friction_ratio
from pipeline.sim.plan import plan_from_rows
from pipeline.sim.scene import box_top_corners, build_scene
from pipeline.sim.validate import ValidateConfig
from pipeline.terrain import TerrainConfig, sample_terrain


def test_scene_box_tops_pass_through_the_sampled_vertices():
    import pybullet as pb
    from scipy.spatial.transform import Rotation

    for fam, seed in (("moderate", 1), ("large", 2)):
        terr = sample_terrain(TerrainConfig(counts={fam: 1}, n_steps=8, large_last_step=6), fam, f"{fam}-s",
                              np.random.default_rng(seed))
        scene = build_scene(terr)
        try:
            for p, bid in zip(terr.patches, scene.patch_ids):
                pos, quat = pb.getBasePositionAndOrientation(bid, physicsClientId=scene.client)
                half = np.asarray(pb.getCollisionShapeData(bid, -1, physicsClientId=scene.client)[0][3]) / 2
                corners = box_top_corners(half, np.asarray(pos), Rotation.from_quat(quat).as_matrix())
                d = np.linalg.norm(p.vertices[:, None, :] - corners[None, :, :], axis=2)
                assert d.min(axis=1).max() < 1e-3, (p.index, d.min(axis=1))  # every vertex on a corner
                assert np.allclose(np.sort(d.argmin(axis=1)), np.arange(4))  # and all four corners used
        finally:
            scene.disconnect()


def test_friction_ratio_of_contact_points():
    # two points, normal +z on B (terrain), 100 N each, 30 N tangential along x in total
    pts = [(0, 0, 0, 0, 0, 0, 0, (0, 0, 1), 0, 100.0, 15.0, (1, 0, 0), 0.0, (0, 1, 0))] * 2
    fn, r = friction_ratio(pts)
    assert fn == pytest.approx(200.0) and r == pytest.approx(0.15)


@functools.lru_cache(maxsize=1)
def _flat_plan():
    terr = sample_terrain(TerrainConfig(counts={"flat": 1}, n_steps=4), "flat", "flat-sim", np.random.default_rng(0))
    cyc, ep, trajs = run_episode(terr, RHPConfig(method="baseline", prediction_steps=1, max_cycles=2),
                                 FormulationConfig(knots_per_phase=4), _solver(), talos_robot_model(),
                                 default_polytopes())
    assert ep["success"] and len(trajs) == 2
    return terr, cyc, trajs


def _solver():
    from pipeline.solvers import SolverConfig

    return SolverConfig()


SMOKE = SimConfig(settle_time=0.3)


def test_smoke_flat_two_steps_is_walked():
    terr, cyc, trajs = _flat_plan()
    plan = plan_from_rows(trajs, terr)
    assert len(plan.swings) == 2
    m, log, _ = simulate_episode(plan, terr, SMOKE)
    assert not m["fell"], m["fall_reason"]
    assert m["steps_landed"] == 2 and m["landing_error_max"] < 0.05
    assert m["com_rms"] < 0.05
    assert m["success"]


def test_episode_task_renders_its_pictures_without_changing_the_episode(tmp_path):
    """validate's picture episodes render in the same simulation: the metrics equal those of the
    run without a camera (rendering does not step the physics) and the PNG / GIF are written."""
    from dataclasses import asdict

    from pipeline.sim.validate import validate_episode_task
    from pipeline.terrain.sampling import terrain_rows

    terr, cyc, trajs = _flat_plan()
    task = {"terrain_id": "flat-sim", "family": "flat", "method": "baseline", "prediction_steps": 1,
            "plan_success": True, "variant": "plan", "patches": terrain_rows(terr), "trajectories": list(trajs),
            "sim": asdict(SMOKE)}
    plain = validate_episode_task(task)["episodes"][0]
    pics = validate_episode_task({**task, "pictures": {"out_dir": str(tmp_path), "snapshots": True, "gif": True,
                                                       "fps": 10.0}})["episodes"][0]
    for k, v in plain.items():
        if k not in ("wall_time", "real_time_factor"):
            assert pics[k] == v or (v != v and pics[k] != pics[k]), k
    assert (tmp_path / "snapshots_flat.png").stat().st_size > 1000
    assert (tmp_path / "episode_flat_flat-sim.gif").stat().st_size > 1000


def test_infeasible_plan_is_a_failure():
    terr, cyc, trajs = _flat_plan()
    plan = plan_from_rows(trajs, terr, force_scale=0.5)
    m, _, _ = simulate_episode(plan, terr, SMOKE)
    assert not m["success"]
    assert m["fell"] or m["com_rms"] > SMOKE.thresholds.com_rms_max


def test_leg_terrain_contact_is_recorded_apart_from_a_fall_and_fails_success():
    """A shin grazing a patch is not a loss of balance (fell stays False) but the plan was not
    executed as planned: success is False and the contact is named."""
    from types import SimpleNamespace

    from pipeline.sim.metrics import episode_metrics

    n = 50
    log = {"t": np.linspace(0, 1, n), "com": np.zeros((n, 3)), "com_ref": np.zeros((n, 3)),
           "L": np.zeros((n, 3)), "L_ref": np.zeros((n, 3)), "landing_error": [0.01], "friction_ratio": [0.1],
           "fell": False, "fall_time": np.nan, "fall_reason": "", "slip_max": 0.0, "torque_ratio_max": 0.5,
           "torque_ratio_joint": "j", "qp_failures": 0, "body_contact": "", "body_contact_time": np.nan}
    plan = SimpleNamespace(swings=[object()], duration=1.0)
    clean = episode_metrics(log, plan, Thresholds())
    assert clean["success"] and not clean["body_contact"]
    touched = episode_metrics({**log, "body_contact": "leg_left_4_link on patch 3 at [0, 0, 0]",
                               "body_contact_time": 0.4}, plan, Thresholds())
    assert not touched["fell"] and touched["body_contact"] and not touched["success"]
    assert touched["body_contact_time"] == 0.4 and "leg_left_4_link" in touched["body_contact_detail"]


def test_a_body_contact_says_whether_the_touching_leg_is_in_stance_or_swing():
    from pipeline.sim.metrics import body_contact_detail

    assert body_contact_detail("leg_right_4_link", 6, [1.7981, -0.0031, 0.084], (True, False)) == \
        "leg_right_4_link on patch 6 at [1.798, -0.003, 0.084], swing leg"
    assert body_contact_detail("leg_left_4_link", 5, [0, 0, 0], (True, False)).endswith(", stance leg")
    assert body_contact_detail("leg_left_4_link", 5, [0, 0, 0], (False, True)).endswith(", swing leg")
    assert body_contact_detail("arm_left_7_link", 5, [0, 0, 0], (False, True)) == "arm_left_7_link on patch 5 at [0.0, 0.0, 0.0]"


def test_fall_cause_names_a_leg_joint_at_its_limit_before_the_fall():
    """metrics.fall_cause: a contact in the last second before the fall wins; else a leg joint at its limit for >= half
    of the last second; else other. The share counts only that last second."""
    from types import SimpleNamespace

    from pipeline.sim.metrics import episode_metrics

    n, names = 301, ["leg_left_1_joint", "leg_left_2_joint", "leg_left_4_joint"]
    t = np.linspace(0, 3, n)
    bits = np.zeros(n, int)
    bits[(t >= 2.0) & (t < 2.6)] = 0b010  # hip roll at its limit for 0.6 of the last second
    bits[t < 1.0] = 0b100  # the knee earlier: outside the window
    log = {"t": t, "com": np.zeros((n, 3)), "com_ref": np.zeros((n, 3)), "L": np.zeros((n, 3)),
           "L_ref": np.zeros((n, 3)), "landing_error": [0.01], "friction_ratio": [0.1], "fell": True,
           "fall_time": 3.0, "fall_reason": "trunk tilt 46 deg (> 45.0)", "slip_max": 0.0, "torque_ratio_max": 0.5,
           "torque_ratio_joint": "j", "qp_failures": 0, "body_contact": "", "body_contact_time": np.nan,
           "at_limit": bits, "leg_joints": names}
    plan = SimpleNamespace(swings=[object()], duration=3.0)
    m = episode_metrics(log, plan, Thresholds())
    assert m["fall_cause"] == "leg joint at its limit" and m["joint_limit_joint"] == "leg_left_2_joint"
    assert abs(m["joint_limit_fraction"] - 0.6) < 0.02
    short = bits.copy()
    short[(t >= 2.4) & (t < 2.6)] = 0  # 0.4 of the last second
    assert episode_metrics({**log, "at_limit": short}, plan, Thresholds())["fall_cause"] == "other"
    touched = {**log, "body_contact": "leg_left_4_link on patch 3 at [0, 0, 0]", "body_contact_time": 0.5,
               "last_body_contact_time": 2.5}
    assert episode_metrics(touched, plan, Thresholds())["fall_cause"] == "leg-terrain contact"
    long_ago = {**touched, "last_body_contact_time": 1.5}  # the last contact 1.5 s before the fall
    assert episode_metrics(long_ago, plan, Thresholds())["fall_cause"] == "leg joint at its limit"
    walked = episode_metrics({**log, "fell": False, "fall_reason": ""}, plan, Thresholds())
    assert walked["fall_cause"] == "-" and abs(walked["joint_limit_fraction"] - (0.6 + 1.0) / 3) < 0.02


def test_episode_log_flags_a_leg_joint_at_its_urdf_limit():
    """EpisodeSim's at_limit bits come from the model's URDF limits: a straight knee (its lower
    limit, 0) sets that joint's bit and no other."""
    from pipeline.sim.episode import EpisodeSim

    terr, cyc, trajs = _flat_plan()
    sim = EpisodeSim(plan_from_rows(trajs, terr), terr, SMOKE)
    try:
        sim._log_step(0.0)
        assert sim.log["at_limit"][-1] == 0  # the initial posture is inside every limit
        knee = sim.leg_joints.index("leg_left_4_joint")
        sim.robot.state.q[sim.robot.get_joint_offset("leg_left_4_joint")] = 0.0
        sim._log_step(0.0)
        assert sim.log["at_limit"][-1] == 1 << knee
    finally:
        sim.scene.disconnect()


def test_bad_validate_config_names_the_field():
    with pytest.raises(ConfigError, match="validate.n_episodes"):
        ValidateConfig(n_episodes=0)
    with pytest.raises(ConfigError, match="control_rate_hz"):
        ValidateConfig(sim_rate_hz=1000.0, control_rate_hz=300.0)
    with pytest.raises(ConfigError, match="infeasible_force_scale"):
        ValidateConfig(infeasible_force_scale=2.0)
    assert ValidateConfig(thresholds={"mu": 0.3}).thresholds == Thresholds(mu=0.3)


def test_landing_fit_keeps_the_box_sole_inside_the_patch():
    from pipeline.sim.plan import fit_footstep

    terr = sample_terrain(TerrainConfig(counts={"moderate": 1}, n_steps=6), "moderate", "m-fit",
                          np.random.default_rng(3))
    patch = terr.patches[3]
    R = patch.rotation
    loc = (patch.vertices - patch.center) @ R
    edge = patch.center + R @ np.array([loc[:, 0].max() - 0.11, loc[:, 1].min() + 0.06, 0.0])  # plan's foot at the edge
    q = (fit_footstep(edge, patch, margin=0.01) - patch.center) @ R
    assert q[0] <= loc[:, 0].max() - 0.105 - 0.01 + 1e-9 and q[1] >= loc[:, 1].min() + 0.065 + 0.01 - 1e-9
    assert abs(q[2]) < 1e-9  # stays on the patch plane
    assert np.allclose(fit_footstep(edge, patch, margin=-1.0), edge)  # off: the plan's footstep


def test_validate_sources_and_contact_model_are_checked():
    with pytest.raises(ConfigError, match="validate.sources"):
        ValidateConfig(sources=["rollouts", "nope"])
    with pytest.raises(ConfigError, match="validate.sources"):
        ValidateConfig(sources=[])
    with pytest.raises(ConfigError, match="contact_model"):
        ValidateConfig(gains={"contact_model": "magic"})
    with pytest.raises(ConfigError, match="landing_margin"):
        ValidateConfig(landing_margin=0.5)


def test_torque_is_held_between_solves_at_500hz():
    # PyBullet applies a TORQUE_CONTROL command for one step only; without the hold every other
    # 1 ms step had zero torque at 500 Hz control and Talos fell within 0.9 s
    terr, cyc, trajs = _flat_plan()
    m, _, _ = simulate_episode(plan_from_rows(trajs, terr), terr, SimConfig(settle_time=0.3, control_rate_hz=500.0))
    assert not m["fell"], m["fall_reason"]
    assert m["steps_landed"] == 2


def test_bench_sim_settings_are_checked_before_work():
    from benchmarks.sim import parse_sim

    assert parse_sim("landing_margin_lateral=0.03,swing_height=0.1") == {"landing_margin_lateral": 0.03,
                                                                          "swing_height": 0.1}
    assert parse_sim("") == {}
    with pytest.raises(ConfigError, match="allowed keys: landing_margin, landing_margin_lateral, settle_time, swing_height"):
        parse_sim("sim_rate=500")
    with pytest.raises(ConfigError, match="landing_margin_lateral: got 0.5"):
        parse_sim("landing_margin_lateral=0.5")


def test_bench_replan_overrides_are_checked_before_work():
    from benchmarks.sim import parse_overrides

    assert parse_overrides("lateral_patch_margin=0.05,bound_com_height=true,com_height=[0.7,0.85]") == {
        "lateral_patch_margin": 0.05, "bound_com_height": True, "com_height": [0.7, 0.85]}
    assert parse_overrides("robot.foot_length=0.19") == {"robot.foot_length": 0.19}
    with pytest.raises(ConfigError, match="allowed keys"):
        parse_overrides("lateral_margin=0.05")
    with pytest.raises(ConfigError, match="robot.foot_width must be a positive number"):
        parse_overrides("robot.foot_width=-1")
    with pytest.raises(ConfigError, match="formulation.lateral_patch_margin"):
        parse_overrides("lateral_patch_margin=0.5")
    assert parse_overrides("prediction_steps=2,max_step_width=0.4") == {"prediction_steps": 2, "max_step_width": 0.4}
    with pytest.raises(ConfigError, match="prediction_steps must be 1, 2, 3 or 4"):
        parse_overrides("prediction_steps=0")


def test_swing_motion_is_the_time_derivative_of_its_pose():
    """The controller's swing velocity and angular velocity feed-forward (Swing.motion) are the
    exact derivatives of the spline it tracks (Swing.pose): central differences agree everywhere,
    the kinks at the LAG and apex included, and the sole ends at the fitted footstep."""
    from pipeline.sim.plan import Swing
    from pipeline.sim.rotations import matrix_to_rotvec, rotvec_to_matrix

    rng = np.random.default_rng(3)
    for tilted in (False, True):
        R0 = rotvec_to_matrix([0.0, 0.3, 0.0]) if tilted else np.eye(3)
        R1 = rotvec_to_matrix([0.2, -0.1, 0.05]) if tilted else np.eye(3)
        w = Swing(side="L", t0=1.0, t1=1.8, p0=rng.normal(size=3), p1=rng.normal(size=3), R0=R0, R1=R1,
                  landing_patch=0, height=0.08, p1_target=rng.normal(size=3))
        h = 1e-6
        for t in np.linspace(0.95, 1.85, 181):
            p, v, R, omega = w.motion(t)
            assert np.allclose(p, w.pose(t)[0]) and np.allclose(R, w.pose(t)[1])
            assert np.allclose(v, (w.pose(t + h)[0] - w.pose(t - h)[0]) / (2 * h), atol=1e-5)
            dR = w.pose(t + h)[1] @ w.pose(t - h)[1].T
            assert np.allclose(omega, matrix_to_rotvec(dR) / (2 * h), atol=1e-5)
        p_end, _, R_end, _ = w.motion(w.t1)
        assert np.allclose(p_end, w.p1_target) and np.allclose(R_end, R1, atol=1e-12)


def test_an_outward_swing_bows_away_from_the_other_column_and_keeps_its_ends():
    """SimConfig.swing_outward (ours): mid-swing, the sole is that far further from the other
    foot's column (+y for the left foot, -y for the right) than the plain spline; lift-off and
    touchdown are unchanged, and the velocity stays the exact derivative."""
    from pipeline.sim.plan import Swing

    for side, sign in (("L", 1.0), ("R", -1.0)):
        kw = dict(side=side, t0=0.0, t1=0.8, p0=np.array([0.0, 0.1 * sign, 0.0]), p1=np.array([0.5, 0.1 * sign, 0.02]),
                  R0=np.eye(3), R1=np.eye(3), landing_patch=2, height=0.08)
        plain, bowed = Swing(**kw), Swing(**kw, outward=0.04)
        assert np.isclose(bowed.pose(0.4)[0][1] - plain.pose(0.4)[0][1], 0.04 * sign)
        for t in (0.0, 0.8):
            assert np.allclose(bowed.pose(t)[0], plain.pose(t)[0])
        h = 1e-6
        for t in np.linspace(0.01, 0.79, 40):
            assert np.allclose(bowed.motion(t)[1], (bowed.pose(t + h)[0] - bowed.pose(t - h)[0]) / (2 * h), atol=1e-5)
            assert sign * (bowed.pose(t)[0][1] - plain.pose(t)[0][1]) >= 0.0
    with pytest.raises(ConfigError, match="swing_outward"):
        ValidateConfig(swing_outward=0.5)


def test_read_state_inverts_write_state_with_the_base_inertial_offset():
    """PyBullet's base pose is its inertial frame's; read_state gives pinocchio's link-origin pose
    and local-frame free-flyer velocity back exactly (a wrong offset or frame fails this)."""
    import pybullet as pb

    from pipeline.sim.scene import load_robot, talos_urdf
    from pipeline.sim.state import build_joint_map, read_state, write_state
    from pipeline.sim.talos_controller import load_placo_talos

    terr, _, _ = _flat_plan()
    scene = build_scene(terr, gui=False, dt=1e-3)
    try:
        robot = load_placo_talos()
        rid = load_robot(scene, talos_urdf())
        jm = build_joint_map(pb, scene.client, rid, robot)
        assert np.linalg.norm(jm.inertial_pos) > 1e-3  # the offset this test is about
        rng = np.random.default_rng(0)
        nq, nv = len(robot.state.q), len(robot.state.qd)
        q = np.zeros(nq)
        q[:3] = [0.1, -0.2, 1.2]
        quat = rng.normal(size=4)
        q[3:7] = np.sign(quat[3]) * quat / np.linalg.norm(quat)
        q[7:] = rng.uniform(-0.3, 0.3, nq - 7)
        qd = rng.normal(size=nv)
        write_state(pb, scene.client, rid, jm, q, qd)
        q2, qd2 = read_state(pb, scene.client, rid, jm, nq, nv)
        assert np.allclose(q2, q, atol=1e-6) and np.allclose(qd2, qd, atol=1e-6)
    finally:
        scene.disconnect()


def test_validate_report_explains_the_large_slope_episodes():
    """report.md's 'why' table: falls by cause and the plans that end before the large slope,
    from the episode rows alone (EPISODE_SCHEMA)."""
    import pyarrow as pa

    from pipeline.sim.validate import EPISODE_SCHEMA, summary_table, to_markdown

    def row(tid, fell, cause, steps, past, body=False):
        return {"terrain_id": tid, "family": "large", "method": "baseline-wb", "prediction_steps": 1,
                "variant": "plan", "plan_success": True, "cycles": steps, "success": not fell, "fell": fell,
                "fall_time": 5.0 if fell else float("nan"), "fall_reason": "trunk tilt 46 deg (> 45.0)" if fell else "",
                "fall_cause": cause, "joint_limit_fraction": 0.7 if cause == "leg joint at its limit" else 0.1,
                "joint_limit_joint": "leg_left_2_joint", "body_contact": body,
                "body_contact_time": 4.5 if body else float("nan"),
                "body_contact_detail": "leg_right_4_link on patch 5 at [0, 0, 0]" if body else "",
                "steps_planned": steps, "steps_landed": steps, "com_rms": 0.01, "com_max": 0.02, "L_rms": 3.0,
                "landing_error_mean": 0.01, "landing_error_max": 0.02, "slip_max": 0.01, "torque_ratio_max": 0.9,
                "friction_violation_fraction": 0.0, "friction_ratio_max": 0.2, "qp_failures": 0, "large_step": 4,
                "past_large_slope": past, "execution": "open-loop", "feedback": ""}

    rows = [row("a", True, "leg joint at its limit", 10, False), row("b", True, "leg-terrain contact", 10, False, True),
            row("c", False, "-", 10, True), row("d", False, "-", 6, False), row("e", True, "other", 5, False)]
    df = pa.Table.from_pylist(rows, schema=EPISODE_SCHEMA).to_pandas()
    summary = summary_table(df)
    assert summary.falls_by_cause[0] == "leg joint at its limit 1, leg-terrain contact 1, other 1"
    md = to_markdown(summary, df)
    why = md.split("## Why the planned episodes fall")[1]
    # episodes, no fall, contact, joint limit, other, plans ending before the slope (steps < 4 + 3), past
    assert "| baseline-wb-ps1 | large | 5 | 2 | 1 | 1 | 1 | 2 | 1 |" in why
    assert ("| a | baseline-wb-ps1 | plan | False | True | trunk tilt 46 deg (> 45.0) | leg joint at its limit | - "
            "| 70 % leg_left_2_joint |") in md  # the episode's cause and its joint at the limit


def test_infeasible_called_failure_counts_the_infeasible_copies_only():
    """validate's manifest check: over the forces_x rows alone (a failed plan or closed-loop row
    does not make it true; a walked x0.5 copy makes it false)."""
    import pandas as pd

    from pipeline.sim.validate import infeasible_called_failure

    df = pd.DataFrame({"variant": ["plan", "online", "forces_x0.5", "forces_x0.5"],
                       "success": [False, False, False, False]})
    assert infeasible_called_failure(df) is True
    walked = df.assign(success=[False, False, False, True])  # one copy walked: the check fails
    assert infeasible_called_failure(walked) is False
    ok_plans = df.assign(success=[True, True, False, False])
    assert infeasible_called_failure(ok_plans) is True
    assert infeasible_called_failure(df[df.variant == "plan"]) is None


def test_snapshot_frames_of_a_periodic_gait_differ(tmp_path):
    """Evenly spaced picks of 3 cycles x 9 frames (0/9/18/27) showed one pose 4 times; the picks
    sit at 4 distinct phases, and the written strip's 4 panels differ."""
    import imageio.v2 as imageio

    from pipeline.sim.episode import snapshot_indices, write_pictures

    for n, period in ((28, 9.0), (33, 10.8), (60, 9.0)):
        idx = snapshot_indices(n, 4, period)
        phases = [round((i / period) % 1.0, 6) for i in idx]
        assert len(set(phases)) == 4 and idx == sorted(idx) and 0 <= idx[0] and idx[-1] < n, (n, idx)
    assert snapshot_indices(28, 4) == [0, 9, 18, 27]  # without a period: even spacing
    frames = [np.full((24, 32, 3), 20 * (i % 9), np.uint8) for i in range(28)]  # pose = phase
    write_pictures(frames, tmp_path, "s.png", None, 10.0, title="t", frame_labels=[""] * 28, period_frames=9.0)
    img = imageio.imread(tmp_path / "s.png")
    panels = [img[-24:, 32 * j: 32 * (j + 1)] for j in range(4)]
    assert all(not np.array_equal(panels[a], panels[b]) for a in range(4) for b in range(a + 1, 4))


def test_large_patch_is_coloured_in_the_scene():
    import pybullet as pb

    from pipeline.sim.scene import LARGE_SLOPE_RGBA

    terr = sample_terrain(TerrainConfig(counts={"large": 1}, n_steps=8, large_last_step=6), "large", "large-c",
                          np.random.default_rng(2))
    scene = build_scene(terr)
    try:
        rgba = [tuple(pb.getVisualShapeData(b, physicsClientId=scene.client)[0][7]) for b in scene.patch_ids]
    finally:
        scene.disconnect()
    large = [i for i, p in enumerate(terr.patches) if p.large_slope]
    assert len(large) == 1
    assert np.allclose(rgba[large[0]], LARGE_SLOPE_RGBA)
    assert not any(np.allclose(c, LARGE_SLOPE_RGBA) for i, c in enumerate(rgba) if i != large[0])


def test_footsteps_moved_by_the_validator_are_recorded():
    """plan.fit_footstep's move is in the episode metrics (count and largest move), not hidden."""
    from types import SimpleNamespace

    from pipeline.sim.metrics import episode_metrics

    n = 10
    log = {"t": np.linspace(0, 1, n), "com": np.zeros((n, 3)), "com_ref": np.zeros((n, 3)),
           "L": np.zeros((n, 3)), "L_ref": np.zeros((n, 3)), "landing_error": [0.01, 0.01], "friction_ratio": [0.1],
           "fell": False, "fall_time": np.nan, "fall_reason": "", "slip_max": 0.0, "torque_ratio_max": 0.5,
           "torque_ratio_joint": "j", "qp_failures": 0, "body_contact": "", "body_contact_time": np.nan}
    p = np.array([0.3, 0.1, 0.0])
    swings = [SimpleNamespace(p1=p, p1_target=p + [0.012, 0.0, 0.0]), SimpleNamespace(p1=p, p1_target=p.copy())]
    m = episode_metrics(log, SimpleNamespace(swings=swings, duration=1.0), Thresholds())
    assert m["footsteps_moved"] == 1 and m["footstep_move_max"] == pytest.approx(0.012)
    terr, _, trajs = _flat_plan()
    plan = plan_from_rows(trajs, terr, landing_margin=-1.0)  # off: nothing moved
    assert all(np.allclose(w.p1_target, w.p1) for w in plan.swings)


class _ReplayClient:
    """The realtime loop's planner client over real solved cycles (the flat plan's rows): a
    payload is delivered at once, except `withhold`'s, which never arrives (a constructed late
    plan: the lateness rule, not the machine's speed, decides)."""

    initial_foot_y, initial_com = 0.1, (0.0, 0.0, 0.75)

    def __init__(self, trajs, withhold=(), prediction_of=None):
        self.trajs, self.withhold, self.prediction_of = trajs, set(withhold), prediction_of or {}
        self.out, self.n, self.states = [], 0, []

    def _payload(self, i):
        import time

        tr = self.trajs[i]
        K = len(tr["time"]) - 1
        x = np.r_[np.reshape(tr["com"], (-1, 3))[K], np.reshape(tr["com_vel"], (-1, 3))[K], np.reshape(tr["L"], (-1, 3))[K]]
        swing = tr["swing_side"]
        feet = {swing: np.asarray(tr["footstep"]), ("R" if swing == "L" else "L"): np.asarray(tr["stance_foot"])}
        fp = {swing: 2 + i, ("R" if swing == "L" else "L"): (1 if swing == "L" else 0) if i == 0 else 1 + i}
        x0 = np.r_[np.reshape(tr["com"], (-1, 3))[0], np.reshape(tr["com_vel"], (-1, 3))[0], np.reshape(tr["L"], (-1, 3))[0]]
        j = self.prediction_of.get(i)
        return {"cycle": i, "success": True, "summary": {}, "solve_time": 0.01, "x_init": x0.tolist(), "row": tr,
                "next_state": {"x": x, "feet": feet, "foot_patch": fp, "step": i + 1},
                "pred_row": None if j is None else self.trajs[j], "pred_state": None, "t_done": time.time()}

    def submit(self, state, terrain_rows=None):
        self.n += 1
        self.states.append(state)
        i = int(state["step"])
        if i not in self.withhold:
            self.out.append({**self._payload(i), "request_id": self.n})
        return self.n

    def poll(self):
        return self.out.pop(0) if self.out else None

    def wait(self):
        return self.poll()


def test_realtime_loop_counts_a_withheld_plan_late():
    """pipeline.sim.realtime's bookkeeping: plans that arrive are in time; a plan withheld past
    its cycle's end is late: with the previous plan's prediction the robot walks it (counted on
    the prediction), without one the plan ends there (the episode fails, the robot stands)."""
    from pipeline.sim.realtime import simulate_realtime

    terr, _, trajs = _flat_plan()
    kw = dict(label="baseline", n_cycles=2, realtime_factor=50.0)
    m, _, _, rec = simulate_realtime(_ReplayClient(trajs), terr, SMOKE, **kw)
    assert [r.in_time for r in rec] == [True, True] and m["cycles_late"] == 0 and m["plan_success"], rec
    assert m["steps_landed"] == 2 and not m["fell"]
    late, _, _, rec = simulate_realtime(_ReplayClient(trajs, withhold={1}), terr, SMOKE, **kw)
    assert [r.source for r in rec] == ["plan", "none"] and late["cycles_late"] == 1 and late["cycles_in_time"] == 1
    assert not late["plan_success"] and not late["success"] and late["steps_planned"] == 1
    pred, _, _, rec = simulate_realtime(_ReplayClient(trajs, withhold={1}, prediction_of={0: 1}), terr, SMOKE, **kw)
    assert [r.source for r in rec] == ["plan", "prediction"] and pred["cycles_on_prediction"] == 1
    assert pred["cycles_late"] == 1 and pred["steps_landed"] == 2 and not pred["fell"]


def test_realtime_episode_renders_its_gif_under_its_own_name(tmp_path):
    """A real-time episode with a camera returns labelled frames that write_pictures turns into a
    GIF; its name carries the variant, so it never overwrites the open-loop plan's GIF."""
    from pipeline.sim.episode import Camera, frame_labels, write_pictures
    from pipeline.sim.realtime import simulate_realtime
    from pipeline.sim.validate import picture_names

    terr, _, trajs = _flat_plan()
    m, arrays, frames, _ = simulate_realtime(_ReplayClient(trajs), terr, SMOKE, label="baseline", n_cycles=2,
                                             realtime_factor=5.0, camera=Camera(width=64, height=48, fps=5.0))
    assert len(frames) >= 5 and frames[0].shape[:2] == (48, 64)
    labels = frame_labels(arrays, int(m["steps_planned"]))
    assert len(labels) == len(frames) and labels[-1].endswith("/2")
    _, gif = picture_names("flat", terr.terrain_id, "realtime-change")
    assert gif != picture_names("flat", terr.terrain_id)[1] and gif.endswith("_realtime-change.gif")
    write_pictures(frames, tmp_path, None, gif, 5.0, title="t", frame_labels=labels)
    assert (tmp_path / gif).stat().st_size > 0
    from pipeline.sim.validate import realtime_gif

    tasks = [{"family": "moderate", "terrain_id": "m-1"}, {"family": "moderate", "terrain_id": "m-1",
                                                           "terrain_change": {"cycle": 2}}]
    assert realtime_gif(tasks, tmp_path, 5.0) == ["episode_moderate_m-1_realtime-change.gif"]
    assert "pictures" in tasks[1] and "pictures" not in tasks[0] and realtime_gif([], tmp_path, 5.0) == []


def test_realtime_start_walks_the_fitted_footstep_and_carries_no_angular_momentum_offset():
    """pipeline.sim.realtime.predicted_start: the swing foot is where the simulator sends it (the
    planned footstep fitted inside its patch by SimConfig's landing margins, as plan_from_rows
    does), not the planned point on the patch edge; the CoM offset at the cycle's start is carried,
    the angular momentum's is not (REALTIME_FEEDBACK), and the stance foot is the measured sole."""
    from pipeline.sim.plan import fit_footstep
    from pipeline.sim.realtime import REALTIME_FEEDBACK, predicted_start

    assert "L" not in REALTIME_FEEDBACK and "com" in REALTIME_FEEDBACK
    terr = sample_terrain(TerrainConfig(counts={"flat": 1}, n_steps=4), "flat", "flat-rt", np.random.default_rng(0))
    patch = terr.patches[2]
    loc = (patch.vertices - patch.center) @ patch.rotation
    edge = patch.center + patch.rotation @ np.array([0.0, loc[:, 1].min() + 0.01, 0.0])  # 1 cm inside a side edge
    x_plan = np.r_[0.1, 0.0, 0.75, 0.2, 0.0, 0.0, 0.0, 0.0, 0.0]
    nxt = {"x": x_plan + 0.05, "feet": {"L": edge, "R": np.array([0.0, -0.1, 0.0])}, "foot_patch": {"L": 2, "R": 1},
           "step": 1}
    meas = {"com": x_plan[:3] + [0.02, -0.01, 0.0], "com_vel": x_plan[3:6], "L": np.array([1.5, 2.0, 0.0]),
            "soles": {"L": np.array([0.0, 0.1, 0.0]), "R": np.array([0.01, -0.12, 0.0])}}
    st = predicted_start(meas, x_plan, nxt, terr, landing_margin=(0.01, 0.01))
    target = fit_footstep(edge, patch, margin=(0.01, 0.01))
    assert np.linalg.norm(target - edge) > 0.05  # the sole box 1 cm inside: the footstep moved 6.5 cm in
    np.testing.assert_allclose(st["feet"]["L"], target, atol=2e-3)
    np.testing.assert_allclose(st["x"][:3], nxt["x"][:3] + [0.02, -0.01, 0.0])
    np.testing.assert_allclose(st["x"][6:], nxt["x"][6:])  # L: the prediction's
    np.testing.assert_allclose(st["feet"]["R"][:2], [0.01, -0.12], atol=2e-3)
    off = predicted_start(meas, x_plan, nxt, terr, landing_margin=-1.0)  # fit off: only onto the patch plane
    np.testing.assert_allclose(off["feet"]["L"], edge, atol=2e-3)
    withL = predicted_start(meas, x_plan, nxt, terr, feedback=("com", "L"), landing_margin=-1.0)
    np.testing.assert_allclose(withL["x"][6:], nxt["x"][6:] + [1.5, 2.0, 0.0])


def test_retilted_patch_moves_in_the_scene_and_in_the_planners_terrain_at_the_same_step():
    """pipeline.sim.terrain_change: at the start of cycle 0 the patch two steps ahead (4) is
    re-tilted; the PyBullet box's top face passes through the new vertices, and the planner's
    next request (cycle 1, sent at that same simulator step) carries the new patch."""
    import pybullet as pb
    from scipy.spatial.transform import Rotation

    from pipeline.sim.episode import EpisodeSim
    from pipeline.sim.realtime import simulate_realtime
    from pipeline.sim.terrain_change import TerrainChange
    from pipeline.terrain import terrain_from_rows

    terr, _, trajs = _flat_plan()
    sim = EpisodeSim(plan_from_rows(trajs, terr), terr, SMOKE)
    try:
        ch = TerrainChange(at_cycle=0, seed=1)
        assert ch.maybe_apply(sim, cycle=0) and not ch.maybe_apply(sim, cycle=0)  # once
        new = sim.scene.terrain.patches[4]
        assert new.tilt_axis != "flat" and 5.0 <= np.degrees(new.tilt_angle) <= 12.0
        bid = sim.scene.patch_ids[4]
        pos, quat = pb.getBasePositionAndOrientation(bid, physicsClientId=sim.cid)
        half = np.asarray(pb.getCollisionShapeData(bid, -1, physicsClientId=sim.cid)[0][3]) / 2
        corners = box_top_corners(half, np.asarray(pos), Rotation.from_quat(quat).as_matrix())
        d = np.linalg.norm(new.vertices[:, None, :] - corners[None, :, :], axis=2)
        assert d.min(axis=1).max() < 1e-3 and np.ptp(new.vertices[:, 2]) > 0.01
    finally:
        sim.scene.disconnect()

    class Recording(_ReplayClient):
        def submit(self, state, terrain_rows=None):
            self.terrains = getattr(self, "terrains", []) + [terrain_rows]
            return super().submit(state, terrain_rows)

    ch = TerrainChange(at_cycle=0, seed=1)
    client = Recording(trajs)
    m, _, _, rec = simulate_realtime(client, terr, SMOKE, label="baseline", n_cycles=2, realtime_factor=50.0,
                                     terrain_change=ch)
    assert ch.applied_k == rec[1].request_k == 0  # the change and the request at the same step
    sent = terrain_from_rows(client.terrains[1]).patches[4]
    assert np.allclose(sent.vertices, new.vertices) and client.terrains[0] is not None
    assert not np.allclose(terr.patches[4].vertices, new.vertices)


def test_realtime_config_is_checked_before_work():
    with pytest.raises(ConfigError, match="validate.terrain_change: needs validate.realtime"):
        ValidateConfig(terrain_change=True, online_methods=["baseline"])
    with pytest.raises(ConfigError, match="validate.realtime: needs validate.online_methods"):
        ValidateConfig(realtime=True)
    with pytest.raises(ConfigError, match="validate.realtime_budget_s"):
        ValidateConfig(realtime=True, online_methods=["baseline"], realtime_budget_s=0.0)
    with pytest.raises(ConfigError, match="validate.realtime_factor"):
        ValidateConfig(realtime=True, online_methods=["baseline"], realtime_factor=0.0)
    with pytest.raises(ConfigError, match="validate.realtime_feedback: got .*'angular'.*allowed"):
        ValidateConfig(realtime=True, online_methods=["baseline"], realtime_feedback=["com", "angular"])
    assert ValidateConfig(realtime=True, online_methods=["baseline"], terrain_change=True).realtime


def test_validate_planner_rhp_is_checked_before_work_and_reaches_the_online_planner():
    """validate.planner_rhp (ours): unknown keys and bad values fail naming them; the online and
    real-time tasks carry the settings, and the planner they load plans with them."""
    import pandas as pd

    from pipeline.sim import cached_planner, rhp_pairs
    from pipeline.sim.validate import online_tasks, realtime_tasks

    with pytest.raises(ConfigError, match=r"validate.planner_rhp: unknown keys \['lg_cap'\]; allowed: .*lg_max_iter"):
        ValidateConfig(planner_rhp={"lg_cap": 60})
    with pytest.raises(ConfigError, match="validate.planner_rhp: rhp.lg_max_iter"):
        ValidateConfig(planner_rhp={"lg_max_iter": 0})
    vcfg = ValidateConfig(online_methods=["lg-fallback"], realtime=True, online_n_episodes=1,
                          planner_rhp={"lg_max_iter": 60})
    episodes = pd.DataFrame({"terrain_id": ["moderate-0"], "family": ["moderate"], "split": ["test"]})
    patches = pd.DataFrame({"terrain_id": ["moderate-0"], "patch_index": [0]})
    online = online_tasks(episodes, patches, vcfg, "releases/demo", 4)
    tasks = online + realtime_tasks(online, vcfg)
    assert [t["planner_rhp"] for t in tasks] == [{"lg_max_iter": 60}] * 2
    planner = cached_planner(tasks[-1]["release"], rhp_pairs(tasks[-1]["planner_rhp"]))
    assert planner.rcfg.lg_max_iter == 60
    assert cached_planner("releases/demo").rcfg.lg_max_iter is None
    assert ValidateConfig().planner_rhp == {}


def test_large_terrains_are_simulated_to_the_end_of_their_window():
    """validate.large_to_window: a large terrain's cycle limit is raised to large_step + 3 (the
    steps past the large slope), a moderate one keeps max_cycles."""
    import pandas as pd

    from pipeline.sim.validate import cycles_limit
    from pipeline.terrain.sampling import terrain_rows

    terr = sample_terrain(TerrainConfig(counts={"large": 1}, n_steps=12, large_first_step=5, large_last_step=5),
                          "large", "large-w", np.random.default_rng(0))
    rows = pd.DataFrame(terrain_rows(terr))
    assert terr.large_step == 5
    assert cycles_limit(4, rows, True) == 8 and cycles_limit(4, rows, False) == 4 and cycles_limit(-1, rows, True) == -1
    assert cycles_limit(9, rows, True) == 9
    mod = pd.DataFrame(terrain_rows(sample_terrain(TerrainConfig(counts={"moderate": 1}, n_steps=8), "moderate",
                                                   "m-w", np.random.default_rng(0))))
    assert cycles_limit(4, mod, True) == 4


def test_realtime_loop_reports_a_failed_first_cycle():
    """A first cycle without a solution: nothing walked, every count present (the bench reads them)."""
    from pipeline.sim.realtime import simulate_realtime

    terr, _, trajs = _flat_plan()

    class Failing(_ReplayClient):
        def _payload(self, i):
            return {**super()._payload(i), "success": False, "row": None}

    m, _, _, rec = simulate_realtime(Failing(trajs), terr, SMOKE, label="baseline", n_cycles=2, realtime_factor=50.0)
    assert not m["plan_success"] and m["cycles_failed"] == 1 and m["cycles_in_time"] == 0 and m["steps_landed"] == 0
    assert [r.source for r in rec] == ["none"] and not m["fell"]


def test_realtime_loop_drops_a_previous_episodes_late_plan():
    """A reused client may still hold the last episode's late payload: the first cycle waits for
    its own request."""
    from pipeline.sim.realtime import simulate_realtime

    terr, _, trajs = _flat_plan()
    client = _ReplayClient(trajs)
    client.out.append({**client._payload(1), "success": False, "request_id": -7})  # stale, another request
    m, _, _, rec = simulate_realtime(client, terr, SMOKE, label="baseline", n_cycles=2, realtime_factor=50.0)
    assert m["plan_success"] and m["cycles_in_time"] == 2 and m["steps_landed"] == 2, rec


def test_sim_config_refuses_an_unknown_controller_before_work():
    from pipeline.checks import ConfigError
    from pipeline.sim.episode import SimConfig

    with pytest.raises(ConfigError, match="validate.gains.controller.*allowed"):
        SimConfig(gains={"controller": "mpc"})


def test_plan_margins_read_a_verified_plan_as_inside_and_a_moved_com_as_outside():
    """pipeline.sim.plan_margins (what bench-sim-falls sets beside each fall): a verified plan's CoM
    is inside every stance polytope (eq. 16) and its forces inside the pyramid (eq. 18); the same
    rows with one knot's CoM moved 10 cm past its polytope, or one force pushed onto the pyramid's
    face, read as exactly that."""
    from pipeline.sim.plan_margins import plan_margins, window_summary

    terr, _, trajs = _flat_plan()
    poly, mu = default_polytopes(), FormulationConfig().pyramid_mu
    m = plan_margins(trajs, terr, poly, mu)
    K = len(trajs[0]["time"]) - 1
    assert len(m["t"]) == 2 * K and np.all(np.diff(m["t"]) > 0)
    assert m["com_slack"].min() >= -1e-5 and m["friction_use"].max() <= 1 + 1e-3
    assert m["patch_slack"].min() >= -1e-5 and m["single_support"].any() and not m["on_large_patch"].any()
    rows = [dict(r) for r in trajs]
    com = np.array(rows[0]["com"], float).reshape(K + 1, 3)
    com[3, 2] += 1.0  # far above any leg's reach
    rows[0]["com"] = com.ravel()
    moved = plan_margins(rows, terr, poly, mu)
    assert moved["com_slack"][2] < -0.5 and np.delete(moved["com_slack"], 2).min() >= -1e-5
    f = np.array(rows[1]["forces_patch"], float).reshape(K, -1, 3)
    q = int(np.flatnonzero(f[0, :, 2] > 1.0)[0])
    f[0, q, 0] = mu * f[0, q, 2]  # on the pyramid's face
    rows[1]["forces_patch"] = f.ravel()
    assert plan_margins(rows, terr, poly, mu)["friction_use"][K] == pytest.approx(1.0)
    w = window_summary(moved, 0.0, moved["t"][2])
    assert w["intervals"] == 3 and w["com_slack_min"] == moved["com_slack"][2]
    assert np.isnan(window_summary(m, -2.0, -1.0)["com_slack_min"])


def test_bench_sim_falls_checks_its_window_and_sources_before_work(tmp_path):
    from benchmarks.sim_falls import main

    with pytest.raises(SystemExit, match="--window"):
        main(["--window", "0"])
    src = tmp_path / "sim.json"
    src.write_text('{"results": {"plans": {"rollouts": "/nonexistent/rollouts/v"}, "groups": {}}}')
    with pytest.raises(SystemExit, match="--plans"):
        main(["--sim", str(src)])
