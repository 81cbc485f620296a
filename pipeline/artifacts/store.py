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
from dataclasses import dataclass
from pathlib import Path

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
        f = self.stage_dir(stage) / "LATEST"
        return f.read_text().strip() if f.is_file() else None

    def load(self, stage: str, version: str, verify: bool | str = False) -> Artifact:
        """`verify`: False, True / "full" (sizes and sha256) or "fast" (sizes only)."""
        p = self.path(stage, version)
        if not (p / MANIFEST).is_file():
            raise ArtifactError(f"no complete artifact {stage}/{version} under {self.root}")
        try:
            manifest = json.loads((p / MANIFEST).read_text())
            if not isinstance(manifest, dict) or not isinstance(manifest.get("files"), dict):
                raise ValueError("no 'files' table")
        except (ValueError, UnicodeDecodeError) as e:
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
        """Re-hash every file listed in the manifest (`fast`: sizes only); one line per problem."""
        problems = []
        for name, meta in sorted(art.manifest["files"].items()):
            f = art.path / name
            if not f.is_file():
                problems.append(f"{art.stage}/{art.version}/{name}: missing")
                continue
            if f.stat().st_size != meta["size"]:
                problems.append(f"{art.stage}/{art.version}/{name}: size {f.stat().st_size} != {meta['size']}")
            elif not fast and sha256_file(f) != meta["sha256"]:
                problems.append(f"{art.stage}/{art.version}/{name}: sha256 mismatch (corrupted)")
        return problems

    # --- publishing ----------------------------------------------------------------------
    def publish(self, stage: str, version: str, out_dir: Path, manifest: dict) -> Artifact:
        """Hash every file of `out_dir`, write the manifest last, rename into place."""
        files = {}
        for f in sorted(out_dir.rglob("*")):
            if f.is_file() and f.name != MANIFEST:
                fsync_file(f)  # on disk before the manifest that vouches for it
                files[str(f.relative_to(out_dir))] = {"size": f.stat().st_size, "sha256": sha256_file(f)}
        manifest = dict(manifest, files=files)
        atomic_write_text(out_dir / MANIFEST, json.dumps(manifest, indent=2, sort_keys=True, default=str))
        dest = self.path(stage, version)
        if dest.exists():  # a forced re-run replaces the old version
            trash = dest.with_name(f".trash-{version}-{os.getpid()}")
            os.rename(dest, trash)
            os.rename(out_dir, dest)
            shutil.rmtree(trash, ignore_errors=True)
        else:
            os.rename(out_dir, dest)
        atomic_write_text(self.stage_dir(stage) / "LATEST", version + "\n")
        return self.load(stage, version)
