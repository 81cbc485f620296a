"""Whole-body validation in PyBullet: scene, Talos and ANYmal controllers, metrics, episodes."""
from __future__ import annotations

import functools


@functools.lru_cache(maxsize=4)
def cached_planner(release: str):
    """The release's Planner, loaded (hashes verified) once per worker process."""
    from pipeline.planner import Planner

    return Planner.load(release)
