"""bench-rhp's default oracle: the final oracles of the store's LATEST augment artifact."""
import pytest

from benchmarks.rhp import default_oracle_dir


def test_default_oracle_dir_reads_the_stores_latest_augment(tmp_path):
    assert default_oracle_dir(tmp_path) is None  # no augment artifact
    (tmp_path / "augment" / "v1" / "final").mkdir(parents=True)
    (tmp_path / "augment" / "LATEST").write_text("v1\n")
    assert default_oracle_dir(tmp_path) == tmp_path / "augment" / "v1" / "final"
    (tmp_path / "augment" / "LATEST").write_text("../../etc\n")
    with pytest.raises(ValueError, match="bare version id"):
        default_oracle_dir(tmp_path)

