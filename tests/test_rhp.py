"""RHP loop (thesis ch. 7.1): rollouts verify, failures are recorded, the worker matches its schemas."""
import numpy as np
import pyarrow as pa
import pytest

from pipeline.formulations.centroidal import FormulationConfig
from pipeline.kinematics import default_polytopes
from pipeline.rhp.loop import RHPConfig, run_episode
from pipeline.rhp.rollout import SCHEMAS, rollout_episode_task
from pipeline.robots import talos_robot_model
from pipeline.solvers import SolverConfig
from pipeline.terrain import TerrainConfig, make_patch, sample_terrain, terrain_rows
from pipeline.terrain.geometry import Terrain

NK = 4
FCFG = FormulationConfig(knots_per_phase=NK)


def _run(terrain, method="baseline", ps=1, cycles=5, **solver):
    return run_episode(terrain, RHPConfig(method=method, prediction_steps=ps, max_cycles=cycles), FCFG,
                       SolverConfig(**solver), talos_robot_model(), default_polytopes())


def _check_episode(cyc, ep, trajs, n):
    assert ep["success"], ep["failure_reason"]
    assert ep["cycles_succeeded"] == n == len(cyc) == len(trajs)
    assert all(r["verified"] and r["status"] == "Solve_Succeeded" for r in cyc)
    assert [r["swing_side"] for r in cyc] == ["L", "R", "L", "R", "L"][:n]
    # cycle i starts where cycle i-1's execution horizon ended
    for a, b in zip(cyc, cyc[1:]):
        np.testing.assert_allclose(b["x_init"], a["x_terminal"])
        assert b["time_budget"] == pytest.approx(a["execution_duration"])
        assert b["online"] == (b["solve_time"] < b["time_budget"])
    assert np.isnan(cyc[0]["time_budget"]) and cyc[0]["online"] is None
    # it walks forward
    xs = [r["footstep"][0] for r in cyc]
    assert all(np.diff(xs) > 0)


def test_flat_ground_five_cycles():
    terr = sample_terrain(TerrainConfig(counts={"flat": 1}, n_steps=6), "flat", "flat-r", np.random.default_rng(0))
    cyc, ep, trajs = _run(terr, cycles=5)
    _check_episode(cyc, ep, trajs, 5)
    assert cyc[-1]["x_terminal"][0] > 1.0


def test_same_side_or_cold_starts_the_first_warm_cycle_cold():
    terr = sample_terrain(TerrainConfig(counts={"flat": 1}, n_steps=6), "flat", "flat-c", np.random.default_rng(0))
    rows = {}
    for source in ("same_side", "same_side_or_cold"):
        rc = RHPConfig(method="baseline", prediction_steps=1, max_cycles=4, warm_start_source=source)
        rows[source], ep, trajs = run_episode(terr, rc, FCFG, SolverConfig(), talos_robot_model(), default_polytopes())
        _check_episode(rows[source], ep, trajs, 4)
    # cycle 1 has no solve with its swing foot yet: shifted (same_side) or cold (same_side_or_cold)
    assert [r["warm_start"] for r in rows["same_side"]] == [False, True, True, True]
    assert [r["warm_start"] for r in rows["same_side_or_cold"]] == [False, False, True, True]
    # both starts reach the same optimum of cycle 1
    assert rows["same_side_or_cold"][1]["cost"] == pytest.approx(rows["same_side"][1]["cost"], rel=1e-3)
    with pytest.raises(Exception, match="warm_start_source"):
        RHPConfig(warm_start_source="previous")


def test_moderate_slope_terrain():
    terr = sample_terrain(TerrainConfig(counts={"moderate": 1}, n_steps=5), "moderate", "mod-r",
                          np.random.default_rng(7))
    cyc, ep, trajs = _run(terr, cycles=4)
    _check_episode(cyc, ep, trajs, 4)
    for r in cyc:  # footsteps lie on their (tilted) patches
        assert terr.patches[r["landing_patch_index"]].contains(np.array(r["footstep"]), tol=1e-5)


def test_large_slope_two_prediction_steps():
    flat = sample_terrain(TerrainConfig(counts={"flat": 1}, n_steps=5), "flat", "lg", np.random.default_rng(0))
    p = flat.patches
    steep = make_patch((p[3].vertices[:, 0].min(), p[3].vertices[:, 0].max()), (-1.0, 0.0), "Y-",
                       np.deg2rad(20.0), "R", 3)  # step 1 (right foot) on a 20 deg slope
    terr = Terrain("large-r", "large", p[:3] + (steep,) + p[4:])
    cyc, ep, trajs = _run(terr, ps=2, cycles=3)
    _check_episode(cyc, ep, trajs, 3)
    assert steep.contains(np.array(cyc[1]["footstep"]), tol=1e-5)


def test_unreachable_patch_is_a_recorded_failure():
    flat = sample_terrain(TerrainConfig(counts={"flat": 1}, n_steps=4), "flat", "far", np.random.default_rng(0))
    p = flat.patches
    far = make_patch((3.0, 3.575), (0.0, 1.0), "flat", 0.0, "L", 2)  # 3 m ahead: out of reach
    terr = Terrain("far", "flat", p[:2] + (far,) + p[3:])
    cyc, ep, trajs = _run(terr, ps=1, cycles=3, max_iter=150)
    assert not ep["success"] and ep["failure_cycle"] == 0 and ep["failure_reason"]
    assert len(cyc) == 1 and not cyc[0]["success"] and trajs == []


def test_worker_rows_match_schemas():
    terr = sample_terrain(TerrainConfig(counts={"flat": 1}, n_steps=3), "flat", "flat-w", np.random.default_rng(0))
    task = {"terrain_id": terr.terrain_id, "family": terr.family, "patches": terrain_rows(terr),
            "method": "baseline", "prediction_steps": 1, "rhp": {"max_cycles": 2},
            "formulation": {"knots_per_phase": NK}, "solver": {}, "polytopes": default_polytopes().to_arrays()}
    out = rollout_episode_task(task, np.random.SeedSequence(0))
    assert set(out) == set(SCHEMAS)
    for name, rows in out.items():
        tab = pa.Table.from_pylist(rows, schema=SCHEMAS[name])
        assert tab.num_rows == len(rows)
    assert out["episodes"][0]["success"] and len(out["cycles"]) == 2
    K = 3 * NK
    assert len(out["trajectories"][0]["com"]) == 3 * (K + 1)


@pytest.mark.parametrize("method", ["mf2-L", "mf3-L"])
def test_mf_extension_short_episode_moderate(method):
    """Our multi-fidelity extensions (relaxed L across the prediction step): the relaxed prediction
    step leaves states the next full-model execution step can continue from (every cycle's plan,
    prediction step included, is verified: eq. 21 and the relaxed L recursion)."""
    terr = sample_terrain(TerrainConfig(counts={"moderate": 1}, n_steps=5), "moderate", "mod-mf2",
                          np.random.default_rng(7))
    cyc, ep, trajs = _run(terr, method=method, cycles=3)
    _check_episode(cyc, ep, trajs, 3)
    assert all(r["verification"] == "ok" for r in cyc)


class _ReplayOracle:
    """A perfect oracle for one episode: the ground truth's own targets, cycle by cycle, through
    the same contact-frame features the learned oracle answers in."""

    def __init__(self, cycles):
        from pipeline.oracle.features import targets_from_cycle
        self.y = [targets_from_cycle(r) for r in cycles]
        self.calls = 0

    def predict(self, X):
        assert np.asarray(X).shape == (85,)
        self.calls += 1
        return self.y[self.calls - 1]


@pytest.mark.parametrize("method", ["lg", "lg-fallback"])
def test_locally_guided_rhp_follows_a_perfect_oracle(method):
    """LG-RHP (ch. 6.2.3): with the ground truth's local objectives every cycle converges,
    verifies (eq. 26 on the switching times included) and lands near the ground truth's footsteps."""
    terr = sample_terrain(TerrainConfig(counts={"moderate": 1}, n_steps=8), "moderate", "mod-lg",
                          np.random.default_rng(5))
    gt, gep, _ = _run(terr, ps=1, cycles=4)
    assert gep["success"]
    oracle = _ReplayOracle(gt)
    cyc, ep, trajs = run_episode(terr, RHPConfig(method=method, prediction_steps=0, max_cycles=4), FCFG,
                                 SolverConfig(), talos_robot_model(), default_polytopes(), oracle=oracle)
    _check_episode(cyc, ep, trajs, 4)
    assert oracle.calls == 4 and not any(r["fallback_used"] for r in cyc)
    for a, b in zip(cyc, gt):
        assert np.linalg.norm(np.subtract(a["footstep"], b["footstep"])) < 0.05
        assert len(a["local_objective"]) == 15 and a["oracle_time"] > 0


def _misled(cycle=1):
    """A moderate terrain and a replay oracle of its ground truth whose targets for `cycle` ask for
    switching times far below the 0.7 s single-support minimum (the LG solve of that cycle fails)."""
    terr = sample_terrain(TerrainConfig(counts={"moderate": 1}, n_steps=8), "moderate", "mod-lg",
                          np.random.default_rng(5))
    gt, _, _ = _run(terr, ps=1, cycles=3)
    bad = _ReplayOracle(gt)
    bad.y[cycle] = bad.y[cycle].copy()
    bad.y[cycle][11:14] = [0.05, 0.1, 0.15]
    return terr, bad


def test_lg_fallback_replans_a_cycle_the_oracle_misleads():
    """Ours: an oracle that asks for an unreachable footstep makes lg fail; lg-fallback re-plans
    that cycle with the baseline RHP and goes on."""
    terr, bad = _misled()
    lg, lg_ep, _ = run_episode(terr, RHPConfig(method="lg", prediction_steps=0, max_cycles=3), FCFG,
                               SolverConfig(), talos_robot_model(), default_polytopes(), oracle=bad)
    assert not lg_ep["success"] and lg_ep["failure_cycle"] == 1
    bad.calls = 0
    fb, fb_ep, _ = run_episode(terr, RHPConfig(method="lg-fallback", prediction_steps=0, max_cycles=3), FCFG,
                               SolverConfig(), talos_robot_model(), default_polytopes(), oracle=bad)
    assert fb_ep["success"] and [r["fallback_used"] for r in fb] == [False, True, False]
    # the first link of the chain that verifies planned the cycle, after the LG solve it replaces
    assert fb[1]["fallback_link"] in ("lg-wide", "baseline-1") and fb[0]["fallback_link"] == ""
    assert fb[1]["solve_time"] > 0 and fb[1]["iterations"] > 0


class _NearestOracle:
    """A perfect oracle asked in any order: the ground-truth row whose oracle inputs are nearest."""

    def __init__(self, cycles):
        from pipeline.oracle.features import inputs_from_cycle, targets_from_cycle
        self.X = np.array([inputs_from_cycle(r) for r in cycles])
        self.y = [targets_from_cycle(r) for r in cycles]

    def predict(self, X):
        return self.y[int(np.argmin(np.linalg.norm(self.X - np.asarray(X), axis=1)))]


def test_lg_lookahead_replans_a_cycle_whose_next_lg_cycle_fails():
    """Ours: with a target for cycle 1 that no LG solve can meet, lg-lookahead sees the failure one
    cycle early and re-plans cycle 0 with rhp.gate_chain's first link; lg-fallback meets it at cycle
    1. With the true targets the look-ahead changes nothing: the same plans as lg."""
    terr = sample_terrain(TerrainConfig(counts={"moderate": 1}, n_steps=8), "moderate", "mod-lg",
                          np.random.default_rng(5))
    gt, _, _ = _run(terr, ps=1, cycles=4)
    args = (FCFG, SolverConfig(), talos_robot_model(), default_polytopes())
    good = _NearestOracle(gt)
    la, la_ep, _ = run_episode(terr, RHPConfig(method="lg-lookahead", prediction_steps=0, max_cycles=3), *args,
                               oracle=good)
    lg, _, _ = run_episode(terr, RHPConfig(method="lg", prediction_steps=0, max_cycles=3), *args, oracle=good)
    assert la_ep["success"] and [r["fallback_link"] for r in la] == ["", "", ""]
    for a, b in zip(la, lg):
        np.testing.assert_allclose(a["footstep"], b["footstep"])
    assert la[0]["iterations"] > lg[0]["iterations"]  # the look-ahead's solve is counted in the cycle
    assert la[0]["oracle_time"] > 0 and la[1]["oracle_time"] == 0.0  # ... and reused by the next one
    bad = _NearestOracle(gt)
    bad.y[1] = bad.y[1].copy()
    bad.y[1][11:14] = [0.05, 0.1, 0.15]  # switching times far below the 0.7 s single-support minimum
    la, la_ep, _ = run_episode(terr, RHPConfig(method="lg-lookahead", prediction_steps=0, max_cycles=3), *args,
                               oracle=bad)
    fb, fb_ep, _ = run_episode(terr, RHPConfig(method="lg-fallback", prediction_steps=0, max_cycles=3), *args,
                               oracle=bad)
    assert la_ep["success"] and fb_ep["success"]
    assert la[0]["fallback_link"] == "lookahead:baseline-2" and fb[0]["fallback_link"] == ""
    assert la[1]["fallback_link"] not in ("", "lookahead:baseline-2")  # cycle 1's LG still fails: the chain plans it
    assert not np.allclose(la[0]["footstep"], fb[0]["footstep"], atol=1e-6)


class _GatedReplayOracle(_ReplayOracle):
    """A replayed ground truth whose 'ensemble' disagrees by the given spread per cycle."""

    def __init__(self, cycles, spreads, threshold):
        from pipeline.oracle.network import EnsembleSpread

        super().__init__(cycles)
        self.spreads = spreads
        self.ensemble_spread = EnsembleSpread(2, np.zeros((2, 14)), {"0.9": threshold})

    def predict_with_spread(self, X):
        y = self.predict(X)
        return y, self.spreads[self.calls - 1]


def test_lg_gated_plans_the_cycles_its_ensemble_disagrees_on_with_the_baseline():
    """Ours: a cycle whose spread is above the gate is planned by rhp.gate_chain (here baseline-2)
    without the LG solve; the others are LG cycles as in lg-fallback. A single network is refused."""
    terr = sample_terrain(TerrainConfig(counts={"moderate": 1}, n_steps=8), "moderate", "mod-lg",
                          np.random.default_rng(5))
    gt, _, _ = _run(terr, ps=1, cycles=3)
    oracle = _GatedReplayOracle(gt, spreads=[0.1, 0.5, 0.2], threshold=0.3)
    oracle.ensemble_spread.validation_quantiles["0.95"] = 0.3  # the moderate default's quantile
    cyc, ep, trajs = run_episode(terr, RHPConfig(method="lg-gated", prediction_steps=0, max_cycles=3), FCFG,
                                 SolverConfig(), talos_robot_model(), default_polytopes(), oracle=oracle)
    _check_episode(cyc, ep, trajs, 3)
    assert [r["gated"] for r in cyc] == [False, True, False]
    assert [r["fallback_link"] for r in cyc] == ["", "baseline-2", ""]
    assert [r["method"] for r in cyc] == ["lg-gated"] * 3 and oracle.calls == 3
    # the gated cycle is the baseline's 2-step plan from the same start: its footstep is not the LG one
    lg, _, _ = run_episode(terr, RHPConfig(method="lg", prediction_steps=0, max_cycles=3), FCFG, SolverConfig(),
                           talos_robot_model(), default_polytopes(), oracle=_ReplayOracle(gt))
    np.testing.assert_allclose(cyc[0]["footstep"], lg[0]["footstep"])
    assert not np.allclose(cyc[1]["footstep"], lg[1]["footstep"], atol=1e-6)
    with pytest.raises(ValueError, match="no ensemble members"):
        run_episode(terr, RHPConfig(method="lg-gated", prediction_steps=0, max_cycles=1), FCFG, SolverConfig(),
                    talos_robot_model(), default_polytopes(), oracle=_ReplayOracle(gt))


def test_lg_with_the_oracle_guess_follows_a_perfect_oracle():
    """Ours (rhp.lg_guess "oracle", no cold retry of the LG solve): the same perfect oracle is
    followed as from the shifted guess (every cycle verified, the same footsteps to 5 cm), from
    other starting points (the iterations differ)."""
    terr = sample_terrain(TerrainConfig(counts={"moderate": 1}, n_steps=8), "moderate", "mod-lg",
                          np.random.default_rng(5))
    gt, _, _ = _run(terr, ps=1, cycles=4)
    runs = {}
    for guess in ("shifted", "oracle"):
        rc = RHPConfig(method="lg", prediction_steps=0, max_cycles=4, lg_guess=guess, lg_retry_cold=False)
        runs[guess] = run_episode(terr, rc, FCFG, SolverConfig(), talos_robot_model(), default_polytopes(),
                                  oracle=_ReplayOracle(gt))
    cyc, ep, trajs = runs["oracle"]
    _check_episode(cyc, ep, trajs, 4)
    for a, b in zip(cyc, gt):
        assert np.linalg.norm(np.subtract(a["footstep"], b["footstep"])) < 0.05
    assert [r["iterations"] for r in cyc] != [r["iterations"] for r in runs["shifted"][0]]


def test_an_lg_iteration_cap_hands_the_cycle_to_the_fallback():
    """Ours (rhp.lg_max_iter): an LG solve stopped at its cap fails, and lg-fallback plans the
    cycle with its chain; without the cap the same LG cycles converge."""
    terr = sample_terrain(TerrainConfig(counts={"moderate": 1}, n_steps=8), "moderate", "mod-cap",
                          np.random.default_rng(5))
    gt, _, _ = _run(terr, ps=1, cycles=2)
    rows = {}
    for cap in (None, 2):
        rc = RHPConfig(method="lg-fallback", prediction_steps=0, max_cycles=2, lg_max_iter=cap,
                       fallback_chain=["baseline-1"])
        rows[cap] = run_episode(terr, rc, FCFG, SolverConfig(), talos_robot_model(), default_polytopes(),
                                oracle=_ReplayOracle(gt))
    assert [r["fallback_link"] for r in rows[None][0]] == ["", ""]
    cyc, ep, trajs = rows[2]
    _check_episode(cyc, ep, trajs, 2)
    assert [r["fallback_link"] for r in cyc] == ["baseline-1", "baseline-1"]
    with pytest.raises(Exception, match=r"rhp.lg_max_iter.*whole number"):
        RHPConfig(method="lg", prediction_steps=0, lg_max_iter=2.5)


@pytest.mark.parametrize("field, value, allowed", [("gate_quantile", {"large": 0.42}, "0.9"),
                                                   ("gate_chain", ["lg-wide"], "baseline-2"),
                                                   ("gate_chain", [], "baseline-1"),
                                                   ("lg_guess", "warm", "shifted"),
                                                   ("lg_retry_cold", "no", "True")])
def test_bad_gate_settings_name_the_field(field, value, allowed):
    from pipeline.checks import ConfigError
    with pytest.raises(ConfigError, match=rf"rhp.{field}.*{allowed}"):
        RHPConfig(method="lg-gated", prediction_steps=0, **{field: value})


def test_tilt_polytopes_plan_inside_the_tilted_polytopes():
    """formulation.tilt_polytopes (ours): cycles whose stance foot stands on a tilted patch are
    planned and verified against that patch's polytopes; the plans differ from the flat-polytope
    ones, and every verified knot's CoM lies in the tilted CoM polytope of each stance foot."""
    from dataclasses import replace

    from pipeline.kinematics.polytopes import tilted_polytopes

    terr = sample_terrain(TerrainConfig(counts={"moderate": 1}, n_steps=5), "moderate", "mod-t",
                          np.random.default_rng(7))
    fcfg = replace(FCFG, tilt_polytopes=True, tilt_polytope_samples=500)
    cyc, ep, trajs = run_episode(terr, RHPConfig(method="baseline", prediction_steps=1, max_cycles=3), fcfg,
                                 SolverConfig(), talos_robot_model(), default_polytopes())
    _check_episode(cyc, ep, trajs, 3)
    flat_cyc, _, _ = _run(terr, cycles=3)
    assert max(np.abs(np.subtract(a["footstep"], b["footstep"])).max() for a, b in zip(cyc, flat_cyc)) > 1e-3
    base = default_polytopes()
    # cycle 1 swings R: the left foot stands on its first landing patch (tilted) all cycle
    L_patch = terr.patches[cyc[0]["landing_patch_index"]]
    assert L_patch.tilt_angle > 0
    tp = tilted_polytopes(base, {"L": L_patch.rotation, "R": terr.patches[1].rotation}, 500)
    com = np.asarray(trajs[1]["com"], float).reshape(-1, 3)
    x = (com - np.asarray(cyc[0]["footstep"], float)) @ L_patch.rotation  # R^T (c - p) per knot
    assert tp.com_in_left.violation(x).max() < 1e-4


def test_wall_cap_is_the_grid_value_below_what_remains():
    from pipeline.rhp.budget import CAP_FLOOR, CAP_STEP, wall_cap

    for remaining in (CAP_FLOOR, 0.0123, 0.37, 1.0, 2.5, 61.0):
        cap = wall_cap(remaining)
        assert remaining / CAP_STEP < cap <= remaining
        k = np.log(cap / CAP_FLOOR) / np.log(CAP_STEP)
        assert abs(k - round(k)) < 1e-9  # on the grid: a bounded number of solver instances
    assert wall_cap(0.999 * CAP_FLOOR) is None and wall_cap(-1.0) is None and wall_cap(float("nan")) is None


def _budgeted_episodes(monkeypatch, solve_takes, budgets=(None, 100.0), caps=None):
    """lg-fallback on the misled cycle 1 (its LG solve fails), with rhp.fallback_budget and a
    clock that advances only by `solve_takes` s per IPOPT solve (the real clock decides nothing)."""
    import pipeline.rhp.budget as budget
    import pipeline.rhp.cycle as cycle

    terr, bad = _misled()
    now = [0.0]
    real_solve = cycle.solve

    def solve(built, cfg, *a, **k):
        if caps is not None:
            caps.append(cfg.max_wall_time)
        now[0] += solve_takes
        return real_solve(built, cfg, *a, **k)

    monkeypatch.setattr(budget, "clock", lambda: now[0])
    monkeypatch.setattr(cycle, "solve", solve)
    out = {}
    for f in budgets:
        bad.calls = 0
        rc = RHPConfig(method="lg-fallback", prediction_steps=0, max_cycles=3, fallback_chain=["baseline-1"],
                       fallback_budget=f)
        out[f] = run_episode(terr, rc, FCFG, SolverConfig(), talos_robot_model(), default_polytopes(), oracle=bad)
    return out


def test_a_fallback_budget_with_time_left_changes_nothing(monkeypatch):
    """Ours (rhp.fallback_budget): when every solve fits in what remains (100 x the budget, the
    caps at solver.max_wall_time as without one), the budgeted chain plans as the unbudgeted one."""
    out = _budgeted_episodes(monkeypatch, solve_takes=0.0)
    (free, free_ep, _), (timed, timed_ep, _) = out[None], out[100.0]
    assert free_ep["success"] and timed_ep["success"]
    assert [r["fallback_link"] for r in timed] == [r["fallback_link"] for r in free] == ["", "baseline-1", ""]
    assert [r["iterations"] for r in timed] == [r["iterations"] for r in free]
    assert [r["footstep"] for r in timed] == [r["footstep"] for r in free]


def test_a_spent_fallback_budget_stops_the_chain(monkeypatch):
    """Ours (rhp.fallback_budget): when the failed LG solve has used the cycle's whole budget, the
    chain's next link is not started: the cycle fails with status Budget_Spent and no solve of it,
    where the unbudgeted chain rescues it. Cycle 0 has no budget (nothing is executing yet)."""
    from pipeline.rhp.budget import BUDGET_SPENT

    out = _budgeted_episodes(monkeypatch, solve_takes=1e5)
    (free, free_ep, _), (timed, timed_ep, _) = out[None], out[100.0]
    assert free_ep["success"] and free[1]["fallback_link"] == "baseline-1"
    assert not timed_ep["success"] and timed_ep["failure_cycle"] == 1
    assert timed[0]["success"] and timed[0]["fallback_link"] == ""
    c1 = timed[1]
    assert c1["status"] == BUDGET_SPENT and c1["fallback_link"] == "baseline-1" and not c1["success"]
    assert 0 < c1["iterations"] < free[1]["iterations"]  # the LG solve's, not baseline-1's
    with pytest.raises(Exception, match="rhp.fallback_budget"):
        RHPConfig(method="lg-fallback", prediction_steps=0, fallback_budget=0.0)


def test_a_fallback_budget_caps_each_solve_at_what_remains(monkeypatch):
    """Ours (rhp.fallback_budget f = 0.25, a clock that only the solves would move and here do not):
    cycle 0 has no budget (solver.max_wall_time), every later solve is capped at the grid value
    just below 0.25 x the previous execution duration. Asserts the caps handed to IPOPT only."""
    from pipeline.rhp.budget import CAP_STEP

    caps = []
    (cyc, _, _), = _budgeted_episodes(monkeypatch, solve_takes=0.0, budgets=(0.25,), caps=caps).values()
    assert caps[0] == SolverConfig().max_wall_time  # cycle 0's solves (its budget is NaN)
    budget = 0.25 * cyc[1]["time_budget"]
    later = [c for c in caps if c != SolverConfig().max_wall_time]
    assert later and all(budget / CAP_STEP < c <= budget for c in later)
