"""Cluster batch runs through hydra-submitit-launcher (submitit's local executor here)."""
import subprocess
import sys

import pandas as pd

from pipeline import stage as st
from pipeline.cluster import main as cluster_main
from pipeline.parallel import Task, partition_tasks

SMOKE = ["experiment=smoke", "progress=false", "parallel.n_jobs=1", "terrain.counts={moderate:3,large:3}"]


def test_partitions_cover_every_task_once_and_keep_affinity_keys_whole():
    tasks = [Task(f"{k}{i}", {}, cost=c, affinity=k) for k, c, m in [("a", 1, 6), ("b", 2, 3), ("c", 1, 1)]
             for i in range(m)]
    for n in (1, 2, 3, 5, 8):
        parts = [partition_tasks(tasks, i, n) for i in range(n)]
        assert sorted(t.task_id for p in parts for t in p) == sorted(t.task_id for t in tasks)
        for k in "abc":  # no more jobs than keys: every key in one job; else a key spans few jobs
            holders = sum(any(t.affinity == k for t in p) for p in parts)
            share = n * {"a": 6, "b": 6, "c": 1}[k] / 13  # its cost's share of the jobs
            assert holders == 1 if n <= 3 else 1 <= holders <= share + 1
    assert [len({t.affinity for t in p}) for p in (partition_tasks(tasks, i, 3) for i in range(3))] == [1, 1, 1]


def test_submitit_local_partitions_then_collect_equal_a_single_run(tmp_path, make_cfg):
    single = st.run_by_name("terrains", make_cfg("terrain.counts={moderate:3,large:3}", store=tmp_path / "one"))
    store = tmp_path / "cl"
    cfg = make_cfg("terrain.counts={moderate:3,large:3}", store=store)
    # a job of the array that was killed before it finished: partitions 0 and 2 ran, 1 did not;
    # and partition 0's last task was killed between its shard and its _done marker
    for i in (0, 2):
        assert st.run_by_name("terrains", make_cfg("terrain.counts={moderate:3,large:3}",
                                                   f"parallel.partition={i}/3", store=store)) is None
    version = st.version_of("terrains", cfg, st.registry())
    shards = st.store_of(cfg).staging("terrains", version) / "shards" / "tasks"
    done = sorted((shards / "_done").glob("*.json"))
    assert len(done) == 4
    done[0].unlink()
    kept = {p.name: p.stat().st_mtime_ns for p in (shards / "patches").glob("*.parquet")
            if (shards / "_done" / f"{p.stem}.json").exists()}

    rc = cluster_main(["submit", "terrains", "3", "launcher=local", f"paths.artifacts={store}", *SMOKE])
    assert rc == 0
    art = st.store_of(cfg).load("terrains", version, verify=True)
    assert art.manifest["tasks"]["tasks"] == {"tasks": 6, "reused": 6, "ran": 0, "failed": 0}  # collect ran none
    pd.testing.assert_frame_equal(art.read_table("patches"), single.read_table("patches"))
    logs = "".join(p.read_text() for p in (store / ".cluster" / "terrains").rglob("*.err"))
    # the two finished partitions redid nothing, the killed one ran its task(s) and partition 0 its lost one
    assert "0 ran, 3 already done" not in logs
    assert logs.count("ran,") == 3
    for name, mtime in kept.items():  # finished shards were not rewritten
        assert not (shards.exists()) or (shards / "patches" / name).stat().st_mtime_ns == mtime

    out = subprocess.run([sys.executable, "-m", "pipeline.cluster", "submit", "terrains", "3", "dry_run=true",
                          f"paths.artifacts={store}", *SMOKE], capture_output=True, text=True)
    assert out.returncode == 0 and "[part]" in out.stdout and "hydra/launcher=slurm" in out.stdout
    assert "terrains       published" in out.stdout


def test_bad_cluster_arguments_fail_before_submitting(tmp_path, capsys):
    assert cluster_main(["submit", "nope", "3", f"paths.artifacts={tmp_path}"]) == 2
    assert cluster_main(["submit", "terrains", "0", f"paths.artifacts={tmp_path}"]) == 2
    assert cluster_main(["submit", "terrains", "2", "launcher=pbs", f"paths.artifacts={tmp_path}"]) == 2
    assert cluster_main(["submit", "terrains", "2", "terrain.n_steps=nan", f"paths.artifacts={tmp_path}"]) == 2
    assert "terrain.n_steps" in capsys.readouterr().err
    assert not (tmp_path / ".cluster").exists()
