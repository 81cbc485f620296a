"""Planner releases (stage publish) and the slim online planner (pipeline.planner): round trip,
tamper detection, import isolation, the same plans as the offline loop, LG cycles with a stand-in
oracle and their fallback, the CLI."""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pipeline import stage as st
from pipeline.planner import (InputShapeError, NonFiniteInputError, OutOfReachError, PatchGeometryError, Planner,
                              ReleaseError, TaskRangeError)
from pipeline.planner.release import MANIFEST, SCHEMA_VERSION, canonical_text

REPO = Path(__file__).resolve().parent.parent
SAMPLE = REPO / "pipeline" / "planner" / "sample_terrain.json"
BLOCKED = ("pandas", "pyarrow", "torch", "sklearn", "hydra", "omegaconf", "joblib", "pinocchio")


@pytest.fixture(scope="module")
def release(smoke_store):
    """The smoke release (publish and everything upstream of it), built once for this module."""
    from pipeline.config import compose

    root = smoke_store
    cfg = compose(["experiment=smoke", f"paths.artifacts={root}", "progress=false", "parallel.n_jobs=2",
                   "publish.name=test-release"])
    art = st.run_by_name("publish", cfg)
    return {"cfg": cfg, "art": art, "root": root, "folder": art.path / "release"}


def test_release_round_trip(release):
    folder, art, cfg = release["folder"], release["art"], release["cfg"]
    man = json.loads((folder / MANIFEST).read_text())
    assert man["schema_version"] == SCHEMA_VERSION and man["name"] == "test-release"
    store = st.store_of(cfg)
    for stage_name in ("kinematics", "gait-tasks", "gait-search", "gait-map"):  # lineage to every input
        assert man["lineage"][stage_name]["version"] == art.manifest["inputs"][stage_name]
        assert store.exists(stage_name, man["lineage"][stage_name]["version"])
    on_disk = {f.relative_to(folder).as_posix() for f in folder.rglob("*") if f.is_file()} - {MANIFEST}
    assert set(man["files"]) == on_disk and "README.md" in on_disk
    assert {Path(f).suffix for f in on_disk} <= {".json", ".md", ".npz", ".safetensors"}
    assert "Held-out results" in (folder / "README.md").read_text()
    assert (release["root"] / "publish" / "LATEST").read_text().strip() == art.version
    # every way of naming it loads the same release
    for path in (folder, art.path, release["root"] / "publish", release["root"]):
        assert Planner.load(path).folder == folder
    p = Planner.load(folder)
    kin = store.load("kinematics", man["lineage"]["kinematics"]["version"])
    from pipeline.kinematics.polytopes import KinematicPolytopes

    ref = KinematicPolytopes.from_rows(kin.read_table("polytopes").to_dict("records")).to_arrays()
    for k, v in p.polytopes.to_arrays().items():
        np.testing.assert_array_equal(v, ref[k])
    assert p.fcfg.knots_per_phase == cfg.formulation.knots_per_phase
    from pipeline.rhp.loop import RELEASED_KEYS  # every released rhp setting reaches the planner's loop

    rhp = json.loads((folder / "planner.json").read_text())["rhp"]
    assert set(RELEASED_KEYS) <= set(rhp)
    assert p.rcfg.lg_guess == rhp["lg_guess"] == cfg.rhp.lg_guess and p.rcfg.lg_retry_cold == rhp["lg_retry_cold"]
    assert p.robot.mass == pytest.approx(kin.read_json("robot.json")["mass"])
    assert (p.oracle is None) == (not man["oracle_families"])
    if man["oracle_families"]:  # the published oracle(s) and their held-out metrics
        assert man["lineage"]["augment"]["version"] == art.manifest["inputs"]["augment"]
        assert man["heldout_metrics"]["oracle"]
    g = p.select_gait("half_cheetah", "J1", 0.0, 1.0, 0.8)
    assert g.success and g.verified and abs(sum(g.probabilities.values()) - 1) < 1e-9
    assert g.gait_key in g.probabilities and g.probabilities[g.gait_key] == max(g.probabilities.values())


def _copy(folder, tmp_path):
    dst = tmp_path / "release"
    shutil.copytree(folder, dst)
    return dst


def test_tamper_detection(release, tmp_path):
    folder = release["folder"]
    names = sorted(f.relative_to(folder).as_posix() for f in folder.rglob("*") if f.is_file())
    assert MANIFEST in names and len(names) >= 8
    for name in names:  # one flipped byte in any file is refused, naming the file
        for frac in ((0.0, 0.5, 0.999) if name == MANIFEST else (0.5,)):
            dst = _copy(folder, tmp_path / f"{name.replace('/', '_')}-{frac}")
            f = dst / name
            b = bytearray(f.read_bytes())
            b[int(frac * (len(b) - 1))] ^= 0xFF
            f.write_bytes(bytes(b))
            with pytest.raises(ReleaseError, match=name.split("/")[-1].replace(".", r"\.")):
                Planner.load(dst)
    dst = _copy(folder, tmp_path / "missing")
    (dst / "polytopes.npz").unlink()
    with pytest.raises(ReleaseError, match=r"polytopes\.npz: missing"):
        Planner.load(dst)
    dst = _copy(folder, tmp_path / "foreign")
    (dst / "gait" / "extra.json").write_text("{}")
    with pytest.raises(ReleaseError, match=r"gait/extra\.json: foreign file"):
        Planner.load(dst)
    dst = _copy(folder, tmp_path / "schema")  # another schema version (manifest otherwise intact)
    man = json.loads((dst / MANIFEST).read_text())
    man["schema_version"] = "mclearn-release/0"
    (dst / MANIFEST).write_text(canonical_text(man))
    with pytest.raises(ReleaseError, match=r"schema_version 'mclearn-release/0'"):
        Planner.load(dst)


def test_import_isolation_and_plan(release):
    """Import and plan in a fresh interpreter where the heavy modules cannot be imported."""
    code = f"""
import sys, importlib.abc
BLOCKED = {BLOCKED!r}
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ImportError(f"blocked: {{name}}")
sys.meta_path.insert(0, Block())
from pipeline.planner import Planner
p = Planner.load({str(release["folder"])!r})
cycles = list(p.plan_episode({str(SAMPLE)!r}, n_cycles=2, mode="baseline"))
assert len(cycles) == 2 and all(c.success and c.verified for c in cycles), [c.summary() for c in cycles]
if p.oracle is not None:  # the published oracle runs too (its quality is the smoke model's)
    lg = p.plan_cycle(p.initial_state({str(SAMPLE)!r}), {str(SAMPLE)!r})
    assert lg.mode == "lg-lookahead" and lg.local_objective is not None
g = p.select_gait("half_cheetah", "J1", 0.0, 1.2, 1.0)
assert g.success, g.summary()
bad = [m for m in sys.modules if m.split(".")[0] in BLOCKED]
assert not bad, bad
print("OK", cycles[1].footstep.tolist())
"""
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=300,
                       env=dict(os.environ, PYTHONPATH=str(REPO)))
    assert r.returncode == 0 and "OK" in r.stdout, r.stdout + r.stderr


def test_same_plans_as_the_offline_loop(release):
    """planner.rhp in baseline mode = pipeline.rhp.loop.run_episode on the same inputs (1e-6)."""
    from pipeline.rhp.loop import RHPConfig, run_episode

    p = Planner.load(release["folder"])
    t = p.check_terrain(SAMPLE)
    cycles = list(p.plan_episode(t, n_cycles=4, mode="baseline"))
    rc = RHPConfig(method="baseline", prediction_steps=1, max_cycles=4)
    rows, ep, _ = run_episode(t, rc, p.fcfg, p.scfg, p.robot, p.polytopes)
    assert ep["success"] and len(rows) == len(cycles) == 4
    for c, r in zip(cycles, rows):
        assert c.success and c.mode == "baseline" and c.swing_side == r["swing_side"]
        np.testing.assert_allclose(c.footstep, r["footstep"], atol=1e-6)
        np.testing.assert_allclose(c.phase_durations, r["phase_durations"], atol=1e-6)
        np.testing.assert_allclose(c.com[-1], r["x_terminal"][:3], atol=1e-6)
    if p.oracle is not None:  # the published oracle: LG-fallback as the offline loop runs it
        net = p.oracle.network_for(t.family)
        rows_lg, _, _ = run_episode(t, RHPConfig(method="lg-fallback", prediction_steps=0, max_cycles=4), p.fcfg,
                                    p.scfg, p.robot, p.polytopes, oracle=net)
        lg = list(p.plan_episode(t, n_cycles=4, mode="lg-fallback"))
        assert len(lg) == len(rows_lg) >= 1
        for c, r in zip(lg, rows_lg):
            assert c.success == r["success"] and c.fallback_used == r["fallback_used"]
            np.testing.assert_allclose(c.footstep, r["footstep"], atol=1e-6)
            np.testing.assert_allclose(c.phase_durations, r["phase_durations"], atol=1e-6)
            np.testing.assert_allclose(c.local_objective["footstep"], r["local_objective"][9:12], atol=1e-9)
    # plan_cycle step by step (warm starts kept between consecutive calls) gives the same plan
    st_ = p.initial_state(t)
    for r in rows:
        c = p.plan_cycle(st_, t, mode="baseline")
        np.testing.assert_allclose(c.footstep, r["footstep"], atol=1e-6)
        st_ = c.next_state


class ReplayOracle:
    """Stand-in oracle (tests only): replays the 14 outputs of the offline baseline rollout's
    cycles in order (a near-perfect oracle); `bad_durations` predicts 3 s phases, outside the
    phase-duration bounds, so eq. 26 makes the LG cycle infeasible."""

    def __init__(self, rows, bad_durations=False):
        from pipeline.oracle.features import oracle_targets

        self.ys = [oracle_targets(r["x_terminal"], r["footstep"], r["phase_durations"], r["stance_foot"],
                                  np.reshape(r["stance_patch_vertices"], (4, 3)),
                                  self._landing(r)) for r in rows]
        if bad_durations:
            for y in self.ys:
                y[-3:] = [3.0, 6.0, 9.0]
        self.k = 0

    landing = {}

    def _landing(self, r):
        return self.landing[r["cycle"]]

    def predict(self, X):
        assert np.shape(X) == (85,)
        y = self.ys[self.k % len(self.ys)]
        self.k += 1
        return y


def _replay(p, t, n, bad=False):
    from pipeline.rhp.loop import RHPConfig, run_episode

    rows, ep, _ = run_episode(t, RHPConfig(method="baseline", prediction_steps=1, max_cycles=n), p.fcfg, p.scfg,
                              p.robot, p.polytopes)
    assert ep["success"]
    ReplayOracle.landing = {i: t.step_patch(i).vertices for i in range(n)}
    return ReplayOracle(rows, bad)


def test_lg_cycles_and_fallback(release):
    p = Planner.load(release["folder"])
    t = p.check_terrain(SAMPLE)
    p.oracle = _replay(p, t, 3)
    lg = list(p.plan_episode(t, n_cycles=3, mode="lg-fallback"))
    assert len(lg) == 3 and all(c.success and c.verified for c in lg), [c.summary() for c in lg]
    assert all(c.mode == "lg-fallback" and not c.fallback_used and not c.fallback_link for c in lg), \
        [c.summary() for c in lg]
    for c in lg:  # the replayed ground truth is tracked (eq. 25 weight 1e4)
        assert np.linalg.norm(c.footstep - np.asarray(c.local_objective["footstep"])) < 0.02
    p.oracle = _replay(p, t, 2, bad=True)
    fb = list(p.plan_episode(t, n_cycles=2, mode="lg-fallback"))
    assert len(fb) == 2 and all(c.success and c.fallback_used and c.fallback_link in ("lg-wide", "baseline-1")
                                and c.lg_status for c in fb), [c.summary() for c in fb]
    p.oracle.k = 0
    only = list(p.plan_episode(t, n_cycles=2, mode="lg"))
    assert len(only) == 1 and not only[0].success and only[0].mode == "lg"


def test_the_planner_plans_a_budgeted_cycle_within_its_budget(release, monkeypatch):
    """rhp.fallback_budget (ours) in the planner: cycle 1's budget is cycle 0's execution duration
    (cycle 0 has none). With a clock that moves 1e5 s whenever it is read, cycle 1 has nothing left
    before its LG solve, so nothing is solved and it fails Budget_Spent (the real clock decides nothing)."""
    import pipeline.rhp.budget as budget
    from pipeline.checks import ConfigError

    p = Planner.load(release["folder"])
    t = p.check_terrain(SAMPLE)
    oracle = _replay(p, t, 2)
    now = [0.0]

    def clock():
        now[0] += 1e5
        return now[0]

    monkeypatch.setattr(budget, "clock", clock)
    p.oracle = oracle
    free = list(p.plan_episode(t, n_cycles=2, mode="lg-fallback"))
    assert [c.success for c in free] == [True, True]
    oracle.k = 0
    timed = list(p.with_rhp(fallback_budget=1.0).plan_episode(t, n_cycles=2, mode="lg-fallback"))
    assert timed[0].success and timed[0].status == free[0].status
    assert len(timed) == 2 and not timed[1].success and timed[1].status == budget.BUDGET_SPENT
    assert timed[1].iterations == 0
    # the LG attempt itself had no time: the chain is not entered, the record is the LG cycle's
    assert timed[1].fallback_link == "" and not timed[1].fallback_used
    assert (timed[1].method, timed[1].prediction_steps) == ("baseline", 0)
    with pytest.raises(ConfigError, match="rhp.fallback_budget"):
        p.with_rhp(fallback_budget=-1.0)


def test_start_projection_moves_a_measured_com_just_outside_eq16_inside_and_plans(release):
    """rhp.start_projection (ours): a start CoM raised 4 mm past a CoM polytope (eq. 16) of the
    stance feet makes the cycle NLP infeasible; with the projection on, the planner moves it the
    least distance that puts it start_projection_margin inside and the cycle verifies. A start
    inside the polytopes is left as it is (the same plan as without the option), and a start
    farther out than the option allows is not moved."""
    from pipeline.kinematics import project_com

    p = Planner.load(release["folder"])
    t = p.check_terrain(SAMPLE)
    st0 = p.initial_state(t)
    feet = {s: (st0.feet[s], t.patches[st0.foot_patch[s]].rotation) for s in ("L", "R")}

    def violation(c):
        return max(float((p.polytopes.com(s).A @ R.T @ (c - f) - p.polytopes.com(s).b).max()) for s, (f, R) in feet.items())

    lo, hi = 0.0, 0.5  # how far up the CoM leaves the polytopes: bisection on the height
    for _ in range(60):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if violation(st0.x[:3] + [0, 0, mid]) < 0 else (lo, mid)
    out = st0.x.copy()
    out[2] += hi + 0.004
    assert violation(out[:3]) > 0.002
    c, d = project_com(out[:3], feet, p.polytopes, margin=0.003)
    assert violation(c) <= -0.003 + 1e-7 and 0.004 < d < 0.02
    assert project_com(st0.x[:3], feet, p.polytopes, margin=0.0) == (pytest.approx(st0.x[:3]), 0.0)

    state = {"x": out.tolist(), "feet": {s: v.tolist() for s, v in st0.feet.items()}, "foot_patch": dict(st0.foot_patch),
             "step": st0.step}
    plain = p.plan_cycle(state, t, mode="baseline")
    assert not plain.success and plain.start_shift == 0.0
    proj = p.with_rhp(start_projection=0.02).plan_cycle(state, t, mode="baseline")
    assert proj.success and proj.verified, proj.summary()
    assert proj.start_shift == pytest.approx(d, abs=1e-6) and np.allclose(proj.com[0], c, atol=1e-6)
    assert not p.with_rhp(start_projection=0.004).plan_cycle(state, t, mode="baseline").success  # too far
    inside = p.with_rhp(start_projection=0.02).plan_cycle(st0, t, mode="baseline")
    again = p.with_rhp(start_projection=0.0).plan_cycle(st0, t, mode="baseline")  # with_rhp: fresh memory
    assert inside.success and inside.start_shift == 0.0 and np.array_equal(inside.com, again.com)
    from pipeline.checks import ConfigError

    with pytest.raises(ConfigError, match="rhp.start_projection"):
        p.with_rhp(start_projection=-1.0)


def test_input_errors_name_what_and_where(release):
    p = Planner.load(release["folder"])
    d = json.loads(SAMPLE.read_text())

    def bad(mutate, err, match):
        dd = json.loads(json.dumps(d))
        mutate(dd)
        with pytest.raises(err, match=match):
            p.check_terrain(dd)

    bad(lambda x: x["patches"][3][1].__setitem__(2, float("nan")), NonFiniteInputError, r"patches\[3\]\.vertices\[1, 2\]")
    bad(lambda x: x["patches"][4].pop(), InputShapeError, r"patches\[4\]\.vertices: expected shape \(4, 3\)")
    bad(lambda x: x["patches"][2][0].__setitem__(2, 0.3), PatchGeometryError, r"patches\[2\]: not planar")
    bad(lambda x: x["patches"][2].reverse(), PatchGeometryError, r"patches\[2\]: .*counter-clockwise")
    bad(lambda x: [v.__setitem__(0, v[0] + 3.0) for v in x["patches"][5]], OutOfReachError, r"patches\[5\]")
    bad(lambda x: x.__setitem__("patches", x["patches"][:2]), InputShapeError, "at least one stepping patch")
    tiny = [[0.30, 0.05, 0.0], [0.25, 0.05, 0.0], [0.25, 0.0, 0.0], [0.30, 0.0, 0.0]]
    bad(lambda x: x["patches"].__setitem__(2, tiny), PatchGeometryError, "smaller than the foot")
    t = p.check_terrain(d)
    s = p.initial_state(t)
    s.x = np.r_[s.x[:8], np.inf]
    with pytest.raises(NonFiniteInputError, match=r"state\.x\[8\]"):
        p.plan_cycle(s, t)
    s = p.initial_state(t)
    s.feet["L"] = s.feet["L"] + [0, 0, 0.2]
    with pytest.raises(OutOfReachError, match=r"state\.feet\['L'\]"):
        p.plan_cycle(s, t)
    for kw, match in ((dict(v=5.0), r"v=5"), (dict(T=0.1), r"T=0.1"), (dict(slope=7.0), "slope=7"),
                      (dict(robot="dog"), "robot='dog'"), (dict(v=float("nan")), "not finite")):
        a = {**dict(robot="half_cheetah", objective="J1", slope=0.0, v=1.0, T=0.8), **kw}
        with pytest.raises((TaskRangeError, NonFiniteInputError), match=match):
            p.select_gait(**a)


def test_warm_up_builds_every_gait_region_so_queries_build_nothing(release):
    from pipeline.formulations.gait import cache as gait_cache

    p = Planner.load(release["folder"])
    with pytest.raises(InputShapeError, match=r"warm_up\(warm_start='cold'\): allowed"):
        p.warm_up(warm_start="cold")
    gait_cache._CACHE.clear()
    p.warm_up()
    built = set(gait_cache._CACHE)
    assert len(built) == sum(len(g.regions) for g in p.gait_groups) > 0
    for g in p.gait_groups:  # every region's gait, queried where the map predicts it
        for key, region in g.regions.items():
            v, T = (float(x) for x in np.asarray(region["X"], float)[0]) if "X" in region else (
                np.mean(g.v_range), np.mean(g.T_range))
            p.select_gait(g.model, g.objective, g.slope_deg, v, T)
    assert set(gait_cache._CACHE) == built


def test_cli_plan_writes_plot(release, tmp_path):
    png = tmp_path / "plan.png"
    r = subprocess.run([sys.executable, "-m", "pipeline.planner", "plan", "--release", str(release["folder"]),
                        "--terrain", str(SAMPLE), "--cycles", "2", "--mode", "baseline", "--plot", str(png)], cwd=REPO,
                       capture_output=True, text=True, timeout=300, env=dict(os.environ, PYTHONPATH=str(REPO)))
    assert r.returncode == 0, r.stdout + r.stderr
    assert "2/2 cycles planned and verified" in r.stdout and png.stat().st_size > 1000
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"patches": [[[0, 0, 0]] * 4] * 3}))
    r = subprocess.run([sys.executable, "-m", "pipeline.planner", "plan", "--release", str(release["folder"]),
                        "--terrain", str(bad)], cwd=REPO, capture_output=True, text=True, timeout=300,
                       env=dict(os.environ, PYTHONPATH=str(REPO)))
    assert r.returncode == 2 and "degenerate" in r.stderr


# --- fuzzing the input checks (hypothesis): thousands of malformed inputs, no other exception ----
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as hs  # noqa: E402

_JUNK = hs.recursive(hs.none() | hs.booleans() | hs.floats(allow_nan=True, allow_infinity=True)
                     | hs.integers(-10 ** 30, 10 ** 30) | hs.text(max_size=4),
                     lambda c: hs.lists(c, max_size=5) | hs.dictionaries(hs.text(max_size=3), c, max_size=3),
                     max_leaves=16)
_NUM = hs.floats(allow_nan=True, allow_infinity=True) | hs.floats(-3, 3)
_MUTATIONS = ("junk_patch", "junk_vertex", "junk_coord", "perturb", "shift", "scale", "permute", "drop",
              "junk_field", "junk_top", "extra_vertex")


@hs.composite
def _terrain_inputs(draw):
    d = json.loads(SAMPLE.read_text())
    for _ in range(draw(hs.integers(1, 3))):
        if not isinstance(d, dict) or not isinstance(d.get("patches"), list) or not d["patches"]:
            break
        P = d["patches"]
        i = draw(hs.integers(0, len(P) - 1))
        kind = draw(hs.sampled_from(_MUTATIONS))
        ok_patch = isinstance(P[i], list) and len(P[i]) == 4 and all(
            isinstance(v, list) and len(v) == 3 and all(type(a) in (int, float) for a in v) for v in P[i])
        if kind == "junk_patch":
            P[i] = draw(_JUNK)
        elif kind == "junk_vertex" and isinstance(P[i], list) and P[i]:
            P[i][draw(hs.integers(0, len(P[i]) - 1))] = draw(_JUNK)
        elif kind == "junk_coord" and ok_patch:
            P[i][draw(hs.integers(0, 3))][draw(hs.integers(0, 2))] = draw(_NUM | _JUNK)
        elif kind == "perturb" and ok_patch:
            P[i][draw(hs.integers(0, 3))][draw(hs.integers(0, 2))] += draw(hs.floats(-2, 2))
        elif kind == "shift" and ok_patch:
            off = [draw(hs.floats(-20, 20)) for _ in range(3)]
            P[i] = [[a + o for a, o in zip(v, off)] for v in P[i]]
        elif kind == "scale" and ok_patch:
            s = draw(hs.floats(0, 3))
            c = np.mean(P[i], axis=0)
            P[i] = (c + s * (np.asarray(P[i]) - c)).tolist()
        elif kind == "permute" and ok_patch:
            P[i] = [P[i][j] for j in draw(hs.permutations(range(4)))]
        elif kind == "drop":
            d["patches"] = P[:draw(hs.integers(0, len(P)))]
        elif kind == "junk_field":
            d[draw(hs.sampled_from(["format", "patches", "terrain_id", "family"]))] = draw(_JUNK)
        elif kind == "junk_top":
            d = draw(_JUNK)
        elif kind == "extra_vertex" and ok_patch:
            P[i] = P[i] + [P[i][0]]
    return d


def _only_input_errors(fn, *args, **kw):
    from pipeline.planner import PlannerInputError

    try:
        fn(*args, **kw)
        return "ok"
    except PlannerInputError as e:
        assert str(e), "an input error must say what and where"
        return type(e).__name__


@pytest.fixture(scope="module")
def planner(release):
    return Planner.load(release["folder"])


_FUZZ = settings(max_examples=1500, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)


@_FUZZ
@given(data=hs.data())
def test_fuzz_terrain(planner, data):
    d = data.draw(_terrain_inputs())
    _only_input_errors(planner.check_terrain, d)


@hs.composite
def _state_inputs(draw):
    s = {"x": [0.0, 0.0, 0.75, 0, 0, 0, 0, 0, 0], "feet": {"L": [0.0, 0.1, 0.0], "R": [0.0, -0.1, 0.0]},
         "foot_patch": {"L": 0, "R": 1}, "step": 0}
    for _ in range(draw(hs.integers(1, 3))):
        kind = draw(hs.sampled_from(["x", "x_entry", "feet", "foot", "foot_entry", "foot_patch", "step", "key", "top"]))
        if not isinstance(s, dict):
            break
        if kind == "x":
            s["x"] = draw(_JUNK)
        elif kind == "x_entry" and isinstance(s.get("x"), list) and s["x"]:
            s["x"][draw(hs.integers(0, len(s["x"]) - 1))] = draw(_NUM | _JUNK)
        elif kind == "feet":
            s["feet"] = draw(_JUNK)
        elif kind == "foot" and isinstance(s.get("feet"), dict):
            s["feet"][draw(hs.sampled_from(["L", "R", "X"]))] = draw(_JUNK | hs.lists(hs.floats(-3, 3), min_size=3, max_size=3))
        elif kind == "foot_entry" and isinstance(s.get("feet"), dict) and isinstance(s["feet"].get("L"), list) and s["feet"]["L"]:
            s["feet"]["L"][draw(hs.integers(0, len(s["feet"]["L"]) - 1))] = draw(_NUM)
        elif kind == "foot_patch":
            s["foot_patch"] = draw(_JUNK | hs.fixed_dictionaries({"L": hs.integers(-3, 12), "R": hs.integers(-3, 12)}))
        elif kind == "step":
            s["step"] = draw(_JUNK | hs.integers(-5, 20))
        elif kind == "key":
            s.pop(draw(hs.sampled_from(["x", "feet", "foot_patch"])), None)
        elif kind == "top":
            s = draw(_JUNK)
    return s


@_FUZZ
@given(data=hs.data())
def test_fuzz_state(planner, data):
    from pipeline.planner.inputs import check_state

    t = planner.check_terrain(SAMPLE)
    _only_input_errors(check_state, data.draw(_state_inputs()), t, planner.reach)


@_FUZZ
@given(robot=hs.sampled_from(["half_cheetah", "anymal"]) | _JUNK, objective=hs.sampled_from(["J1", "J2"]) | _JUNK,
       slope=hs.sampled_from([0.0, 20.0]) | _NUM | _JUNK, v=_NUM | hs.floats(-1, 4) | _JUNK,
       T=_NUM | hs.floats(0, 3) | _JUNK, ws=hs.sampled_from(["knn", "mean", "none"]) | _JUNK)
def test_fuzz_gait_task(planner, robot, objective, slope, v, T, ws):
    _only_input_errors(planner.check_gait_task, robot, objective, slope, v, T, ws)


def test_smoke_evaluate(release):
    """Stage evaluate on the smoke release: gait tasks and (train, smoke has no test) terrains
    through the published planner."""
    from pipeline.config import compose

    cfg = compose(["experiment=smoke", f"paths.artifacts={release['root']}", "progress=false", "parallel.n_jobs=2",
                   "publish.name=test-release", "evaluate.terrain_split=train", "evaluate.max_terrains_per_family=1",
                   "evaluate.max_cycles=2"])
    art = st.run_by_name("evaluate", cfg)
    assert art.manifest["inputs"]["publish"] == release["art"].version  # the published release, not offline code
    s = json.loads(art.file("summary.json").read_text())
    g = s["gait"]["all"]
    assert g["n_tasks"] >= 1 and {"knn", "mean", "none"} <= set(g)
    gait = art.read_table("gait")
    assert set(gait.warm_start) == {"knn", "mean", "none"}
    assert (~gait.consistent | gait.success).all()  # consistent only when converged and verified
    assert (gait.reference_time_s > 0).all()
    rhp = art.read_table("rhp")
    base = rhp[rhp.variant == "baseline-ps1"]
    assert len(base) == 2 and base.available.all() and (base.cycles_run >= 1).all()
    lg = rhp[rhp.variant.isin(["lg", "lg-fallback"])]
    assert lg.available.all() == bool(release["art"].manifest["metrics"]["oracle_families"])
    rep = art.file("report.md").read_text()
    assert "Table 7" in rep and "93.66" in rep and "baseline-ps1" in rep
    assert art.file("gait_times.png").stat().st_size > 1000


def test_online_closed_loop_walks_talos_in_pybullet(release):
    """The release's planner walks Talos in PyBullet cycle by cycle (pipeline.sim.online): without
    feedback each cycle starts from the planner's own prediction (the same cycles as Planner.rhp);
    with feedback from the simulated state, which differs from the prediction."""
    from pipeline.sim.episode import SimConfig
    from pipeline.sim.online import simulate_online

    p = Planner.load(release["folder"])
    t = p.check_terrain(SAMPLE)
    cfg = SimConfig(settle_time=0.3)
    ref = list(p.plan_episode(t, n_cycles=2, mode="baseline"))
    assert len(ref) == 2 and all(c.success for c in ref)
    m0, _, _, c0 = simulate_online(p, t, cfg, mode="baseline", n_cycles=2, feedback=())
    assert not m0["fell"] and m0["plan_success"] and m0["steps_landed"] == 2, m0
    assert np.allclose(c0[1]["x_init"], ref[0].next_state.x, atol=1e-6)
    assert all(np.allclose(a["footstep"], b.footstep, atol=1e-4) for a, b in zip(c0, ref))
    m1, _, _, c1 = simulate_online(p, t, cfg, mode="baseline", n_cycles=2)  # every measured quantity
    x_pred, x_meas = ref[0].next_state.x, np.asarray(c1[1]["x_init"])
    assert not c1[1]["from_prediction"] and m1["cycles_from_prediction"] == 0
    assert np.abs(x_meas - x_pred).max() > 1e-3  # the simulated state, not the prediction
    assert np.linalg.norm(x_meas[:3] - x_pred[:3]) < 0.05 and m1["state_jump_com"] < 0.05
    assert not m1["fell"] and m1["steps_landed"] == 2, m1


def test_online_feedback_names_are_checked_and_measured_feet_land_on_their_patch(release):
    from pipeline.checks import ConfigError
    from pipeline.planner.inputs import check_state
    from pipeline.sim.online import measured_state, simulate_online

    p = Planner.load(release["folder"])
    t = p.check_terrain(SAMPLE)
    with pytest.raises(ConfigError, match=r"feedback: got \['com', 'velocity'\]; allowed: .*'com_vel'"):
        simulate_online(p, t, None, feedback=("com", "velocity"))
    st = p.initial_state(t)
    meas = {"com": st.x[:3] + 0.01, "com_vel": np.full(3, 0.1), "L": np.full(3, 2.0),
            "soles": {"L": st.feet["L"] + [0.3, 0.02, 0.03], "R": st.feet["R"] + [0.01, 0.0, -0.002]}}
    new = measured_state(meas, st, t)
    check_state(new, t, p.reach)  # the planner accepts it: each sole on its patch (clipped inside)
    assert np.allclose(new.x, np.r_[meas["com"], meas["com_vel"], meas["L"]])
    patch = t.patches[st.foot_patch["L"]]
    assert patch.contains(new.feet["L"], tol=1e-6)  # 10 cm off its front edge: clipped 1 mm inside
    assert new.feet["L"][0] == pytest.approx(patch.vertices[:, 0].max() - 1e-3, abs=1e-6)
    assert new.feet["R"] == pytest.approx(st.feet["R"] + [0.01, 0.0, 0.0], abs=1e-9)  # onto the plane
    only_com = measured_state(meas, st, t, feedback=("com",))
    assert np.allclose(only_com.x[3:], st.x[3:]) and np.allclose(only_com.feet["R"], st.feet["R"])


def test_validate_online_task_row_fits_the_episode_schema(release):
    """validate's closed-loop task (variant online) on a published terrain: one planned step
    walked, the row self-describing (execution, feedback) and inside EPISODE_SCHEMA."""
    import dataclasses

    import pyarrow as pa

    from pipeline.sim.validate import EPISODE_SCHEMA, ValidateConfig, validate_online_task

    store = st.store_of(release["cfg"])
    patches = store.load("terrains", store.latest("terrains")).read_table("patches")
    tid = sorted(patches[patches.family == "moderate"].terrain_id.unique())[0]
    vcfg = ValidateConfig(settle_time=0.3, online_methods=["baseline"], online_feedback=["com", "feet"])
    task = {"terrain_id": tid, "family": "moderate", "method": "baseline", "release": str(release["folder"]),
            "patches": patches[patches.terrain_id == tid].to_dict("records"), "feedback": ["com", "feet"],
            "n_cycles": 1, "sim": dataclasses.asdict(vcfg.sim_config())}
    row = validate_online_task(task)["episodes"][0]
    assert row["variant"] == "online" and row["execution"] == "closed-loop" and row["feedback"] == "com,feet"
    assert row["plan_success"] and row["cycles"] == 1 and row["steps_landed"] == 1 and not row["fell"], row
    assert row["past_large_slope"] is None and row["large_step"] is None  # a moderate terrain
    table = pa.Table.from_pylist([row], schema=EPISODE_SCHEMA)
    assert table.column("execution")[0].as_py() == "closed-loop"
    from pipeline.checks import ConfigError
    with pytest.raises(ConfigError, match="validate.online_methods"):
        ValidateConfig(online_methods=["lgg"])


def test_a_terrain_without_a_known_family_is_refused_for_the_oracle(release):
    """Without its family the planner would take another family's oracle and eq. 26 slack."""
    p = Planner.load(release["folder"])
    assert p.oracle is not None and p.oracle.families == ["large", "moderate"]
    d = json.loads(SAMPLE.read_text())
    d.pop("family")
    with pytest.raises(InputShapeError, match=r"terrain.family: got 'custom'; this release has oracles for"):
        p.plan_cycle(p.initial_state(d), d, mode="lg")
    base = p.plan_cycle(p.initial_state(d), d, mode="baseline")  # the baseline needs no family
    assert base.mode == "baseline"


def test_lg_gated_is_refused_for_a_release_of_single_networks(release):
    """lg-gated compares ensemble members; a release whose oracles are one network each has none."""
    p = Planner.load(release["folder"])
    assert all(p.oracle.network_for(f).ensemble_spread is None for f in p.oracle.families)
    d = json.loads(SAMPLE.read_text())
    with pytest.raises(InputShapeError, match=r"mode 'lg-gated'.*single networks.*oracle.ensemble >= 2"):
        p.plan_cycle(p.initial_state(d), d, mode="lg-gated")
    with pytest.raises(InputShapeError, match=r"allowed: \['lg-lookahead', 'lg-fallback', 'lg', 'lg-gated', 'baseline'\]"):
        p.plan_cycle(p.initial_state(d), d, mode="gated")


def test_released_rhp_settings_can_be_overridden_at_load_and_are_checked(release):
    """Planner.load(..., rhp=...) / with_rhp: a released RHP setting replaced (an LG iteration cap
    reaches the LG solves' settings); an unknown key or a bad value fails naming it."""
    from pipeline.checks import ConfigError
    from pipeline.planner import PlannerInputError
    from pipeline.rhp.cycle import guided_solver

    base = Planner.load(release["folder"])
    p = Planner.load(release["folder"], rhp={"lg_max_iter": 60})
    assert base.rcfg.lg_max_iter is None and p.rcfg.lg_max_iter == 60
    assert guided_solver(p.scfg, p.rcfg).max_iter == 60 and guided_solver(base.scfg, base.rcfg).max_iter == base.scfg.max_iter
    assert p.rcfg.lg_slack == base.rcfg.lg_slack  # the other released settings stay the release's
    with pytest.raises(PlannerInputError, match=r"\['max_cycles'\]: allowed \[.*'lg_max_iter'"):
        base.with_rhp(max_cycles=3)
    with pytest.raises(ConfigError, match=r"rhp.lg_max_iter"):
        base.with_rhp(lg_max_iter=0)
    assert base.rcfg.lg_max_iter is None  # a refused override leaves the planner as it was
    # the same settings reach the simulation's planner process (bench-sim --planner-rhp)
    from benchmarks.sim import planner_settings
    from pipeline.sim import cached_planner

    rhp = planner_settings("lg_max_iter=60,gate_chain=[baseline-1, baseline-2]")
    assert rhp == (("gate_chain", ("baseline-1", "baseline-2")), ("lg_max_iter", 60))
    sp = cached_planner(str(release["folder"]), rhp)
    assert sp.rcfg.lg_max_iter == 60 and list(sp.rcfg.gate_chain) == ["baseline-1", "baseline-2"]
    assert cached_planner(str(release["folder"])).rcfg.lg_max_iter is None
