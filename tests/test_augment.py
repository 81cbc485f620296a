"""The oracle's incremental training (thesis ch. 6.2.2): where recoveries start, when they rejoin,
the smoke chain ground truth -> dataset -> O_1 -> LG rollouts -> recoveries -> O_2, and resume."""
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pipeline import stage as st
from pipeline.config import ConfigError
from pipeline.oracle.dagger import AugmentConfig, recovery_starts, rejoined

REPO = Path(__file__).resolve().parent.parent


def _constructed():
    """Three LG episodes: A succeeded (5 cycles), B failed at cycle 4, C failed at cycle 1."""
    eps = pd.DataFrame([{"terrain_id": t, "family": "moderate", "success": s, "failure_cycle": f}
                        for t, s, f in (("A", True, -1), ("B", False, 4), ("C", False, 1))])
    rows = []
    for t, n in (("A", 5), ("B", 5), ("C", 2)):
        for c in range(n):
            side = "L" if c % 2 == 0 else "R"
            rows.append({"terrain_id": t, "cycle": c, "swing_side": side, "x_init": [c, 0, 0.75] + [0] * 6,
                         "swing_foot": [c, 0.1 if side == "L" else -0.1, 0], "stance_foot": [c, -0.1, 0],
                         "left_patch_index": 2 + c, "right_patch_index": 3 + c})
    return eps, pd.DataFrame(rows)


def test_targeted_recoveries_start_1_to_3_cycles_before_each_failure_only():
    eps, cy = _constructed()
    starts = recovery_starts(eps, cy, AugmentConfig(strategy="targeted"))
    got = sorted((s["terrain_id"], s["cycle"]) for s in starts)
    assert got == [("B", 1), ("B", 2), ("B", 3), ("C", 0)]  # nothing from the successful episode A
    b2 = next(s for s in starts if (s["terrain_id"], s["cycle"]) == ("B", 2))
    assert b2["x"][0] == 2 and b2["foot_patch_index"] == {"L": 4, "R": 5}
    assert b2["foot_pos"]["L"][1] == 0.1  # cycle 2 swings the left foot: it is the swing foot
    dag = recovery_starts(eps, cy, AugmentConfig(strategy="dagger", dagger_max_starts=3))
    assert {s["terrain_id"] for s in dag} == {"A", "B", "C"} and len(dag) == 3 + 3 + 2
    assert recovery_starts(eps, cy, AugmentConfig(strategy="noise")) == []
    with pytest.raises(ConfigError, match="augment.cycles_before"):
        AugmentConfig(cycles_before=[0, 1])


def test_rejoin_needs_state_and_footstep_close_to_the_ground_truth():
    ref = {"cycles": {3: ([1.0, 0, 0.75, 0.3, 0, 0, 0, 0, 0], [1.2, 0.1, 0.0])}, "position": 0.03, "velocity": 0.1}
    row = {"cycle": 3, "success": True, "x_terminal": [1.01, 0, 0.75, 0.35, 0, 0, 1, 1, 1], "footstep": [1.2, 0.11, 0.0]}
    assert rejoined(row, ref)
    assert not rejoined(dict(row, footstep=[1.25, 0.1, 0.0]), ref)
    assert not rejoined(dict(row, x_terminal=[1.01, 0, 0.75, 0.5, 0, 0, 0, 0, 0]), ref)
    assert not rejoined(dict(row, cycle=4), ref) and not rejoined(dict(row, success=False), ref)


def test_recovery_rescue_replaces_the_ground_truths_resolves_in_recoveries_only():
    from pipeline.oracle.dagger import recovery_tasks

    start = {"terrain_id": "t", "cycle": 2, "x": [0.0] * 9, "foot_pos": {"L": [0, 0.1, 0], "R": [0, -0.1, 0]},
             "foot_patch_index": {"L": 2, "R": 3}}
    args = ([start], {"t": [{"terrain_id": "t"}]}, {"rhp": {"max_cycles": 10}, "solver": {"max_iter": 100}},
            {"method": "baseline", "prediction_steps": 3, "rescue": ["cold", "iterations_x3"]}, {"cycles": {}})
    gt_own = recovery_tasks(*args, AugmentConfig())[0].params
    none = recovery_tasks(*args, AugmentConfig(recovery_rescue=[]))[0].params
    cold = recovery_tasks(*args, AugmentConfig(recovery_rescue=["cold"]))[0].params
    assert gt_own["rhp"]["rescue"] == ["cold", "iterations_x3"]
    assert none["rhp"]["rescue"] == [] and cold["rhp"]["rescue"] == ["cold"]
    assert none["solver"] == gt_own["solver"] and none["rhp"]["max_cycles"] == gt_own["rhp"]["max_cycles"]
    with pytest.raises(ConfigError, match="augment.recovery_rescue"):
        AugmentConfig(recovery_rescue=["restart"])
    with pytest.raises(ConfigError, match="augment.recovery_rescue: duplicates"):
        AugmentConfig(recovery_rescue=["cold", "cold"])


UPSTREAM = ("terrains", "kinematics", "ground-truth", "oracle-dataset")  # augment's inputs


def test_augment_smoke_chain_adds_recoveries_of_failed_episodes_only(make_cfg, smoke_store):
    cfg = make_cfg(store=smoke_store)
    art = st.run_by_name("augment", cfg)
    it = art.read_table("iterations")
    assert it.iteration.tolist() == [1, 2]
    ds0 = st.store_of(cfg).load("oracle-dataset", art.manifest["inputs"]["oracle-dataset"]).read_table("dataset")
    ds = art.read_table("dataset")
    assert len(ds) == len(ds0) + it.points_added.sum() == it.dataset_rows.iloc[-1]
    new = ds[ds.origin == "augment-1"]
    lg = art.read_table("lg_episodes")
    rec = art.read_table("recoveries")
    failed = lg[(lg.iteration == 1) & ~lg.success]
    assert set(rec.terrain_id) <= set(failed.terrain_id)
    for r in rec.itertuples():  # each recovery starts 1-3 cycles before that episode's failure
        f = int(failed[failed.terrain_id == r.terrain_id].failure_cycle.iloc[0])
        assert 1 <= f - r.start_cycle <= 3
    assert set(new.terrain_id) <= set(rec.terrain_id)
    for fam in ("moderate", "large"):
        for ext in ("safetensors", "json"):
            assert (art.path / "final" / f"oracle_{fam}.{ext}").is_file()
            assert (art.path / "iter_2" / f"oracle_{fam}.{ext}").is_file()
    assert "Table 6" in art.file("table6.md").read_text()

    # lg-rollouts takes augment's train-terrain `lg` episodes of the final oracle: the same rows
    # as solving them again (timings apart)
    rollouts = ("lg_rollouts.split=train", "lg_rollouts.max_terrains_per_family=-1")
    reused = st.run_by_name("lg-rollouts", make_cfg(*rollouts, store=smoke_store))
    fresh = st.run_by_name("lg-rollouts", make_cfg(*rollouts, "lg_rollouts.reuse_augment=false", store=smoke_store))
    n_train = lg[lg.iteration == 1].terrain_id.nunique()
    assert reused.manifest["metrics"]["reused_augment_episodes"] == n_train > 0
    assert fresh.manifest["metrics"]["reused_augment_episodes"] == 0
    for name in ("episodes", "cycles", "trajectories"):
        a, b = reused.read_table(name), fresh.read_table(name)
        key = [c for c in ("method", "terrain_id", "cycle", "knot") if c in a.columns]
        a, b = a.sort_values(key).reset_index(drop=True), b.sort_values(key).reset_index(drop=True)
        assert list(a.columns) == list(b.columns) and len(a) == len(b) > 0
        compared = deterministic_columns(a.columns)
        assert "success" in compared or name == "trajectories"
        for c in compared:
            assert a[c].astype(str).tolist() == b[c].astype(str).tolist(), (name, c)


def test_lg_rollouts_every_iteration_scores_each_oracle_on_the_test_terrains(make_cfg, smoke_store):
    """Table 6 held out: every augmentation iteration's oracle on the same test terrains; the
    published iteration's rows are the stage's own lg test episodes, another iteration's are what
    an episode with that iteration's oracle gives."""
    from types import SimpleNamespace

    from pipeline.rhp.rollout import rollout_episode_task, shared_task_params

    # the smoke terrains plus one fixed large test terrain, the large family alone
    cfg = make_cfg("terrain.test_fraction=0", "+terrain.test_counts={large: 1}", "ground_truth.families=[large]",
                   "lg_rollouts.split=test", "lg_rollouts.methods=[lg]", "lg_rollouts.every_iteration=true",
                   "lg_rollouts.families=[large]", store=smoke_store)
    art = st.run_by_name("lg-rollouts", cfg)
    store = st.store_of(cfg)
    aug = store.load("augment", art.manifest["inputs"]["augment"])
    final = aug.manifest["metrics"]["final_oracle_iteration"]
    by, ep = art.read_table("by_iteration"), art.read_table("episodes")
    assert set(by.family) == set(ep.family) == {"large"} and set(ep.split) == {"test"}
    for fam, g in by.groupby("family"):
        assert sorted(g.iteration.unique()) == [1, 2]
        ids = [sorted(h.terrain_id) for _, h in g.groupby("iteration")]
        assert ids[0] == ids[1] == sorted(ep[ep.family == fam].terrain_id)
        pub = g[g.iteration == final[fam]].sort_values("terrain_id")
        mine = ep[ep.family == fam].sort_values("terrain_id")
        for c in ("terrain_id", "success", "cycles_succeeded"):
            assert pub[c].tolist() == mine[c].tolist(), (fam, c)
    # a non-published iteration re-solved by hand with its own oracle
    fam = "large"
    other = 3 - final[fam]
    row = by[(by.family == fam) & (by.iteration == other)].iloc[0]
    terrains = store.load("terrains", art.manifest["inputs"]["terrains"])
    patches = terrains.read_table("patches")
    ctx = SimpleNamespace(inputs={"kinematics": store.load("kinematics", art.manifest["inputs"]["kinematics"]),
                                  "terrains": terrains},
                          config={k: cfg[k] for k in ("rhp", "formulation", "solver")}, root_seed=int(cfg.seed))
    task = dict(shared_task_params(ctx), patches=patches[patches.terrain_id == row.terrain_id].to_dict("records"),
                method="lg", prediction_steps=0, oracle=str(aug.path / f"iter_{other}" / f"oracle_{fam}.safetensors"))
    got = rollout_episode_task(task)["episodes"][0]
    for c in deterministic_columns(by.columns):
        if c in got:
            assert str(got[c]) == str(getattr(row, c)), c
    md = art.file("by_iteration.md").read_text()
    assert "held-out" in md and md.count("(published)") == 1
    report = st.run_by_name("rhp-report", cfg).file("report.md").read_text()  # beside the train Table 6
    assert "## Incremental training of the oracle" in report and "## Incremental training on held-out" in report
    with pytest.raises(ConfigError, match="lg_rollouts.every_iteration"):
        st.run_by_name("lg-rollouts", make_cfg("lg_rollouts.split=train", "lg_rollouts.every_iteration=true",
                                               store=smoke_store))


def deterministic_columns(columns):
    """The columns no wall clock decides: timings, and the online flags (solve time < budget,
    ch. 7.1), which differ with machine load between two runs of the same cycles, are left out."""
    return [c for c in columns if c != "task_id" and "time" not in c and "online" not in c]


def test_deterministic_columns_leave_out_every_clock_decided_column():
    from pipeline.rhp.rollout import SCHEMAS
    kept = {n: set(deterministic_columns(s.names)) for n, s in SCHEMAS.items()}
    clocked = {"online", "cycles_online", "online_success", "window_online_success", "solve_time",
               "oracle_time", "total_solve_time", "median_solve_time"}
    for n, s in SCHEMAS.items():
        assert not kept[n] & clocked, n
    assert {"success", "cycles_succeeded", "x_terminal"} <= kept["episodes"] | kept["cycles"]


def test_killed_augment_resumes_at_its_iteration_and_shard(make_cfg, tmp_path, smoke_store):
    fresh = st.run_by_name("augment", make_cfg(store=smoke_store))  # uninterrupted (shared smoke store)
    store = tmp_path / "killed"
    for stage in UPSTREAM:  # the published inputs, copied (not part of the kill)
        shutil.copytree(smoke_store / stage, store / stage, ignore=shutil.ignore_patterns(".staging"))
    cfg = make_cfg(store=store)
    version = st.version_of("augment", cfg, st.registry())
    assert st.store_of(cfg).exists("oracle-dataset", st.version_of("oracle-dataset", cfg, st.registry()))
    shards = st.store_of(cfg).staging("augment", version) / "shards"
    cmd = [sys.executable, "-m", "pipeline", "run", "augment", "experiment=smoke", f"paths.artifacts={store}",
           "progress=false", "parallel.n_jobs=1"]
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    deadline = time.time() + 120
    while time.time() < deadline and not list((shards / "recovery_iter_1" / "_done").glob("*.json")):
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    n_rec = len(list((shards / "recovery_iter_1" / "_done").glob("*.json")))
    assert n_rec >= 1 and (shards / "oracle_iter_1" / "_done").exists()
    assert not st.store_of(cfg).exists("augment", version)
    resumed = st.run_by_name("augment", cfg)
    stats = resumed.manifest["tasks"]
    assert stats["lg_iter_1"]["ran"] == 0 and stats["lg_iter_1"]["reused"] == stats["lg_iter_1"]["tasks"]
    assert stats["recovery_iter_1"]["reused"] >= n_rec
    pd.testing.assert_frame_equal(resumed.read_table("iterations"), fresh.read_table("iterations"))
    # the killed run's recoveries were solved in another process: IPOPT / MUMPS agree with the
    # uninterrupted run to rounding there (1e-13 seen on a clean clone), not bit for bit
    fresh_rows, resumed_rows = fresh.read_table("dataset"), resumed.read_table("dataset")
    assert len(resumed_rows) == len(fresh_rows)
    np.testing.assert_allclose(np.stack(resumed_rows.outputs), np.stack(fresh_rows.outputs), rtol=1e-9, atol=1e-12)
