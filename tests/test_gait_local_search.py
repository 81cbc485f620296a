"""The parametric gait NLP (one per robot and phase count, the contact pattern as bounds) and the
non-enumerating local gait search (pipeline.gait.local_search)."""
import numpy as np
import pytest

from pipeline.formulations.gait import cache as gait_cache
from pipeline.formulations.gait import (GaitFormulationConfig, build_gait_nlp,
                                        parametric_gait_nlp, random_initial_guess, solve)
from pipeline.gait.local_search import PatternScorer, feasible_by_rule, local_search, neighbours
from pipeline.gait.patterns import (HALF_CHEETAH_GAITS, as_n_phases, canonical, pattern_key,
                                    thesis_gaits)
from pipeline.gait.search import (GaitSearchConfig, exhaustive_search, gait_model,
                                  gait_search_task, tie_broken, verify_result)
from pipeline.robots.half_cheetah import half_cheetah

TIGHT = {"ipopt": {"tol": 1e-10}}


@pytest.mark.parametrize("gait", ["gallop", "bound", "pronk"])
def test_parametric_nlp_reaches_the_per_pattern_optimum(gait):
    """Same problem, same guess: the parametric NLP (pattern through bounds) and the NLP built
    for the pattern agree on the optimal cost to 1e-6 relative."""
    model = half_cheetah()
    cfg = GaitFormulationConfig(n_phases=4, knots_per_phase=5)
    G = as_n_phases(HALF_CHEETAH_GAITS[gait], 4)[0]
    par = parametric_gait_nlp(model, "J1", cfg, TIGHT)
    red = build_gait_nlp(model, "J1", G, cfg, TIGHT)
    v, T = 1.3, 0.7
    for s in range(4):
        x0 = random_initial_guess(par, v, T, 0.0, np.random.default_rng(s))
        a = solve(par, v, T, 0.0, x0, gait_pattern=G)
        b = solve(red, v, T, 0.0, red.pack(par.unpack(x0), 0.0))
        if a.success and b.success:
            break
    assert a.success and b.success
    assert a.cost == pytest.approx(b.cost, rel=1e-6)
    scfg = GaitSearchConfig(n_phases=4, knots_per_phase=5)
    assert verify_result(a, model, "J1", v, T, 0.0, scfg, cfg)["ok"]


def test_parametric_nlp_is_built_once_per_process():
    model = half_cheetah()
    cfg = GaitFormulationConfig(n_phases=3, knots_per_phase=3)
    a = parametric_gait_nlp(model, "J1", cfg)
    n = len(gait_cache._CACHE)
    for G in thesis_gaits("half_cheetah", 3)[:3]:
        assert parametric_gait_nlp(model, "J1", cfg) is a
        solve(a, 1.0, 0.6, 0.0, random_initial_guess(a, 1.0, 0.6, 0.0, np.random.default_rng(0)),
              gait_pattern=G)
    assert len(gait_cache._CACHE) == n


def test_seeds_and_neighbourhood():
    # pronk (2 phases) in 4: three held-longer expansions and the double-pronk
    ex = as_n_phases(HALF_CHEETAH_GAITS["pronk"], 4)
    assert len(ex) == 4 and any(np.array_equal(C, canonical([[0, 1, 0, 1], [0, 1, 0, 1]])) for C in ex)
    assert all(pattern_key(C) in (pattern_key(HALF_CHEETAH_GAITS["pronk"]), "0101|0101") for C in ex)
    assert len(thesis_gaits("half_cheetah", 4, all_expansions=False)) == 8
    P = np.array([[0, 1, 1, 0], [1, 1, 0, 0]])
    nb = neighbours(P)
    assert len(nb) == 8 + 4 + 1  # flips, leg shifts by +-1, one swap
    assert all(np.abs(Q - P).sum() in (1, 2, 4) for Q in nb)
    assert not feasible_by_rule(np.zeros((2, 4), int), 1.0, 0.6)
    assert not feasible_by_rule(np.array([[1, 1, 1, 1], [0, 1, 0, 1]]), 1.0, 0.6)


def test_local_search_matches_exhaustive_on_a_tiny_space():
    """3 phases x 3 knots (16 pattern classes): the local search finds the enumeration's gait
    while solving fewer patterns; every answer it keeps passes the verifier."""
    cfg = GaitSearchConfig(method="local", n_phases=3, knots_per_phase=3, local_restarts=1,
                           exhaustive_inits=1)
    model = gait_model("half_cheetah")
    agree = 0
    for v, T in ((0.4, 0.7), (1.6, 0.6)):
        out = local_search(model, "J1", v, T, 0.0, cfg, seed=1)
        sc = out["scorer"]
        assert isinstance(sc, PatternScorer) and out["stats"]["n_evals"] == sc.n_evals
        best = tie_broken(sc.verified(), model, cfg.tie_tolerance)
        assert best is not None
        assert verify_result(best, model, "J1", v, T, 0.0, cfg)["ok"]
        res, _ = exhaustive_search("half_cheetah", "J1", v, T, 0.0, cfg, seed=1)
        assert sc.n_evals < len(res)
        ver = [r for _, r in res if r.success and verify_result(r, model, "J1", v, T, 0.0, cfg)["ok"]]
        ref = tie_broken(ver, model, cfg.tie_tolerance)
        agree += pattern_key(ref.gait_pattern) == pattern_key(best.gait_pattern)
        assert best.cost <= ref.cost * 1.02
    assert agree == 2


def test_local_search_budget_and_stage_worker():
    cfg = dict(method="local", n_phases=3, knots_per_phase=3, local_max_evals=5)
    out = gait_search_task(dict(task_id="t", model="half_cheetah", v=1.0, T=0.6, slope_deg=0.0,
                                objective="J1", search=cfg), np.random.SeedSequence(0))
    (row,) = out["restarts"]
    assert row["method"] == "local" and row["n_nlp"] == 5
    sol = out["solutions"][0]
    assert sol["found"] and sol["method"] == "local"
    with pytest.raises(Exception, match="gait_search.local_init"):
        GaitSearchConfig(local_init="warm")


def test_map_prediction_is_seeded(tmp_path):
    """seed_map: the published map's likely gaits join the thesis gaits as seeds."""
    from pipeline.gait.learning import GaitMapClassifier
    from pipeline.gait.search import map_seed_patterns
    key = "0011|0110"  # not one of the thesis gaits' expansions with 3 phases
    GaitMapClassifier().fit([[1.0, 0.6], [1.2, 0.7]], [key, key]).export(tmp_path / "m")
    model = gait_model("half_cheetah")
    seeds = map_seed_patterns(str(tmp_path / "m"), model, 1.0, 0.6)
    assert [pattern_key(S) for S in seeds][0] == pattern_key(np.array([[0, 0, 1, 1], [0, 1, 1, 0]]))
    base = dict(task_id="t", model="half_cheetah", v=1.0, T=0.6, slope_deg=0.0, objective="J1")
    cfg = dict(method="local", n_phases=4, knots_per_phase=3, local_max_evals=1)
    out = gait_search_task(dict(base, search=dict(cfg, seed_map=str(tmp_path / "m"))),
                           np.random.SeedSequence(0))
    assert out["restarts"][0]["n_nlp"] == 1
    # with one solve allowed, the solved pattern is the map's (its seeds come first)
    lcfg = GaitSearchConfig(**cfg)
    res = local_search(model, "J1", 1.0, 0.6, 0.0, lcfg, seed=0, seed_patterns=seeds)
    (P, _, _), = res["scorer"].results.values()
    assert pattern_key(P) == pattern_key(seeds[0])


def test_polish_resolves_the_cheapest_classes_and_never_raises_a_cost():
    """Screening solves with a low iteration cap leave some classes unconverged or at a poor
    local minimum; polish re-solves the cheapest verified ones from fresh guesses (cap 400) and
    keeps a result only when it is verified and cheaper."""
    model = half_cheetah()
    cfg = GaitSearchConfig(method="local", n_phases=3, knots_per_phase=4, local_max_iter=60,
                           local_restarts=0, local_beam=1)
    sc = PatternScorer(model, "J1", 1.0, 0.8, 0.0, cfg, seed=3)
    for G in thesis_gaits("half_cheetah", 3)[:4]:
        sc.score(G)
    before = {k: (r.cost, ok) for k, (_, r, ok) in sc.results.items()}
    n_ok = sum(ok for _, ok in before.values())
    assert n_ok >= 2
    better = sc.polish(top=2, n_inits=2, max_iter=400)
    assert sc.n_polish == 4 and 0 <= better <= 2
    after = {k: (r.cost, ok) for k, (_, r, ok) in sc.results.items()}
    assert set(after) == set(before)
    for k, (c, ok) in after.items():
        assert ok == before[k][1] and c <= before[k][0]  # verified stays verified, cost never up
    for r in sc.verified():
        assert verify_result(r, model, "J1", 1.0, 0.8, 0.0, cfg)["ok"]
    out = local_search(model, "J1", 1.0, 0.8, 0.0, GaitSearchConfig(
        method="local", n_phases=3, knots_per_phase=4, local_restarts=0, local_beam=1,
        local_polish_top=1), seed=3)
    assert out["stats"]["n_polish_solves"] == 2


def test_seed_inits_escape_a_poor_local_minimum_of_a_seed():
    """The measured J1 paper-map mislabel (flat, v 0.3, T 0.6): from one random guess walk
    stops at a local minimum ~60 % above its optimum, so gallop-walk wins a task where the two
    tie; with local_seed_inits 2 the search's seed solve reaches it, and the tie rule (more
    contacts) answers walk."""
    model = half_cheetah()
    walk, gallop_walk = np.array([[0, 1, 1, 1], [1, 1, 0, 1]]), np.array([[0, 1, 1, 1], [1, 1, 1, 0]])
    costs = {}
    for n in (1, 2):
        cfg = GaitSearchConfig(method="local", n_phases=4, knots_per_phase=10, local_max_iter=60)
        sc = PatternScorer(model, "J1", 0.3, 0.6, 0.0, cfg, seed=0)
        costs[n] = (sc.score(walk, n_inits=n), sc.score(gallop_walk, n_inits=n))
        best = tie_broken(sc.verified(), model, cfg.tie_tolerance)
        assert pattern_key(best.gait_pattern) == pattern_key(walk if n == 2 else gallop_walk)
    assert costs[1][0] > 1.3 * costs[1][1]  # the poor local minimum
    assert costs[2][0] <= costs[2][1] * 1.001  # walk ties gallop-walk within the tie tolerance
    assert costs[2][0] < costs[1][0]
    with pytest.raises(Exception, match="local_seed_inits"):
        GaitSearchConfig(local_seed_inits=0)


@pytest.mark.parametrize("retry", [False, True])
def test_failed_warm_start_is_retried_from_a_random_guess(retry):
    """The measured bench miss (J2 flat, v 2.14, T 0.54): the double-bound warm-started from the
    double-pronk's solution hits the 60-iteration cap; from its random guess it converges."""
    model = half_cheetah()
    cfg = GaitSearchConfig(method="local", local_max_iter=60, local_retry_random=retry)
    sc = PatternScorer(model, "J2", 2.14, 0.54, 0.0, cfg, seed=0)
    dp = np.array([[0, 1, 0, 1], [0, 1, 0, 1]])
    assert np.isfinite(sc.score(dp))
    db = np.array([[0, 1, 0, 1], [1, 0, 1, 0]])  # a leg shift of the double-pronk
    c = sc.score(db, warm_from=tuple(canonical(dp).ravel()))
    assert np.isfinite(c) == retry
    if retry:
        assert c < sc.score(dp)  # the double-bound is the cheaper gait here


def test_3d_preset_bench_checks_its_inputs_before_work(tmp_path):
    """bench_search --presets-3d names an unknown preset and refuses a reference with no task."""
    import json

    from benchmarks.gait_search import PRESETS_3D, run_3d_presets, summarise
    ref = tmp_path / "ref.json"
    ref.write_text(json.dumps({"results": {"rows": []}}))
    with pytest.raises(ValueError, match="unknown.*allowed"):
        run_3d_presets(str(ref), ["reference", "nope"], str(tmp_path / "out.json"))
    with pytest.raises(ValueError, match="no finished task"):
        run_3d_presets(str(ref), list(PRESETS_3D)[:1], str(tmp_path / "out.json"))
    rows = [dict(local_time_s=1.0, local_evals=3, same_gait=True, cost_ratio=1.0),
            dict(local_time_s=2.0, local_evals=5, same_gait=False, cost_ratio=1.02)]
    s = summarise(rows)  # preset rows carry no enumeration times
    assert s["same_gait"] == 1 and s["within_1pct"] == 1 and "speedup_median" not in s
