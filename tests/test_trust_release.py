"""Releases trust nothing a hash does not cover: LATEST, names that become paths, lineage, values.
Each forgery re-hashes the release (and its store manifest) consistently, as a forger with write
access to the publish artifact would; every one is a ReleaseError naming the file."""
import os
import shutil
import stat

import pytest

from benchmarks import chaos
from pipeline.planner import Planner, ReleaseError


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    root = tmp_path_factory.mktemp("trust-release") / "store"
    rel = chaos.synthetic_release_store(root)
    return root, rel


@pytest.mark.parametrize("name", sorted(chaos.FORGERIES))
def test_consistent_forgery_is_refused_naming_the_file(base, tmp_path, name):
    root0, rel0 = base
    root = tmp_path / "store"
    shutil.copytree(root0, root)
    rel = root / rel0.relative_to(root0)
    chaos.FORGERIES[name](rel, root)
    if not name.startswith("latest_"):
        chaos.rehash(rel)
    with pytest.raises(ReleaseError) as e:
        Planner.load(root)
    assert str(root) in str(e.value)


def test_untouched_release_loads_from_its_store_and_as_a_copy(base, tmp_path):
    root, rel = base
    p = Planner.load(root)
    assert p.folder == rel and p.oracle is not None
    copy = tmp_path / "copy"
    shutil.copytree(rel, copy)  # outside the store no upstream manifest is present: still loads
    assert Planner.load(copy).name == "synthetic"


def test_a_rehashed_release_whose_store_manifest_was_not_updated_is_refused(base, tmp_path):
    root0, rel0 = base
    root = tmp_path / "store"
    shutil.copytree(root0, root)
    rel = root / rel0.relative_to(root0)
    (rel / "README.md").write_text("# changed\n")
    chaos.rehash(rel, store_too=False)
    with pytest.raises(ReleaseError, match="re-hashed or replaced after publishing"):
        Planner.load(root)


def test_release_files_follow_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        rel = chaos.synthetic_release_store(tmp_path / "store")
    finally:
        os.umask(old)
    modes = {p.relative_to(rel).as_posix(): stat.S_IMODE(p.stat().st_mode) for p in rel.rglob("*")}
    assert modes["manifest.json"] == 0o644 and modes["oracle/oracle_moderate.safetensors"] == 0o644
    assert all(m == (0o755 if (rel / n).is_dir() else 0o644) for n, m in modes.items()), modes
