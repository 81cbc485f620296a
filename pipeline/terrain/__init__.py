"""Terrains: sequences of tilted rectangular contact patches."""
from pipeline.terrain.geometry import SIDES, TILT_AXES, Patch, Terrain, make_patch
from pipeline.terrain.sampling import (FAMILIES, TerrainConfig, sample_terrain,
                                       split_of, terrain_from_rows, terrain_ids, terrain_rows,
                                       terrains_from_table)

__all__ = ["SIDES", "TILT_AXES", "Patch", "Terrain", "make_patch", "FAMILIES", "PATCH_SCHEMA",
           "TerrainConfig", "sample_terrain", "split_of", "terrain_from_rows", "terrain_ids", "terrain_rows", "terrains_from_table"]


def __getattr__(name):  # PATCH_SCHEMA needs pyarrow: built on first use (the slim planner has none)
    if name == "PATCH_SCHEMA":
        from pipeline.terrain import sampling

        return sampling.PATCH_SCHEMA
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
