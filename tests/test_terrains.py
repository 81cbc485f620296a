"""Terrain invariants: planar, upward, sizes and tilts in range, L/R alternation, reproducible."""
import numpy as np
import pandas as pd
import pytest

from pipeline import stage as st
from pipeline.terrain import TerrainConfig, sample_terrain, split_of, terrains_from_table


@pytest.fixture
def terrains(make_cfg):
    art = st.run_by_name("terrains", make_cfg("terrain.counts.moderate=6", "terrain.counts.large=6",
                                              "terrain.n_steps=10"))
    return art, terrains_from_table(art.read_table("patches"))


def test_patch_geometry_invariants(terrains):
    art, ts = terrains
    cfg = TerrainConfig(**art.manifest["config"]["terrain"])
    assert len(ts) == 12
    for t in ts:
        assert t.n_steps == 10
        for p in t.patches:
            v = p.vertices
            n = p.normal
            assert np.isclose(np.linalg.norm(n), 1.0) and n[2] > 0.8  # upward
            assert np.allclose((v - v[0]) @ n, 0.0, atol=1e-12)  # planar
            dx, dy = np.ptp(v[:, 0]), np.ptp(v[:, 1])
            if p.index >= 2:
                assert np.isclose(dx, cfg.patch_length) and np.isclose(dy, cfg.patch_width)
            # vertices CCW seen from above
            area2 = sum(v[i, 0] * v[(i + 1) % 4, 1] - v[(i + 1) % 4, 0] * v[i, 1] for i in range(4))
            assert area2 > 0
            assert p.contains(p.center)
        sides = [p.side for p in t.stepping_patches]
        assert sides == ["L", "R"] * 5  # first step swings the left foot
        assert all(p.center[1] > 0 for p in t.patches if p.side == "L")
        assert all(p.center[1] < 0 for p in t.patches if p.side == "R")


def test_tilt_angles_within_family_ranges(terrains):
    art, ts = terrains
    cfg = TerrainConfig(**art.manifest["config"]["terrain"])
    for t in ts:
        deg = np.array([np.rad2deg(p.tilt_angle) for p in t.stepping_patches])
        assert all(p.tilt_axis in ("X+", "X-", "Y+", "Y-") for p in t.stepping_patches)
        moderate = (deg >= cfg.moderate_min_deg - 1e-9) & (deg <= cfg.moderate_max_deg + 1e-9)
        large = (deg >= cfg.large_min_deg - 1e-9) & (deg <= cfg.large_max_deg + 1e-9)
        if t.family == "moderate":
            assert moderate.all()
        else:
            assert large.sum() == 1 and (moderate | large).all()
            assert np.argmax(large) >= cfg.large_first_step
        # the tilt really is the angle between the normal and the vertical
        for p in t.stepping_patches:
            assert np.isclose(np.arccos(p.normal[2]), p.tilt_angle, atol=1e-9)


def test_reproducible_from_seed(make_cfg, tmp_path):
    a = st.run_by_name("terrains", make_cfg(store=tmp_path / "a")).read_table("patches")
    b = st.run_by_name("terrains", make_cfg("parallel.n_jobs=2", store=tmp_path / "b")).read_table("patches")
    c = st.run_by_name("terrains", make_cfg("seed=7", store=tmp_path / "c")).read_table("patches")
    pd.testing.assert_frame_equal(a, b)
    assert not np.allclose(np.stack(a.vertices), np.stack(c.vertices))


def test_split_is_by_terrain_id():
    ids = [f"moderate-{i:05d}" for i in range(2000)]
    frac = np.mean([split_of(i, 0.2) == "test" for i in ids])
    assert 0.17 < frac < 0.23
    assert split_of("moderate-00042", 0.2) == split_of("moderate-00042", 0.2)


def test_flat_family_is_flat():
    t = sample_terrain(TerrainConfig(counts={"flat": 1}), "flat", "flat-0", np.random.default_rng(0))
    assert all(np.allclose(p.normal, [0, 0, 1]) for p in t.patches)
