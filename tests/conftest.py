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


@pytest.fixture(scope="session")
def smoke_store(tmp_path_factory):
    """One smoke artifact store per test worker for the modules that only build and read the smoke
    chain (augment, publish, rhp-report): a stage another module already ran is a cache hit there.
    A test that corrupts, forces or counts versions keeps its own store (make_cfg)."""
    return tmp_path_factory.mktemp("smoke") / "artifacts"
