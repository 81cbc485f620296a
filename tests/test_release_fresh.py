"""benchmarks.release_fresh: fresh terrains (deterministic, windows inside the episode) and one
episode through the shipped release, scored from its own cycles."""
import numpy as np
import pytest

from benchmarks.release_fresh import episode, fresh_terrains, parse_mode, parse_variant, summarise


def _vertices(ts):
    return np.concatenate([np.concatenate([p.vertices.ravel() for p in t.patches]) for t in ts])


def test_fresh_terrains_are_deterministic_and_their_windows_fit():
    a, b = fresh_terrains(3, 6, seed=5), fresh_terrains(3, 6, seed=5)
    assert np.array_equal(_vertices(a), _vertices(b))
    assert not np.array_equal(_vertices(a), _vertices(fresh_terrains(3, 6, seed=6)))
    large = [t for t in a if t.family == "large"]
    assert len(large) == 3 and len(a) == 6
    assert all(2 <= t.large_step and t.large_step + 2 <= 6 - 1 for t in large)  # left inside the episode
    assert len({t.terrain_id for t in a}) == 6 and all(t.terrain_id.startswith("fresh-") for t in a)


@pytest.mark.parametrize("bad", ["lg:2", "baseline:x", "mf2", "lg-wide"])
def test_bad_mode_is_refused_naming_the_allowed_ones(bad):
    with pytest.raises(SystemExit, match="allowed: lg, lg-fallback, lg-gated, lg-gated:random, lg-lookahead, baseline"):
        parse_mode(bad)


def test_episode_scores_its_own_cycles():
    t = next(t for t in fresh_terrains(1, 5, seed=5) if t.family == "large")
    row = episode("releases/demo", t, "baseline", 5)
    assert row["cycles_planned"] >= row["cycles_ok"] and len(row["cycle_times"]) == row["cycles_planned"]
    assert row["crossed"] == (row["cycles_ok"] >= t.large_step + 3)
    s = summarise([row])["releases/demo"]["baseline"]["large"]  # keyed by what the rows name
    assert s["terrains"] == 1 and s["crossed"] == int(row["crossed"])


def test_the_random_gate_control_gates_at_its_rate_and_the_same_cycles_on_a_rerun():
    from benchmarks.release_fresh import RANDOM_GATE, RandomGate

    class Net:
        ensemble_spread = object()

        def predict(self, X):
            return np.asarray(X)[:14] * 2

    X = np.random.default_rng(0).normal(size=(400, 85))
    gate = RandomGate(Net(), 0.3)
    s = np.array([gate.predict_with_spread(x)[1] for x in X])
    assert set(np.unique(s)) <= {np.inf, -np.inf} and 0.2 < np.mean(s > 0) < 0.4
    np.testing.assert_array_equal(s, [RandomGate(Net(), 0.3).predict_with_spread(x)[1] for x in X])
    np.testing.assert_array_equal(gate.predict_with_spread(X[0])[0], Net().predict(X[0]))
    assert not any(RandomGate(Net(), 0.0).predict_with_spread(x)[1] > 0 for x in X[:50])
    assert parse_mode(RANDOM_GATE) == ("lg-gated", None)


def test_an_rhp_variant_overrides_the_planners_settings_and_keys_its_rows():
    from benchmarks.release_fresh import _planner

    label, ov = parse_variant("oracle-guess:lg_guess=oracle,lg_retry_cold=false")
    assert (label, ov) == ("oracle-guess", {"lg_guess": "oracle", "lg_retry_cold": False})
    assert parse_variant("chain:gate_chain=[baseline-1, baseline-2],lg_max_iter=100") == \
        ("chain", {"gate_chain": ["baseline-1", "baseline-2"], "lg_max_iter": 100})
    for bad in ("nolabel", ":lg_guess=oracle", "x:lg_guess", "a b:lg_guess=oracle"):
        with pytest.raises(SystemExit, match="LABEL:key=value"):
            parse_variant(bad)
    assert _planner("releases/demo", None, (label, ov)).rcfg.lg_guess == "oracle"
    assert _planner("releases/demo", None).rcfg.lg_guess == "shifted"  # the release's own settings
    t = next(t for t in fresh_terrains(1, 5, seed=5) if t.family == "moderate")
    row = episode("releases/demo", t, "baseline", 5, variant=(label, ov))
    assert row["variant"] == "oracle-guess"
