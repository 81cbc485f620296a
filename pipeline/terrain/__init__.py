"""Terrains: sequences of tilted rectangular contact patches."""
from pipeline.terrain.geometry import SIDES, TILT_AXES, Patch, Terrain, make_patch
from pipeline.terrain.sampling import (FAMILIES, PATCH_SCHEMA, TerrainConfig, sample_terrain,
                                       split_of, terrain_from_rows, terrain_ids, terrain_rows,
                                       terrains_from_table)

__all__ = ["SIDES", "TILT_AXES", "Patch", "Terrain", "make_patch", "FAMILIES", "PATCH_SCHEMA",
           "TerrainConfig", "sample_terrain", "split_of", "terrain_from_rows", "terrain_ids", "terrain_rows", "terrains_from_table"]
