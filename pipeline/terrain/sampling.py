"""Terrain sampling (thesis ch. 7.1; docs/thesis-reference.md, Experiments) and the patch table layout."""
from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import numpy as np

from pipeline.checks import ConfigError, check_range
from pipeline.terrain.geometry import Patch, Terrain, make_patch

FAMILIES = ("flat", "moderate", "large")
STEP_AXES = ("X+", "X-", "Y+", "Y-")


@dataclass
class TerrainConfig:
    """Config group `terrain/`: the generator's parameters (angles in degrees)."""

    counts: dict[str, int] = field(default_factory=lambda: {"moderate": 10})  # terrains per family
    n_steps: int = 12  # K stepping patches per terrain
    patch_length: float = 0.575  # projected, forward (x)
    patch_width: float = 1.0  # projected, lateral (y)
    init_x_min: float = -0.2
    init_x_max: float = 0.2
    moderate_min_deg: float = 5.0
    moderate_max_deg: float = 12.0
    large_min_deg: float = 17.0
    large_max_deg: float = 26.0
    large_first_step: int = 2  # the large slope is step k in [large_first_step, large_last_step]
    large_last_step: int = 25  # keep k + 2 (the cycle that leaves it) < the episode's cycles: the
    #   rollouts stage refuses terrains whose large slope its episodes never reach (thesis ch. 7.4)
    test_fraction: float = 0.2
    # ours: a fixed held-out set per family, ids "<family>-test-<i>", sampled from their own seed
    # streams and never trained on; with it every terrain of `counts` is a train terrain
    test_counts: dict[str, int] = field(default_factory=dict)

    def __post_init__(self):
        fams = tuple(self.counts)
        for f in fams:
            if f not in FAMILIES:
                raise ConfigError(f"terrain.counts: unknown terrain family {f!r}; allowed: {list(FAMILIES)}")
            check_range(f"terrain.counts.{f}", self.counts[f], lo=0)
        if not fams:
            raise ConfigError(f"terrain.counts: must name at least one of {list(FAMILIES)}")
        if not any(self.counts.values()):
            raise ConfigError(f"terrain.counts: got {dict(self.counts)}; give at least one family a positive count")
        check_range("terrain.n_steps", self.n_steps, lo=1)
        check_range("terrain.patch_length", self.patch_length, lo=0.05, hi=5.0)
        check_range("terrain.patch_width", self.patch_width, lo=0.05, hi=5.0)
        # the start patch holds the robot's initial feet at x = 0
        check_range("terrain.init_x_min", self.init_x_min, lo=-5.0, hi=0.0)
        check_range("terrain.init_x_max", self.init_x_max, lo=0.0, hi=5.0)
        check_range("terrain.test_fraction", self.test_fraction, lo=0.0, hi=1.0)
        for f, n in dict(self.test_counts).items():
            if f not in FAMILIES:
                raise ConfigError(f"terrain.test_counts: unknown terrain family {f!r}; allowed: {list(FAMILIES)}")
            check_range(f"terrain.test_counts.{f}", n, lo=0)
        if any(dict(self.test_counts).values()) and self.test_fraction != 0.0:
            raise ConfigError(f"terrain.test_counts: a fixed test set is given, so terrain.test_fraction must be 0 "
                              f"(got {self.test_fraction}); every terrain of terrain.counts is then a train terrain")
        for name in ("moderate", "large"):
            lo, hi = getattr(self, f"{name}_min_deg"), getattr(self, f"{name}_max_deg")
            check_range(f"terrain.{name}_min_deg", lo, lo=0.0, hi=60.0)
            check_range(f"terrain.{name}_max_deg", hi, lo=0.0, hi=60.0)
            if lo > hi:
                raise ConfigError(f"terrain.{name}_min_deg ({lo}) must be <= terrain.{name}_max_deg ({hi})")
        if self.init_x_min >= self.init_x_max:
            raise ConfigError("terrain.init_x_min must be < terrain.init_x_max")
        if "large" in fams and self.counts["large"] > 0:
            check_range("terrain.large_first_step", self.large_first_step, lo=0, hi=self.n_steps - 1)
            check_range("terrain.large_last_step", self.large_last_step, lo=self.large_first_step,
                        hi=self.n_steps - 1)


TEST_TAG = "-test-"  # in the ids of the fixed held-out set (terrain.test_counts)


def terrain_ids(counts: dict[str, int], test_counts: dict[str, int] | None = None) -> list[tuple[str, str]]:
    """(family, terrain id) of every terrain the `terrains` stage samples, in its order."""
    ids = [(fam, f"{fam}-{i:05d}") for fam, n in sorted(counts.items()) for i in range(n)]
    return ids + [(fam, f"{fam}{TEST_TAG}{i:05d}") for fam, n in sorted((test_counts or {}).items()) for i in range(n)]


def split_of(terrain_id: str, test_fraction: float) -> str:
    """Train/test split by terrain id: stable whatever the number of terrains sampled; the fixed
    held-out set (terrain.test_counts) is always test."""
    if TEST_TAG in terrain_id:
        return "test"
    h = int.from_bytes(hashlib.sha256(terrain_id.encode()).digest()[:8], "big") / 2**64
    return "test" if h < test_fraction else "train"


def sample_terrain(cfg: TerrainConfig, family: str, terrain_id: str, rng: np.random.Generator) -> Terrain:
    """Sample one terrain of `family` (flat / moderate / large)."""
    if family not in FAMILIES:
        raise ConfigError(f"terrain family {family!r} unknown; allowed: {list(FAMILIES)}")
    w, L = cfg.patch_width, cfg.patch_length
    patches = [
        make_patch((cfg.init_x_min, cfg.init_x_max), (0.0, w), "flat", 0.0, "L", 0),
        make_patch((cfg.init_x_min, cfg.init_x_max), (-w, 0.0), "flat", 0.0, "R", 1),
    ]
    large_step = None
    if family == "large":
        large_step = int(rng.integers(cfg.large_first_step, cfg.large_last_step + 1))
    for k in range(cfg.n_steps):
        side = "L" if k % 2 == 0 else "R"
        # each column advances by one patch length per step on that side (side-by-side pairs)
        x0 = cfg.init_x_max + (k // 2) * L
        y_range = (0.0, w) if side == "L" else (-w, 0.0)
        if family == "flat":
            axis, angle = "flat", 0.0
        else:
            axis = STEP_AXES[int(rng.integers(len(STEP_AXES)))]
            if k == large_step:
                angle = np.deg2rad(rng.uniform(cfg.large_min_deg, cfg.large_max_deg))
            else:
                angle = np.deg2rad(rng.uniform(cfg.moderate_min_deg, cfg.moderate_max_deg))
        patches.append(make_patch((x0, x0 + L), y_range, axis, angle, side, 2 + k, large_slope=k == large_step))
    return Terrain(terrain_id=terrain_id, family=family, patches=tuple(patches),
                   split=split_of(terrain_id, cfg.test_fraction))


# --- table layout: one row per patch ---------------------------------------------------------
# built on first use (module __getattr__): the slim planner imports this package without pyarrow
def _patch_schema():
    import pyarrow as pa

    return pa.schema([
    ("terrain_id", pa.string()),
    ("family", pa.string()),
    ("split", pa.string()),
    ("patch_index", pa.int32()),
    ("role", pa.string()),  # "initial" or "step"
    ("side", pa.string()),
    ("tilt_axis", pa.string()),
    ("tilt_angle", pa.float64()),  # rad
    ("vertices", pa.list_(pa.float64(), 12)),  # 4 x 3, row-major
    ("normal", pa.list_(pa.float64(), 3)),
    ("large_slope", pa.bool_()),  # the one large slope of a `large` terrain (thesis ch. 7.4)
    ])


def __getattr__(name):
    if name == "PATCH_SCHEMA":
        globals()[name] = _patch_schema()
        return globals()[name]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def terrain_rows(t: Terrain) -> list[dict]:
    return [{
        "terrain_id": t.terrain_id, "family": t.family, "split": t.split,
        "patch_index": p.index, "role": "initial" if p.index < 2 else "step", "side": p.side,
        "tilt_axis": p.tilt_axis, "tilt_angle": p.tilt_angle,
        "vertices": p.vertices.reshape(-1).tolist(), "normal": p.normal.tolist(),
        "large_slope": bool(p.large_slope),
    } for p in t.patches]


def terrain_from_rows(rows: list[dict]) -> Terrain:
    """Rebuild one Terrain from its PATCH_SCHEMA rows (dicts), e.g. inside a shard worker."""
    rows = sorted(rows, key=lambda r: int(r["patch_index"]))
    patches = tuple(Patch(vertices=np.asarray(r["vertices"], dtype=float).reshape(4, 3), tilt_axis=r["tilt_axis"],
                          tilt_angle=float(r["tilt_angle"]), side=r["side"], index=int(r["patch_index"]),
                          large_slope=bool(r.get("large_slope", False)))
                    for r in rows)
    r0 = rows[0]
    return Terrain(terrain_id=r0["terrain_id"], family=r0["family"], patches=patches,
                   split=r0.get("split", "train"))


def terrains_from_table(df) -> list[Terrain]:
    """Rebuild Terrain objects from the `patches` table (a pandas DataFrame), sorted by id."""
    return [terrain_from_rows(g.to_dict("records"))
            for _, g in df.groupby("terrain_id", sort=True)]
