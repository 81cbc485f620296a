"""The humanoid stages end to end on the smoke config: kinematics -> rollouts -> rhp-report."""
import numpy as np
import pandas as pd
import pytest

from pipeline import stage as st
from pipeline.kinematics.polytopes import POLYTOPE_NAMES, KinematicPolytopes


def test_rollouts_and_report(make_cfg, smoke_store):
    cfg = make_cfg("parallel.n_jobs=2", store=smoke_store)
    report = st.run_by_name("rhp-report", cfg)  # produces kinematics, terrains, rollouts first
    store = st.store_of(cfg)
    ro = store.load("rollouts", report.manifest["inputs"]["rollouts"], verify=True)
    kin = store.load("kinematics", ro.manifest["inputs"]["kinematics"], verify=True)

    # polytopes from the URDF contain their samples and are bounded, non-empty
    poly = KinematicPolytopes.from_rows(kin.read_table("polytopes").to_dict("records"))
    samples = kin.read_table("samples")
    for n in POLYTOPE_NAMES:
        pts = samples[samples.polytope == n][["x", "y", "z"]].to_numpy()
        assert len(pts) > 100 and getattr(poly, n).contains(pts, tol=1e-7).all()
    assert 85 < kin.read_json("robot.json")["mass"] < 95

    cycles, episodes = ro.read_table("cycles"), ro.read_table("episodes")
    assert set(episodes.method) == {"baseline", "mf2"}
    # every large-slope episode's window holds the cycle that lands on the large patch and the
    # one that takes the foot off it again (thesis ch. 7.4)
    large = episodes[episodes.family == "large"]
    assert len(large) and (large.large_step >= 0).all()
    assert ((large.window_start <= large.large_step) & (large.window_end >= large.large_step + 2)).all()
    assert (large.window_end < large.cycles_planned).all()
    lc = cycles[cycles.family == "large"].merge(large[["terrain_id", "large_step"]], on="terrain_id")
    patches = st.store_of(cfg).load("terrains", ro.manifest["inputs"]["terrains"]).read_table("patches")
    big = patches[patches.large_slope]
    for r in lc[lc.cycle == lc.large_step].itertuples():  # that cycle lands on the large patch
        assert r.landing_patch_index == int(big[big.terrain_id == r.terrain_id].patch_index.iloc[0])
        assert r.in_window
    assert (np.rad2deg(big.tilt_angle) >= 17.0).all()
    assert (cycles.terrains_version == ro.manifest["inputs"]["terrains"]).all() and (cycles.root_seed == cfg.seed).all()
    # every cycle counted as a success passed the independent verification
    assert (cycles.success <= cycles.verified).all()
    base = episodes[(episodes.method == "baseline") & (episodes.prediction_steps == 1)]
    assert base.success.all(), base[["terrain_id", "failure_reason"]]
    assert (cycles[cycles.method == "baseline"].cycle.max()) == 2  # smoke: 3 cycles
    # the report's numbers are the rollouts' numbers
    succ = pd.read_csv(report.file("success.csv"))
    row = succ[(succ.method == "baseline") & (succ.prediction_steps == 1)].iloc[0]
    assert row.ep_success_offline == 100.0 and row.episodes == len(base)
    assert np.isclose(row.cy_success_offline, 100 * cycles[cycles.method == "baseline"].success.mean())
    md = report.file("report.md").read_text()
    assert "| baseline | 1 |" in md and "Table 3" in md and "[100.00%]" in md
    big = succ[succ.family == "large"].iloc[0]  # scored over the window's cycles only
    assert big.cycles == int(cycles[(cycles.family == "large") & cycles.in_window.fillna(False)].shape[0])
    # iterations by start: every rollout cycle in exactly one row, every episode's first cycle cold
    its = pd.read_csv(report.file("iterations.csv"))
    assert set(episodes.method) <= set(its.method)
    for (method, ps), g in its[its.method.isin(set(episodes.method))].groupby(["method", "prediction_steps"]):
        mine = cycles[(cycles.method == method) & (cycles.prediction_steps == ps)]
        assert g.cycles.sum() == len(mine)
        assert g[g.start == "cold, cycle 0"].cycles.sum() == (mine.cycle == 0).sum()
    assert "Where the iterations go" in md
    timing = pd.read_csv(report.file("timing.csv"))  # all budgeted cycles beside the converged ones
    assert (timing.all_cycles >= timing.cycles).all() and "median / p90, all cycles" in md


def test_start_kind_names_each_cycles_start():
    from pipeline.rhp.report import START_KINDS, start_kind
    cy = pd.DataFrame({"cycle": [0, 1, 2, 3, 4], "warm_start": [False, True, True, True, False],
                       "retried_cold": [False, False, False, True, False]})
    assert list(start_kind(cy)) == [START_KINDS[0], START_KINDS[1], START_KINDS[2], START_KINDS[3], START_KINDS[4]]


def test_fallback_table_counts_links_and_cycles_out_of_budget():
    """lg-fallback's table: the link that planned each verified cycle, and the failed cycles whose
    last solve had no time left (Budget_Spent) or was cut at its wall-time cap, apart from others."""
    from pipeline.rhp.report import fallback_table
    cy = pd.DataFrame({"method": ["lg-fallback"] * 5 + ["lg"], "family": "large", "split": "test",
                       "success": [True, True, False, False, False, False],
                       "fallback_link": ["", "baseline-1", "baseline-1", "lg-wide", "", ""],
                       "fallback_used": [False, True, True, True, False, False],
                       "status": ["Solve_Succeeded", "Solve_Succeeded", "Budget_Spent",
                                  "Maximum_WallTime_Exceeded", "Infeasible_Problem_Detected", "Budget_Spent"],
                       "solve_time": [0.1, 0.5, 0.9, 0.9, 0.2, 0.1], "time_budget": [float("nan"), 1.0, 1.0, 1.0, 1.0, 1.0]})
    row = fallback_table(cy).iloc[0]
    assert (row.cycles, row.lg, row["baseline-1"], row["lg-wide"], row.failed, row.out_of_budget) == (5, 1, 1, 0, 3, 2)
    assert row.online_f100 == pytest.approx(25.0)  # 1 of the 4 budgeted cycles


def test_trajectories_explain_themselves(make_cfg, smoke_store):
    """eq. 17 residuals rebuilt from trajectories.parquet alone (pyarrow + numpy, no project code)."""
    import pyarrow.parquet as pq
    cfg = make_cfg(store=smoke_store)
    ro = st.run_by_name("rollouts", cfg)
    t = pq.read_table(ro.file("trajectories.parquet")).to_pylist()
    assert t
    worst = 0.0
    for r in t:
        K = 3 * r["knots_per_phase"]
        time = np.asarray(r["time"])
        c, v, L = (np.asarray(r[k]).reshape(K + 1, 3) for k in ("com", "com_vel", "L"))
        P = np.asarray(r["contact_points"]).reshape(K, 8, 3)
        F = np.asarray(r["forces_world"]).reshape(K, 8, 3)
        act = np.asarray(r["active"]).reshape(K, 8)
        assert np.isnan(P[~act]).all() and np.isfinite(P[act]).all() and (F[~act] == 0).all()
        idx = np.asarray(r["contact_patch_index"]).reshape(K, 8)
        assert ((idx >= 0) == act).all()
        nrm = np.asarray(r["contact_normals"]).reshape(K, 8, 3)
        assert np.allclose(np.linalg.norm(nrm[act], axis=1), 1.0)
        assert np.isclose(time[-1], sum(r["phase_durations"]))
        for k in range(K):
            tau = time[k + 1] - time[k]
            f = F[k][act[k]]
            torque = np.cross(P[k][act[k]] - c[k], f).sum(0)
            worst = max(worst,
                        np.abs(c[k + 1] - c[k] - tau * v[k]).max(),                       # eq. 17a
                        np.abs(v[k + 1] - v[k] - tau * (f.sum(0) / r["mass"] - [0, 0, r["gravity"]])).max(),
                        np.abs(L[k + 1] - L[k] - tau * torque).max())                     # eq. 17c
            # eq. 18 (the outer pyramid) in the patch frame rebuilt from the normal alone
            fn = (f * nrm[k][act[k]]).sum(1)
            assert (fn >= -1e-6).all()
    assert worst < 1e-6


def test_large_slope_out_of_reach_is_refused_before_work(make_cfg):
    """A 'large slope' row must have met its large slope: terrains whose large slope the
    episodes never reach are refused, naming the settings to change."""
    import pytest

    from pipeline.config import ConfigError
    cfg = make_cfg("terrain.large_first_step=3", "terrain.large_last_step=5")
    with pytest.raises(ConfigError, match="terrain.large_last_step"):
        st.run_by_name("rollouts", cfg)


def test_bench_sim_replan_resolves_published_episodes_with_overrides(make_cfg):
    """bench-sim --replan (benchmarks.sim): the published baseline episode re-solved on the same
    terrain with the rollouts artifact's config + the override; its landing feet keep the lateral
    margin (ours) on their patches, and the label names the override."""
    from benchmarks.sim import _published_plans, _replanned

    cfg = make_cfg()
    st.run_by_name("rollouts", cfg)
    root = str(st.store_of(cfg).root)
    plans, sources = _published_plans(root, ["moderate"], ["baseline"], 1, -1, split="all")
    assert len(plans) == 1 and "rollouts" in sources
    every = {t.terrain_id for _, _, t, _ in _published_plans(root, ["moderate"], ["baseline"], 9, -1, split="all")[0]}
    per_split = {sp: _published_plans(root, ["moderate"], ["baseline"], 9, -1, split=sp)[0] for sp in ("test", "train")}
    for sp, got in per_split.items():  # the published episodes of that split only
        assert {t.split for _, _, t, _ in got} <= {sp}
    assert {t.terrain_id for got in per_split.values() for _, _, t, _ in got} == every
    out = _replanned(root, sources, plans, {"lateral_patch_margin": 0.05})
    assert len(out) == 1
    label, fam, terr, trajs = out[0]
    assert label == "baseline[lateral_patch_margin=0.05]" and fam == "moderate" and trajs
    for r in trajs:  # the landing foot's contact points in the last interval (double support)
        K = len(r["time"]) - 1
        slots = slice(0, 4) if r["swing_side"] == "L" else slice(4, 8)
        pts = np.asarray(r["contact_points"]).reshape(K, 8, 3)[-1, slots]
        patch = terr.patches[int(np.asarray(r["contact_patch_index"]).reshape(K, 8)[-1, slots][0])]
        A, b = patch.halfspaces()
        side = np.abs(A[:, 1]) > np.abs(A[:, 0])
        assert (pts @ A[side].T - b[side]).max() <= -0.05 + 1e-6
