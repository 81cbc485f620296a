"""A committed copy of one experiment's reports (e.g. docs/results/medium/): for every stage whose
version that config resolves to is published in the store, its small report files (markdown, CSV,
figures, summary JSON; never parquet or weights) and a manifest excerpt (version, commit, date,
wall time, row counts, metrics, the stage's config sections, the overrides), with an index
README.md that inlines the markdown reports. The versions are the ones the config resolves to, not
LATEST, so a store that holds the demo and the medium runs side by side gives each its own
snapshot. A `label` keeps a variant beside the default (`<stage>--<label>/`, e.g. the learning
curve with the thesis's training settings); the index lists every folder present.
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path

from pipeline.results.store import cell, demote, table

REPORT_SUFFIXES = (".md", ".csv", ".png", ".json")
MAX_BYTES = 5_000_000  # the whole snapshot folder: it is committed
EXCERPT = "manifest_excerpt.json"


def _report_files(version_dir: Path) -> list[Path]:
    return sorted(p for p in version_dir.iterdir()
                  if p.is_file() and p.suffix in REPORT_SUFFIXES and p.name != "manifest.json")


def _excerpt(m: dict, sections, overrides) -> dict:
    ex = {k: m.get(k) for k in ("stage", "version", "created_at", "git", "wall_s", "row_counts", "metrics", "inputs")}
    ex["config"] = {k: v for k, v in (m.get("config") or {}).items() if k in sections}
    ex["snapshot_overrides"] = [o for o in overrides if not o.startswith("paths.")]  # the store's path stays local
    return ex


def _families_table(metrics: dict) -> list[str]:
    """The manifest's per-family metrics (e.g. the ground truth's episode success), as a table."""
    fam = metrics.get("families")
    if not isinstance(fam, dict) or not fam or not all(isinstance(v, dict) for v in fam.values()):
        return []
    keys = sorted({k for v in fam.values() for k, x in v.items() if isinstance(x, (int, float))})
    return table(["family"] + keys, [[f] + [cell(str(v.get(k, ""))) for k in keys] for f, v in sorted(fam.items())]) + [""]


def _size(d: Path) -> int:
    return sum(p.stat().st_size for p in d.rglob("*") if p.is_file()) if d.is_dir() else 0


def snapshot(cfg, out_dir: Path, overrides=(), max_bytes: int = MAX_BYTES, stages=None,
             label: str | None = None) -> list[str]:
    """Copy `cfg`'s published stages into out_dir/<stage>[--<label>]/ (replacing those folders)
    and rewrite out_dir/README.md over every folder there; returns the folders written.
    `overrides`: the ones that composed cfg, kept in each excerpt; `stages`: only these (default:
    every stage). Fails before writing when nothing is published or out_dir would exceed max_bytes."""
    from pipeline.artifacts.latest import BARE_NAME
    from pipeline.checks import ConfigError
    from pipeline.stage import registry, store_of, topological_order, version_of

    if label is not None and not BARE_NAME.fullmatch(label):
        raise ConfigError(f"snapshot label: got {label!r}; allowed: letters, digits, '-', '_'")
    store, mods = store_of(cfg), registry()
    found = []
    for name in topological_order(mods):
        if stages and name not in stages:
            continue
        v = version_of(name, cfg, mods)
        d = store.stage_dir(name) / v
        if (d / "manifest.json").is_file():
            found.append((name, d, _report_files(d)))
    if not found:
        raise ConfigError(f"snapshot: no stage of this config is published in {store.root}")
    folder = {name: name if label is None else f"{name}--{label}" for name, *_ in found}
    new = sum(p.stat().st_size for *_, files in found for p in files)
    kept = _size(out_dir) - sum(_size(out_dir / f) for f in folder.values())
    if new + kept > max_bytes:
        big = sorted(((p.stat().st_size, f"{n}/{p.name}") for n, _, files in found for p in files), reverse=True)
        raise ConfigError(f"snapshot: {(new + kept) / 1e6:.1f} MB of reports exceed {max_bytes / 1e6:.1f} MB; "
                          "largest: " + ", ".join(f"{f} ({s / 1e6:.1f} MB)" for s, f in big[:3]))
    out_dir.mkdir(parents=True, exist_ok=True)
    for name, d, files in found:
        tmp = out_dir / f".{folder[name]}.tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir()
        for p in files:
            shutil.copy2(p, tmp / p.name)
        m = json.loads((d / "manifest.json").read_text())
        _large_slopes(d, tmp, m, cfg, store, mods)
        (tmp / EXCERPT).write_text(json.dumps(_excerpt(m, mods[name].STAGE.config, overrides), indent=1,
                                              sort_keys=True, default=str) + "\n")
        shutil.rmtree(out_dir / folder[name], ignore_errors=True)
        tmp.rename(out_dir / folder[name])
    write_index(out_dir, topological_order(mods))
    return [folder[n] for n, *_ in found]


def _large_slopes(version_dir: Path, tmp: Path, manifest: dict, cfg, store, mods) -> None:
    """A stage's episodes by large-slope orientation (pipeline.rhp.report.large_slope_section) as
    large_slopes.md, for stored versions whose report predates that section; the section is
    computed from the stored episode table and the terrains it was planned on."""
    from omegaconf import OmegaConf

    from pipeline.rhp.report import LARGE_SLOPE_HEADING, large_slope_section
    from pipeline.stage import version_of

    report = version_dir / "report.md"
    if not (version_dir / "episodes.parquet").is_file() or (report.is_file() and LARGE_SLOPE_HEADING in report.read_text()):
        return
    import pandas as pd

    patches_file = store.stage_dir("terrains") / version_of("terrains", cfg, mods) / "patches.parquet"
    if not patches_file.is_file():
        return
    form = (manifest.get("config") or {}).get("formulation") or OmegaConf.to_container(cfg.formulation, resolve=True)
    text = large_slope_section(pd.read_parquet(version_dir / "episodes.parquet"), pd.read_parquet(patches_file), form)
    if text:
        (tmp / "large_slopes.md").write_text(text)


def write_index(out_dir: Path, stage_order: list[str]) -> None:
    """out_dir/README.md over every <stage>[--<label>]/ folder with a manifest excerpt."""
    rank = {s: i for i, s in enumerate(stage_order)}
    dirs = sorted((d for d in out_dir.iterdir() if (d / EXCERPT).is_file()),
                  key=lambda d: (rank.get(d.name.split("--")[0], len(rank)), d.name))
    lines = ["# Results of one experiment, copied from its store", "",
             "Generated by `python -m pipeline.results --snapshot` from the stage versions a config resolves "
             "to; do not edit by hand. Each folder names its version, commit, date, wall time (a resumed "
             "stage's is its last run's) and the overrides it was composed with; a `--label` folder is a "
             "variant beside the default.", ""]
    for d in dirs:
        ex = json.loads((d / EXCERPT).read_text())
        git = ex.get("git") or {}
        files = sorted(p for p in d.iterdir() if p.is_file() and p.name != EXCERPT)
        lines += [f"## {d.name}", "",
                  f"version `{ex.get('version')}`, commit {str(git.get('commit', ''))[:8]}"
                  f"{'+dirty' if git.get('dirty') else ''}, {str(ex.get('created_at', ''))[:19]} UTC, wall "
                  f"{float(ex.get('wall_s') or 0) / 60:.1f} min; overrides: "
                  + (", ".join(f"`{o}`" for o in ex.get("snapshot_overrides") or []) or "none")
                  + f"; [manifest excerpt]({d.name}/{EXCERPT})"
                  + "".join(f", [{p.name}]({d.name}/{p.name})" for p in files if p.suffix != ".md"), ""]
        lines += _families_table(ex.get("metrics") or {})
        for p in sorted(files, key=lambda p: p.suffix != ".md"):
            if p.suffix == ".md":
                lines += demote(p.read_text(), 2) + [""]
            elif p.suffix == ".png":
                lines += [f"![{d.name}: {p.stem}]({d.name}/{p.name})", ""]
    (out_dir / "README.md").write_text("\n".join(lines))
