"""Artifact store and stage runner: atomic publish, cache hits, versions, integrity."""

import pytest

from pipeline import stage as st
from pipeline.__main__ import main as cli
from pipeline.artifacts.store import ArtifactError
from tests.toy_stages import counting_stage, run_counting


def test_second_run_is_a_cache_hit(make_cfg, capsys):
    cfg = make_cfg()
    a1 = st.run_by_name("terrains", cfg)
    mtime = (a1.path / "manifest.json").stat().st_mtime_ns
    a2 = st.run_by_name("terrains", cfg)
    assert a2.version == a1.version
    assert (a2.path / "manifest.json").stat().st_mtime_ns == mtime
    assert "cache hit" in capsys.readouterr().err
    m = a1.manifest
    for key in ("stage", "version", "created_at", "config", "inputs", "git", "packages", "root_seed",
                "files", "row_counts", "metrics"):
        assert key in m, key
    assert m["row_counts"]["patches.parquet"] == 4 * (2 + 6)
    assert m["packages"]["casadi"] == "3.8.2"
    assert (a1.path.parent / "LATEST").read_text().strip() == a1.version


def test_forced_run_recomputes(make_cfg):
    cfg = make_cfg()
    a1 = st.run_by_name("terrains", cfg)
    a2 = st.run_by_name("terrains", make_cfg("force=true"))
    assert a2.version == a1.version
    assert a2.manifest["created_at"] != a1.manifest["created_at"]


def test_changed_config_or_input_gives_new_version(make_cfg):
    base = run_counting(make_cfg(), n=3)
    other_seed = run_counting(make_cfg("seed=1"), n=3)
    changed_input = run_counting(make_cfg("terrain.n_steps=7"), n=3)
    assert len({base.version, other_seed.version, changed_input.version}) == 3
    assert base.manifest["inputs"]["terrains"] != changed_input.manifest["inputs"]["terrains"]
    # the same config still resolves to the first version
    assert run_counting(make_cfg(), n=3).version == base.version


def test_crash_before_publish_leaves_no_artifact(make_cfg):
    cfg = make_cfg()
    stage, _ = counting_stage(n=2)

    def crashing(ctx):
        (ctx.out_dir / "half.parquet").write_bytes(b"partial")
        raise RuntimeError("boom")

    with pytest.raises(RuntimeError, match="boom"):
        st.execute(stage, crashing, cfg)
    store = st.store_of(cfg)
    assert store.versions("toy-draws") == []
    assert store.latest("toy-draws") is None
    assert not store.exists("toy-draws", st.version_of(stage, cfg, st.registry()))


def test_flipped_byte_is_caught_by_verify_and_by_a_reader(make_cfg, tmp_path, capsys):
    cfg = make_cfg()
    art = st.run_by_name("terrains", cfg)
    assert cli(["verify", f"paths.artifacts={tmp_path / 'artifacts'}"]) == 0
    f = art.path / "patches.parquet"
    data = bytearray(f.read_bytes())
    data[len(data) // 2] ^= 0xFF
    f.write_bytes(bytes(data))
    capsys.readouterr()
    assert cli(["verify", f"paths.artifacts={tmp_path / 'artifacts'}"]) == 1
    out = capsys.readouterr().out
    assert "terrains" in out and "patches.parquet" in out and "sha256" in out
    with pytest.raises(ArtifactError, match="refusing input terrains"):
        run_counting(cfg, n=2)


def test_missing_file_is_named_by_verify(make_cfg, tmp_path, capsys):
    art = st.run_by_name("terrains", make_cfg())
    (art.path / "terrains.png").unlink()
    assert cli(["verify", f"paths.artifacts={tmp_path / 'artifacts'}"]) == 1
    assert "terrains.png: missing" in capsys.readouterr().out


def test_missing_input_is_produced_first(make_cfg):
    art = run_counting(make_cfg(), n=2)
    store = st.store_of(make_cfg())
    assert store.exists("terrains", art.manifest["inputs"]["terrains"])
    assert art.metrics["n_patches_in"] == 4 * 8


def test_show_lists_versions(make_cfg, tmp_path, capsys):
    st.run_by_name("terrains", make_cfg())
    assert cli(["show", "terrains", "experiment=smoke", f"paths.artifacts={tmp_path / 'artifacts'}"]) == 0
    out = capsys.readouterr().out
    assert "published" in out and "LATEST" in out


def test_latest_has_one_reader_with_each_callers_error(tmp_path):
    """The store and the planner's release resolution read LATEST through the one reader
    (pipeline.artifacts.latest): a bare version id is read alike, a path is refused by each with
    its own error type, naming the file."""
    from pipeline.artifacts.store import ArtifactError, ArtifactStore
    from pipeline.planner.release import ReleaseError, latest_version_folder

    store = ArtifactStore(tmp_path)
    (tmp_path / "publish" / "abc123").mkdir(parents=True)
    (tmp_path / "publish" / "LATEST").write_text("abc123\n")
    assert store.latest("publish") == "abc123"
    assert latest_version_folder(tmp_path / "publish") == tmp_path / "publish" / "abc123"
    (tmp_path / "publish" / "LATEST").write_text("../abc123")
    for call, err in ((lambda: store.latest("publish"), ArtifactError),
                      (lambda: latest_version_folder(tmp_path / "publish"), ReleaseError)):
        with pytest.raises(err, match="bare version id") as e:
            call()
        assert str(tmp_path / "publish" / "LATEST") in str(e.value)
