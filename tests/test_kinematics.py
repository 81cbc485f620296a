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
