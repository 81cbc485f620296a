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
5. consistent release forgeries (LATEST, names that become paths, lineage, values; the release
   and its store manifest re-hashed): each a ReleaseError naming the file; a release written
   under umask 022 read by another user; a reader racing forced republishes: no false reports.
"""
from __future__ import annotations

import argparse
import hashlib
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


def bad_override(key: str, value, rng: random.Random) -> tuple[str, str]:
    """(kind, override) that no sane config allows for `key` (current `value`)."""
    if isinstance(value, bool):
        kinds = ["wrong_type", "typo"]
    elif isinstance(value, (int, float)):
        kinds = ["wrong_type", "nan", "inf", "out_of_range", "typo"]
    elif isinstance(value, list):
        kinds = ["empty", "wrong_type", "typo"] + (["nan"] if value and isinstance(value[0], float) else [])
    else:
        kinds = ["empty", "wrong_type", "typo"]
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


# --- releases: consistent forgeries, LATEST, readability -------------------------------------------
V_KIN, V_AUG, V_PUB = "0000000000000001", "0000000000000002", "0000000000000003"


def _publish_files(store, stage: str, version: str, files: dict, manifest: dict | None = None):
    """Publish `files` ({relative path: bytes, or a callable(path) writing it}) as stage/version."""
    out = store.staging(stage, version) / "out"
    out.mkdir(parents=True)
    for rel, data in files.items():
        f = out / rel
        f.parent.mkdir(parents=True, exist_ok=True)
        data(f) if callable(data) else f.write_bytes(data)
    art = store.publish(stage, version, out, dict(manifest or {}, stage=stage, version=version))
    shutil.rmtree(store.stage_dir(stage) / ".staging", ignore_errors=True)
    return art


def _oracle_writer(family: str, seed: int = 0):
    def write(path: Path):
        import numpy as np

        from pipeline.oracle import features
        from pipeline.oracle.network import OracleNetwork

        r = np.random.default_rng(seed)
        sizes = [features.N_INPUTS, 8, features.N_OUTPUTS]
        W = [r.normal(size=(o, i)) * 0.1 for i, o in zip(sizes, sizes[1:])]
        b = [np.zeros(o) for o in sizes[1:]]
        net = OracleNetwork(W, b, np.zeros(sizes[0]), np.ones(sizes[0]), np.zeros(sizes[-1]), np.ones(sizes[-1]))
        net.save(path.with_suffix(""), family)
    return write


def synthetic_release_store(root: Path) -> Path:
    """A store holding kinematics, augment (one oracle) and the publish artifact of a release built
    from them (as stage publish builds it, without the gait maps): seconds instead of the smoke
    pipeline's minutes. Returns the release folder."""
    import dataclasses
    from datetime import datetime, timezone

    import numpy as np

    from pipeline.artifacts.store import ArtifactStore
    from pipeline.formulations.centroidal import FormulationConfig
    from pipeline.kinematics import default_polytopes
    from pipeline.planner.release import write_release
    from pipeline.publish import lineage
    from pipeline.robots.talos import talos_robot_model
    from pipeline.solvers import SolverConfig

    store = ArtifactStore(root)
    robot = json.dumps(dataclasses.asdict(talos_robot_model()), indent=2, sort_keys=True).encode()
    kin = _publish_files(store, "kinematics", V_KIN, {"robot.json": robot})
    oracle = _oracle_writer("moderate")

    def both(path: Path):  # the .safetensors and its .json in one go
        oracle(path)

    aug = _publish_files(store, "augment", V_AUG, {"final/oracle_moderate.safetensors": both})
    src = root / "release-src"
    (src / "oracle").mkdir(parents=True)
    (src / "gait").mkdir()
    (src / "robot.json").write_bytes(robot)
    np.savez(src / "polytopes.npz", **default_polytopes().to_arrays())
    (src / "planner.json").write_text(json.dumps({
        "formulation": dataclasses.asdict(FormulationConfig()), "solver": dataclasses.asdict(SolverConfig()),
        "rhp": {"method": "baseline", "prediction_steps": 1, "initial_com": [0.0, 0.0, 0.75],
                "initial_foot_y": 0.1}}, indent=2, default=list))
    (src / "gait" / "index.json").write_text(json.dumps({"groups": []}))
    for ext in ("safetensors", "json"):
        shutil.copy2(aug.path / f"final/oracle_moderate.{ext}", src / "oracle" / f"oracle_moderate.{ext}")
    (src / "README.md").write_text("# synthetic release (chaos probes)\n")
    man = {"name": "synthetic", "created_at": datetime.now(timezone.utc).isoformat(),
           "lineage": lineage({"kinematics": kin, "augment": aug}, store), "oracle_families": ["moderate"],
           "gait_groups": []}

    def release(path: Path):
        path.parent.mkdir(parents=True, exist_ok=True)
        write_release(src, path, man)

    pub = _publish_files(store, "publish", V_PUB, {"release/manifest.json": lambda p: release(p.parent)},
                         {"inputs": {"kinematics": V_KIN, "augment": V_AUG}})
    return pub.path / "release"


def rehash(folder: Path, store_too: bool = True) -> None:
    """Re-hash a tampered release consistently (the forger rewrites its manifest) and, with
    `store_too`, the publish artifact's store manifest as well."""
    from pipeline.artifacts.store import MANIFEST, manifest_sha256, sha256_file
    from pipeline.planner.release import write_release

    man = json.loads((folder / "manifest.json").read_text())
    write_release(folder, folder, {k: v for k, v in man.items() if k not in ("files", "manifest_sha256")})
    art = folder.parent
    if store_too and (art / MANIFEST).is_file():
        pm = json.loads((art / MANIFEST).read_text())
        pm["files"] = {f.relative_to(art).as_posix(): {"size": f.stat().st_size, "sha256": sha256_file(f)}
                       for f in sorted(art.rglob("*")) if f.is_file() and f.relative_to(art).as_posix() != MANIFEST}
        pm.pop("manifest_sha256", None)
        pm["manifest_sha256"] = manifest_sha256(pm)
        (art / MANIFEST).write_text(json.dumps(pm, indent=2, sort_keys=True))


def _edit_json(path: Path, fn) -> None:
    d = json.loads(path.read_text())
    fn(d)
    path.write_text(json.dumps(d))


def _manifest_edit(fn):
    """A forgery of the release manifest's own fields (then re-hashed)."""
    return lambda rel, root: _edit_json(rel / "manifest.json", fn)


def _npz_edit(fn):
    def edit(rel, root):
        import numpy as np

        with np.load(rel / "polytopes.npz") as z:
            d = {k: z[k] for k in z.files}
        fn(d)
        np.savez(rel / "polytopes.npz", **d)
    return edit


def _latest(text):
    return lambda rel, root: (root / "publish" / "LATEST").write_text(text)


def _foreign_oracle(rel, root):
    _oracle_writer("moderate", seed=7)(rel / "oracle" / "oracle_moderate.safetensors")


def _nan_oracle(rel, root):
    import numpy as np
    from safetensors.numpy import load_file, save_file

    f = rel / "oracle" / "oracle_moderate.safetensors"
    t = load_file(str(f))
    t["layers.0.weight"] = np.full_like(t["layers.0.weight"], np.nan)
    save_file(t, str(f))
    _edit_json(f.with_suffix(".json"), lambda d: d.update(weights_sha256=hashlib.sha256(f.read_bytes()).hexdigest()))


def _group(**kw):
    g = dict(name="g", model="half_cheetah", objective="J1", slope_deg=0.0, v_range=[0.5, 1.5], T_range=[0.5, 1.0],
             formulation={"n_phases": 3, "knots_per_phase": 4})
    g.update(kw)
    return lambda rel, root: _edit_json(rel / "gait" / "index.json", lambda d: d["groups"].append(g))


def _set(key, value, path="robot.json"):
    return lambda rel, root: _edit_json(rel / path, lambda d: d.__setitem__(key, value))


FORGERIES = {
    # LATEST (no hash covers it)
    "latest_dotdot": _latest(".."),
    "latest_dot": _latest("."),
    "latest_absolute": lambda rel, root: (root / "publish" / "LATEST").write_text(str(rel.parent)),
    "latest_up_two": _latest(f"../kinematics/{V_KIN}"),
    "latest_missing": _latest("ffffffffffffffff"),
    # names that become paths
    "gait_group_dotdot": _group(name="../../../x"),
    "gait_group_unlisted": _group(name="nowhere"),
    "gait_model_dotdot": _group(name="nowhere", model="../models/x"),
    "oracle_family_dotdot": _manifest_edit(lambda d: d.update(oracle_families=["../../x"])),
    "oracle_family_unlisted": _manifest_edit(lambda d: d.update(oracle_families=["moderate", "large"])),
    # lineage
    "foreign_oracle": _foreign_oracle,
    "lineage_sha_forged": _manifest_edit(lambda d: d["lineage"]["augment"].update(manifest_sha256="0" * 64)),
    "lineage_version_forged": _manifest_edit(lambda d: d["lineage"]["augment"].update(version="000000000000000f")),
    "lineage_stage_dotdot": _manifest_edit(lambda d: d["lineage"].update({"../x": d["lineage"]["augment"]})),
    "robot_not_the_lineage_one": _set("mass", 60.0),
    # values
    "robot_mass_nan": _set("mass", float("nan")),
    "robot_mass_negative": _set("mass", -1.0),
    "robot_mass_missing": lambda rel, root: _edit_json(rel / "robot.json", lambda d: d.pop("mass")),
    "robot_unknown_key": _set("wings", 2),
    "robot_not_an_object": lambda rel, root: (rel / "robot.json").write_text("[1, 2]"),
    "polytope_nan": _npz_edit(lambda d: d["com_in_left_b"].__setitem__(0, float("nan"))),
    "polytope_shape": _npz_edit(lambda d: d.update(com_in_left_A=d["com_in_left_A"][:, :2])),
    "polytope_missing": _npz_edit(lambda d: d.pop("left_in_right_b")),
    "planner_json_no_rhp": lambda rel, root: _edit_json(rel / "planner.json", lambda d: d.pop("rhp")),
    "planner_initial_com_nan": lambda rel, root: _edit_json(
        rel / "planner.json", lambda d: d["rhp"].update(initial_com=[0, 0, float("nan")])),
    "oracle_weights_nan": _nan_oracle,
    "oracle_std_zero": lambda rel, root: _edit_json(
        rel / "oracle" / "oracle_moderate.json", lambda d: d["normalisation"].update(
            input_std=[0.0] * len(d["normalisation"]["input_std"]))),
    "gait_index_not_json": lambda rel, root: (rel / "gait" / "index.json").write_text("{"),
    "gait_range_reversed": _group(name="nowhere", v_range=[2.0, 1.0]),
}


def release_forgeries(work: Path, names=None) -> dict:
    """Each forgery applied to a fresh copy of the synthetic release store, the release (and its
    store manifest) re-hashed consistently, then `Planner.load(<store>)`: refused with a
    ReleaseError naming the file, or not."""
    from pipeline.planner import Planner, ReleaseError

    base = work / "release-base"
    rel0 = synthetic_release_store(base)
    Planner.load(base)  # the untouched one loads
    refused, missed, wrong_error = 0, [], {}
    names = list(FORGERIES) if names is None else names
    for name in names:
        root = work / f"forged-{name}"
        shutil.copytree(base, root)
        rel = root / rel0.relative_to(base)
        FORGERIES[name](rel, root)
        if not name.startswith("latest_"):
            rehash(rel)
        try:
            Planner.load(root)
            missed.append(name)
        except ReleaseError as e:
            refused += int(str(root) in str(e) or "LATEST" in str(e))
            if not (str(root) in str(e) or "LATEST" in str(e)):
                wrong_error[name] = f"no file named: {str(e)[:160]}"
        except Exception as e:  # noqa: BLE001 - the figure counts these
            wrong_error[name] = f"{type(e).__name__}: {str(e)[:160]}"
        shutil.rmtree(root)
    return {"forgeries": len(names), "refused_with_release_error": refused, "accepted": missed,
            "other_errors": wrong_error}


def release_readability(work: Path) -> dict:
    """A release written under umask 022 is readable by another user: every file of the store's
    publish artifact o+r, every folder o+rx; as root, a child switched to `nobody` reads each one."""

    old = os.umask(0o022)
    top = Path(tempfile.mkdtemp(prefix="mclearn-umask-"))  # 0700 like every mkdtemp: opened below
    try:
        rel = synthetic_release_store(top / "store")
        res = _readability(rel.parent, top)
    finally:
        os.umask(old)
        shutil.rmtree(top, ignore_errors=True)
    return res


def _readability(art: Path, top: Path) -> dict:
    import stat

    os.chmod(top, 0o755)  # the folder above the store is the user's choice, not the release's
    bad = [str(p.relative_to(art)) for p in [art, *art.rglob("*")]
           if not (p.stat().st_mode & stat.S_IROTH) or (p.is_dir() and not p.stat().st_mode & stat.S_IXOTH)]
    other_user = None
    if os.geteuid() == 0:
        pid = os.fork()
        if pid == 0:  # child: drop to nobody, read every file
            code = 0
            try:
                os.setgid(65534)
                os.setuid(65534)
                for p in art.rglob("*"):
                    if p.is_file():
                        p.read_bytes()
            except OSError:
                code = 1
            os._exit(code)
        _, status = os.waitpid(pid, 0)
        other_user = os.WEXITSTATUS(status) == 0
    return {"files": sum(1 for p in art.rglob("*") if p.is_file()), "not_world_readable": bad,
            "read_by_nobody": other_user}


def reader_race(work: Path, n_loads: int = 2000) -> dict:
    """A forced republish of one version, over and over in a child process, while this process
    loads (and fully verifies) it `n_loads` times: every failed load is a false corruption report."""
    import multiprocessing as mp

    from pipeline.artifacts.store import ArtifactError, ArtifactStore

    store = ArtifactStore(work / "race")
    _publish_files(store, "race", "v1", {"f0.bin": b"x"})
    ctx = mp.get_context("fork")
    stop, count = ctx.Event(), ctx.Value("i", 0)
    p = ctx.Process(target=_republish, args=(str(work / "race"), stop, count))
    p.start()
    false_reports, examples = 0, []
    try:
        for _ in range(n_loads):
            try:
                store.load("race", "v1", verify="full")
            except ArtifactError as e:
                false_reports += 1
                examples = examples[:2] + [str(e)[:200]]
    finally:
        stop.set()
        p.join()
    return {"loads": n_loads, "republishes": int(count.value), "false_corruption_reports": false_reports,
            "examples": examples}


def _republish(root: str, stop, count) -> None:
    from pipeline.artifacts.store import ArtifactStore

    store = ArtifactStore(root)
    i = 0
    while not stop.is_set():
        _publish_files(store, "race", "v1", {f"f{k}.bin": os.urandom(4000 + i % 97) for k in range(3)})
        i += 1
        count.value = i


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
