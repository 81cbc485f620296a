"""ANYmal whole-body validation: pipeline/sim/anymal, stage validate-gait."""
from __future__ import annotations

import types

import numpy as np
import pytest

from pipeline.checks import ConfigError
from pipeline.gait.search import gait_model
from pipeline.gait.warmstart import fixed_gait_to
from pipeline.sim.anymal.episode import AnymalSimConfig, simulate_gait
from pipeline.sim.anymal.plan import gait_plan, nominal_trot
from pipeline.sim.anymal.reach import plan_reach
from pipeline.sim.anymal.validate import GaitPoint, ValidateGaitConfig, check_points

TROT = np.array([[1, 1, 1, 0], [1, 0, 1, 1], [1, 0, 1, 1], [1, 1, 1, 0]])  # walking trot, LF LH RF RH


@pytest.fixture(scope="module")
def model():
    return gait_model("anymal")


@pytest.fixture(scope="module")
def solved(model):
    """A real periodic SRB plan (fixed-gait TO, IPOPT, eq. 30-38) at v 0.45 m/s, T 0.75 s, flat."""
    r = fixed_gait_to(model, "J3", 0.45, 0.75, 0.0, TROT, "random", rng=np.random.default_rng(0), spread="task")
    assert r.success
    return r


def test_reference_is_periodic_and_on_the_plan(model, solved):
    plan = gait_plan(solved.trajectory, TROT, 0.45, 0.75, 0.0, model.mass, n_cycles=2)
    c0, _, _ = plan.base_ref(0.1)
    c1, _, _ = plan.base_ref(0.1 + 0.75)
    assert np.allclose(c1 - c0, [0.45 * 0.75, 0, 0], atol=1e-9)  # cycle j = cycle 0 + j v T
    for leg in range(4):  # stance feet sit on the plan's footholds (raised by the foot frame offset)
        k = int(np.argmax(plan.gait_pattern[leg]))  # a stance phase
        t = float(np.cumsum(np.r_[0, plan.phase_durations])[k]) + 1e-3
        p, v = plan.foot_ref(leg, t)
        assert plan.in_contact(t)[leg] and np.allclose(v, 0) and abs(p[2] - plan.lift[2]) < 1e-9
    # a swing ends where the next stance begins
    w = plan.swings[0]
    assert np.allclose(plan.foot_ref(w.leg, w.t1 - 1e-9)[0], w.p1 + plan.lift, atol=1e-6)


def test_flat_real_plan_one_cycle_does_not_fall(model, solved):
    plan = gait_plan(solved.trajectory, TROT, 0.45, 0.75, 0.0, model.mass, n_cycles=1, swing_height=0.05)
    m, _, _ = simulate_gait(plan, AnymalSimConfig())
    assert not m["fell"], m["fall_reason"]
    assert m["qp_failures"] == 0 and m["sim_time"] == pytest.approx(0.75, abs=2e-3)


def test_controller_walks_a_nominal_trot(model):
    """The same controller on a synthetic trot with reachable footholds and the plan's timing."""
    plan = nominal_trot(model, 0.45, 0.75, swing_fraction=0.152, n_cycles=2)
    m, _, _ = simulate_gait(plan, AnymalSimConfig())
    assert m["success"] and not m["fell"]
    assert m["com_rms"] < 0.01 and m["orientation_rms_deg"] < 1.0 and m["slip_max"] < 0.01


def test_forces_x05_is_a_failure(model):
    """The plan that walks with its forces is called a failure with them halved."""
    plan = nominal_trot(model, 0.45, 0.75, swing_fraction=0.152, n_cycles=2)
    cfg = AnymalSimConfig()
    ok, _, _ = simulate_gait(plan, cfg)
    bad, _, _ = simulate_gait(plan.scaled(0.5), cfg)
    assert ok["success"] and ok["force_rms"] < cfg.thresholds.force_rms_max
    assert not bad["success"] and bad["force_rms"] > cfg.thresholds.force_rms_max


def test_reach_check_flags_an_unreachable_foothold(model):
    plan = nominal_trot(model, 0.45, 0.75, n_cycles=1)
    assert plan_reach(plan)["reach_ratio_max"] < 0.9
    far = nominal_trot(model, 0.45, 0.75, n_cycles=1)
    far.p = far.p.copy()
    far.p[:, 0, 0] += 0.3  # LF footholds 0.3 m further forward
    r = plan_reach(far)
    assert r["reach_ratio_max"] > 1.0 and r["reach_leg"] == "LF"


def _release(groups):
    """A planner's gait-map index without the maps (check_points needs names, slopes and ranges)."""
    from pipeline.planner.planner import Planner

    ns = types.SimpleNamespace(gait_groups=groups, name="test-release")
    ns.check_gait_task = lambda *a: Planner.check_gait_task(ns, *a)
    return ns


def _group(slope):
    from pathlib import Path

    from pipeline.formulations.gait import GaitFormulationConfig
    from pipeline.planner.gait import GaitGroup

    return GaitGroup(name=f"anymal_J3_{slope:g}deg", model="anymal", objective="J3", slope_deg=slope,
                     v_range=(0.3, 0.6), T_range=(0.6, 0.9), formulation=GaitFormulationConfig(), folder=Path("."))


def test_bad_configs_fail_before_work_naming_the_field():
    with pytest.raises(ConfigError, match=r"validate_gait\.points\[0\]\.v"):
        ValidateGaitConfig(points=[GaitPoint(-0.2, 0.75, 0.0)])
    with pytest.raises(ConfigError, match=r"validate_gait\.slope_fallback"):
        ValidateGaitConfig(slope_fallback="nearest")
    rel = _release([_group(0.0)])
    cfg = ValidateGaitConfig(points=[GaitPoint(0.45, 0.75, 0.0), GaitPoint(0.45, 0.75, 20.0)])
    with pytest.raises(ConfigError, match=r"points\[1\]\.slope_deg.*slope=20 deg.*anymal', 'J3', 0\.0"):
        check_points(rel, cfg)
    cfg.slope_fallback = "flat_map"
    got = check_points(rel, cfg)
    assert got[1]["map"] == "anymal_J3_0deg" and got[1]["selected_on"].startswith("flat_map")
    with pytest.raises(ConfigError, match=r"points\[0\]\.T.*outside"):
        check_points(rel, ValidateGaitConfig(points=[GaitPoint(0.45, 1.5, 0.0)]))


def test_fall_detection_fires_on_a_constructed_fall(model):
    """The validator's x0.5 copies are failures by their force error and need not fall, so the
    fall detection is shown here: a trot whose base reference sinks 0.35 m from t = 0.2 s
    (the controller drives the base into the ground) stops at the fall, mid-cycle."""
    import dataclasses

    plan = nominal_trot(model, 0.45, 0.75, swing_fraction=0.152, n_cycles=1)
    sink = np.clip((plan.t - 0.2) / 0.2, 0.0, 1.0)[:, None]
    low = dataclasses.replace(plan, c=plan.c - 0.35 * sink * plan.normal)
    m, _, _ = simulate_gait(low, AnymalSimConfig())
    assert m["fell"] and not m["success"], m
    assert 0.2 < m["fall_time"] < plan.duration - 0.05 and m["sim_time"] < plan.duration - 0.05
    assert m["fall_reason"].startswith(("base", "a link other than the feet"))
