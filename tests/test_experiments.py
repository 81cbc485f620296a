"""The experiment presets compose, and the medium preset's held-out terrains are its own."""
import pytest

from pipeline.config import compose
from pipeline.stage import registry, validate
from pipeline.terrain import TerrainConfig, split_of, terrain_ids


@pytest.mark.parametrize("name", ["smoke", "demo", "medium", "paper"])
def test_experiment_composes_and_validates(name, tmp_path):
    cfg = compose([f"experiment={name}", f"paths.artifacts={tmp_path}"])
    mods = registry()
    validate(cfg, [m.STAGE for m in mods.values()], mods)  # every section typed and checked, no work


def test_medium_train_and_test_terrains_are_disjoint(tmp_path):
    cfg = compose(["experiment=medium", f"paths.artifacts={tmp_path}"])
    t = TerrainConfig(**cfg.terrain)
    assert cfg.formulation.knots_per_phase == 8 and cfg.augment.iterations == 5
    ids = terrain_ids(t.counts, t.test_counts)
    train = {i for _, i in ids if split_of(i, t.test_fraction) == "train"}
    test = {i for _, i in ids if split_of(i, t.test_fraction) == "test"}
    assert not train & test
    assert len(train) == 600 and len(test) == 200
    for fam in ("moderate", "large"):
        assert sum(i.startswith(f"{fam}-") for i in train) == 300
        assert sum(i.startswith(f"{fam}-") for i in test) == 100
    # the held-out ids are not a prefix-extension of the train ids: more train terrains never eat them
    more = {i for _, i in terrain_ids({"moderate": 1000, "large": 1000})}
    assert not more & test


def test_fixed_test_set_needs_test_fraction_zero():
    from pipeline.checks import ConfigError

    with pytest.raises(ConfigError, match="terrain.test_fraction must be 0"):
        TerrainConfig(counts={"moderate": 2}, test_counts={"moderate": 1}, test_fraction=0.2)
