"""Gait-pattern MINLP (thesis ch. 9.3.2): Bonmin, exhaustive search, numpy verifier, warm start."""
import numpy as np
import pytest

from pipeline.config import ConfigError
from pipeline.formulations.gait import (GaitFormulationConfig, build_gait_nlp,
                                        build_gait_problem, foot_structure,
                                        random_initial_guess, solve)
from pipeline.gait.patterns import (HALF_CHEETAH_GAITS, candidate_patterns, gait_name,
                                    minlp_pattern_cuts, pattern_key, prune_reasons)
from pipeline.gait.search import (SCHEMAS, GaitSearchConfig, gait_search_task,
                                  trajectory_from_row)
from pipeline.gait.verify import verify_gait_trajectory
from pipeline.gait.warmstart import (export_mean_trajectories, fixed_gait_to,
                                     load_mean_trajectories, mean_trajectories, shift_trajectory)
from pipeline.robots.half_cheetah import half_cheetah

# a tiny instance: 3 phases x 4 knots (64 patterns), one Bonmin restart (~5 s)
TINY = dict(task_id="tiny", model="half_cheetah", v=1.0, T=0.5, slope_deg=0.0, objective="J1",
            search=dict(n_restarts=1, n_phases=3, knots_per_phase=4))


@pytest.fixture(scope="module")
def bonmin_tiny():
    return gait_search_task(dict(TINY), np.random.SeedSequence(0))


@pytest.fixture(scope="module")
def exhaustive_tiny():
    task = dict(TINY, search=dict(TINY["search"], method="exhaustive"))
    return gait_search_task(task, np.random.SeedSequence(0))


def test_minlp_finds_periodic_gait_that_passes_numpy_check(bonmin_tiny):
    sol = bonmin_tiny["solutions"][0]
    assert sol["found"], bonmin_tiny["restarts"]
    assert bonmin_tiny["restarts"][0]["verified"]
    model = half_cheetah()
    tr = trajectory_from_row(sol, model)
    chk = verify_gait_trajectory(tr, model, sol["v"], sol["T"], 0.0, sol["knots_per_phase"], tol=1e-5)
    assert chk["ok"], chk
    # periodic and moving forward: c_T = c_0 + v T (eq. 31a)
    assert tr["c"][-1, 0] - tr["c"][0, 0] == pytest.approx(sol["v"] * sol["T"], abs=1e-6)
    assert tr["phase_durations"].sum() == pytest.approx(sol["T"], abs=1e-6)
    assert tr["phase_durations"].min() >= 0.1 * sol["T"] - 1e-6
    # the verifier is not vacuous: corrupt the solution and it must fail the right checks
    G = tr["gait_pattern"]
    l, q = np.argwhere(G == 0)[0]
    bad = {k: np.array(v, copy=True) for k, v in tr.items()}
    bad["f"][q * 4, l, 1] = 50.0  # a force on a swinging foot
    assert "swing_force" in verify_gait_trajectory(bad, model, sol["v"], sol["T"], 0.0, 4)["failed"]
    l, q = np.argwhere(G == 1)[0]
    bad = {k: np.array(v, copy=True) for k, v in tr.items()}
    bad["p"][q * 4 + 1, l, 0] += 0.05  # a stance foot slides
    failed = verify_gait_trajectory(bad, model, sol["v"], sol["T"], 0.0, 4)["failed"]
    assert "stance_motion" in failed and "dynamics_linear" in failed
    bad = {k: np.array(v, copy=True) for k, v in tr.items()}
    bad["c_dot"][3, 1] += 0.1  # breaks Newton's law (eq. 32a)
    assert "dynamics_linear" in verify_gait_trajectory(bad, model, sol["v"], sol["T"], 0.0, 4)["failed"]


def test_exhaustive_and_bonmin_agree(bonmin_tiny, exhaustive_tiny):
    b, e = bonmin_tiny["solutions"][0], exhaustive_tiny["solutions"][0]
    assert e["found"] and b["found"]
    assert exhaustive_tiny["restarts"][0]["n_nlp"] > 10
    assert b["gait_key"] == e["gait_key"]
    assert b["cost"] == pytest.approx(e["cost"], rel=2e-3)


def test_rows_match_schemas(bonmin_tiny):
    import pyarrow as pa
    for name, rows in bonmin_tiny.items():
        pa.Table.from_pylist(rows, schema=SCHEMAS[name])  # raises on a mismatch


def test_gait_names_and_pruning():
    walk = np.array(HALF_CHEETAH_GAITS["walk"])
    assert gait_name(np.roll(walk, 1, axis=1)) == "walk"
    assert gait_name(np.array(HALF_CHEETAH_GAITS["gallop"])[::1]) == "gallop"
    assert gait_name([[0, 0, 0, 1], [0, 1, 0, 0]]) == "bound"
    assert gait_name([[0, 1, 1, 0], [0, 1, 1, 0]]) == "pronk"
    assert gait_name([[0, 1, 0, 1], [0, 1, 0, 1]]) == "double-pronk"
    assert gait_name([[1, 1, 0, 0], [0, 0, 1, 1], [0, 0, 1, 1], [1, 1, 0, 0]], "anymal") == "walking-trot"
    assert pattern_key(walk) == pattern_key(np.roll(walk, 2, axis=1))
    assert prune_reasons(np.zeros((2, 4), int), 0.5, 0.5, 0.4) == ["no-contact"]
    assert "stance-always" in prune_reasons(np.array([[1, 1, 1, 1], [0, 1, 1, 1]]), 0.2, 0.8, 0.4)
    assert prune_reasons(np.array([[1, 1, 1, 1], [0, 1, 1, 1]]), 0.0, 0.8, 0.4) == []
    # 70 cyclic classes of 2 x 4 patterns; minus all-zero and the 11 with an always-down foot
    assert len(candidate_patterns(2, 4, 0.0, 0.5, 0.4)) == 69
    assert len(candidate_patterns(2, 4, 0.1, 0.5, 0.4)) == 58
    cuts = minlp_pattern_cuts(2, 4, 1.0, 0.8, 0.4)
    assert len(cuts) == 1 + 3 + 2


def test_config_errors_name_the_key():
    with pytest.raises(ConfigError, match="gait_search.method"):
        GaitSearchConfig(method="knitro")
    with pytest.raises(ConfigError, match="gait.formulation.min_phase_fraction"):
        GaitFormulationConfig(n_phases=4, min_phase_fraction=0.3)
    with pytest.raises(ConfigError, match="gait.objective"):
        build_gait_problem(half_cheetah(), "J9", "fixed")


def test_foot_structure_pins_stance_feet():
    G = np.array([[0, 1, 1], [1, 0, 0]])  # 3 phases x 2 knots
    st = foot_structure(G, 2)
    # front: knots 2..6 pinned (stance phases 1-2, and the knot ending phase 2) -> one foothold;
    # hind: knots 0..2 pinned (phase 0 and its end knot) -> a second foothold
    assert st["hold"][:, 0].tolist() == [-1, -1, 0, 0, 0, 0, 0]
    assert st["hold"][:, 1].tolist() == [1, 1, 1, -1, -1, -1, -1]
    assert st["n_hold"] == 2
    assert st["stance"][:, 0].tolist() == [False, False, True, True, True, True]


def test_fixed_gait_nlp_is_smaller_and_solves_the_same_problem():
    """The NLP specialised to a pattern drops swing forces, stance velocities, the degenerate
    0 >= 0 friction / unilateral rows of swing feet and the clearance / no-slip rows of stance
    feet; from the same guess it reaches the full transcription's optimum, and it verifies."""
    model = half_cheetah()
    cfg = GaitFormulationConfig(knots_per_phase=6)
    G = np.array(HALF_CHEETAH_GAITS["gallop"])
    v, T = 1.2, 0.7
    full = build_gait_problem(model, "J1", "fixed", cfg)
    red = build_gait_nlp(model, "J1", G, cfg)
    assert red.n_x < 0.75 * full.n_x and len(red.lbg) < 0.8 * len(full.lbg)
    assert "bigM_force" not in red.row_groups and "clearance" in red.row_groups
    x0 = random_initial_guess(full, v, T, 0.0, np.random.default_rng(2))
    a = solve(full, v, T, 0.0, x0, gait_pattern=G)
    b = solve(red, v, T, 0.0, red.pack(full.unpack(x0), 0.0))
    assert a.success and b.success
    assert b.cost == pytest.approx(a.cost, rel=1e-4)
    tr = b.trajectory
    assert verify_gait_trajectory(tr, model, v, T, 0.0, 6, tol=1e-6)["ok"]
    stance = np.repeat(G, 6, axis=1).T.astype(bool)  # (N, L)
    assert np.all(tr["f"][~stance] == 0.0) and np.all(tr["p_dot"][stance] == 0.0)
    assert np.all(tr["p"][:-1][stance][:, 1] == 0.0)  # stance feet exactly on the ground
    with pytest.raises(ValueError, match="another gait pattern"):
        solve(red, v, T, 0.0, b.x, gait_pattern=np.roll(G, 1, axis=1))
    with pytest.raises(ConfigError, match="gait pattern"):
        build_gait_nlp(model, "J1", np.ones((2, 3), int), cfg)


def test_warm_start_reduces_iterations(tmp_path):
    model = half_cheetah()
    cfg = GaitFormulationConfig(knots_per_phase=6)
    G = np.array(HALF_CHEETAH_GAITS["gallop"])
    rng = np.random.default_rng(3)
    samples = []
    for v, T in ((1.2, 0.6), (1.4, 0.7), (1.2, 0.7), (1.4, 0.6)):
        r = fixed_gait_to(model, "J1", v, T, 0.0, G, "random", rng=rng, cfg=cfg)
        assert r.success
        tr = shift_trajectory(r.trajectory, 1, 6, v, T, 0.0) if v > 1.3 else r.trajectory
        assert verify_gait_trajectory(tr, model, v, T, 0.0, 6)["ok"]
        samples.append({"traj": tr, "v": v, "T": T, "slope_rad": 0.0, "cost": r.cost})
    means = mean_trajectories(samples, model, 6, "J1", cfg)
    assert len(means) == 1 and list(means.values())[0]["n"] == 4  # shifted copies re-aligned
    mean = list(means.values())[0]
    assert mean["X"].shape == (4, 2) and mean["lam_g"].shape[0] == 4  # k-NN primal-dual data
    export_mean_trajectories(means, tmp_path / "m.npz")  # published form keeps the k-NN data
    back = list(load_mean_trajectories(tmp_path / "m.npz").values())[0]
    np.testing.assert_array_equal(back["lam_x"], mean["lam_x"])
    np.testing.assert_array_equal(back["samples"]["f"], mean["samples"]["f"])
    v, T = 1.3, 0.65
    warm = fixed_gait_to(model, "J1", v, T, 0.0, None, "mean", mean=mean, cfg=cfg)
    knn = fixed_gait_to(model, "J1", v, T, 0.0, None, "knn", mean=back, cfg=cfg)
    rand = [fixed_gait_to(model, "J1", v, T, 0.0, G, "random", rng=np.random.default_rng(s), cfg=cfg)
            for s in range(3)]
    assert warm.success and knn.success
    assert verify_gait_trajectory(knn.trajectory, model, v, T, 0.0, 6)["ok"]
    assert warm.iterations < np.median([r.iterations for r in rand])
    assert knn.iterations < warm.iterations
    best = min(r.cost for r in rand if r.success)
    assert warm.cost <= best * (1 + 1e-3) and knn.cost <= best * (1 + 1e-3)


def test_densified_knn_data_is_verified_marked_and_shortens_warm_starts(tmp_path, monkeypatch):
    """densify_knn_regions (ours) adds the map's gait solved at new (v, T) points, only when the
    verifier passes it, marks the rows as not training, keeps the thesis's region mean, survives
    export, and the k-NN start between the training corners then takes fewer iterations."""
    import pipeline.gait.verify as verify_mod
    from pipeline.gait.warmstart import densify_knn_regions

    model, cfg = half_cheetah(), GaitFormulationConfig(knots_per_phase=6)
    G = np.array(HALF_CHEETAH_GAITS["gallop"])
    samples = []
    for v, T in ((1.0, 0.5), (1.6, 0.8)):
        r = fixed_gait_to(model, "J1", v, T, 0.0, G, "random", rng=np.random.default_rng(3), cfg=cfg)
        assert r.success
        samples.append({"traj": r.trajectory, "v": v, "T": T, "slope_rad": 0.0, "cost": r.cost})
    means = mean_trajectories(samples, model, 6, "J1", cfg)
    (key, region), = means.items()
    mean_f, n = region["f"].copy(), region["n"]
    query = (1.35, 0.62)
    before = fixed_gait_to(model, "J1", *query, 0.0, None, "knn", mean=region, cfg=cfg)
    pts = [(1.3, 0.6), (1.4, 0.65)]
    rejected = {k: dict(m, samples=dict(m["samples"])) for k, m in means.items()}
    real = verify_mod.verify_gait_trajectory
    monkeypatch.setattr(verify_mod, "verify_gait_trajectory", lambda *a, **k: dict(real(*a, **k), ok=False))
    rep = densify_knn_regions(rejected, lambda X: [key] * len(X), pts, model, "J1", 0.0, cfg, 1e-4)
    assert rep["added"] == 0 and rep["not_verified"] == 2 and len(rejected[key]["X"]) == 2
    monkeypatch.setattr(verify_mod, "verify_gait_trajectory", real)
    rep = densify_knn_regions(means, lambda X: [key, "no-such-gait"], pts, model, "J1", 0.0, cfg, 1e-4)
    assert rep["added"] == 1 and rep["no_region"] == 1  # the second point's gait has no region
    assert len(region["X"]) == 3 and list(region["is_training"]) == [1.0, 1.0, 0.0]
    np.testing.assert_array_equal(region["f"], mean_f)
    assert region["n"] == n and region["lam_g"].shape[0] == region["samples"]["f"].shape[0] == 3
    export_mean_trajectories(means, tmp_path / "m.npz")
    back = load_mean_trajectories(tmp_path / "m.npz")[key]
    np.testing.assert_array_equal(back["is_training"], [1.0, 1.0, 0.0])
    after = fixed_gait_to(model, "J1", *query, 0.0, None, "knn", mean=back, cfg=cfg)
    assert before.success and after.success
    assert verify_gait_trajectory(after.trajectory, model, *query, 0.0, 6)["ok"]
    assert after.iterations < before.iterations
    assert after.cost <= before.cost * (1 + 1e-3)


def test_near_tied_gaits_resolve_to_the_gait_with_more_contacts():
    from pipeline.gait.search import select_best
    from pipeline.gait.patterns import contact_fraction
    walk, gw = pattern_key(HALF_CHEETAH_GAITS["walk"]), pattern_key(HALF_CHEETAH_GAITS["gallop-walk"])
    assert contact_fraction(walk) == 0.75 and contact_fraction(gw) == pytest.approx(4 / 6)
    rows = [dict(task_id="a", found=True, cost=100.0, gait_key=gw, class_keys=[gw], class_costs=[100.0]),
            dict(task_id="a", found=True, cost=100.05, gait_key=walk, class_keys=[walk], class_costs=[100.05]),
            dict(task_id="a", found=False, cost=np.inf, gait_key="", class_keys=[], class_costs=[])]
    (b,) = select_best(rows, tie_tolerance=1e-3)
    assert b["gait_key"] == walk and b["argmin_gait_key"] == gw and b["argmin_cost"] == 100.0
    assert b["class_keys"] == [gw, walk]
    (b,) = select_best(rows, tie_tolerance=0.0)  # plain argmin
    assert b["gait_key"] == gw
    rows[1]["cost"] = 100.2  # 0.2 % dearer: no longer a tie
    (b,) = select_best(rows, tie_tolerance=1e-3)
    assert b["gait_key"] == gw
