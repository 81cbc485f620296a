"""Versioned, integrity-checked artifact store.

Layout under the store root (``paths.artifacts``)::

    <stage>/<version>/manifest.json   # written last: a folder with it is complete
    <stage>/<version>/<files...>
    <stage>/LATEST                    # the last published version, replaced atomically
    <stage>/.staging/<version>/       # work in progress: out/ (to publish) + shards/ (resume)

Publishing renames the staging ``out/`` folder to ``<stage>/<version>`` in one ``os.rename``,
so a reader never sees half an artifact.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from pipeline.artifacts.latest import LATEST, read_latest

MANIFEST = "manifest.json"


class ArtifactError(RuntimeError):
    """An artifact is missing, incomplete or corrupted."""


def sha256_file(path: Path, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()


def current_umask() -> int:
    """The process umask, read without changing it (os.umask can only set it, which would race
    with other threads); /proc is Linux, elsewhere the set-and-restore fallback."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    old = os.umask(0o022)
    os.umask(old)
    return old


def fsync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write_text(path: Path, text: str) -> None:
    """Write via a temp file in the same folder + os.replace (atomic on POSIX). The file gets
    the permissions an ordinary write would (0666 less the umask; mkstemp alone gives 0600, so
    other users of a shared store could not read manifests)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, 0o666 & ~current_umask())
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


REREAD_ATTEMPTS = 20


def _stamp(p: Path):
    """What changes when a version folder or its manifest is replaced."""
    try:
        a, m = os.stat(p), os.stat(p / MANIFEST)
        return a.st_ino, m.st_ino, m.st_mtime_ns, m.st_size
    except OSError:
        return None


def manifest_sha256(manifest: dict) -> str:
    """sha256 of the manifest's canonical JSON without this field (it vouches for itself)."""
    body = {k: v for k, v in manifest.items() if k != "manifest_sha256"}
    return hashlib.sha256(json.dumps(body, sort_keys=True, default=str).encode()).hexdigest()


def exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux renameat2 RENAME_EXCHANGE); False where unsupported."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    AT_FDCWD, RENAME_EXCHANGE = -100, 2
    return fn(AT_FDCWD, os.fsencode(str(a)), AT_FDCWD, os.fsencode(str(b)), RENAME_EXCHANGE) == 0


@dataclass(frozen=True)
class Artifact:
    """A published, complete artifact: a folder plus its manifest."""

    stage: str
    version: str
    path: Path
    manifest: dict

    def file(self, name: str) -> Path:
        p = self.path / name
        if name not in self.manifest["files"]:
            raise ArtifactError(f"{self.stage}/{self.version} has no file {name!r}; "
                                f"files: {sorted(self.manifest['files'])}")
        return p

    def read_table(self, name: str):
        """A parquet table of this artifact as a pandas DataFrame (`name` without .parquet)."""
        import pandas as pd

        return pd.read_parquet(self.file(f"{name}.parquet"))

    def read_json(self, name: str):
        return json.loads(self.file(name).read_text())

    @property
    def metrics(self) -> dict:
        return self.manifest.get("metrics", {})


class ArtifactStore:
    def __init__(self, root: str | Path):
        self.root = Path(root).resolve()
        self.broken: dict[str, str] = {}  # manifest path -> why it could not be read (see versions)

    def check_root(self) -> None:
        """The store must be an existing folder (for commands that only read it)."""
        if not self.root.is_dir():
            what = "is not a folder" if self.root.exists() else "does not exist"
            raise ArtifactError(f"artifact store {self.root} {what}: check paths.artifacts "
                                f"(nothing has been published there)")

    # --- paths ---------------------------------------------------------------------------
    def stage_dir(self, stage: str) -> Path:
        return self.root / stage

    def path(self, stage: str, version: str) -> Path:
        return self.stage_dir(stage) / version

    def staging(self, stage: str, version: str) -> Path:
        return self.stage_dir(stage) / ".staging" / version

    # --- queries -------------------------------------------------------------------------
    def exists(self, stage: str, version: str) -> bool:
        """True only for a complete artifact (its manifest is written last)."""
        return (self.path(stage, version) / MANIFEST).is_file()

    def stages(self) -> list[str]:
        if not self.root.is_dir():
            return []
        return sorted(p.name for p in self.root.iterdir() if p.is_dir() and not p.name.startswith("."))

    def versions(self, stage: str) -> list[Artifact]:
        """Complete versions of `stage`, oldest first."""
        d = self.stage_dir(stage)
        if not d.is_dir():
            return []
        arts = []
        for p in d.iterdir():
            if p.is_dir() and not p.name.startswith(".") and (p / MANIFEST).is_file():
                try:  # one unreadable manifest is named (self.broken), the others go on
                    arts.append(self.load(stage, p.name))
                except ArtifactError as e:
                    self.broken[str(p / MANIFEST)] = str(e)
        return sorted(arts, key=lambda a: str(a.manifest.get("created_at", "")))

    def latest(self, stage: str) -> str | None:
        """The version LATEST names: a bare id (a path there would lead out of the stage folder)."""
        return read_latest(self.stage_dir(stage), ArtifactError, ": re-run the stage to rewrite it")

    def load(self, stage: str, version: str, verify: bool | str = False) -> Artifact:
        """`verify`: False, True / "full" (sizes and sha256) or "fast" (sizes only).

        A forced republish swaps the version folder while we read: a failed check whose manifest
        was replaced meanwhile (or a folder gone mid-swap) is read again, so a reader never
        reports a healthy version as damaged."""
        for attempt in range(REREAD_ATTEMPTS):
            p = self.path(stage, version)
            try:
                stamp = _stamp(p)
                art = self._load_once(stage, version, verify)
            except ArtifactError:
                if attempt + 1 < REREAD_ATTEMPTS and (self._swapping(stage, version)
                                                      or _stamp(p) != stamp):
                    time.sleep(0.01 * (attempt + 1))
                    continue
                raise
            return art
        raise AssertionError("unreachable")

    def _swapping(self, stage: str, version: str) -> bool:
        """A republish of `version` is under way (its old folder is being moved aside)."""
        return any(self.stage_dir(stage).glob(f".trash-{version}-*"))

    def _load_once(self, stage: str, version: str, verify: bool | str) -> Artifact:
        p = self.path(stage, version)
        if not (p / MANIFEST).is_file():
            raise ArtifactError(f"no complete artifact {stage}/{version} under {self.root}")
        try:
            manifest = json.loads((p / MANIFEST).read_text())
            if not isinstance(manifest, dict) or not isinstance(manifest.get("files"), dict):
                raise ValueError("no 'files' table")
        except (OSError, ValueError, UnicodeDecodeError) as e:
            raise ArtifactError(f"{p / MANIFEST}: unreadable manifest ({type(e).__name__}: "
                                f"{str(e)[:120]})") from None
        art = Artifact(stage, version, p, manifest)
        if verify:
            problems = self.verify(art, fast=verify == "fast")
            if problems:
                raise ArtifactError(f"artifact {stage}/{version} failed its integrity check: "
                                    + "; ".join(problems))
        return art

    def verify(self, art: Artifact, fast: bool = False) -> list[str]:
        """Re-hash every file listed in the manifest (`fast`: sizes only), check the manifest's own
        hash (manifests written since 2026-12-23 carry one) and report every file present that the
        manifest does not list (a dropped entry would leave that file unchecked); one line per
        problem."""
        problems = []
        where = f"{art.stage}/{art.version}"
        own = art.manifest.get("manifest_sha256")
        if own is not None and own != manifest_sha256(art.manifest):
            problems.append(f"{where}/{MANIFEST}: changed since it was published (manifest_sha256 does not match)")
        for name, meta in sorted(art.manifest["files"].items()):
            f = art.path / name
            if not isinstance(meta, dict) or not isinstance(meta.get("size"), int):
                problems.append(f"{where}/{name}: malformed manifest entry")
                continue
            try:
                inside = f.resolve().is_relative_to(art.path.resolve())
            except OSError:
                inside = False
            if not inside:
                problems.append(f"{where}/{name}: path leaves the artifact folder")
                continue
            try:
                if not f.is_file():
                    problems.append(f"{where}/{name}: missing")
                    continue
                size = f.stat().st_size
                if size != meta["size"]:
                    problems.append(f"{where}/{name}: size {size} != {meta['size']}")
                elif not fast and sha256_file(f) != meta.get("sha256"):
                    problems.append(f"{where}/{name}: sha256 mismatch (corrupted)")
            except OSError as e:  # gone or unreadable while we read it
                problems.append(f"{where}/{name}: unreadable ({type(e).__name__})")
        listed = art.manifest["files"]
        try:
            present = sorted(art.path.rglob("*"))
        except OSError as e:
            present = []
            problems.append(f"{where}: folder unreadable ({type(e).__name__})")
        old_format = own is None  # before 2026-12-23 every file named manifest.json was left out
        for f in present:
            rel = f.relative_to(art.path).as_posix()
            if old_format and f.name == MANIFEST:
                continue
            if (f.is_file() or f.is_symlink()) and rel != MANIFEST and rel not in listed:
                problems.append(f"{where}/{rel}: foreign file (not in the manifest)")
        return problems

    # --- publishing ----------------------------------------------------------------------
    def publish(self, stage: str, version: str, out_dir: Path, manifest: dict) -> Artifact:
        """Hash every file of `out_dir`, write the manifest last, rename into place."""
        files = {}
        mask = current_umask()
        for f in sorted(out_dir.rglob("*")):
            if f.is_symlink():
                continue
            # readable by whoever the umask allows (some writers, e.g. safetensors, make 0600)
            f.chmod((0o777 if f.is_dir() else 0o666) & ~mask)
            if f.is_file() and f.relative_to(out_dir).as_posix() != MANIFEST:
                fsync_file(f)  # on disk before the manifest that vouches for it
                files[f.relative_to(out_dir).as_posix()] = {"size": f.stat().st_size, "sha256": sha256_file(f)}
        manifest = dict(manifest, files=files)
        manifest.pop("manifest_sha256", None)
        manifest["manifest_sha256"] = manifest_sha256(manifest)
        atomic_write_text(out_dir / MANIFEST, json.dumps(manifest, indent=2, sort_keys=True, default=str))
        dest = self.path(stage, version)
        if dest.exists():  # a forced re-run replaces the old version
            trash = dest.with_name(f".trash-{version}-{os.getpid()}")
            if exchange(out_dir, dest):  # one atomic swap: a reader sees the old or the new version
                os.rename(out_dir, trash)
            else:
                os.rename(dest, trash)
                os.rename(out_dir, dest)
            shutil.rmtree(trash, ignore_errors=True)
        else:
            os.rename(out_dir, dest)
        atomic_write_text(self.stage_dir(stage) / LATEST, version + "\n")
        return self.load(stage, version)
