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

SCHEMA_VERSION = "mclearn-release/1"
MANIFEST = "manifest.json"
ALLOWED_SUFFIXES = (".json", ".md", ".npz", ".safetensors")


class ReleaseError(ValueError):
    """A release folder is missing, incomplete, tampered with or of another schema version."""


def sha256_file(path: Path, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()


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
    if (p / "LATEST").is_file():
        return resolve_release(p / (p / "LATEST").read_text().strip())
    if (p / "publish" / "LATEST").is_file():  # an artifact store root
        return resolve_release(p / "publish")
    raise ReleaseError(f"{p} is not a release: no {MANIFEST} with schema_version, no release/ "
                       f"subfolder, no LATEST")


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
    return man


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
    if src != dest:
        if dest.exists():
            shutil.rmtree(dest)
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(str(src), str(dest))
    return dest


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
