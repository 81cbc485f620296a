"""Release folders: what an online planner loads, integrity-checked (stdlib + numpy only).

A release is one folder::

    manifest.json          schema_version, name, created_at, files {path: {sha256, size}},
                           lineage {stage: {version, manifest_sha256, config}}, packages,
                           heldout_metrics, contents (what each file holds, frames, units)
    README.md              model card (what it was trained on, held-out results, limits, loading)
    robot.json             Talos constants (RobotModel fields: kg, m, m/s^2)
    polytopes.npz          kinematic polytopes, <name>_A (m, 3) / <name>_b (m,) in the sole frame
    planner.json           formulation / solver / RHP settings the planner must use
    gait/index.json        gait-map groups (model, objective, slope, v/T ranges, formulation)
    gait/models/<m>.json   single-rigid-body model parameters per gait model
    gait/<group>/...       gait_map.json, gait_map_weights.npz, mean_trajectories.npz
    oracle/...             oracle_<family>.safetensors + oracle_<family>.json (when trained)

Only JSON, Markdown, npz (read with allow_pickle=False) and safetensors: loading runs no code.
`verify_release` re-hashes every file and refuses a missing, changed or foreign file, or
another schema version, naming the file.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path

from pipeline.artifacts.latest import BARE_NAME, LATEST, read_latest
from pipeline.artifacts.store import sha256_file  # stdlib only, like the rest of the planner's imports

SCHEMA_VERSION = "mclearn-release/1"
MANIFEST = "manifest.json"
ALLOWED_SUFFIXES = (".json", ".md", ".npz", ".safetensors")


class ReleaseError(ValueError):
    """A release folder is missing, incomplete, tampered with or of another schema version."""


def resolve_release(path) -> Path:
    """The release folder for `path`: a release folder itself, a `publish` stage artifact
    (its `release/` subfolder), or a `publish` stage folder with LATEST (the last one)."""
    p = Path(path)
    if not p.exists():
        raise ReleaseError(f"release path {p} does not exist")
    if (p / MANIFEST).is_file() and _is_release_manifest(p / MANIFEST):
        return p
    if (p / "release" / MANIFEST).is_file():
        return p / "release"
    if (p / LATEST).is_file():
        return _release_in(latest_version_folder(p))
    if (p / "publish" / LATEST).is_file():  # an artifact store root
        return _release_in(latest_version_folder(p / "publish"))
    raise ReleaseError(f"{p} is not a release: no {MANIFEST} with schema_version, no release/ "
                       f"subfolder, no LATEST")


def latest_version_folder(stage_dir: Path) -> Path:
    """The version folder `stage_dir/LATEST` names: a bare version id (no path: not '.', '..', '/'
    or an absolute path, which would lead out of the store) of an existing sibling folder."""
    f = Path(stage_dir) / LATEST
    name = read_latest(stage_dir, ReleaseError, ", the name of a folder beside it")
    if name is None:
        raise ReleaseError(f"{f}: missing (a publish stage folder holds LATEST, the version to load)")
    target = Path(stage_dir) / name
    if target.is_symlink() or not target.is_dir():
        raise ReleaseError(f"{f}: names {name!r}, which is not a version folder in {stage_dir}")
    return target


def _release_in(version_dir: Path) -> Path:
    """The release of a publish version folder (no further LATEST is followed)."""
    for cand in (version_dir / "release", version_dir):
        if (cand / MANIFEST).is_file() and _is_release_manifest(cand / MANIFEST):
            return cand
    raise ReleaseError(f"{version_dir}: no release ({MANIFEST} with schema_version, or release/)")


def _is_release_manifest(f: Path) -> bool:
    try:
        return "schema_version" in json.loads(f.read_text())
    except (OSError, ValueError):
        return False


def read_manifest(folder: Path) -> dict:
    f = Path(folder) / MANIFEST
    if not f.is_file():
        raise ReleaseError(f"{f}: missing (not a release folder)")
    try:
        text = f.read_bytes().decode("utf-8")
        man = json.loads(text)
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise ReleaseError(f"{f}: not readable JSON ({e})") from None
    if not isinstance(man, dict):
        raise ReleaseError(f"{f}: not a JSON object")
    got = man.get("schema_version")
    if got != SCHEMA_VERSION:
        raise ReleaseError(f"{f}: schema_version {got!r}; this planner reads {SCHEMA_VERSION!r} "
                           f"(publish the release again with this code, or use the matching planner)")
    # the manifest is not in its own file table: it carries the sha256 of its canonical text
    # without that field, and must be exactly that canonical text (one changed byte is refused)
    body = {k: v for k, v in man.items() if k != "manifest_sha256"}
    if man.get("manifest_sha256") != _canonical_sha(body) or text != canonical_text(man):
        raise ReleaseError(f"{f}: changed since it was published (its manifest_sha256 / canonical form "
                           f"does not match)")
    if not isinstance(man.get("files"), dict) or not man["files"]:
        raise ReleaseError(f"{f}: no 'files' table")
    return man


def canonical_text(man: dict) -> str:
    return json.dumps(man, indent=2, sort_keys=True, ensure_ascii=True) + "\n"


def _canonical_sha(body: dict) -> str:
    return hashlib.sha256(canonical_text(body).encode()).hexdigest()


def verify_release(folder) -> dict:
    """Re-hash every file of the release; return its manifest. Raises ReleaseError naming the
    first missing / changed / foreign file (all problems are listed in the message)."""
    folder = Path(folder)
    man = read_manifest(folder)
    problems = []
    listed = man["files"]
    for name, meta in sorted(listed.items()):
        f = folder / name
        if not _inside(folder, f):
            problems.append(f"{name}: path leaves the release folder")
            continue
        if not f.is_file():
            problems.append(f"{name}: missing")
            continue
        if Path(name).suffix not in ALLOWED_SUFFIXES:
            problems.append(f"{name}: file type not allowed in a release ({ALLOWED_SUFFIXES})")
        if f.stat().st_size != meta.get("size"):
            problems.append(f"{name}: size {f.stat().st_size} != {meta.get('size')} in the manifest (changed)")
        elif sha256_file(f) != meta.get("sha256"):
            problems.append(f"{name}: sha256 does not match the manifest (changed)")
    for f in sorted(folder.rglob("*")):
        rel = f.relative_to(folder).as_posix()
        if f.is_file() and rel != MANIFEST and rel not in listed:
            problems.append(f"{rel}: foreign file (not in the manifest)")
        elif f.is_symlink():
            problems.append(f"{rel}: symbolic link (not allowed in a release)")
    if problems:
        raise ReleaseError(f"release {folder} failed its integrity check: " + "; ".join(problems))
    check_release(folder, man)
    return man


# --- what the hashes cannot vouch for: names, lineage, values ----------------------------------
def _bare(value, where: str) -> str:
    if not isinstance(value, str) or not BARE_NAME.fullmatch(value):
        raise ReleaseError(f"{where}: {str(value)[:80]!r} is not a bare name (letters, digits, '-', '_')")
    return value


def _listed(man: dict, rel: str, where: str) -> None:
    """A path built from a name read in a release file must be one of the verified files."""
    if rel not in man["files"]:
        raise ReleaseError(f"{where}: {rel} is not a file of the release's manifest")


def _numbers(value, where: str, shape=None, positive: bool = False):
    import numpy as np

    if isinstance(value, (str, bytes, bool)) or value is None:
        raise ReleaseError(f"{where}: expected numbers, got {type(value).__name__}")
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise ReleaseError(f"{where}: expected numbers, got {str(value)[:60]}") from None
    if shape is not None and a.shape != shape:
        raise ReleaseError(f"{where}: shape {a.shape}, expected {shape}")
    if not np.isfinite(a).all():
        raise ReleaseError(f"{where}: not finite")
    if positive and not (a > 0).all():
        raise ReleaseError(f"{where}: must be > 0, got {a.tolist() if a.size < 8 else '...'}")
    return a


def check_release(folder: Path, man: dict) -> None:
    """After the hashes (which a consistently re-hashed manifest passes): every name that becomes
    a path is a bare name listed in the manifest, the lineage matches the upstream manifests where
    they are present, and every file the planner loads holds finite values of the right shapes
    and signs. Any failure is a ReleaseError naming the file."""
    folder = Path(folder)
    _check_robot(folder)
    _check_polytopes(folder)
    _check_planner_json(folder)
    groups = _check_gait(folder, man)
    fams = man.get("oracle_families") or []
    if not isinstance(fams, list):
        raise ReleaseError(f"{folder / MANIFEST}: oracle_families must be a list, got {type(fams).__name__}")
    for fam in fams:
        _bare(fam, f"{folder / MANIFEST}: oracle_families")
        for ext in ("safetensors", "json"):
            _listed(man, f"oracle/oracle_{fam}.{ext}", f"{folder / MANIFEST}: oracle_families {fam!r}")
        _check_oracle(folder / "oracle" / f"oracle_{fam}.safetensors")
    check_lineage(folder, man, groups, fams)


def _check_robot(folder: Path) -> None:
    import dataclasses

    from pipeline.robots.talos import RobotModel

    f = folder / "robot.json"
    d = load_json(f)
    fields = {x.name for x in dataclasses.fields(RobotModel)}
    if not isinstance(d, dict) or not {"name", "mass", "foot_length", "foot_width"} <= set(d) or set(d) - fields:
        raise ReleaseError(f"{f}: expected an object with name, mass, foot_length, foot_width (keys "
                           f"allowed: {sorted(fields)}), got {sorted(d) if isinstance(d, dict) else type(d).__name__}")
    for k in ("mass", "foot_length", "foot_width", "gravity"):
        if k in d:
            _numbers(d[k], f"{f}: {k}", shape=(), positive=True)
    for k in ("name", "left_sole", "right_sole", "source"):
        if k in d and not isinstance(d[k], str):
            raise ReleaseError(f"{f}: {k} must be a string")


def _check_polytopes(folder: Path) -> None:
    from pipeline.kinematics.polytopes import POLYTOPE_NAMES

    f = folder / "polytopes.npz"
    z = load_npz(f)
    for n in POLYTOPE_NAMES:
        if f"{n}_A" not in z or f"{n}_b" not in z:
            raise ReleaseError(f"{f}: no {n}_A / {n}_b arrays")
        A, b = z[f"{n}_A"], z[f"{n}_b"]
        if A.ndim != 2 or A.shape[1] != 3 or A.shape[0] < 4 or b.shape != (A.shape[0],):
            raise ReleaseError(f"{f}: {n}_A {A.shape} / {n}_b {b.shape}; expected (m, 3) / (m,), m >= 4 "
                               f"(a bounded polytope in 3-D, eq. 15-16)")
        _numbers(A, f"{f}: {n}_A")
        _numbers(b, f"{f}: {n}_b")
        import numpy as np

        if (np.linalg.norm(A, axis=1) < 1e-12).any():
            raise ReleaseError(f"{f}: {n}_A has a zero row (not a half-space)")


def _check_planner_json(folder: Path) -> None:
    f = folder / "planner.json"
    d = load_json(f)
    if not isinstance(d, dict) or not all(isinstance(d.get(k), dict) for k in ("formulation", "solver", "rhp")):
        raise ReleaseError(f"{f}: expected objects 'formulation', 'solver' and 'rhp'")
    rhp = d["rhp"]
    for k in ("method", "prediction_steps", "initial_com", "initial_foot_y"):
        if k not in rhp:
            raise ReleaseError(f"{f}: rhp.{k} missing")
    _numbers(rhp["initial_com"], f"{f}: rhp.initial_com", shape=(3,))
    _numbers(rhp["initial_foot_y"], f"{f}: rhp.initial_foot_y", shape=(), positive=True)


def _check_gait(folder: Path, man: dict) -> list:
    f = folder / "gait" / "index.json"
    if "gait/index.json" not in man["files"]:
        return []
    d = load_json(f)
    if not isinstance(d, dict) or not isinstance(d.get("groups"), list):
        raise ReleaseError(f"{f}: expected an object with a 'groups' list")
    names = []
    for i, g in enumerate(d["groups"]):
        where = f"{f}: groups[{i}]"
        if not isinstance(g, dict):
            raise ReleaseError(f"{where}: expected an object")
        for k in ("name", "model", "objective", "slope_deg", "v_range", "T_range", "formulation"):
            if k not in g:
                raise ReleaseError(f"{where}: {k} missing")
        name, model = _bare(g["name"], f"{where}.name"), _bare(g["model"], f"{where}.model")
        if not isinstance(g["objective"], str) or not isinstance(g["formulation"], dict):
            raise ReleaseError(f"{where}: objective must be a string and formulation an object")
        _numbers(g["slope_deg"], f"{where}.slope_deg", shape=())
        for k in ("v_range", "T_range"):
            lo, hi = _numbers(g[k], f"{where}.{k}", shape=(2,), positive=True)
            if lo > hi:
                raise ReleaseError(f"{where}.{k}: [{lo:g}, {hi:g}] is not a range (lo > hi)")
        if "verify_tol" in g:
            _numbers(g["verify_tol"], f"{where}.verify_tol", shape=(), positive=True)
        for part in ("gait_map.json", "gait_map_weights.npz", "mean_trajectories.npz"):
            _listed(man, f"gait/{name}/{part}", f"{where}.name")
        _listed(man, f"gait/models/{model}.json", f"{where}.model")
        _check_gait_files(folder / "gait" / name, folder / "gait" / "models" / f"{model}.json")
        names.append(name)
    listed = man.get("gait_groups")
    if listed is not None and sorted(listed) != sorted(names):
        raise ReleaseError(f"{f}: groups {sorted(names)} differ from the manifest's gait_groups {listed}")
    return names


def _check_gait_files(group_dir: Path, model_json: Path) -> None:
    """The gait map, its warm starts and the model load, and hold finite numbers."""
    from pipeline.gait.export import load_gait_map
    from pipeline.gait.warmstart import load_mean_trajectories
    from pipeline.planner.gait import model_from_json

    for path, what in ((group_dir / "gait_map_weights.npz", "weights"), (group_dir / "mean_trajectories.npz", "warm starts")):
        for k, a in load_npz(path).items():
            if a.dtype.kind == "f" and not _finite(a):
                raise ReleaseError(f"{path}: {k} ({what}) is not finite")
    for path, load in ((group_dir / "gait_map.json", lambda: load_gait_map(group_dir)),
                       (group_dir / "mean_trajectories.npz", lambda: load_mean_trajectories(group_dir / "mean_trajectories.npz")),
                       (model_json, lambda: model_from_json(load_json(model_json)))):
        try:
            load()
        except ReleaseError:
            raise
        except Exception as e:  # noqa: BLE001 - any loader complaint is a bad release file
            raise ReleaseError(f"{path}: unusable ({type(e).__name__}: {str(e)[:200]})") from None


def _finite(a) -> bool:
    import numpy as np

    return bool(np.isfinite(a).all())


def _check_oracle(path: Path) -> None:
    from pipeline.oracle.network import OracleNetwork

    try:
        net = OracleNetwork.load(path)
    except Exception as e:  # noqa: BLE001 - format, layout, missing tensors: a bad release file
        raise ReleaseError(f"{path}: unusable oracle ({type(e).__name__}: {str(e)[:200]})") from None
    for i, (w, b) in enumerate(zip(net.weights, net.biases)):
        if not (_finite(w) and _finite(b)):
            raise ReleaseError(f"{path}: layers.{i} weights are not finite")
    for k in ("input_mean", "input_std", "output_mean", "output_std"):
        a = getattr(net, k, None)
        if a is not None and not _finite(a):
            raise ReleaseError(f"{path.with_suffix('.json')}: normalisation {k} is not finite")
        if a is not None and k.endswith("_std") and not (a > 0).all():
            raise ReleaseError(f"{path.with_suffix('.json')}: normalisation {k} must be > 0")


def _store_root(folder: Path) -> Path | None:
    """<store>/publish/<version>/release -> <store>, when the release sits in its artifact store."""
    art = folder.parent
    if folder.name == "release" and art.parent.name == "publish" and (art / MANIFEST).is_file():
        return art.parent.parent
    return None


def _store_manifest(path: Path) -> dict:
    try:
        d = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise ReleaseError(f"{path}: unreadable store manifest ({type(e).__name__})") from None
    if not isinstance(d, dict) or not isinstance(d.get("files"), dict):
        raise ReleaseError(f"{path}: store manifest without a 'files' table")
    return d


def _same_file(release_file: Path, man: dict, rel: str, upstream: Path) -> None:
    meta = man["files"].get(rel)
    if not isinstance(meta, dict) or meta.get("sha256") != sha256_file(release_file):
        raise ReleaseError(f"{release_file}: differs from {rel} of {upstream} (its lineage says it was "
                           f"copied from there: a foreign file, or that stage was rebuilt after publishing)")


def check_lineage(folder: Path, man: dict, groups: list, fams: list) -> None:
    """Where the upstream manifests are present (the release in its store): the publish
    artifact's manifest vouches for release/manifest.json, every lineage entry's manifest_sha256
    matches that stage's manifest, and the oracle / gait-map files equal the ones published by the
    stages the lineage names."""
    lin = man.get("lineage")
    if not isinstance(lin, dict):
        raise ReleaseError(f"{folder / MANIFEST}: lineage must be an object")
    for stage, d in lin.items():
        if not isinstance(d, dict) or not isinstance(d.get("manifest_sha256"), str):
            raise ReleaseError(f"{folder / MANIFEST}: lineage.{stage} must hold version and manifest_sha256")
        _bare(stage, f"{folder / MANIFEST}: lineage stage")
        _bare(d.get("version"), f"{folder / MANIFEST}: lineage.{stage}.version")
    root = _store_root(folder)
    if root is None:
        return
    pub = _store_manifest(folder.parent / MANIFEST)
    meta = pub["files"].get(f"release/{MANIFEST}")
    # store manifests since 2026-12-23 (with their own manifest_sha256) list release/manifest.json
    if (meta is not None or "manifest_sha256" in pub) and (
            not isinstance(meta, dict) or meta.get("sha256") != sha256_file(folder / MANIFEST)):
        raise ReleaseError(f"{folder / MANIFEST}: not the manifest {folder.parent / MANIFEST} published "
                           f"(re-hashed or replaced after publishing)")
    for stage, ver in (pub.get("inputs") or {}).items():
        if stage not in lin or lin[stage].get("version") != ver:
            raise ReleaseError(f"{folder / MANIFEST}: lineage.{stage} does not name the input "
                               f"{stage} {ver} of {folder.parent / MANIFEST}")
    ups = {}
    for stage, d in lin.items():
        m = root / stage / d["version"] / MANIFEST
        if not m.is_file():
            continue  # pruned or copied elsewhere: nothing to compare with
        if hashlib.sha256(m.read_bytes()).hexdigest() != d["manifest_sha256"]:
            raise ReleaseError(f"{folder / MANIFEST}: lineage.{stage}.manifest_sha256 does not match {m} (the "
                               f"lineage is forged, or {stage} was rebuilt after this release was published: "
                               f"publish again with force=true)")
        ups[stage] = (_store_manifest(m), m.parent)
    if "augment" in ups:
        aman, adir = ups["augment"]
        for fam in fams:
            for ext in ("safetensors", "json"):
                _same_file(folder / "oracle" / f"oracle_{fam}.{ext}", aman, f"final/oracle_{fam}.{ext}", adir)
    if "gait-map" in ups:
        gman, gdir = ups["gait-map"]
        for name in groups:
            for part in ("gait_map.json", "gait_map_weights.npz", "mean_trajectories.npz"):
                _same_file(folder / "gait" / name / part, gman, f"{name}/{part}", gdir)
    if "kinematics" in ups:
        kman, kdir = ups["kinematics"]
        k_robot = kdir / "robot.json"
        if k_robot.is_file() and kman["files"].get("robot.json", {}).get("sha256") == sha256_file(k_robot):
            if load_json(k_robot) != load_json(folder / "robot.json"):
                raise ReleaseError(f"{folder / 'robot.json'}: differs from {k_robot} (its lineage's kinematics)")


def _inside(root: Path, f: Path) -> bool:
    try:
        f.resolve().relative_to(root.resolve())
        return True
    except ValueError:
        return False


def write_release(src: Path, dest: Path, manifest: dict) -> Path:
    """Hash every file of `src` (allowed types only), write manifest.json last, move to `dest`."""
    src, dest = Path(src), Path(dest)
    files = {}
    for f in sorted(src.rglob("*")):
        if not f.is_file() or f.name == MANIFEST and f.parent == src:
            continue
        rel = f.relative_to(src).as_posix()
        if f.suffix not in ALLOWED_SUFFIXES:
            raise ReleaseError(f"{rel}: file type {f.suffix!r} not allowed in a release ({ALLOWED_SUFFIXES})")
        files[rel] = {"sha256": sha256_file(f), "size": f.stat().st_size}
    man = json.loads(json.dumps(dict(manifest, schema_version=SCHEMA_VERSION, files=files)))
    man.pop("manifest_sha256", None)
    man["manifest_sha256"] = _canonical_sha(man)
    fd, tmp = tempfile.mkstemp(dir=src, prefix=".manifest.", suffix=".tmp")
    with os.fdopen(fd, "w") as fh:
        fh.write(canonical_text(man))
    os.replace(tmp, src / MANIFEST)
    follow_umask(src)
    if src != dest:
        if dest.exists():
            shutil.rmtree(dest)
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(str(src), str(dest))
    return dest


def follow_umask(root: Path) -> None:
    """Every file 0666 and every folder 0777 less the umask, as an ordinary write makes them:
    mkstemp (the manifest) and some writers (safetensors) give 0600, so a planner running under
    another account could not read the release."""
    from pipeline.artifacts.store import current_umask

    mask = current_umask()
    for f in [Path(root), *Path(root).rglob("*")]:
        if not f.is_symlink():
            f.chmod((0o777 if f.is_dir() else 0o666) & ~mask)


def load_npz(path: Path) -> dict:
    """Every array of an npz, loaded without pickle (a release never runs code)."""
    import numpy as np

    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError) as e:
        raise ReleaseError(f"{path}: not a pickle-free npz ({e})") from None


def load_json(path: Path):
    try:
        return json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise ReleaseError(f"{path}: not readable JSON ({e})") from None
