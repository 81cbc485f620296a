"""Reliability figures (`make chaos`): kills, bad configs, corrupted artifacts.

    python -m benchmarks.chaos [--kills 20] [--configs 100] [--seed 0] [--out artifacts/bench/chaos.json]

1. kill -9 of `run terrains` (smoke config, 60 terrains, one worker) at random moments, each
   followed by a rerun: finished shards redone (must be 0) and the published table equal to an
   uninterrupted run's.
2. random bad configs over every leaf key of the smoke config (wrong type, NaN/inf, out of range,
   empty, typo of the key): rejected by `compose` + `validate` (before any work) naming the key.
3. every file of a published artifact corrupted in turn (flip a byte, truncate, delete): caught
   by `verify` and by the stage's own read of it (a cache hit verifies).
4. settings checked across sections (selections, sizes): rejected before work naming the key;
   settings that used to publish runs whose every solve failed: rejected, or refused to publish.
5. (benchmarks.chaos_release) consistent release forgeries (LATEST, names that become paths,
   lineage, values; the release and its store manifest re-hashed): each a ReleaseError naming the
   file; a release written under umask 022 read by another user; a reader racing forced
   republishes: no false reports.
"""
from __future__ import annotations

import argparse
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# part 5 (releases); FORGERIES, rehash and synthetic_release_store re-exported for the tests
from benchmarks.chaos_release import (FORGERIES, reader_race, rehash, release_forgeries,  # noqa: F401
                                      release_readability, synthetic_release_store)

KILL_ARGS = ["experiment=smoke", "progress=false", "parallel.n_jobs=1", "terrain.counts={moderate:30,large:30}"]


def _run_cmd(store: Path) -> list[str]:
    return [sys.executable, "-m", "pipeline", "run", "terrains", f"paths.artifacts={store}", *KILL_ARGS]


def kill_figures(n_kills: int, rng: random.Random, work: Path) -> dict:
    import pandas as pd

    ref_store = work / "ref"
    subprocess.run(_run_cmd(ref_store), check=True, capture_output=True)
    (ref_dir,) = [p for p in (ref_store / "terrains").iterdir() if p.is_dir() and not p.name.startswith(".")]
    ref = pd.read_parquet(ref_dir / "patches.parquet")
    t0 = time.perf_counter()
    subprocess.run(_run_cmd(work / "timing"), check=True, capture_output=True)
    full = time.perf_counter() - t0
    redone = equal = killed_mid = 0
    for k in range(n_kills):
        store = work / f"kill{k}"
        p = subprocess.Popen(_run_cmd(store), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(rng.uniform(0.05, 0.95) * full)
        if p.poll() is None:
            os.kill(p.pid, signal.SIGKILL)
            killed_mid += 1
        p.wait()
        markers = {f.name: f.stat().st_mtime_ns for f in store.glob("terrains/.staging/*/shards/tasks/_done/*.json")}
        shards = {f.name: f.stat().st_mtime_ns for f in store.glob("terrains/.staging/*/shards/tasks/patches/*.parquet")}
        done_shards = {n: m for n, m in shards.items() if n.replace(".parquet", ".json") in markers}
        log = work / f"kill{k}.log"
        # the rerun's shards land in the same staging folder until it publishes: watch them
        staging = list(store.glob("terrains/.staging/*/shards/tasks/patches"))
        seen_before = dict(done_shards)
        with open(log, "w") as f:
            subprocess.run(_run_cmd(store), check=True, stdout=f, stderr=f)
        (d,) = [q for q in (store / "terrains").iterdir() if q.is_dir() and not q.name.startswith(".")]
        art = json.loads((d / "manifest.json").read_text())
        stats = art["tasks"]["tasks"]
        redone += max(0, len(seen_before) - stats["reused"])  # finished before the kill, run again
        equal += int(pd.read_parquet(d / "patches.parquet").equals(ref))
        del staging
    return {"kills": n_kills, "killed_mid_run": killed_mid, "finished_shards_redone": redone,
            "published_equal_to_uninterrupted": equal, "uninterrupted_run_s": round(full, 2)}


# --- bad configs ---------------------------------------------------------------------------------
def _leaves(node, prefix=""):
    from omegaconf import OmegaConf

    if OmegaConf.is_dict(node):
        for k in node.keys():
            yield from _leaves(node[k], f"{prefix}.{k}" if prefix else str(k))
    elif OmegaConf.is_list(node):
        if len(node) and not (OmegaConf.is_dict(node[0]) or OmegaConf.is_list(node[0])):
            yield prefix, OmegaConf.to_container(node)
        else:
            for i in range(len(node)):
                yield from _leaves(node[i], f"{prefix}[{i}]")
    else:
        yield prefix, node


# lists whose empty value is a setting, not a mistake (no re-solves)
EMPTY_ALLOWED = ("rescue", "expert_rescue")


def bad_override(key: str, value, rng: random.Random) -> tuple[str, str]:
    """(kind, override) that no sane config allows for `key` (current `value`). Empty is bad
    only where the key holds something now and is not one of EMPTY_ALLOWED."""
    empty = ["empty"] if value not in ("", []) and key.rpartition(".")[2] not in EMPTY_ALLOWED else []
    if isinstance(value, bool):
        kinds = ["wrong_type", "typo"]
    elif isinstance(value, (int, float)):
        kinds = ["wrong_type", "nan", "inf", "out_of_range", "typo"]
    elif isinstance(value, list):
        kinds = empty + ["wrong_type", "typo"] + (["nan"] if value and isinstance(value[0], float) else [])
    else:
        kinds = empty + ["wrong_type", "typo"]
    kind = rng.choice(kinds)
    if kind == "typo":
        parent, _, leaf = key.rpartition(".")
        return kind, f"+{parent + '.' if parent else ''}{leaf}x=1"
    if kind == "nan":
        return kind, f"{key}=" + (f"[{','.join(['nan'] * len(value))}]" if isinstance(value, list) else "nan")
    if kind == "inf":
        return kind, f"{key}={rng.choice(['inf', '-inf'])}"
    if kind == "out_of_range":
        return kind, f"{key}={rng.choice([-1e12, 1e12])}"
    if kind == "empty":
        return kind, f"{key}=" + ("[]" if isinstance(value, list) else "''")
    return kind, f"{key}=" + ("[abc]" if isinstance(value, list) else ("maybe" if isinstance(value, bool) else "abc"))


def config_figures(n: int, rng: random.Random, store: Path) -> dict:
    from omegaconf import OmegaConf

    from pipeline import stage as st
    from pipeline.config import ConfigError, compose

    base = ["experiment=smoke", f"paths.artifacts={store}"]
    cfg = compose(base)
    skip = {"paths.artifacts", "parallel.partition", "cluster.stage", "cluster.step", "cluster.part", "cluster.jobs"}
    leaves = [(k, v) for k, v in _leaves(cfg) if k not in skip and not k.startswith("solver.extra")]
    mods = st.registry()
    stages = [mods[n].STAGE for n in st.topological_order(mods)]
    rejected, named, accepted = 0, 0, []
    for _ in range(n):
        key, value = rng.choice(leaves)
        kind, override = bad_override(key, value, rng)
        try:
            st.validate(compose(base + [override]), stages, mods)
            accepted.append(override)
        except ConfigError as e:
            rejected += 1
            want = override.lstrip("+").split("=", 1)[0].split("[")[0]
            named += int(want in str(e) or want.rsplit(".", 1)[0] in str(e))
    del OmegaConf
    return {"configs": n, "rejected_before_work": rejected, "key_named": named, "accepted": accepted}


# --- corrupted artifacts -------------------------------------------------------------------------
def corruption_figures(work: Path) -> dict:
    from pipeline import stage as st
    from pipeline.artifacts.store import ArtifactError
    from pipeline.config import ConfigError, compose

    src = work / "corrupt-src"
    cfg = compose(["experiment=smoke", f"paths.artifacts={src}", "progress=false", "parallel.n_jobs=1"])
    art = st.run_by_name("terrains", cfg)
    files = sorted(p.name for p in art.path.iterdir())
    cases = by_verify = by_stage = 0
    missed = []
    for name in files:
        for how in ("flip", "truncate", "delete"):
            store = work / f"corrupt-{name}-{how}"
            shutil.copytree(src, store)
            f = store / "terrains" / art.version / name
            if how == "flip":
                b = bytearray(f.read_bytes())
                b[len(b) // 2] ^= 0x01
                f.write_bytes(bytes(b))
            elif how == "truncate":
                f.write_bytes(f.read_bytes()[: len(f.read_bytes()) // 2])
            else:
                f.unlink()
            cases += 1
            problems = st.verify_store(st.store_of(compose(["experiment=smoke", f"paths.artifacts={store}"])))
            by_verify += int(bool(problems))
            c = compose(["experiment=smoke", f"paths.artifacts={store}", "progress=false", "parallel.n_jobs=1"])
            try:
                got = st.run_by_name("terrains", c)
                # a deleted manifest is an unpublished version: the stage rebuilds it (never reads it)
                ok = name == "manifest.json" and how == "delete" and st.store_of(c).verify(got) == []
            except (ArtifactError, ConfigError):
                ok = True
            by_stage += int(ok)
            if not (problems and ok):
                missed.append(f"{name}:{how}")
            shutil.rmtree(store)
    return {"cases": cases, "caught_by_verify": by_verify, "caught_by_stage": by_stage, "missed": missed}


# --- runs whose every solve failed -----------------------------------------------------------------
# the settings that passed validation and published runs of build_error cycles (2026-12-23)
EVERY_SOLVE_FAILED = ["+solver.extra.print_level=99", "+solver.extra.sb=maybe", "+solver.extra.linear_solver=ma27",
                      "solver.name=fatrop", "rhp.initial_foot_y=5.0", "rhp.initial_foot_y=-0.5",
                      "rhp.initial_com=[0,0,-0.75]", "solver.max_iter=1", "solver.max_wall_time=1e-6",
                      "rhp.initial_com=[0,0,1.2]"]
# settings checked only after inputs were built, or not at all (2026-12-23)
LATE_SETTINGS = ["ground_truth.families=[moderate,moderate]", "lg_rollouts.families=[moderate,moderate]",
                 "oracle.min_terrains=100", "ground_truth.families=[flat]", "lg_rollouts.families=[]",
                 "gait_search.seed_map=/nonexistent/map", "augment.cycles_before=[1,100]", "publish.name=' '",
                 "terrain.n_steps=100000000", "terrain.counts={moderate:100000000}", "kinematics.n_samples=100000000"]


def failed_solve_figures(work: Path) -> dict:
    """Each setting: rejected before work (ConfigError), or run as a one-episode `rollouts` (smoke):
    refused to publish (StageFailure) or published; a published run must have a verified cycle."""
    import pyarrow.parquet as pq

    from pipeline import stage as st
    from pipeline.config import ConfigError, compose
    from pipeline.parallel import StageFailure

    base = ["experiment=smoke", f"paths.artifacts={work / 'failed-solves'}", "progress=false", "parallel.n_jobs=1",
            "rollouts.runs=[{method: baseline, prediction_steps: 1, families: [moderate]}]"]
    out = {"settings": len(EVERY_SOLVE_FAILED), "rejected_before_work": 0, "refused_to_publish": 0,
           "published_with_a_verified_solve": 0, "published_with_every_solve_failed": [], "detail": {}}
    for o in EVERY_SOLVE_FAILED:
        try:
            art = st.run_by_name("rollouts", compose(base + [o]))
        except ConfigError as e:
            out["rejected_before_work"] += 1
            out["detail"][o] = f"rejected: {str(e)[:160]}"
            continue
        except StageFailure as e:
            out["refused_to_publish"] += 1
            out["detail"][o] = f"refused: {str(e)[:160]}"
            continue
        cy = pq.read_table(art.path / "cycles.parquet", columns=["verified"]).column("verified").to_pylist()
        if any(cy):
            out["published_with_a_verified_solve"] += 1
            out["detail"][o] = f"published, {sum(cy)}/{len(cy)} cycles verified"
        else:
            out["published_with_every_solve_failed"].append(o)
    return out


def late_setting_figures(store: Path) -> dict:
    """Settings whose check needs several sections: rejected by `validate` (before any work) naming
    the key."""
    from pipeline import stage as st
    from pipeline.config import ConfigError, compose

    mods = st.registry()
    stages = [mods[n].STAGE for n in st.topological_order(mods)]
    rejected, named, accepted = 0, 0, []
    for o in LATE_SETTINGS:
        try:
            st.validate(compose(["experiment=smoke", f"paths.artifacts={store}", o]), stages, mods)
            accepted.append(o)
        except ConfigError as e:
            rejected += 1
            named += int(o.split("=", 1)[0].lstrip("+") in str(e))
    return {"settings": len(LATE_SETTINGS), "rejected_before_work": rejected, "key_named": named, "accepted": accepted}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--kills", type=int, default=20)
    ap.add_argument("--configs", type=int, default=150)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="")
    ap.add_argument("--race-loads", type=int, default=100_000)
    ap.add_argument("--no-solves", action="store_true", help="skip the every-solve-failed runs")
    a = ap.parse_args(argv)
    rng = random.Random(a.seed)
    with tempfile.TemporaryDirectory(prefix="mclearn-chaos-") as tmp:
        work = Path(tmp)
        res = {"bad_configs": config_figures(a.configs, rng, work / "cfg"),
               "late_settings": late_setting_figures(work / "late"),
               "corruption": corruption_figures(work),
               "release_forgeries": release_forgeries(work / "forgeries"),
               "release_readability": release_readability(work / "umask"),
               "reader_race": reader_race(work / "race", a.race_loads)}
        if not a.no_solves:
            res["every_solve_failed"] = failed_solve_figures(work)
        if a.kills:
            res["kill9"] = kill_figures(a.kills, rng, work)
    b, c = res["bad_configs"], res["corruption"]
    late, f, u, r = res["late_settings"], res["release_forgeries"], res["release_readability"], res["reader_race"]
    print(f"late settings: {late['rejected_before_work']}/{late['settings']} rejected before work, key named in "
          f"{late['key_named']}; accepted: {late['accepted']}")
    print(f"release forgeries: {f['refused_with_release_error']}/{f['forgeries']} refused with a ReleaseError naming "
          f"the file; accepted: {f['accepted']}; other errors: {f['other_errors']}")
    print(f"release under umask 022: {u['files']} files, not world-readable: {u['not_world_readable']}, read by "
          f"nobody: {u['read_by_nobody']}")
    print(f"reader race: {r['false_corruption_reports']} false corruption reports in {r['loads']} loads "
          f"({r['republishes']} republishes)")
    if "every_solve_failed" in res:
        e = res["every_solve_failed"]
        print(f"every-solve-failed settings: {e['rejected_before_work']} rejected before work, {e['refused_to_publish']} "
              f"refused to publish, {e['published_with_a_verified_solve']} published with a verified solve, "
              f"published with every solve failed: {e['published_with_every_solve_failed']}")
    print(f"bad configs: {b['rejected_before_work']}/{b['configs']} rejected before work, key named in "
          f"{b['key_named']}; accepted: {b['accepted']}")
    print(f"corruption: {c['caught_by_verify']}/{c['cases']} caught by verify, {c['caught_by_stage']}/{c['cases']} "
          f"by the stage; missed: {c['missed']}")
    if "kill9" in res:
        k = res["kill9"]
        print(f"kill -9: {k['kills']} kills ({k['killed_mid_run']} mid-run), finished shards redone: "
              f"{k['finished_shards_redone']}, published equal to uninterrupted: {k['published_equal_to_uninterrupted']}/{k['kills']}")
    if a.out:  # with the machine, git state and packages, like every benchmark
        from benchmarks.common import write_bench

        Path(a.out).parent.mkdir(parents=True, exist_ok=True)
        write_bench(Path(a.out).stem, res, Path(a.out).parent)
    ok = (b["rejected_before_work"] == b["configs"] and not c["missed"]
          and late["rejected_before_work"] == late["settings"] == late["key_named"]
          and f["refused_with_release_error"] == f["forgeries"] and not u["not_world_readable"]
          and u["read_by_nobody"] is not False and r["false_corruption_reports"] == 0
          and not res.get("every_solve_failed", {}).get("published_with_every_solve_failed")
          and ("kill9" not in res or (res["kill9"]["finished_shards_redone"] == 0
                                      and res["kill9"]["published_equal_to_uninterrupted"] == res["kill9"]["kills"])))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
