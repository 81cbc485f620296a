"""Shard helper: stable seeds, recorded failures, resume after kill -9."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pipeline import stage as st
from pipeline.parallel import StageFailure, Task, map_shards, task_seed
from tests.toy_stages import DRAW_SCHEMA, counting_stage, draw_task, run_counting

REPO = Path(__file__).resolve().parent.parent


def test_task_seed_depends_on_id_not_order():
    a = np.random.default_rng(task_seed(0, "s", "t1")).uniform()
    b = np.random.default_rng(task_seed(0, "s", "t1")).uniform()
    c = np.random.default_rng(task_seed(0, "s", "t2")).uniform()
    d = np.random.default_rng(task_seed(1, "s", "t1")).uniform()
    assert a == b and len({a, c, d}) == 3


def test_failures_are_recorded_and_others_go_on(tmp_path):
    tasks = [Task(f"t{i}", {"i": i, "sleep": 0.0, "fail": i == 2}) for i in range(5)]
    res = map_shards(draw_task, tasks, tmp_path, {"draws": DRAW_SCHEMA}, root_seed=0, stage="x",
                     n_jobs=1, max_failure_fraction=0.5, progress=False)
    assert res.n_ran == 4 and res.n_failed == 1
    assert res.failures[0]["task_id"] == "t2" and res.failures[0]["exception"] == "RuntimeError"
    with pytest.raises(StageFailure, match="1/5 tasks failed"):
        map_shards(draw_task, tasks, tmp_path / "b", {"draws": DRAW_SCHEMA}, root_seed=0, stage="x",
                   n_jobs=1, max_failure_fraction=0.0, progress=False)


def test_failure_table_is_published(make_cfg):
    art = run_counting(make_cfg("parallel.max_failure_fraction=0.5"), n=4, fail=(1,))
    fails = art.read_table("failures")
    assert list(fails.task_id) == ["t001"]
    assert "asked to fail" in fails.message.iloc[0]
    assert len(art.read_table("draws")) == 3


def test_parallel_equals_serial(make_cfg, tmp_path):
    serial = run_counting(make_cfg(store=tmp_path / "a"), n=6).read_table("draws")
    par = run_counting(make_cfg("parallel.n_jobs=2", store=tmp_path / "b"), n=6).read_table("draws")
    pd.testing.assert_frame_equal(serial.drop(columns="pid"), par.drop(columns="pid"))
    assert par.pid.nunique() >= 1


KILL_SCRIPT = """
import sys
from pipeline.config import compose
from tests.toy_stages import run_counting
cfg = compose(["experiment=smoke", "paths.artifacts=" + sys.argv[1], "progress=false", "parallel.n_jobs=1"])
run_counting(cfg, n=12, sleep=0.15)
"""


def test_killed_stage_resumes_and_only_runs_missing_tasks(make_cfg, tmp_path):
    store_dir = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-c", KILL_SCRIPT, str(store_dir)], cwd=REPO,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    cfg = make_cfg(store=store_dir)
    stage, _ = counting_stage(n=12, sleep=0.15)
    version = st.version_of(stage, cfg, st.registry())
    done_dir = st.store_of(cfg).staging("toy-draws", version) / "shards" / "tasks" / "_done"
    deadline = time.time() + 60
    while time.time() < deadline and len(list(done_dir.glob("*.json"))) < 4:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    n_done = len(list(done_dir.glob("*.json")))
    assert 4 <= n_done < 12, n_done
    assert not st.store_of(cfg).exists("toy-draws", version)  # nothing half-published

    resumed = run_counting(cfg, n=12, sleep=0.15)
    stats = resumed.manifest["tasks"]["tasks"]
    assert stats["reused"] == n_done and stats["ran"] == 12 - n_done and stats["failed"] == 0

    fresh = run_counting(make_cfg(store=tmp_path / "fresh"), n=12, sleep=0.0)
    a, b = resumed.read_table("draws"), fresh.read_table("draws")
    pd.testing.assert_frame_equal(a.drop(columns="pid"), b.drop(columns="pid"))
    assert a.i.tolist() == list(range(12))


def test_partitioned_runs_then_final_publish(make_cfg, tmp_path):
    """Cluster mode: array jobs i/n fill the shared staging folder, a final run publishes."""
    cfg0 = make_cfg(store=tmp_path / "p")
    st.run_by_name("terrains", cfg0)  # inputs are published first
    for i in range(3):
        assert run_counting(make_cfg(f"parallel.partition={i}/3", store=tmp_path / "p"), n=7) is None
    stage, _ = counting_stage(n=7)
    assert not st.store_of(cfg0).exists("toy-draws", st.version_of(stage, cfg0, st.registry()))
    art = run_counting(cfg0, n=7)
    assert art.manifest["tasks"]["tasks"] == {"tasks": 7, "reused": 7, "ran": 0, "failed": 0}
    fresh = run_counting(make_cfg(store=tmp_path / "q"), n=7)
    pd.testing.assert_frame_equal(art.read_table("draws").drop(columns="pid"),
                                  fresh.read_table("draws").drop(columns="pid"))


def test_partition_value_is_checked(make_cfg):
    from pipeline.config import ConfigError

    with pytest.raises(ConfigError, match="parallel.partition"):
        run_counting(make_cfg("parallel.partition=3/3"), n=2)


def test_longest_tasks_are_dispatched_first_and_tables_keep_task_order(tmp_path):
    tasks = [Task(f"t{i}", {"i": i, "sleep": 0.0, "fail": False}, cost=c) for i, c in enumerate([1.0, 3.0, 2.0, 3.0])]
    res = map_shards(draw_task, tasks, tmp_path, {"draws": DRAW_SCHEMA}, root_seed=0, stage="x",
                     n_jobs=1, progress=False)
    assert res.ran_ids == ["t1", "t3", "t2", "t0"]  # by cost, ties in task order
    from pipeline.parallel import collect_table
    table = collect_table(tmp_path, "draws", DRAW_SCHEMA, [t.task_id for t in tasks]).to_pandas()
    assert list(dict.fromkeys(table.task_id)) == ["t0", "t1", "t2", "t3"]


def test_choose_affinity_keeps_its_key_then_warm_then_free_then_joins():
    from pipeline.parallel import choose_affinity

    rem = {"a": 3.0, "b": 5.0, "c": 4.0}
    assert choose_affinity(rem, held=set(), active_elsewhere=set(), current="a") == "a"  # keep
    assert choose_affinity(rem, held={"a"}, active_elsewhere=set(), current=None) == "a"  # warm cache
    assert choose_affinity(rem, held=set(), active_elsewhere={"b"}, current=None) == "c"  # free, costliest
    assert choose_affinity(rem, held=set(), active_elsewhere={"a", "b", "c"}, current=None) == "b"  # join
    assert choose_affinity({}, held={"a"}, active_elsewhere=set(), current="a") is None


def test_one_worker_runs_tasks_key_by_key(tmp_path):
    # keys by total cost (kB 4 > kA 2), tasks by cost within a key: a worker stays on one key
    spec = [("a1", 1.0, "kA-order"), ("b1", 3.0, "kB-order"), ("a2", 1.0, "kA-order"), ("b2", 1.0, "kB-order")]
    tasks = [Task(t, {"i": i, "sleep": 0.0, "fail": False}, cost=c, affinity=k) for i, (t, c, k) in enumerate(spec)]
    res = map_shards(draw_task, tasks, tmp_path, {"draws": DRAW_SCHEMA}, root_seed=0, stage="x",
                     n_jobs=1, progress=False)
    assert res.ran_ids == ["b1", "b2", "a1", "a2"]
    assert not any((tmp_path / "_claims").iterdir())  # this call's claims are cleaned up


def test_two_workers_with_affinity_run_every_task_once(tmp_path):
    from pipeline.parallel import collect_table

    tasks = [Task(f"t{i}", {"i": i, "sleep": 0.05, "fail": i == 5}, affinity=f"key{i % 3}") for i in range(9)]
    kw = dict(root_seed=0, stage="x", progress=False, max_failure_fraction=0.5)
    par = map_shards(draw_task, tasks, tmp_path / "p", {"draws": DRAW_SCHEMA}, n_jobs=2, **kw)
    ser = map_shards(draw_task, tasks, tmp_path / "s", {"draws": DRAW_SCHEMA}, n_jobs=1, **kw)
    assert par.n_ran == 8 and [f["task_id"] for f in par.failures] == ["t5"]
    assert sorted(par.ran_ids) == sorted(ser.ran_ids)
    ids = [t.task_id for t in tasks]
    a = collect_table(tmp_path / "p", "draws", DRAW_SCHEMA, ids).to_pandas()
    b = collect_table(tmp_path / "s", "draws", DRAW_SCHEMA, ids).to_pandas()
    pd.testing.assert_frame_equal(a.drop(columns="pid"), b.drop(columns="pid"))
