import pytest

from pipeline.config import compose


@pytest.fixture
def make_cfg(tmp_path):
    """Compose the smoke config with the artifact store under tmp_path."""
    def _make(*overrides, store=None):
        root = store or (tmp_path / "artifacts")
        return compose(["experiment=smoke", f"paths.artifacts={root}", "progress=false",
                        "parallel.n_jobs=1", *overrides])
    return _make
