"""docs/results.md is rendered from a store's LATEST artifacts and the bench JSON (pipeline.results):
a tiny hand-made store, the numbers of its files in the output, the thesis beside, provenance,
missing stages named, links that resolve, the README block replaced."""

import csv
import json
from datetime import datetime, timezone
from pathlib import Path

from pipeline.results import BEGIN, END, main, render, update_readme

SUCCESS_COLS = [
    "family",
    "method",
    "prediction_steps",
    "evaluated_on",
    "episodes",
    "ep_success_offline",
    "thesis_ep_success_offline",
    "ep_success_online",
    "thesis_ep_success_online",
    "cy_success_offline",
    "thesis_cy_success_offline",
    "cy_success_online",
    "thesis_cy_success_online",
]


def _artifact(root: Path, stage: str, version: str, metrics=None, files=None, commit="abc1234567"):
    d = root / stage / version
    d.mkdir(parents=True)
    for name, text in (files or {}).items():
        (d / name).write_text(text)
    man = {
        "stage": stage,
        "version": version,
        "created_at": "2026-12-23T17:02:03+00:00",
        "git": {"commit": commit, "dirty": False},
        "wall_s": 120.0,
        "metrics": metrics or {},
        "files": {n: {} for n in files or {}},
    }
    (d / "manifest.json").write_text(json.dumps(man))
    (root / stage / "LATEST").write_text(version + "\n")
    return d


def _csv(rows, cols) -> str:
    import io

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols)
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue()


def _bench_json(path, created_at: str, git: dict, results: dict) -> None:
    """A benchmark JSON as benchmarks.common.write_bench lays it out."""
    path.write_text(json.dumps({"benchmark": path.stem, "created_at": created_at, "git": git,
                                "machine": {"cores": 2, "cpu": "AMD EPYC"}, "results": results}))


def _store(tmp_path: Path) -> Path:
    root = tmp_path / "store"
    success = [
        dict(
            zip(
                SUCCESS_COLS,
                [
                    "moderate",
                    "baseline",
                    1,
                    "all",
                    6,
                    83.33,
                    100.0,
                    50.0,
                    0.0,
                    97.5,
                    100.0,
                    61.25,
                    51.31,
                ],
            )
        ),
        dict(
            zip(
                SUCCESS_COLS,
                ["large", "lg", 0, "train", 29, 62.07, 79.9, 55.17, 76.1, 91.0, 95.99, 90.0, 95.0],
            )
        ),
    ]
    lg_cols = [
        "family",
        "method",
        "evaluated_on",
        "cycles",
        "solve_time_mean",
        "solve_time_std",
        "solve_time_median",
        "solve_time_p90",
        "time_budget_mean",
        "time_budget_std",
    ]
    lg = [dict(zip(lg_cols, ["large", "lg", "test", 40, 0.08, 0.05, 0.0631, 0.19, 2.0, 0.3]))]
    old = _artifact(
        root,
        "rhp-report",
        "0ld0ld0ld0ld0ld0",
        files={"success.csv": _csv([dict(success[0], ep_success_offline=11.11)], SUCCESS_COLS)},
    )
    assert old.is_dir()  # an older version the LATEST pointer no longer names
    (root / "rhp-report" / "LATEST").unlink()
    _artifact(
        root,
        "rhp-report",
        "1234abcd1234abcd",
        files={
            "success.csv": _csv(success, SUCCESS_COLS),
            "timing.csv": "",
            "lg_timing.csv": _csv(lg, lg_cols),
            "episode.png": "png",
        },
    )
    _artifact(
        root,
        "gait-map",
        "feedfeedfeedfeed",
        metrics={
            "groups": {
                "half_cheetah_J1_0deg": {
                    "n_train": 40,
                    "n_test": 50,
                    "test_accuracy": 0.94,
                    "test_accuracy_within_0.01": 1.0,
                    "temperature": 1.7,
                }
            }
        },
    )
    bench = root / "bench"
    bench.mkdir()
    _bench_json(bench / "planner.json", "2026-12-22T10:00:00+00:00", {"commit": "9876543210fedcba", "dirty": True},
                {"import_s": 0.56, "load_s": 0.14, "later_plan_cycle_median_s": 0.07})
    fam = lambda large, moderate: {"large": {"crossed": large, "terrains": 12},  # noqa: E731
                                   "moderate": {"all_cycles": moderate, "terrains": 12}}
    _bench_json(bench / "release_fresh.json", "2026-12-24T08:00:00+00:00", {"commit": "fedcba9876543210", "dirty": False},
                {"releases": {"demo": {"created_at": "2026-12-23"}}, "terrains_per_family": 12,
                 "summary": {"demo": {"lg": fam(2, 10), "baseline": fam(8, 12)},
                             "demo+capped": {"lg": fam(3, 10), "baseline": fam(8, 12)}},
                 "rhp_variants": {"capped": {"lg_max_iter": 50}}})
    _bench_json(bench / "release_fresh_100.json", "2026-12-24T21:00:00+00:00", {"commit": "fedcba9876543210", "dirty": False},
                {"terrains_per_family": 100, "seed": 20261224,
                 "summary": {"demo": {"lg-lookahead": {"large": {"crossed": 75, "terrains": 100},
                                                       "moderate": {"all_cycles": 97, "terrains": 100}}}}})
    ep = lambda fell, past: {"fell": fell, "large_step": 4, "past_large_slope": past}  # noqa: E731
    _bench_json(bench / "sim_realtime.json", "2026-12-24T09:00:00+00:00", {"commit": "fedcba9876543210", "dirty": False},
                {"groups": {"realtime[x1]/lg-fallback/large/1000Hz": {
                    "episodes_detail": [ep(True, False), ep(False, True), ep(False, False)],
                    "cycles": 20, "cycles_in_time": 17}}})
    return root


def test_render_reads_the_latest_artifacts_and_names_their_source(tmp_path):
    root = _store(tmp_path)
    out = tmp_path / "docs" / "results.md"
    when = datetime(2026, 12, 23, 18, 0, tzinfo=timezone.utc)
    text, head = render(root, root / "bench", out, now=when)
    assert "Rendered 2026-12-23 18:00 UTC" in text
    # the LATEST version's numbers with the thesis's beside, not the older version's
    assert "83.3 (100.0)" in text and "11.1" not in text
    assert "62.1 (79.9)" in text
    assert "0.063 / 0.190" in text and "(0.36 +/- 0.23)" in text  # Table 4 beside ours
    assert "`1234abcd1234abcd`, commit abc12345, 2026-12-23 17:02 UTC" in text
    assert "half_cheetah_J1_0deg | 40 | 50 | 94 % | 100 % | 1.70" in text
    # stages the store lacks are named as not built, nothing is invented for them
    assert "ANYmal from `validate-gait`: not built in this store." in text
    assert "From `evaluate`: not built in this store." in text
    # the bench JSON: its commit, machine and headline times
    assert "| 2026-12-22 | 98765432+dirty | 2 cores, AMD EPYC |" in text
    assert "import 0.560 s; load 0.140 s; later cycle median 0.070 s" in text
    assert "demo: lg large 2/12, moderate 10/12, baseline large 8/12, moderate 12/12" in text
    assert ("realtime[x1]/lg-fallback/large/1000Hz: no fall 2/3, past the large slope 1/3, "
            "cycles in time 17/20") in text
    # a store outside the repository is named, not its machine's path
    assert "A store outside the repository (each stage's LATEST version)" in text and str(root) not in text
    rows = {r[0]: r for r in head}
    fresh = rows["release demo on 12 fresh large terrains: past the large patch, lg, baseline (Planner.plan_episode)"]
    assert fresh[1] == "2/12, 8/12"
    assert not any("demo+capped" in r for r in rows)  # a variant's row stays in its bench file
    hundred = "release demo on 100 fresh {} terrains (seed 20261224): {}, lg-lookahead (Planner.plan_episode)"
    assert rows[hundred.format("large", "past the large patch")][1] == "75/100"
    assert rows[hundred.format("moderate", "every cycle planned")][1] == "97/100"
    base = rows["baseline, 1 prediction step, moderate: episodes succeeded %"]
    assert base[1] == "83.3 (6 episodes)" and base[2] == "100.0"
    # the figure link resolves from the rendered file's folder
    link = text.split("[episode.png](")[1].split(")")[0]
    assert (out.parent / link).resolve() == (
        root / "rhp-report" / "1234abcd1234abcd" / "episode.png"
    )
    text2, _ = render(root, root / "bench", out, link_prefix="../artifacts", now=when)
    assert "(../artifacts/rhp-report/1234abcd1234abcd/episode.png)" in text2
    assert "[planner](../artifacts/bench/planner.json)" in text2


def test_empty_store_renders_without_inventing_numbers(tmp_path):
    text, head = render(tmp_path / "none", tmp_path / "none" / "bench", tmp_path / "r.md")
    assert head == [] and "Nothing built yet." in text and "No benchmark JSON found" in text


def test_cli_writes_the_file_and_the_readme_block(tmp_path):
    root = _store(tmp_path)
    readme = tmp_path / "README.md"
    readme.write_text(f"# x\n\nbefore\n{BEGIN}\nold table\n{END}\nafter\n")
    out = tmp_path / "results.md"
    assert main(["--out", str(out), "--readme", str(readme), f"paths.artifacts={root}"]) == 0
    assert "83.3 (100.0)" in out.read_text()
    r = readme.read_text()
    assert (
        "old table" not in r and r.startswith("# x\n\nbefore\n") and r.endswith(f"{END}\nafter\n")
    )
    assert (
        "| baseline, 1 prediction step, moderate: episodes succeeded % | 83.3 (6 episodes) | 100.0 |"
        in r
    )
    assert "| release demo on 12 fresh large terrains: past the large patch, lg, baseline (Planner.plan_episode) | 2/12, 8/12 | - |" in r
    other = tmp_path / "OTHER.md"
    other.write_text("no markers\n")
    assert update_readme(other, []) is False and other.read_text() == "no markers\n"


def test_snapshot_copies_the_reports_of_the_versions_the_config_resolves_to(tmp_path):
    import pytest

    from pipeline.checks import ConfigError
    from pipeline.config import compose
    from pipeline.results.snapshot import snapshot
    from pipeline.stage import registry, version_of

    root = tmp_path / "store"
    over = ["experiment=smoke", f"paths.artifacts={root}"]
    cfg = compose(over)
    with pytest.raises(ConfigError, match="no stage of this config is published"):
        snapshot(cfg, tmp_path / "snap", over)
    v = version_of("ground-truth", cfg, registry())
    metrics = {"families": {"large": {"episode_success": 0.8, "episodes": 300}}}
    _artifact(root, "ground-truth", v, metrics, {"report.md": "# GT report\nbody\n", "curve.csv": "a\n1\n",
                                                 "cycles.parquet": "not a report"})
    _artifact(root, "terrains", "0000000000000000", {}, {"report.md": "# another config's\n"})  # not resolved to
    out = tmp_path / "docs" / "medium"
    assert snapshot(cfg, out, over) == ["ground-truth"]
    with pytest.raises(ConfigError, match="no stage of this config is published"):
        snapshot(cfg, tmp_path / "only", over, stages=["terrains"])
    assert sorted(p.name for p in (out / "ground-truth").iterdir()) == ["curve.csv", "manifest_excerpt.json",
                                                                         "report.md"]
    text = (out / "README.md").read_text()
    assert "`experiment=smoke`" in text and str(root) not in text  # the store's path is not committed
    assert f"version `{v}`, commit abc12345" in text and "### GT report" in text
    assert "| large | 0.8 | 300 |" in text and "another config's" not in text
    ex = json.loads((out / "ground-truth" / "manifest_excerpt.json").read_text())
    assert ex["version"] == v and ex["metrics"] == metrics
    # a labelled variant sits beside the default; the index lists both
    over2 = over + ["seed=7"]
    v2 = version_of("ground-truth", compose(over2), registry())
    _artifact(root, "ground-truth", v2, {}, {"report.md": "# GT seed 7\n"})
    assert snapshot(compose(over2), out, over2, label="seed7") == ["ground-truth--seed7"]
    text = (out / "README.md").read_text()
    assert "## ground-truth\n" in text and "## ground-truth--seed7" in text and "### GT seed 7" in text
    assert "`seed=7`" in text and (out / "ground-truth" / "report.md").is_file()
    with pytest.raises(ConfigError, match="snapshot label"):
        snapshot(cfg, out, over, label="../x")
    with pytest.raises(ConfigError, match=r"exceed 0\.0 MB; largest: ground-truth/"):
        snapshot(cfg, out, over, max_bytes=10)
    assert (out / "README.md").read_text() == text  # a refused snapshot leaves the last one


def test_solver_bench_headlines_name_every_loop_with_its_counts_and_median():
    from pipeline.results.bench import bench_summary

    loop = {"cycles_succeeded": 46, "cycles_planned": 48, "solve_time": {"median": 0.282}}
    res = {"cases": {"baseline_ps1": {"ipopt_rhp": loop,
                                      "ipopt_rhp_variants": {"tol1e-4": dict(loop, solve_time={"median": 0.247})}}}}
    line = bench_summary("solvers_ipopt_variants", res)
    assert line == "baseline_ps1: ipopt 46/48 cycles, median 0.282 s, tol1e-4 46/48 cycles, median 0.247 s"
    assert bench_summary("solvers", {"cases": {}}).startswith("keys: ")  # nothing known: its keys, no numbers


def test_medium_rows_are_the_snapshots_test_terrains_only(tmp_path):
    """The headline's medium rows come from a committed snapshot's rhp-report success.csv: LG on the
    test terrains (never the train ones), the baselines only if rollouts ran on the test split; the
    terrain count includes episodes that failed before the large-slope window; none without a snapshot."""
    import json

    from pipeline.results.headline import medium_rows

    assert medium_rows(tmp_path / "none") == [] and medium_rows(None) == []
    d = tmp_path / "rhp-report"
    d.mkdir()
    head = ("family,method,prediction_steps,evaluated_on,episodes,failed_before_window,ep_success_offline,"
            "thesis_ep_success_offline\n")
    (d / "success.csv").write_text(head + "large,lg,0,train,287,13,81.53,79.9\nlarge,lg,0,test,93,7,83.87,79.9\n"
                                   "large,baseline,1,all,100,0,70.0,78.47\nmoderate,lg,0,train,300,0,98.7,75.7\n")
    rows = {r[0]: r for r in medium_rows(tmp_path)}
    assert rows["medium experiment, 100 held-out test terrains: LG-RHP, large-slope windows: episodes %"][1:] == \
        ["83.9 (93 episodes)", "79.9", "docs/results/medium"]
    assert not any("LG-RHP, moderate" in k for k in rows)  # its only row is on the train terrains
    assert not any("baseline" in k for k in rows)  # where the rollouts ran is not known
    (tmp_path / "rollouts").mkdir()
    (tmp_path / "rollouts" / "manifest_excerpt.json").write_text(json.dumps({"config": {"rollouts": {"split": "test"}}}))
    rows = {r[0]: r for r in medium_rows(tmp_path)}
    key = "medium experiment, 100 held-out test terrains: baseline, 1 prediction step, large-slope windows: episodes %"
    assert rows[key][1] == "70.0 (100 episodes)"
