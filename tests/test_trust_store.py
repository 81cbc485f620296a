"""Store manifests check themselves and every file present; a reader racing a forced republish
never reports a healthy version as damaged; published files follow the umask."""
import json
import os
import stat

from benchmarks import chaos, chaos_release
from pipeline import stage as st
from pipeline.artifacts.store import ArtifactStore, manifest_sha256


def _drop_entry(art, name, rehash):
    m = json.loads((art.path / "manifest.json").read_text())
    del m["files"][name]
    if rehash:
        m["manifest_sha256"] = manifest_sha256(m)
    (art.path / "manifest.json").write_text(json.dumps(m))


def test_a_dropped_manifest_entry_leaves_a_foreign_file_that_verify_and_a_cache_hit_report(make_cfg):
    art = st.run_by_name("terrains", make_cfg())
    _drop_entry(art, "terrains.png", rehash=True)  # consistent: the manifest's own hash updated
    (art.path / "terrains.png").write_bytes(b"damaged")
    problems = st.verify_store(st.store_of(make_cfg()))
    assert any("terrains.png: foreign file" in p for p in problems), problems
    try:
        st.run_by_name("terrains", make_cfg())
        raise AssertionError("the cache hit passed")
    except st.ArtifactError as e:
        assert "terrains.png: foreign file" in str(e)


def test_a_manifest_edited_without_its_own_hash_is_reported(make_cfg):
    art = st.run_by_name("terrains", make_cfg())
    _drop_entry(art, "terrains.png", rehash=False)
    problems = st.verify_store(st.store_of(make_cfg()))
    assert any("manifest.json: changed since it was published" in p for p in problems), problems


def test_a_file_added_to_a_published_artifact_is_reported(make_cfg):
    art = st.run_by_name("terrains", make_cfg())
    (art.path / "extra.txt").write_text("x")
    assert st.store_of(make_cfg()).verify(art) == [f"terrains/{art.version}/extra.txt: foreign file (not in the manifest)"]


def test_reader_racing_a_forced_republish_sees_no_false_corruption(tmp_path):
    res = chaos.reader_race(tmp_path, n_loads=1500)
    assert res["loads"] > 0 and res["false_corruption_reports"] == 0, res["examples"]


def test_published_files_follow_the_umask(tmp_path):
    store = ArtifactStore(tmp_path / "s")
    old = os.umask(0o022)
    try:
        def private(path):  # as mkstemp / safetensors write: 0600
            path.write_bytes(b"x")
            os.chmod(path, 0o600)
        art = chaos_release.publish_files(store, "x", "v1", {"a/b.bin": private})
    finally:
        os.umask(old)
    assert stat.S_IMODE((art.path / "a" / "b.bin").stat().st_mode) == 0o644
    assert stat.S_IMODE((art.path / "a").stat().st_mode) == 0o755


def test_a_store_latest_that_is_a_path_is_reported(make_cfg):
    art = st.run_by_name("terrains", make_cfg())
    (art.path.parent / "LATEST").write_text("../gait-tasks/" + art.version)
    problems = st.verify_store(st.store_of(make_cfg()))
    assert any("LATEST" in p and "bare version id" in p for p in problems), problems


def test_an_old_format_artifact_with_a_nested_manifest_still_verifies(tmp_path):
    store = ArtifactStore(tmp_path / "s")
    art = chaos_release.publish_files(store, "x", "v1", {"release/manifest.json": b"{}", "a.bin": b"x"})
    assert "release/manifest.json" in art.manifest["files"] and store.verify(art) == []
    m = json.loads((art.path / "manifest.json").read_text())  # as written before 2026-12-23
    del m["manifest_sha256"], m["files"]["release/manifest.json"]
    (art.path / "manifest.json").write_text(json.dumps(m))
    assert store.verify(store.load("x", "v1")) == []
