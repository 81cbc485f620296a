"""Extra gait-task groups with their own ranges and per-model search settings (the demo's ANYmal
map beside the half-cheetah's)."""
import numpy as np
import pytest

from pipeline.checks import ConfigError
from pipeline.gait.search import GaitSearchConfig, _cfg_from_task
from pipeline.gait_tasks import GaitTasksConfig, gait_task_rows


def test_extra_group_has_its_own_ranges_and_keeps_the_base_rows():
    base = dict(objectives=["J1"], slopes_deg=[0.0], n_speeds=2, n_durations=2)
    plain = gait_task_rows(GaitTasksConfig(**base), np.random.default_rng(0))
    cfg = GaitTasksConfig(**base, extra_groups=[dict(models=["anymal"], objectives=["J3"], speed_min=0.2,
                                                     speed_max=0.6, duration_min=0.6, duration_max=0.9,
                                                     test_fraction=0.0)])
    rows = gait_task_rows(cfg, np.random.default_rng(0))
    assert rows[:4] == plain  # the base group is unchanged by the extra one
    extra = rows[4:]
    assert len(extra) == 4 and {r["model"] for r in extra} == {"anymal"} and {r["objective"] for r in extra} == {"J3"}
    assert {r["v"] for r in extra} == {0.2, 0.6} and {r["T"] for r in extra} == {0.6, 0.9}
    assert {r["split"] for r in extra} == {"train"}


def test_bad_groups_and_overrides_fail_naming_the_field():
    with pytest.raises(ConfigError, match=r"extra_groups\[0\].*unknown"):
        GaitTasksConfig(extra_groups=[{"modls": ["anymal"]}])
    with pytest.raises(ConfigError, match=r"extra_groups\[0\].*speed_max"):
        GaitTasksConfig(extra_groups=[{"speed_max": 0.01}])
    with pytest.raises(ConfigError, match="repeat"):  # the same tasks twice
        gait_task_rows(GaitTasksConfig(n_speeds=2, n_durations=2, extra_groups=[{}]), np.random.default_rng(0))
    with pytest.raises(ConfigError, match="per_model"):
        GaitSearchConfig(per_model={"robot": {}})
    with pytest.raises(ConfigError, match=r"per_model\.anymal.*method"):
        GaitSearchConfig(per_model={"anymal": {"method": "guess"}})


def test_per_model_settings_reach_the_task_worker():
    cfg = GaitSearchConfig(method="exhaustive", per_model={"anymal": {"method": "local", "knots_per_phase": 6}})
    scfg = {f: getattr(cfg, f) for f in cfg.__dataclass_fields__}
    a = _cfg_from_task({"model": "anymal", "search": scfg})
    h = _cfg_from_task({"model": "half_cheetah", "search": scfg})
    assert (a.method, a.knots_per_phase) == ("local", 6)
    assert (h.method, h.knots_per_phase) == ("exhaustive", 10)
