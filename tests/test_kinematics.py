"""Kinematic polytopes from the Talos URDF (thesis Fig. 13, eq. 15-16)."""
import numpy as np
import pytest

from pipeline.config import ConfigError
from pipeline.kinematics import KinematicPolytopes, KinematicsConfig, compute_polytopes, hull_polytope
from pipeline.robots import talos_robot_model


def test_robot_model_from_urdf():
    r = talos_robot_model()
    assert abs(r.mass - 90.27) < 0.01
    assert 0.19 < r.foot_length < 0.24 and 0.10 < r.foot_width < 0.15
    assert r.contact_offsets.shape == (4, 3)


@pytest.fixture(scope="module")
def sampled():
    cfg = KinematicsConfig(n_samples=600, max_facets_com=20, max_facets_foot=12)
    return cfg, *compute_polytopes(cfg, np.random.default_rng(1))


def test_samples_respect_filters(sampled):
    cfg, poly, S = sampled
    assert len(S["com_in_left"]) == cfg.n_samples
    assert np.all(-S["right_in_left"][:, 1] >= cfg.min_lateral - 1e-12)
    assert np.all(np.abs(S["right_in_left"][:, 0]) <= cfg.max_forward + 1e-12)
    assert np.all(S["com_in_left"][:, 2] >= cfg.min_com_height)
    # left in right is the mirror of right in left
    np.testing.assert_allclose(S["left_in_right"], -S["right_in_left"])


def test_polytopes_contain_samples_and_standing_pose(sampled):
    cfg, poly, S = sampled
    for name in ("com_in_left", "com_in_right", "right_in_left", "left_in_right"):
        P = getattr(poly, name)
        assert len(P.b) <= (cfg.max_facets_com if name.startswith("com") else cfg.max_facets_foot)
        assert np.all(P.contains(S[name], tol=1e-9))
    # nominal standing: CoM 0.75 above the feet midpoint, feet 0.2 apart
    assert poly.com_in_left.contains(np.array([0.0, -0.1, 0.75]))[0]
    assert poly.right_in_left.contains(np.array([0.0, -0.2, 0.0]))[0]
    # far away points are outside
    assert not poly.com_in_left.contains(np.array([0.0, -0.1, 1.5]))[0]
    assert not poly.right_in_left.contains(np.array([1.0, -0.2, 0.0]))[0]
    assert not poly.right_in_left.contains(np.array([0.0, 0.2, 0.0]))[0]  # feet crossed


def test_save_load_roundtrip(sampled, tmp_path):
    _, poly, _ = sampled
    poly.save(tmp_path / "p.npz")
    back = KinematicPolytopes.load(tmp_path / "p.npz")
    np.testing.assert_array_equal(back.com_in_right.A, poly.com_in_right.A)
    rows = KinematicPolytopes.from_rows(poly.to_rows())
    np.testing.assert_array_equal(rows.left_in_right.b, poly.left_in_right.b)


def test_hull_exact_when_enough_facets():
    cube = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    P = hull_polytope(cube, 50)
    assert len(P.b) == 6
    assert P.contains(np.array([0.5, 0.5, 0.5]))[0] and not P.contains(np.array([1.1, 0.5, 0.5]))[0]


def test_config_range_names_key():
    with pytest.raises(ConfigError, match="kinematics.n_samples"):
        KinematicsConfig(n_samples=1)


def test_tilted_sole_sampler_puts_the_sole_on_the_patch_orientation():
    """_yaw_and_ankle: under an upright base the leg's forward kinematics give the sole exactly
    the patch's orientation (every tilt axis of the terrain sampler), and with R = I it is the
    flat-sole sampler's ankle (q5 = -(q3 + q4), q6 = -q2, hip yaw 0)."""
    import pinocchio as pin

    from pipeline.kinematics.polytopes import _yaw_and_ankle
    from pipeline.robots.talos import load_talos_pinocchio
    from pipeline.terrain.geometry import make_patch

    model, _ = load_talos_pinocchio()
    data = model.createData()
    fid = model.getFrameId("left_sole_link")
    idx = [model.joints[model.getJointId(f"leg_left_{j}_joint")].idx_q for j in range(1, 7)]
    assert _yaw_and_ankle(np.eye(3), 0.2, -0.3) == pytest.approx((0.0, 0.3, -0.2))
    rng = np.random.default_rng(0)
    checked = 0
    for axis in ("X+", "X-", "Y+", "Y-"):
        R = make_patch((0, 0.5), (0, 1), axis, np.radians(22.0), "L", 2).rotation
        for _ in range(20):
            q = pin.neutral(model)
            q[idx[1]], q[idx[2]], q[idx[3]] = rng.uniform(-0.3, 0.3), rng.uniform(-1.0, 0.3), rng.uniform(0.2, 1.5)
            sol = _yaw_and_ankle(R, q[idx[1]], q[idx[2]] + q[idx[3]])
            assert sol is not None
            q[idx[0]], q[idx[4]], q[idx[5]] = sol
            pin.framesForwardKinematics(model, data, q)
            assert np.abs(data.oMf[fid].rotation - R).max() < 1e-9
            checked += 1
    assert checked == 80


def test_tilted_samples_are_in_the_tilted_sole_frame():
    from pipeline.kinematics.polytopes import KinematicsConfig, sample_standing_configurations
    from pipeline.terrain.geometry import make_patch

    cfg = KinematicsConfig(n_samples=300)
    flat = sample_standing_configurations(cfg, np.random.default_rng(1))
    R = make_patch((0, 0.5), (0, 1), "X+", np.radians(22.0), "L", 2).rotation
    tilt = sample_standing_configurations(cfg, np.random.default_rng(1), R)
    # sole rolled 22 deg about x, base upright: in the sole frame the CoM above the foot lies at
    # R^T (0, 0, h) = (0, h sin 22, h cos 22), ~0.3 m towards +y; the flat sampler has no shift
    mean_flat, mean_tilt = flat["com_in_left"].mean(axis=0), tilt["com_in_left"].mean(axis=0)
    assert mean_tilt[1] - mean_flat[1] > 0.1
    assert np.all(tilt["com_in_left"][:, 2] > 0)


def test_tilted_polytopes_keep_flat_patches_and_fit_the_nlp_rows():
    from pipeline.kinematics import default_polytopes
    from pipeline.kinematics.polytopes import tilted_polytopes
    from pipeline.terrain.geometry import make_patch

    base = default_polytopes()
    R = make_patch((0, 0.5), (0, 1), "X+", np.radians(22.0), "L", 2).rotation
    tp = tilted_polytopes(base, {"L": R, "R": np.eye(3)}, n_samples=300)
    assert tp.com_in_right is base.com_in_right and tp.left_in_right is base.left_in_right  # flat: as given
    assert len(tp.com_in_left.b) <= len(base.com_in_left.b) and len(tp.right_in_left.b) <= len(base.right_in_left.b)
    assert tilted_polytopes(base, {"L": R, "R": np.eye(3)}, n_samples=300).com_in_left is tp.com_in_left  # cached
    # sole rolled 22 deg about x (its +y edge up), base upright: a CoM 0.25 m towards -y of the sole
    # frame is reachable with flat soles, not with the rolled one (measured: 0.19 m outside)
    x = np.array([0.0, -0.25, 0.75])
    assert base.com_in_left.violation(x)[0] < 0.0 < tp.com_in_left.violation(x)[0]
