"""The LATEST pointer of a stage folder: the bare id of its last published version.

The one reader of it, shared by the artifact store (pipeline.artifacts.store) and the slim
planner's release resolution (pipeline.planner.release), so it imports nothing beyond the
standard library. LATEST is covered by no hash, so it is trusted only as a bare name: a path
there ('..', '.', '/x', 'a/b') would lead out of the stage folder.
"""
from __future__ import annotations

import re
from pathlib import Path

LATEST = "LATEST"
# a name read from a store or release file that becomes a path part (a version id, a gait group,
# a model, an oracle family): no separators, no '.' / '..', no leading dot
BARE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]{0,127}")


def read_latest(stage_dir: Path, error: type[Exception], hint: str = "") -> str | None:
    """The version id `stage_dir/LATEST` names, None without the file. An unreadable file, or
    one that holds anything but a bare name, raises `error` naming the file (`hint` appended:
    what the caller's user does about it)."""
    f = Path(stage_dir) / LATEST
    if not f.is_file():
        return None
    try:
        text = f.read_bytes().decode("ascii").strip()
    except (OSError, UnicodeDecodeError) as e:
        raise error(f"{f}: unreadable ({type(e).__name__})") from None
    if not BARE_NAME.fullmatch(text):
        raise error(f"{f}: names {text[:80]!r}; LATEST holds a bare version id (letters, digits, "
                    f"'-', '_'){hint}")
    return text
