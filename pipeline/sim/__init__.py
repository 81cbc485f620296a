"""Whole-body validation in PyBullet: scene, Talos and ANYmal controllers, metrics, episodes."""
from __future__ import annotations

import functools


@functools.lru_cache(maxsize=4)
def cached_planner(release: str, rhp: tuple = ()):
    """The release's Planner, loaded (hashes verified) once per worker process; `rhp`: (key, value)
    pairs of released RHP settings to plan with instead (Planner.with_rhp)."""
    from pipeline.planner import Planner

    return Planner.load(release, rhp=dict(rhp) or None)


def rhp_pairs(settings: dict | None) -> tuple:
    """Released RHP settings to plan with instead ({key: value}) as cached_planner's key: sorted
    (key, value) pairs, lists as tuples."""
    return tuple(sorted((str(k), tuple(v) if isinstance(v, (list, tuple)) else v)
                        for k, v in (settings or {}).items()))
