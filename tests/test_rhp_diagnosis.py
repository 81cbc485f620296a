"""Failure anatomy, re-solves and the perfect-oracle ceiling (pipeline.rhp.anatomy / rescue /
perfect_oracle): a constructed solver failure is "solver", a constructed unreachable landing is
"not found", the replayed ground truth is reproduced by LG-RHP within eq. 26's slack."""
from dataclasses import replace

import numpy as np

from pipeline.formulations.centroidal import FormulationConfig
from pipeline.kinematics import default_polytopes
from pipeline.rhp.anatomy import anatomy_task, largest_violation
from pipeline.rhp.loop import RHPConfig, run_episode
from pipeline.rhp.perfect_oracle import PerfectOracle
from pipeline.robots import talos_robot_model
from pipeline.solvers import SolverConfig
from pipeline.terrain import TerrainConfig, sample_terrain, terrain_rows

NK = 4
FCFG = FormulationConfig(knots_per_phase=NK)


def _terrain(seed=5, n_steps=7):
    return sample_terrain(TerrainConfig(counts={"moderate": 1}, n_steps=n_steps), "moderate", f"mod-d{seed}",
                          np.random.default_rng(seed))


def _failed_row(terrain, **solver):
    cyc, ep, _ = run_episode(terrain, RHPConfig(method="baseline", prediction_steps=1, max_cycles=3), FCFG,
                             SolverConfig(**solver), talos_robot_model(), default_polytopes())
    assert not ep["success"]
    row = cyc[-1]
    assert not row["success"]
    return {**row, "split": terrain.split}


def _anatomy(terrain, row):
    task = {"row": row, "patches": terrain_rows(terrain), "source": "rollouts", "rhp": {},
            "formulation": {"knots_per_phase": NK}, "solver": {}, "polytopes": None, "robot": None}
    return anatomy_task(task)["anatomy"][0]


def test_a_cycle_failed_by_a_3_iteration_cap_is_a_solver_failure():
    t = _terrain()
    row = _failed_row(t, max_iter=3)
    assert row["cycle"] == 0 and row["status"] == "Maximum_Iterations_Exceeded"
    a = _anatomy(t, row)  # re-solved with the default cap
    assert a["cause"] == "solver" and a["rescued_by"] == "cold" and a["cold_verified"]
    assert a["largest_violation"] != "" and a["iterations"] == 3


def test_an_unreachable_landing_patch_is_not_found():
    t = _terrain()
    p = list(t.patches)
    far = p[2].vertices + np.array([2.5, 0.0, 0.0])  # step 0's landing patch 2.5 m further ahead
    p[2] = replace(p[2], vertices=far)
    t_far = replace(t, patches=tuple(p))
    assert np.allclose(t_far.patches[2].vertices, far)
    row = _failed_row(t_far)
    assert row["cycle"] == 0
    a = _anatomy(t_far, row)
    assert a["cause"] == "not found" and a["rescued_by"] == ""
    assert not any(a[f"{k}_verified"] for k in ("cold", "perturbed_0", "perturbed_1", "perturbed_2",
                                                  "iterations_x3", "more_prediction"))


def test_largest_violation_is_relative_to_the_tolerance():
    # friction 5e-3 is 5x its 1e-3 tolerance; dynamics_c 1e-4 is 10x its 1e-5 one
    assert largest_violation("friction=0.005; dynamics_c=0.0001") == ("dynamics_c", 1e-4)
    assert largest_violation("ok")[0].startswith("none")


def test_replayed_ground_truth_is_reproduced_within_the_eq26_slack():
    t = _terrain(seed=3)
    gt_rcfg = RHPConfig(method="baseline", prediction_steps=2, max_cycles=3)
    gt, gt_ep, _ = run_episode(t, gt_rcfg, FCFG, SolverConfig(), talos_robot_model(), default_polytopes())
    assert gt_ep["success"]
    oracle = PerfectOracle("replay", ground_truth_rows=gt)
    lg, ep, _ = run_episode(t, RHPConfig(method="lg", prediction_steps=0, max_cycles=3), FCFG, SolverConfig(),
                            talos_robot_model(), default_polytopes(), oracle=oracle)
    assert ep["success"] and not oracle.missing
    eps = RHPConfig().lg_slack["moderate"]
    for a, b in zip(lg, gt):
        np.testing.assert_allclose(a["local_objective"][:9], b["x_terminal"])  # the target is the ground truth's
        assert np.linalg.norm(np.subtract(a["footstep"], b["footstep"])) < 0.02  # eq. 25 weight 1e4
        assert np.linalg.norm(np.subtract(a["x_terminal"][:3], b["x_terminal"][:3])) < 0.02
        ta, tb = np.cumsum(a["phase_durations"]), np.cumsum(b["phase_durations"])
        assert np.all(np.abs(ta - tb) <= eps * tb + 1e-6)  # eq. 26


def test_diagnosis_config_refuses_empty_lists_naming_the_key():
    import pytest

    from pipeline.checks import ConfigError
    from stages.rhp_diagnosis import DiagnosisConfig

    with pytest.raises(ConfigError, match="diagnosis.ceiling_families"):
        DiagnosisConfig(ceiling_families=[])
    with pytest.raises(ConfigError, match="diagnosis.anatomy_methods"):
        DiagnosisConfig(anatomy_methods=[])
    with pytest.raises(ConfigError, match="diagnosis.ceiling_slacks"):
        DiagnosisConfig(ceiling_slacks=[1.5])
    DiagnosisConfig(ceiling=False, ceiling_families=[])  # nothing to check when the ceiling is off


def test_a_perfect_oracle_without_any_target_fails_the_cycle_unsolved_and_the_fallback_plans_it():
    t = _terrain(seed=3)
    args = (FCFG, SolverConfig(), talos_robot_model(), default_polytopes())
    oracle = PerfectOracle("replay")  # no ground truth: no target at cycle 0 and none before
    cyc, ep, _ = run_episode(t, RHPConfig(method="lg", prediction_steps=0, max_cycles=2), *args, oracle=oracle)
    assert not ep["success"] and ep["failure_cycle"] == 0 and len(cyc) == 1
    assert ep["failure_reason"].startswith("oracle: perfect oracle: no target")
    assert cyc[0]["status"] == "no local objective" and cyc[0]["iterations"] == 0 and cyc[0]["local_objective"] == []
    assert oracle.missing == [(t.terrain_id, 0)]
    oracle = PerfectOracle("replay")
    cyc, ep, _ = run_episode(t, RHPConfig(method="lg-fallback", prediction_steps=0, max_cycles=1), *args,
                             oracle=oracle)
    assert ep["success"] and cyc[0]["fallback_link"] == "baseline-1"  # lg-wide has no target to widen


def test_target_noise_moves_only_its_group_reproducibly():
    from pipeline.formulations.centroidal import LocalObjective
    from pipeline.rhp.perfect_oracle import NOISE_GROUPS, noisy_target

    lo = LocalObjective(np.arange(9.0), np.array([1.0, 2.0, 0.3]), np.array([0.2, 1.0, 1.2]))
    sd = {g: 0.05 for g in NOISE_GROUPS}
    a = noisy_target(lo, {"sd": sd, "groups": ["com"], "scale": 1.0, "seed": 0}, ("large-00001", 3))
    b = noisy_target(lo, {"sd": sd, "groups": ["com"], "scale": 1.0, "seed": 0}, ("large-00001", 3))
    c = noisy_target(lo, {"sd": sd, "groups": ["com"], "scale": 1.0, "seed": 0}, ("large-00001", 4))
    np.testing.assert_array_equal(a.x_terminal, b.x_terminal)  # a resumed run draws the same noise
    assert not np.allclose(a.x_terminal[:3], lo.x_terminal[:3]) and not np.allclose(a.x_terminal[:3], c.x_terminal[:3])
    np.testing.assert_array_equal(a.x_terminal[3:], lo.x_terminal[3:])
    np.testing.assert_array_equal(a.footstep, lo.footstep)
    np.testing.assert_array_equal(a.switching_times, lo.switching_times)
    t = noisy_target(lo, {"sd": {**sd, "switching_times": 2.0}, "groups": ["switching_times"], "scale": 1.0, "seed": 1},
                     ("x", 0))
    assert np.all(np.diff(t.switching_times) >= 0) and t.switching_times[0] >= 0.05  # still a schedule
    f = noisy_target(lo, {"sd": sd, "groups": ["footstep"], "scale": 1.0, "seed": 0}, ("x", 0))
    assert f.footstep[2] == lo.footstep[2] and not np.allclose(f.footstep[:2], lo.footstep[:2])
    z = noisy_target(lo, {"sd": sd, "groups": list(NOISE_GROUPS), "scale": 0.0, "seed": 0}, ("x", 0))
    np.testing.assert_array_equal(z.x_terminal, lo.x_terminal)


def test_ceiling_noise_entries_are_checked_before_work():
    import pytest

    from pipeline.config import ConfigError
    from stages.rhp_diagnosis import DiagnosisConfig

    assert DiagnosisConfig(ceiling_noise=["all:0.5", "com:1"]).noise_variants()[1] == ("com:1", ["com"], 1.0)
    with pytest.raises(ConfigError, match=r"ceiling_noise \(group\): got 'torso'; allowed: \['all', 'com'"):
        DiagnosisConfig(ceiling_noise=["torso:1"])
    with pytest.raises(ConfigError, match="'<group>:<scale>'"):
        DiagnosisConfig(ceiling_noise=["com"])
    with pytest.raises(ConfigError, match="noise_sd: got groups"):
        DiagnosisConfig(noise_sd={"com": 0.02})
    with pytest.raises(ConfigError, match="noise_sd.com: got"):
        DiagnosisConfig(noise_sd={**DiagnosisConfig().noise_sd, "com": [0.1, 0.2]})


def test_a_noise_ceiling_task_plans_towards_the_noisy_ground_truth_targets():
    import pandas as pd

    from pipeline.rhp.rollout import rollout_with_variant
    from stages.rhp_diagnosis import DiagnosisConfig, _ceiling_tasks

    t = _terrain(seed=3)
    gt, gt_ep, _ = run_episode(t, RHPConfig(method="baseline", prediction_steps=2, max_cycles=3), FCFG, SolverConfig(),
                               talos_robot_model(), default_polytopes())
    assert gt_ep["success"]
    cycles = pd.DataFrame([{**r, "terrain_id": t.terrain_id} for r in gt])

    class _In:
        def read_table(self, name):
            return cycles

    ctx = type("Ctx", (), {"inputs": {"ground-truth": _In()}})()
    cfg = DiagnosisConfig(ceiling_families=["moderate"], ceiling_oracles={"train": "replay"}, ceiling_noise=["com:1.0"])
    by_terrain = {t.terrain_id: [{**r, "split": "train"} for r in terrain_rows(t)]}
    tasks = _ceiling_tasks(ctx, cfg, {"rhp": {"max_cycles": 3}, "formulation": {"knots_per_phase": NK}}, by_terrain)
    assert [k.params["variant"] for k in tasks] == ["replay/family", "replay + noise com:1.0/family"]
    out = rollout_with_variant(tasks[1].params)
    for a, b in zip(out["cycles"], gt):  # the targets are the ground truth's with the CoM moved, the rest kept
        assert a["variant"] == "replay + noise com:1.0/family"
        assert not np.allclose(a["local_objective"][:3], b["x_terminal"][:3])
        np.testing.assert_allclose(a["local_objective"][3:9], b["x_terminal"][3:])
