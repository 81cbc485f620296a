"""Reliability defects found by running the smoke configs as a new user would.

Each test failed before its fix: a bad setting that exited 0 with real-looking results, a cache
hit or a resume that trusted damaged bytes, a store-wide traceback from one bad file, files other
users could not read, a traceback where one line naming the key or path was due.
"""
import errno
import os
import stat

import pytest

from pipeline import stage as st
from pipeline.__main__ import main as cli
from pipeline.artifacts.store import ArtifactError
from pipeline.checks import check_range
from pipeline.config import ConfigError
from pipeline.parallel import StageFailure
from tests.toy_stages import counting_stage, run_counting


def _flip(path, at=None):
    b = bytearray(path.read_bytes())
    b[len(b) // 2 if at is None else at] ^= 0x01
    path.write_bytes(bytes(b))


# --- 1. bad settings that exited 0 ---------------------------------------------------------------
@pytest.mark.parametrize("value", [float("nan"), float("inf"), float("-inf")])
def test_check_range_rejects_non_finite_numbers(value):
    for kw in ({"lo": 0.0}, {"hi": 1.0}, {"lo": 0.0, "hi": 1.0}, {}):
        with pytest.raises(ConfigError, match=r"x\.y: got .*finite"):
            check_range("x.y", value, **kw)


@pytest.mark.parametrize("override, key", [
    ("formulation.mu=nan", "formulation.mu"),
    ("rhp.initial_com=[0,0,nan]", "rhp.initial_com"),
    ("gait_search.verify_tol=-1", "gait_search.verify_tol"),
    ("gait_tasks.speed_max=nan", "gait_tasks.speed_max"),
    ("terrain.patch_length=inf", "terrain.patch_length"),
    ("terrain.init_x_max=inf", "terrain.init_x_max"),
    ("solver.tol=nan", "solver.tol"),
    ("parallel.max_failure_fraction=nan", "parallel.max_failure_fraction"),
    ("rhp.initial_com=[0,0]", "rhp.initial_com"),
    ("terrain.counts={moderate:0,large:0}", "terrain.counts"),
    ("gait_tasks.slopes_deg=[0.0,0.0]", "gait_tasks.slopes_deg"),
    ("gait_tasks.objectives=[J1,J1]", "gait_tasks.objectives"),
    ("force=maybe", "force"),
    ("force=no", "force"),
    ("force='false'", "force"),
    ("progress=yes", "progress"),
    ("seed=true", "seed"),
    ("verify=slow", "verify"),
    ("paths.artifacts=", "paths.artifacts"),
])
def test_bad_settings_fail_before_work_naming_the_key(make_cfg, override, key):
    cfg = make_cfg(override)
    with pytest.raises(ConfigError) as e:
        st.run_all(cfg)
    assert key in str(e.value)
    if override != "paths.artifacts=":
        assert st.store_of(cfg).stages() == []  # nothing ran


def test_misspelt_solver_option_is_rejected_before_work(make_cfg):
    cfg = make_cfg("+solver.extra.bogus_option=1")
    with pytest.raises(ConfigError, match=r"solver\.extra\.bogus_option.*IPOPT"):
        st.run_all(cfg)
    with pytest.raises(ConfigError, match=r"solver\.extra\.mu_strategy.*adaptive"):
        st.run_all(make_cfg("+solver.extra.mu_strategy=sideways"))
    st.validate(make_cfg("+solver.extra.mu_strategy=adaptive"), [st.registry()["rollouts"].STAGE])


def test_a_stage_that_produced_no_rows_fails(make_cfg):
    stage, compute = counting_stage(n=0)
    with pytest.raises(StageFailure, match="no rows"):
        st.execute(stage, compute, make_cfg())
    assert not st.store_of(make_cfg()).versions("toy-draws")


def test_a_stage_whose_every_task_failed_fails_whatever_the_allowed_fraction(make_cfg):
    with pytest.raises(StageFailure, match="3/3 tasks failed"):
        run_counting(make_cfg("parallel.max_failure_fraction=1.0"), n=3, fail=(0, 1, 2))


# --- 2. a cache hit verifies ---------------------------------------------------------------------
def test_cache_hit_verifies_sha256_unless_fast(make_cfg, capsys):
    art = st.run_by_name("terrains", make_cfg())
    _flip(art.path / "patches.parquet")
    with pytest.raises(ArtifactError, match=r"terrains/.*patches\.parquet.*sha256.*force=true"):
        st.run_by_name("terrains", make_cfg())
    assert st.run_by_name("terrains", make_cfg("verify=fast")).version == art.version  # size only
    with open(art.path / "patches.parquet", "ab") as f:
        f.write(b"x")
    with pytest.raises(ArtifactError, match="size"):
        st.run_by_name("terrains", make_cfg("verify=fast"))
    fixed = st.run_by_name("terrains", make_cfg("force=true"))
    assert fixed.version == art.version and st.store_of(make_cfg()).verify(fixed) == []


# --- 3. one truncated manifest -------------------------------------------------------------------
def test_truncated_manifest_is_named_skipped_and_verify_exits_1(make_cfg, tmp_path, capsys):
    store = tmp_path / "artifacts"
    tasks = st.run_by_name("gait-tasks", make_cfg())
    terr = st.run_by_name("terrains", make_cfg())
    m = terr.path / "manifest.json"
    m.write_text(m.read_text()[:40])
    capsys.readouterr()
    assert cli(["verify", f"paths.artifacts={store}"]) == 1
    out = capsys.readouterr().out
    assert str(m) in out or f"terrains/{terr.version}/manifest.json" in out
    assert cli(["show", f"paths.artifacts={store}", "experiment=smoke"]) == 0
    cap = capsys.readouterr()
    assert tasks.version in cap.out and "manifest.json" in cap.err
    with pytest.raises(ArtifactError, match=r"manifest\.json"):  # the broken version itself
        st.run_by_name("terrains", make_cfg())
    assert st.run_by_name("gait-tasks", make_cfg()).version == tasks.version  # the rest goes on
    assert st.run_by_name("terrains", make_cfg("force=true")).version == terr.version


# --- 4. damaged finished shards heal on resume ---------------------------------------------------
def _half_run(make_cfg, n=6):
    """A run whose last task fails: its finished shards stay in the staging folder."""
    with pytest.raises(StageFailure):
        run_counting(make_cfg(), n=n, fail=(n - 1,))
    store = st.store_of(make_cfg())
    (staging,) = (store.stage_dir("toy-draws") / ".staging").iterdir()
    return staging / "shards" / "tasks"


@pytest.mark.parametrize("damage", ["flip", "truncate", "delete"])
def test_damaged_finished_shard_is_rerun(make_cfg, damage, capsys):
    shards = _half_run(make_cfg)
    victim = shards / "draws" / "t001.parquet"
    if damage == "flip":
        _flip(victim)
    elif damage == "truncate":
        victim.write_bytes(victim.read_bytes()[:20])
    else:
        victim.unlink()
    capsys.readouterr()
    art = run_counting(make_cfg(), n=6)
    assert art.manifest["tasks"]["tasks"]["reused"] == 4 and art.manifest["tasks"]["tasks"]["ran"] == 2
    assert "t001" in capsys.readouterr().err  # named as re-run
    assert sorted(art.read_table("draws").i) == list(range(6))


def test_shards_are_fsynced_before_their_done_marker(make_cfg, monkeypatch):
    from pipeline import parallel

    order = []
    real = os.fsync
    monkeypatch.setattr(parallel.os, "fsync", lambda fd: (order.append(os.readlink(f"/proc/self/fd/{fd}")), real(fd))[1])
    run_counting(make_cfg(), n=1)
    shard = [i for i, p in enumerate(order) if p.endswith(".tmp") and "draws" in p]
    done = [i for i, p in enumerate(order) if "_done" in p and "toy-draws" in p]
    assert shard and done and shard[0] < done[0]


def test_resume_message_only_when_shards_are_done(make_cfg, capsys):
    stage, compute = counting_stage(n=2, fail=(0, 1))
    with pytest.raises(StageFailure):
        st.execute(stage, compute, make_cfg())
    capsys.readouterr()
    with pytest.raises(StageFailure):
        st.execute(stage, compute, make_cfg())
    assert "resuming" not in capsys.readouterr().err


# --- 5. the umask is respected ---------------------------------------------------------------------
def test_manifest_and_latest_follow_the_umask(make_cfg):
    old = os.umask(0o022)
    try:
        art = st.run_by_name("terrains", make_cfg())
    finally:
        os.umask(old)
    for f in (art.path / "manifest.json", art.path.parent / "LATEST", art.path / "patches.parquet"):
        assert stat.S_IMODE(f.stat().st_mode) == 0o644, f


# --- 6. verify on a store that is not there --------------------------------------------------------
def test_verify_of_a_missing_or_invalid_store_fails(tmp_path, capsys):
    assert cli(["verify", f"paths.artifacts={tmp_path / 'nope'}"]) == 2
    assert "nope" in capsys.readouterr().err
    f = tmp_path / "file"
    f.write_text("x")
    assert cli(["verify", f"paths.artifacts={f}/x"]) == 2
    assert cli(["verify", "paths.artifacts="]) == 2
    assert "paths.artifacts" in capsys.readouterr().err


# --- 7. one line instead of a traceback ------------------------------------------------------------
def test_os_errors_name_the_path(tmp_path, capsys, monkeypatch):
    f = tmp_path / "file"
    f.write_text("x")
    assert cli(["run", "gait-tasks", "experiment=smoke", "progress=false", f"paths.artifacts={f}/store"]) == 2
    err = capsys.readouterr().err
    assert str(f) in err and "paths.artifacts" in err and "Traceback" not in err

    import pyarrow.parquet as pqm

    def full(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device", str(tmp_path / "s"))

    monkeypatch.setattr(pqm, "write_table", full)
    assert cli(["run", "gait-tasks", "experiment=smoke", "progress=false", f"paths.artifacts={tmp_path}/s"]) == 2
    err = capsys.readouterr().err
    assert "No space left" in err and "paths.artifacts" in err


def test_duplicate_run_entries_and_unmatched_families_fail_before_inputs(make_cfg):
    run = "{method: baseline, prediction_steps: 1, families: [moderate]}"
    for override, key in [
        (f"rollouts.runs=[{run},{run}]", "rollouts.runs[1]"),
        ("rollouts.runs=[{method: baseline, prediction_steps: 1, families: []}]", "rollouts.runs[0].families"),
        ("rollouts.runs=[{method: baseline, prediction_steps: 1, families: [flat]}]", "rollouts.runs[0].families"),
        ("rollouts.runs=[{method: baseline, prediction_steps: 1, familes: [moderate]}]", "rollouts.runs[0].familes"),
    ]:
        cfg = make_cfg(override)
        with pytest.raises(ConfigError) as e:
            st.run_by_name("rollouts", cfg)
        assert key in str(e.value), (override, str(e.value))
        assert st.store_of(cfg).stages() == []  # no input was built
    with pytest.raises(ConfigError, match=r"'method', 'prediction_steps', 'families'"):
        st.run_by_name("rollouts", make_cfg(
            "rollouts.runs=[{method: baseline, prediction_steps: 1, familes: [moderate]}]"))
    with pytest.raises(ConfigError, match=r"rollouts.split.*test"):
        st.run_by_name("rollouts", make_cfg("rollouts.split=test", "terrain.test_fraction=0.0"))


# --- 11. minor -------------------------------------------------------------------------------------
def test_dict_override_replaces_instead_of_merging(make_cfg):
    from pipeline.terrain import TerrainConfig
    from pipeline.config import section

    t = section(make_cfg("terrain.counts={moderate:3}"), "terrain", TerrainConfig)
    assert t.counts == {"moderate": 3}
    t = section(make_cfg("terrain=flat", "terrain.counts={flat:2}"), "terrain", TerrainConfig)
    assert t.counts == {"flat": 2}  # the dataclass default {moderate: 10} is not merged in
    with pytest.raises(ConfigError, match="terrain.counts"):
        section(make_cfg("terrain.counts={}"), "terrain", TerrainConfig)


def test_override_merge_errors_give_the_reason(tmp_path, capsys):
    assert cli(["run", "terrains", f"paths.artifacts={tmp_path}", "terrain.counts=[1,2]"]) == 2
    err = capsys.readouterr().err
    assert "terrain.counts" in err and len(err.strip()) > len("error: Error merging override terrain.counts=[1,2]")


# --- concurrent runs on one store ------------------------------------------------------------------
def test_concurrent_runs_of_the_same_and_other_stages_stay_consistent(tmp_path):
    import subprocess
    import sys
    import time

    args = ["experiment=smoke", "progress=false", "parallel.n_jobs=1", f"paths.artifacts={tmp_path}",
            "terrain.counts={moderate:15,large:15}"]
    run = lambda stage: subprocess.Popen([sys.executable, "-m", "pipeline", "run", stage, *args],  # noqa: E731
                                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    first = run("terrains")
    time.sleep(1.0)
    same, other = run("terrains"), run("gait-tasks")
    outs = [(lambda o: (p.returncode, o))(p.communicate()) for p in (first, same, other)]
    assert outs[0][0] == 0 and outs[2][0] == 0
    rc, (_, err) = outs[1]
    assert rc == 0 or (rc == 2 and "being produced by another process" in err), err
    assert cli(["verify", f"paths.artifacts={tmp_path}"]) == 0
