"""Benchmark bookkeeping: machine facts, robust statistics, JSON under artifacts/bench/."""
from __future__ import annotations

import json
import os
import platform
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from pipeline.artifacts.store import atomic_write_text
from pipeline.stage import REPO_ROOT, git_info, package_versions


def machine_info() -> dict:
    cpu = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem_gib = None
    try:
        mem_gib = round(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30, 1)
    except (ValueError, OSError):
        pass
    return {"cpu": cpu or platform.processor(), "cores": os.cpu_count(), "memory_gib": mem_gib,
            "platform": platform.platform(), "python": platform.python_version()}


def stats(values) -> dict:
    """median / p90 / mean / std / n of a list of numbers (NaNs dropped)."""
    v = np.asarray([x for x in values if x is not None], dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"n": 0, "median": None, "p90": None, "mean": None, "std": None}
    return {"n": int(v.size), "median": float(np.median(v)), "p90": float(np.percentile(v, 90)),
            "mean": float(v.mean()), "std": float(v.std())}


def write_bench(name: str, results: dict, root: str | Path | None = None) -> Path:
    """Write `artifacts/bench/<name>.json` with the machine, git state and packages."""
    root = Path(root) if root else REPO_ROOT / "artifacts" / "bench"
    payload = {"benchmark": name, "created_at": datetime.now(timezone.utc).isoformat(),
               "machine": machine_info(), "git": git_info(), "packages": package_versions(),
               "results": results}
    path = root / f"{name}.json"
    atomic_write_text(path, json.dumps(payload, indent=2, sort_keys=True, default=str))
    return path


# the bench terrains: fixed seeds no config or test uses for anything else
MODERATE_SEEDS = (11, 12, 13)
LARGE_SEEDS = (21, 22, 23)


def bench_terrains(n_moderate: int, n_large: int, n_steps: int, cycles: int) -> list:
    """The large slope lands at step <= cycles - 3, so every episode crosses it (thesis ch. 7.4
    window: it is left at cycle large_step + 2 <= cycles - 1)."""
    from pipeline.terrain import TerrainConfig, sample_terrain

    tc = TerrainConfig(counts={"moderate": 1, "large": 1}, n_steps=n_steps,
                       large_first_step=min(2, cycles - 3), large_last_step=cycles - 3)
    out = [sample_terrain(tc, "moderate", f"bench-moderate-{s}", np.random.default_rng(s))
           for s in MODERATE_SEEDS[:n_moderate]]
    out += [sample_terrain(tc, "large", f"bench-large-{s}", np.random.default_rng(s)) for s in LARGE_SEEDS[:n_large]]
    return out
