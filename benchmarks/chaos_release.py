"""Release probes of `make chaos` (benchmarks.chaos, part 5): consistent forgeries of a release
(LATEST, names that become paths, lineage, values; the release and its store manifest re-hashed),
each to be refused with a ReleaseError naming the file; a release written under umask 022 read by
another user; a reader racing forced republishes of one version, to report no false corruption.

The release is synthetic (`synthetic_release_store`: kinematics, one oracle, no gait maps): seconds
instead of the smoke pipeline's minutes.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path

V_KIN, V_AUG, V_PUB = "0000000000000001", "0000000000000002", "0000000000000003"


def publish_files(store, stage: str, version: str, files: dict, manifest: dict | None = None):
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
    kin = publish_files(store, "kinematics", V_KIN, {"robot.json": robot})
    oracle = _oracle_writer("moderate")

    def both(path: Path):  # the .safetensors and its .json in one go
        oracle(path)

    aug = publish_files(store, "augment", V_AUG, {"final/oracle_moderate.safetensors": both})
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

    pub = publish_files(store, "publish", V_PUB, {"release/manifest.json": lambda p: release(p.parent)},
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
    publish_files(store, "race", "v1", {"f0.bin": b"x"})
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
        publish_files(store, "race", "v1", {f"f{k}.bin": os.urandom(4000 + i % 97) for k in range(3)})
        i += 1
        count.value = i
