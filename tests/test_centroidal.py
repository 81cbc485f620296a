"""Centroidal TO (eq. 11-18) and the multi-fidelity candidates (eq. 19-21): build and solve."""
import numpy as np
import pytest

from pipeline.config import ConfigError
from pipeline.formulations.centroidal import (CycleProblem, FormulationConfig, HorizonShape, build_nlp,
                                              initial_guess, pack_parameters, unpack)
from pipeline.kinematics import default_polytopes
from pipeline.robots import talos_robot_model
from pipeline.solvers import SolverConfig, solve
from pipeline.terrain import TerrainConfig, sample_terrain
from pipeline.verification import verify_solution

NK = 4


def _problem(terr, n):
    feet = {"L": np.array([0, 0.1, 0.0]), "R": np.array([0, -0.1, 0.0])}
    fp = {"L": terr.patches[0], "R": terr.patches[1]}
    landing = [terr.step_patch(j) for j in range(n)]
    x0 = np.r_[0, 0, 0.75, np.zeros(6)]
    return feet, fp, landing, x0


@pytest.fixture(scope="module")
def flat():
    return sample_terrain(TerrainConfig(counts={"flat": 1}), "flat", "flat-t", np.random.default_rng(0))


@pytest.mark.parametrize("method", ["baseline", "mf1", "mf2", "mf3"])
def test_each_method_builds_and_solves_one_cycle(method, flat):
    robot, poly = talos_robot_model(), default_polytopes()
    cfg = FormulationConfig(knots_per_phase=NK)
    sh = HorizonShape(method, 1, NK, "L")
    b = build_nlp(sh, cfg, robot, poly)
    feet, fp, landing, x0 = _problem(flat, sh.n_steps)
    prob = CycleProblem.from_patches(x0, feet, fp, landing, cfg.goal)
    r = solve(b, SolverConfig(), pack_parameters(b, prob), initial_guess(b, prob))
    assert r.success, r.status
    sol = unpack(b, r.x, x0, r.f)
    rep = verify_solution(sol, landing, feet, fp, robot, poly, cfg, x_init=x0)
    assert rep.passed, rep.summary()
    # the robot walks forward, the first footstep swings the left foot onto its patch
    assert sol.footsteps[0][0] > 0.25 and sol.footsteps[0][1] > 0
    assert sol.footsteps[1][1] < 0
    assert sol.execution_terminal_state[0] > 0.05
    # phase durations in their bounds; fixed in the mf prediction horizon
    assert 0.7 - 1e-6 <= sol.phase_durations[0, 1] <= 1.2 + 1e-6
    if method != "baseline":
        np.testing.assert_allclose(sol.phase_durations[1], cfg.prediction_phase_durations)
        assert np.all(np.isnan(sol.states[-1, 6:]))  # no L in the prediction horizon
    else:
        assert np.all(np.isfinite(sol.states[:, 6:]))
    # body weight is carried (mean vertical force ~ m g over the horizon)
    fz = sol.forces_patch[:, :, 2].sum(1)
    assert 0.7 * robot.weight < fz.mean() < 1.3 * robot.weight


def test_model_sizes_follow_table1(flat):
    robot, poly = talos_robot_model(), default_polytopes()
    cfg = FormulationConfig(knots_per_phase=NK)
    n = {m: build_nlp(HorizonShape(m, 1, NK, "L"), cfg, robot, poly).n_x for m in ("baseline", "mf1", "mf2", "mf3")}
    assert n["mf1"] < n["baseline"] < n["mf2"]  # mf2: auxiliary variables of eq. 20-21
    assert n["mf3"] < n["mf2"]  # point feet reduce the relaxation


def test_parameters_change_the_solution_without_rebuild(flat):
    """The terrain enters as parameters: the same NLP solves a tilted patch."""
    from pipeline.terrain import make_patch
    from pipeline.terrain.geometry import Terrain
    robot, poly = talos_robot_model(), default_polytopes()
    cfg = FormulationConfig(knots_per_phase=NK)
    sh = HorizonShape("baseline", 0, NK, "L")
    b = build_nlp(sh, cfg, robot, poly)
    tilted = make_patch((0.2, 0.775), (0.0, 1.0), "Y+", np.deg2rad(10), "L", 2)
    terr = Terrain("tilt", "moderate", flat.patches[:2] + (tilted,) + flat.patches[3:])
    sols = []
    for t in (flat, terr):
        feet, fp, landing, x0 = _problem(t, 1)
        prob = CycleProblem.from_patches(x0, feet, fp, landing, cfg.goal)
        r = solve(b, SolverConfig(), pack_parameters(b, prob), initial_guess(b, prob))
        assert r.success
        sol = unpack(b, r.x, x0, r.f)
        assert verify_solution(sol, landing, feet, fp, robot, poly, cfg, x_init=x0).passed
        sols.append(sol)
    assert abs(sols[0].footsteps[0][2]) < 1e-6 and abs(sols[1].footsteps[0][2]) > 1e-3
    assert tilted.contains(sols[1].footsteps[0], tol=1e-6)


def test_config_errors_name_the_key():
    with pytest.raises(ConfigError, match="formulation.knots_per_phase"):
        FormulationConfig(knots_per_phase=0)
    with pytest.raises(ConfigError, match="formulation.single_support"):
        FormulationConfig(single_support=(1.0, 0.5))
    with pytest.raises(ConfigError, match="formulation.com_vel_yz"):  # a negative bound empties the NLP's box
        FormulationConfig(com_vel_yz=-1.0)
    with pytest.raises(ConfigError, match="rhp.method"):
        HorizonShape("nope", 1, 4, "L")
    with pytest.raises(ConfigError, match="solver.name"):
        SolverConfig(name="knitro")


def test_generator_weights_reproduce_forces_in_the_pyramid():
    from pipeline.formulations.centroidal import friction_generators, generator_weights
    rng = np.random.default_rng(0)
    mu = 0.3
    fn = rng.uniform(0, 400, 50)
    f = np.c_[rng.uniform(-1, 1, 50) * mu * fn, rng.uniform(-1, 1, 50) * mu * fn, fn]
    w = generator_weights(f, mu)
    assert np.all(w >= 0)
    np.testing.assert_allclose(w @ friction_generators(mu).T, f, atol=1e-9)
    # outside the pyramid: projected onto its boundary, never negative weights
    w_out = generator_weights(np.array([[200.0, 0.0, 100.0], [0.0, 0.0, -5.0]]), mu)
    assert np.all(w_out >= 0)
    np.testing.assert_allclose((w_out @ friction_generators(mu).T)[0], [30.0, 0.0, 100.0], atol=1e-9)


def test_friction_generators_and_rows_give_the_same_optimum(flat):
    """eq. 18 as pyramid-edge weights (bounds) or as 4 rows per contact point: same feasible set,
    so the same optimal cost; the generator NLP has ~1/4 of the friction rows."""
    robot, poly = talos_robot_model(), default_polytopes()
    sh = HorizonShape("baseline", 1, NK, "L")
    feet, fp, landing, x0 = _problem(flat, sh.n_steps)
    costs, rows = {}, {}
    for cone in ("generators", "rows"):
        cfg = FormulationConfig(knots_per_phase=NK, friction_cone=cone)
        b = build_nlp(sh, cfg, robot, poly)
        prob = CycleProblem.from_patches(x0, feet, fp, landing, cfg.goal)
        r = solve(b, SolverConfig(), pack_parameters(b, prob), initial_guess(b, prob))
        assert r.success, (cone, r.status)
        sol = unpack(b, r.x, x0, r.f)
        assert verify_solution(sol, landing, feet, fp, robot, poly, cfg, x_init=x0).passed
        costs[cone], rows[cone] = r.f, b.n_g
    assert costs["generators"] == pytest.approx(costs["rows"], rel=1e-4)
    assert rows["generators"] < rows["rows"]


def test_locally_guided_one_step_nlp_tracks_its_local_objective(flat):
    """eq. 25-26: the 1-step NLP with a ground-truth local objective (the execution horizon of a
    2-step solve) reaches its footstep and terminal state, inside the eq. 26 duration bounds."""
    from pipeline.formulations.centroidal import LocalObjective
    robot, poly = talos_robot_model(), default_polytopes()
    cfg = FormulationConfig(knots_per_phase=NK)
    sh = HorizonShape("baseline", 1, NK, "L")
    b = build_nlp(sh, cfg, robot, poly)
    feet, fp, landing, x0 = _problem(flat, 2)
    prob = CycleProblem.from_patches(x0, feet, fp, landing, cfg.goal)
    r = solve(b, SolverConfig(), pack_parameters(b, prob), initial_guess(b, prob))
    assert r.success
    truth = unpack(b, r.x, x0, r.f)
    lo = LocalObjective.from_solution(truth, duration_slack=0.15)
    gs = HorizonShape("baseline", 0, NK, "L", terminal="local_objective")
    g = build_nlp(gs, cfg, robot, poly)
    gp = CycleProblem.from_patches(x0, feet, fp, landing[:1], cfg.goal, local_objective=lo)
    rg = solve(g, SolverConfig(), pack_parameters(g, gp), initial_guess(g, gp))
    assert rg.success, rg.status
    sol = unpack(g, rg.x, x0, rg.f)
    rep = verify_solution(sol, landing[:1], feet, fp, robot, poly, cfg, x_init=x0, local_objective=lo)
    assert rep.passed, rep.summary()
    assert np.linalg.norm(sol.footsteps[0] - lo.footstep) < 0.02
    assert np.linalg.norm(sol.execution_terminal_state[:3] - lo.x_terminal[:3]) < 0.02
    # eq. 26 is checked by the verifier: a tighter slack than the solution's own durations fails
    tight = LocalObjective(lo.x_terminal, lo.footstep, np.cumsum(sol.phase_durations[0]) * 1.5, 0.01)
    bad = verify_solution(sol, landing[:1], feet, fp, robot, poly, cfg, x_init=x0, local_objective=tight)
    assert not bad.passed


def test_guide_towards_moves_the_guess_to_the_local_objective(flat):
    """Ours (rhp.lg_guess "oracle"): the guess lands at p* (inside its patch), takes t~'s phase
    durations and ends the execution horizon at x*; the shifted guess is left as it was, and the
    guided NLP solves and verifies from it. A problem without a local objective is refused."""
    from pipeline.formulations.centroidal import LocalObjective, guide_towards
    robot, poly = talos_robot_model(), default_polytopes()
    cfg = FormulationConfig(knots_per_phase=NK)
    b = build_nlp(HorizonShape("baseline", 1, NK, "L"), cfg, robot, poly)
    feet, fp, landing, x0 = _problem(flat, 2)
    prob = CycleProblem.from_patches(x0, feet, fp, landing, cfg.goal)
    r = solve(b, SolverConfig(), pack_parameters(b, prob), initial_guess(b, prob))
    lo = LocalObjective.from_solution(unpack(b, r.x, x0, r.f), duration_slack=0.15)
    g = build_nlp(HorizonShape("baseline", 0, NK, "L", terminal="local_objective"), cfg, robot, poly)
    gp = CycleProblem.from_patches(x0, feet, fp, landing[:1], cfg.goal, local_objective=lo)
    shifted = initial_guess(g, gp)
    kept = shifted.copy()
    guess = guide_towards(g, gp, shifted)
    np.testing.assert_array_equal(shifted, kept)
    p = g.get(guess, "p_0")
    A, bb = gp.landing_A[0], gp.landing_b[0]
    assert np.all(A @ p <= bb + 1e-9)  # on the landing patch ...
    assert np.linalg.norm(p - lo.footstep) < np.linalg.norm(g.get(shifted, "p_0") - lo.footstep)  # ... nearer p*
    np.testing.assert_allclose(g.get(guess, "T_0"), np.diff(np.r_[0.0, lo.switching_times]), atol=1e-12)
    np.testing.assert_allclose(g.get(guess, f"x_0_2_{NK - 1}"), lo.x_terminal, atol=1e-9)
    rg = solve(g, SolverConfig(), pack_parameters(g, gp), guess)
    assert rg.success, rg.status
    sol = unpack(g, rg.x, x0, rg.f)
    assert verify_solution(sol, landing[:1], feet, fp, robot, poly, cfg, x_init=x0, local_objective=lo).passed
    with pytest.raises(ValueError, match="local objective"):
        guide_towards(b, prob, initial_guess(b, prob))


def test_local_objective_terminal_needs_the_execution_horizon_only():
    with pytest.raises(ConfigError, match="prediction_steps"):
        HorizonShape("baseline", 1, NK, "L", terminal="local_objective")
    with pytest.raises(ConfigError, match="terminal"):
        HorizonShape("baseline", 0, NK, "L", terminal="nearby")


def test_both_swing_sides_share_one_nlp(flat):
    """One symbolic NLP (and its solvers) per horizon shape: the right-swing NLP is a view of the
    left-swing one with the feet relabelled, and the polytopes travel as parameters."""
    from pipeline.rhp import clear_nlp_cache, get_nlp

    robot, poly = talos_robot_model(), default_polytopes()
    cfg = FormulationConfig(knots_per_phase=NK)
    clear_nlp_cache()
    bl = get_nlp(HorizonShape("baseline", 1, NK, "L"), cfg, robot, poly)
    br = get_nlp(HorizonShape("baseline", 1, NK, "R"), cfg, robot, poly)
    assert br.nlp is bl.nlp and br.solvers is bl.solvers and br.shape.first_swing == "R"
    assert br.side_map == {"L": "R", "R": "L"}
    # swing phase of the execution step: the stance foot carries the forces, in world names
    assert bl.step_info[0]["phases"][1]["contacts"] == ["R"] and br.step_info[0]["phases"][1]["contacts"] == ["L"]
    assert br.step_info[0]["swing"] == "R" and br.step_info[1]["swing"] == "L"
    assert br.var_index["w_0_1_0_L"] == bl.var_index["w_0_1_0_R"]
    assert br.for_swing("L").var_index == bl.var_index
    # parameters: the right-swing cycle puts the right foot and its polytopes on the NLP's "L"
    feet, fp, landing, x0 = _problem(flat, 2)
    prob = CycleProblem.from_patches(x0, feet, fp, landing, cfg.goal)
    lay, _ = br.param_layout
    P = pack_parameters(br, prob)
    o, _ = lay["foot_pos_L"]
    np.testing.assert_allclose(P[o:o + 3], feet["R"])
    o, s = lay["com_b_L"]
    np.testing.assert_allclose(P[o:o + len(poly.com("R").b)], poly.com("R").b)
    # the RHP loop's second cycle swings the right foot through the view, and verifies
    from pipeline.rhp import RHPConfig, run_episode

    cycles, episode, _ = run_episode(flat, RHPConfig(max_cycles=2), cfg, SolverConfig(), robot, poly)
    assert [c["swing_side"] for c in cycles] == ["L", "R"] and all(c["success"] for c in cycles), \
        [c["verification"] for c in cycles]
    assert cycles[1]["footstep"][1] < 0 < cycles[0]["footstep"][1]


def test_lateral_patch_margin_keeps_the_landing_feet_off_the_side_edges():
    """formulation.lateral_patch_margin (ours): every contact point of every landing foot at least
    the margin inside its patch's side edges (front and back edges untouched), verified plan."""
    terr = sample_terrain(TerrainConfig(counts={"moderate": 1}), "moderate", "mod-t", np.random.default_rng(3))
    robot, poly = talos_robot_model(), default_polytopes()
    margin = 0.05
    cfg = FormulationConfig(knots_per_phase=NK, lateral_patch_margin=margin)
    sh = HorizonShape("baseline", 1, NK, "L")
    b = build_nlp(sh, cfg, robot, poly)
    feet, fp, landing, x0 = _problem(terr, sh.n_steps)
    prob = CycleProblem.from_patches(x0, feet, fp, landing, cfg.goal, lateral_patch_margin=margin)
    plain = CycleProblem.from_patches(x0, feet, fp, landing, cfg.goal)
    for A, b_m, b_0 in zip(prob.landing_A, prob.landing_b, plain.landing_b):
        side = np.abs(A[:, 1]) > np.abs(A[:, 0])
        np.testing.assert_allclose(b_0 - b_m, margin * side)  # two side edges, not front / back
    r = solve(b, SolverConfig(), pack_parameters(b, prob), initial_guess(b, prob))
    assert r.success, r.status
    sol = unpack(b, r.x, x0, r.f)
    assert verify_solution(sol, landing, feet, fp, robot, poly, cfg, x_init=x0).passed
    for j, patch in enumerate(landing):
        A, bb = patch.halfspaces()
        side = np.abs(A[:, 1]) > np.abs(A[:, 0])
        pts = np.array([sol.footsteps[j] + patch.rotation @ o for o in robot.contact_offsets])
        assert (pts @ A[side].T - bb[side]).max() <= -margin + 1e-6
    with pytest.raises(ConfigError, match="formulation.lateral_patch_margin"):
        FormulationConfig(lateral_patch_margin=-0.1)


def _walk_with_and_without(terr, cfg, cycles: int):
    """(plain plans, plans with cfg) of `cycles` baseline cycles on terr, every cycle verified;
    the contact points of a cycle's landing foot as a helper."""
    from pipeline.rhp.loop import RHPConfig, run_episode

    robot, poly = talos_robot_model(), default_polytopes()
    rcfg = RHPConfig(max_cycles=cycles)
    plain, _, _ = run_episode(terr, rcfg, FormulationConfig(knots_per_phase=NK), SolverConfig(), robot, poly)
    cleared, _, _ = run_episode(terr, rcfg, cfg, SolverConfig(), robot, poly)
    assert all(c["success"] for c in plain + cleared), [c["verification"] for c in plain + cleared]

    def points(c, patch):
        return np.array([np.asarray(c["footstep"]) + patch.rotation @ o for o in robot.contact_offsets])
    return plain, cleared, points


def test_seam_clearance_keeps_the_landing_feet_off_a_higher_neighbour_only():
    """formulation.seam_clearance (ours): Terrain.seam_rise measures the other column's wall at the
    seam; through the RHP loop a landing foot beside a wall higher than seam_rise keeps its contact
    points the clearance off the seam edge, one beside a lower neighbour may stand closer, and the
    plans verify."""
    from pipeline.terrain.geometry import Terrain, make_patch

    pat = [make_patch((-0.2, 0.2), (0.0, 1.0), "flat", 0.0, "L", 0), make_patch((-0.2, 0.2), (-1.0, 0.0), "flat", 0.0, "R", 1)]
    x = 0.2
    for k, (side, rise) in enumerate([("L", 0.0), ("R", 0.0), ("L", 0.0), ("R", 0.0)]):
        y = (0.0, 1.0) if side == "L" else (-1.0, 0.0)
        pat.append(make_patch((x, x + 0.3), y, "flat", 0.0, side, 2 + k))
        x += 0.3 * (k % 2)
    # step 0 (left, x 0.2-0.5) stands beside right patch 3 raised 10 cm; step 2's neighbour is level
    pat[3] = make_patch((0.2, 0.5), (-1.0, 0.0), "flat", 0.0, "R", 3, center_z=0.10)
    terr = Terrain("seam", "moderate", tuple(pat))
    assert terr.seam_rise(terr.step_patch(0)) == pytest.approx(0.10)
    assert terr.seam_rise(terr.step_patch(1)) == pytest.approx(-0.10)
    assert terr.seam_rise(terr.step_patch(2)) == pytest.approx(0.0)
    clearance = 0.2
    cfg = FormulationConfig(knots_per_phase=NK, seam_clearance=clearance)
    margins = cfg.edge_margins(terr, [terr.step_patch(j) for j in range(3)])
    A0 = terr.step_patch(0).halfspaces()[0]
    assert margins[0].tolist() == [clearance if a[1] < -0.9 else 0.0 for a in A0]  # the seam edge (y = 0) alone
    assert not margins[1].any() and not margins[2].any()
    assert FormulationConfig(knots_per_phase=NK).edge_margins(terr, [terr.step_patch(0)]) is None

    plain, cleared, points = _walk_with_and_without(terr, cfg, 3)

    def inner_edge(c, patch):  # the least distance of the landing foot's contact points from y = 0
        return float(np.abs(points(c, patch)[:, 1]).min())

    assert inner_edge(cleared[0], terr.step_patch(0)) >= clearance - 1e-6
    assert inner_edge(plain[0], terr.step_patch(0)) < clearance - 0.01  # so the margin changed the plan
    assert inner_edge(cleared[2], terr.step_patch(2)) < clearance - 0.01  # a level neighbour: no margin
    with pytest.raises(ConfigError, match="formulation.seam_clearance"):
        FormulationConfig(seam_clearance=-0.01)


def test_front_clearance_keeps_the_landing_feet_back_from_a_higher_patch_ahead_only():
    """formulation.front_clearance (ours): Terrain.front_rise measures the wall the next patch of
    the column makes at a patch's front edge; through the RHP loop a landing foot before a wall
    higher than front_rise keeps its contact points the clearance behind that edge, one before a
    lower patch may stand closer, and the plans verify."""
    from pipeline.terrain.geometry import Terrain, make_patch

    L, R = (0.0, 1.0), (-1.0, 0.0)
    pat = [make_patch((-0.2, 0.2), L, "flat", 0.0, "L", 0), make_patch((-0.2, 0.2), R, "flat", 0.0, "R", 1)]
    for k in range(6):  # three rows of 0.45 m patches per column
        x0 = 0.2 + 0.45 * (k // 2)
        pat.append(make_patch((x0, x0 + 0.45), L if k % 2 == 0 else R, "flat", 0.0, "LR"[k % 2], 2 + k,
                              center_z=0.10 if k == 3 else 0.0))  # the right column's second patch 10 cm up
    terr = Terrain("front", "moderate", tuple(pat))
    assert terr.front_rise(terr.step_patch(1)) == pytest.approx(0.10)
    assert terr.front_rise(terr.step_patch(3)) == pytest.approx(-0.10)
    assert terr.front_rise(terr.step_patch(0)) == pytest.approx(0.0)
    assert terr.front_rise(terr.step_patch(4)) == -np.inf  # nothing follows
    clearance = 0.10
    cfg = FormulationConfig(knots_per_phase=NK, front_clearance=clearance)
    margins = cfg.edge_margins(terr, [terr.step_patch(j) for j in range(4)])
    A1 = terr.step_patch(1).halfspaces()[0]
    assert margins[1].tolist() == [clearance if a[0] > 0.9 else 0.0 for a in A1]  # the front edge alone
    assert not (margins[0].any() or margins[2].any() or margins[3].any())

    plain, cleared, points = _walk_with_and_without(terr, cfg, 4)

    def front_gap(c, patch):  # how far the landing foot's contact points stay behind the front edge
        return float(patch.vertices[:, 0].max() - points(c, patch)[:, 0].max())

    assert front_gap(cleared[1], terr.step_patch(1)) >= clearance - 1e-6
    assert front_gap(plain[1], terr.step_patch(1)) < clearance - 0.01  # so the margin changed the plan
    assert front_gap(cleared[3], terr.step_patch(3)) < clearance - 0.01  # a lower patch ahead: no margin
    with pytest.raises(ConfigError, match="formulation.front_clearance"):
        FormulationConfig(front_clearance=-0.01)


def test_for_method_is_idempotent():
    """Applied twice, for_method gives what applying it once gives (mu scaled once), for every
    method; the marker that makes it so is no config field (asdict unchanged)."""
    from dataclasses import asdict

    cfg = FormulationConfig(knots_per_phase=NK)
    for method in ("baseline", "mf2", "baseline-wb"):
        once = cfg.for_method(method)
        twice = once.for_method(method)
        assert twice == once and asdict(twice) == asdict(once)
    wb = cfg.for_method("baseline-wb")
    assert wb.for_method("baseline-wb").mu == pytest.approx(0.9 * cfg.mu)
    assert set(asdict(wb)) == set(asdict(cfg))


def test_baseline_wb_plans_with_its_own_margin_and_com_band():
    """baseline-wb (ours) = the baseline with wb_lateral_patch_margin and the wb_com_height band on,
    through the RHP loop's plan_cycle (the rollouts and the planner's path): verified cycles whose
    landing contact points keep the margin off the side edges, whose CoM stays in the band above
    the stance foot (its patch frame) and whose forces keep the scaled friction pyramid. The
    thesis's baseline is left as it is."""
    from pipeline.rhp.loop import RHPConfig, run_episode

    cfg = FormulationConfig(knots_per_phase=NK)
    assert cfg.for_method("baseline") is cfg and cfg.for_method("mf2") is cfg
    wb = cfg.for_method("baseline-wb")
    assert (wb.lateral_patch_margin, wb.bound_com_height, wb.com_height) == (0.05, True, (0.7, 0.85))
    assert wb.mu == pytest.approx(0.9 * cfg.mu)
    with pytest.raises(ConfigError, match="method"):
        cfg.for_method("baseline-xx")
    # a large slope within the 3 cycles: the baseline's forces reach mu 0.3 there (measured)
    terr = sample_terrain(TerrainConfig(counts={"large": 1}, n_steps=8, large_first_step=0, large_last_step=1),
                          "large", "large-wb", np.random.default_rng(5))
    robot, poly = talos_robot_model(), default_polytopes()
    cycles, episode, trajs = run_episode(terr, RHPConfig(method="baseline-wb", prediction_steps=1, max_cycles=3),
                                         cfg, SolverConfig(), robot, poly)
    assert episode["cycles_succeeded"] == 3 and all(c["verified"] for c in cycles)
    for c, tr in zip(cycles, trajs):
        patch = terr.patches[c["landing_patch_index"]]
        A, b = patch.halfspaces()
        side = np.abs(A[:, 1]) > np.abs(A[:, 0])
        pts = np.array([np.asarray(c["footstep"]) + patch.rotation @ o for o in robot.contact_offsets])
        assert (pts @ A[side].T - b[side]).max() <= -0.05 + 1e-6
        stance = "R" if c["swing_side"] == "L" else "L"
        sp = terr.patches[c[f"{'left' if stance == 'L' else 'right'}_patch_index"]]
        z = (np.asarray(tr["com"]).reshape(-1, 3) - np.asarray(tr["stance_foot"])) @ sp.rotation[:, 2]
        z = z[1:]  # knot 0 is x_init, the previous cycle's end (a parameter, bound there under its stance)
        assert z.min() >= 0.7 - 1e-5 and z.max() <= 0.85 + 1e-5, (z.min(), z.max())
        f = np.asarray(tr["forces_patch"]).reshape(-1, 3)  # [t_x t_y n] in each patch's frame
        assert (np.abs(f[:, :2]).max(axis=1) <= wb.mu * f[:, 2] + 1e-3).all()  # eq. 18 at 0.9 mu
    f = np.concatenate([np.asarray(t["forces_patch"]).reshape(-1, 3) for t in trajs])
    f = f[f[:, 2] > 1.0]
    # the plan uses the 0.9-mu pyramid's edge (0.27 measured), not a doubly scaled one (0.243)
    assert (np.abs(f[:, :2]).max(axis=1) / f[:, 2]).max() > 0.26
