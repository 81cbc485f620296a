"""Bad configs fail before any work, naming the key and what is allowed."""
import pytest

from pipeline import stage as st
from pipeline.__main__ import main as cli
from pipeline.config import ConfigError


@pytest.mark.parametrize("override, key, allowed", [
    ("terrain.n_steps=-1", "terrain.n_steps", ">= 1"),
    ("terrain.counts.moderate=-3", "terrain.counts.moderate", ">= 0"),
    ("+terrain.counts.rocky=3", "terrain.counts", "'moderate'"),
    ("terrain.moderate_min_deg=15", "terrain.moderate_min_deg", "<= terrain.moderate_max_deg"),
    ("parallel.n_jobs=0", "parallel.n_jobs", "-1 (all cores)"),
    ("gait_tasks.models=[dog]", "gait_tasks.models", "half_cheetah"),
    ("gait_tasks.speed_min=3.0", "gait_tasks.speed_min", "gait_tasks.speed_max"),
    ("terrain.n_steps=many", "terrain.n_steps", "Integer"),
])
def test_invalid_values_name_the_key(make_cfg, override, key, allowed):
    cfg = make_cfg(override)
    with pytest.raises(ConfigError) as e:
        st.run_all(cfg)
    assert key in str(e.value) and allowed in str(e.value)
    assert st.store_of(cfg).stages() == []  # nothing ran


def test_unknown_keys_are_rejected(make_cfg):
    with pytest.raises(ConfigError, match=r"terrain.colour: unknown config key.*'n_steps'"):
        make_cfg("terrain.colour=red")
    with pytest.raises(ConfigError, match=r"unknown config key 'typo'"):
        st.run_all(make_cfg("+typo=1"))


def test_cli_reports_config_errors(tmp_path, capsys):
    assert cli(["run", "terrains", "terrain.n_steps=0", f"paths.artifacts={tmp_path}"]) == 2
    assert "terrain.n_steps" in capsys.readouterr().err
    assert cli(["run", "no-such-stage", f"paths.artifacts={tmp_path}"]) == 2
    assert "unknown stage 'no-such-stage'" in capsys.readouterr().err


def test_gait_tasks_grid(make_cfg):
    art = st.run_by_name("gait-tasks", make_cfg())
    df = art.read_table("tasks")
    assert len(df) == 3 * 2  # smoke: 3 speeds x 2 durations, one slope, one objective
    assert df.v.between(0.1, 2.3).all() and df["T"].between(0.4, 1.6).all()
    assert df.task_id.is_unique and set(df.objective) == {"J1"}


@pytest.mark.parametrize("experiment", [None, "demo", "smoke", "paper"])
def test_every_shipped_config_validates_for_every_stage(tmp_path, experiment):
    """`make all`'s up-front check on each experiment the repo ships (a key a stage does not
    know, e.g. one pasted into the wrong section, fails here instead of at `make all`)."""
    from pipeline.config import compose

    cfg = compose(([f"experiment={experiment}"] if experiment else []) + [f"paths.artifacts={tmp_path}"])
    mods = st.registry()
    st.validate(cfg, [mods[n].STAGE for n in st.topological_order(mods, None)], mods)


@pytest.mark.parametrize("override, key", [
    ("evaluate.gait_warm_starts=[]", "evaluate.gait_warm_starts"),
    ("evaluate.cost_rtol=1e12", "evaluate.cost_rtol"),
    ("oracle_dataset.outlier_limits.vx=1e12", "oracle_dataset.outlier_limits.vx"),
    ("oracle_dataset.outlier_limits.Lz=1e6", "oracle_dataset.outlier_limits.Lz"),
])
def test_out_of_range_settings_are_refused_before_work_naming_the_key(make_cfg, override, key):
    from pipeline import stage as st

    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        st.run_all(make_cfg(override))


def test_an_option_at_its_neutral_value_changes_no_version_id():
    """VERSION_NEUTRAL keys (added after stores were published) are hashed only when set, so the
    stores made before them resume; set, they make a new version."""
    from omegaconf import OmegaConf

    from pipeline.config import compose
    from pipeline.stage import VERSION_NEUTRAL, registry, version_of

    mods = registry()
    cfg = compose(["experiment=smoke"])
    assert cfg.formulation.steep_single_support is None and ("formulation", "steep_single_support") in VERSION_NEUTRAL
    base = version_of("ground-truth", cfg, mods)
    without = OmegaConf.to_container(cfg, resolve=True)
    del without["formulation"]["steep_single_support"]  # the config as it was before the option
    assert version_of("ground-truth", OmegaConf.create(without), mods) == base
    cfg.formulation.steep_single_support = 0.3
    assert version_of("ground-truth", cfg, mods) != base



def test_a_chain_only_setting_recomputes_only_the_stages_that_read_it():
    """rhp.fallback_budget is read by the guided methods with a fallback chain alone: setting it
    gives lg-rollouts (which runs them) a new version and leaves ground-truth, augment and rollouts
    (which run none) as they were."""
    from pipeline.config import compose
    from pipeline.stage import registry, version_of

    mods = registry()
    cfg = compose(["experiment=smoke"])
    stages = ("ground-truth", "augment", "rollouts", "learning-curve", "lg-rollouts", "publish")
    before = {s: version_of(s, cfg, mods) for s in stages}
    cfg.rhp.fallback_budget = 1.0
    after = {s: version_of(s, cfg, mods) for s in stages}
    assert [s for s in stages if after[s] != before[s]] == ["lg-rollouts", "publish"]
