"""A run whose every solve failed exits non-zero and publishes nothing; the initial state of the
RHP is checked for physical sense before any work."""
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from pipeline import stage as st
from pipeline.config import ConfigError
from pipeline.parallel import StageFailure
from pipeline.stage import Stage


def _solves_stage(statuses, verified):
    stage = Stage(name="toy-solves", config={}, outputs=("cycles.parquet",))

    def compute(ctx):
        pq.write_table(pa.table({"status": statuses, "verified": verified}), ctx.out_dir / "cycles.parquet")
        return {}

    return stage, compute


def test_a_table_of_solves_none_verified_is_refused_naming_status_and_setting(make_cfg):
    stage, compute = _solves_stage(["Maximum_Iterations_Exceeded"] * 3 + ["build_error"], [False] * 4)
    with pytest.raises(StageFailure, match=r"every solve failed.*0 of 4.*'Maximum_Iterations_Exceeded', 3 of 4"
                                           r".*solver\.max_iter"):
        st.execute(stage, compute, make_cfg())
    assert not st.store_of(make_cfg()).versions("toy-solves")
    stage, compute = _solves_stage(["Maximum_Iterations_Exceeded", "Solve_Succeeded"], [False, True])
    assert st.execute(stage, compute, make_cfg()).manifest["row_counts"]["cycles.parquet"] == 2


def test_rollouts_whose_every_cycle_failed_exit_non_zero_and_publish_nothing(make_cfg, tmp_path, capsys):
    from pipeline.__main__ import main as cli

    store = tmp_path / "artifacts"
    rc = cli(["run", "rollouts", "experiment=smoke", f"paths.artifacts={store}", "progress=false",
              "parallel.n_jobs=1", "solver.max_iter=1", "rollouts.runs=[{method: baseline, prediction_steps: 1, "
              "families: [moderate]}]"])
    err = capsys.readouterr().err
    assert rc != 0 and "every solve failed" in err and "solver.max_iter" in err
    assert st.store_of(make_cfg()).versions("rollouts") == []


@pytest.mark.parametrize("override, key", [
    ("rhp.initial_foot_y=5.0", "rhp.initial_foot_y"),
    ("rhp.initial_foot_y=-0.5", "rhp.initial_foot_y"),
    ("rhp.initial_foot_y=0.05", "rhp.initial_foot_y"),  # the feet would overhang their patches
    ("rhp.initial_com=[0,0,-0.75]", r"rhp.initial_com\[2\]"),
    ("rhp.initial_com=[0,0,1.5]", r"rhp.initial_com\[2\]"),
    ("rhp.initial_com=[2.0,0,0.75]", r"rhp.initial_com\[0\]"),
    ("terrain.init_x_min=-0.05", "terrain.init_x_min"),
])
def test_unphysical_initial_state_is_refused_before_work(make_cfg, override, key):
    mods = st.registry()
    with pytest.raises(ConfigError, match=key):
        st.validate(make_cfg(override), [mods["rollouts"].STAGE], mods)


def test_the_default_initial_state_passes(make_cfg):
    mods = st.registry()
    st.validate(make_cfg("rhp.initial_com=[0.05,0,0.8]", "rhp.initial_foot_y=0.12"), [mods["rollouts"].STAGE], mods)


@pytest.mark.parametrize("stage, override, key", [
    ("ground-truth", "ground_truth.families=[moderate,moderate]", "ground_truth.families"),
    ("lg-rollouts", "lg_rollouts.families=[moderate,moderate]", "lg_rollouts.families"),
    ("ground-truth", "ground_truth.families=[flat]", "ground_truth.families"),
    ("lg-rollouts", "lg_rollouts.families=[]", "lg_rollouts.families"),
    ("train-oracle", "oracle.min_terrains=100", "oracle.min_terrains"),
    ("gait-search", "gait_search.seed_map=/nonexistent/map", "gait_search.seed_map"),
    ("terrains", "terrain.n_steps=100000000", "terrain.n_steps"),
    ("terrains", "terrain.counts={moderate:100000000}", "terrain.counts.moderate"),
    ("kinematics", "kinematics.n_samples=100000000", "kinematics.n_samples"),
    ("terrains", "+check_sizes=maybe", "check_sizes"),
])
def test_selections_and_sizes_fail_before_any_input_is_built(make_cfg, stage, override, key):
    cfg = make_cfg(override)
    with pytest.raises(ConfigError, match=key):
        st.run_by_name(stage, cfg)
    assert st.store_of(cfg).stages() == []  # nothing ran, no input was built


def test_a_size_bound_is_lifted_by_its_named_key(make_cfg):
    mods = st.registry()
    st.validate(make_cfg("terrain.n_steps=1500", "+check_sizes=false"), [mods["terrains"].STAGE], mods)


def test_a_dataclass_setting_missing_from_the_yaml_is_legal(make_cfg):
    cfg = make_cfg("gait_search.per_model={half_cheetah: {method: exhaustive}}")
    mods = st.registry()
    typed = st.validate(cfg, [mods["gait-search"].STAGE], mods)
    assert typed["gait_search"].for_model("half_cheetah").method == "exhaustive"
    with pytest.raises(ConfigError, match="gait_search.per_modelx: unknown config key"):
        make_cfg("gait_search.per_modelx=1")


@pytest.mark.parametrize("stage, override, key", [
    ("augment", "augment.cycles_before=[1,100]", "augment.cycles_before"),
    ("publish", "publish.name=' '", "publish.name"),
])
def test_minor_settings_fail_before_work(make_cfg, stage, override, key):
    mods = st.registry()
    with pytest.raises(ConfigError, match=key):
        st.validate(make_cfg(override), [mods[stage].STAGE], mods)
