"""Reading a store's LATEST artifacts, and the formatting every section shares."""

from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path

from pipeline.artifacts.latest import read_latest

REPO = Path(__file__).resolve().parents[2]
BEGIN, END = "<!-- results:begin -->", "<!-- results:end -->"

# thesis Table 4 (LG-RHP, moderate / large): solve time mean, std; time budget mean, std [s]
THESIS_TABLE4 = {"moderate": (0.37, 0.19, 1.97, 0.23), "large": (0.36, 0.23, 2.01, 0.48)}
# thesis Table 7 (2-D, gait map + region-mean warm start): TO solve time [s]
THESIS_TABLE7_WARM = 0.115
FIGURES = {  # stage -> figure files linked when present (glob patterns)
    "rhp-report": ("episode.png", "solve_time_vs_budget.png", "augment_success_per_iteration.png"),
    "evaluate": ("gait_times.png",),
    "gait-map": ("gait_map_*.png", "reliability_*.png"),
    "terrains": ("terrains.png",),
    "train-oracle": ("*.png",),
    "learning-curve": ("learning_curve.png",),
}


# --- reading the store ---------------------------------------------------------------------------
class Store:
    """The LATEST artifact of each stage of a store folder (read-only; missing stages are None)."""

    def __init__(self, root: Path, link_prefix: str | None = None):
        self.root = Path(root)
        self.link_prefix = link_prefix

    def latest(self, stage: str) -> Path | None:
        """The LATEST version folder with its manifest; None without one (a bad LATEST raises)."""
        name = read_latest(self.root / stage, ValueError)
        p = None if name is None else self.root / stage / name
        return p if p is not None and (p / "manifest.json").is_file() else None

    def manifest(self, stage: str) -> dict | None:
        p = self.latest(stage)
        if p is None:
            return None
        try:
            return json.loads((p / "manifest.json").read_text())
        except (OSError, ValueError):
            return None

    def file(self, stage: str, name: str) -> Path | None:
        p = self.latest(stage)
        return p / name if p is not None and (p / name).is_file() else None

    def csv(self, stage: str, name: str) -> list[dict] | None:
        f = self.file(stage, name)
        if f is None:
            return None
        with open(f, newline="") as fh:
            return list(csv.DictReader(fh))

    def link(self, path: Path, out_dir: Path) -> str:
        """A markdown link target for a file of the store, from the folder of the rendered file."""
        if self.link_prefix is not None:
            return f"{self.link_prefix.rstrip('/')}/{path.relative_to(self.root).as_posix()}"
        return os.path.relpath(path, out_dir)


def source(stage: str, m: dict | None, what: str = "From") -> str:
    """'From `stage` <provenance>.' or, for a stage the store lacks, that it is not built."""
    return (
        f"{what} `{stage}` {provenance(m)}." if m else f"{what} `{stage}`: not built in this store."
    )


def provenance(m: dict | None) -> str:
    """'version v, commit c (dirty), 2026-12-23 17:02 UTC' of a manifest."""
    if not m:
        return "not built"
    git = m.get("git") or {}
    commit = str(git.get("commit") or "?")[:8] + ("+dirty" if git.get("dirty") else "")
    when = str(m.get("created_at", ""))[:16].replace("T", " ")
    return f"`{m.get('version', '?')}`, commit {commit}, {when} UTC"


# --- formatting ----------------------------------------------------------------------------------
def num(x) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return math.nan
    return v


def fmt(x, digits: int = 1, unit: str = "") -> str:
    v = num(x)
    return "-" if math.isnan(v) else f"{v:.{digits}f}{unit}"


def beside(ours, thesis, digits: int = 1) -> str:
    """'ours (thesis t)', or ours alone where the thesis gives no number."""
    t = num(thesis)
    return fmt(ours, digits) + ("" if math.isnan(t) else f" ({fmt(t, digits)})")


def table(header: list[str], rows: list[list]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)] + [
        "| " + " | ".join(str(c) for c in r) + " |" for r in rows
    ]


def demote(markdown: str, levels: int = 2) -> list[str]:
    """A stage's report.md inside this document: its headings `levels` deeper."""
    return [
        ("#" * levels + line) if line.startswith("#") else line for line in markdown.splitlines()
    ]


# --- sections ------------------------------------------------------------------------------------

def cell(v: str) -> str:
    """A CSV cell for a table: numbers rounded, text as it is."""
    try:
        x = float(v)
    except ValueError:
        return v
    return v if x.is_integer() and "." not in v else f"{x:.3g}"
