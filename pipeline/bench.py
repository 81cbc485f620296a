"""Benchmark bookkeeping: machine facts, robust statistics, JSON under artifacts/bench/."""
from __future__ import annotations

import json
import os
import platform
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from pipeline.artifacts.store import atomic_write_text
from pipeline.stage import REPO_ROOT, _git_info, _package_versions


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
               "machine": machine_info(), "git": _git_info(), "packages": _package_versions(),
               "results": results}
    path = root / f"{name}.json"
    atomic_write_text(path, json.dumps(payload, indent=2, sort_keys=True, default=str))
    return path
