"""Validated planner inputs: terrains (terrain.json), robot states, gait tasks.

Every rejection is a `PlannerInputError` (a ValueError) subclass whose message says what is wrong
and where (`terrain.patches[3].vertices`, `state.x[4]`, `select_gait(v=...)`); nothing is solved
on inputs that failed. Frames and units: world frame, z up, metres, seconds, kg m^2/s.

terrain.json (format "mclearn-terrain/1")::

    {"format": "mclearn-terrain/1",
     "terrain_id": "sample",                  # optional
     "family": "moderate",                    # optional
     "patches": [                             # 2 initial patches (left, right), then one per step
       [[x, y, z], [x, y, z], [x, y, z], [x, y, z]],   # 4 vertices, counter-clockwise from above
       ...]}

Stepping patch k (patches[2 + k]) is landed by the left foot for even k, the right for odd k
(the first step swings the left foot). Each patch must be a planar, convex, non-degenerate
quadrilateral at least as large as the foot, tilted less than `MAX_TILT_DEG`, and within the
robot's reach of the patch before it (the relative-foot polytopes, eq. 15).
"""
from __future__ import annotations

import hashlib
import json
import math
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.terrain.geometry import Patch, Terrain

TERRAIN_FORMAT = "mclearn-terrain/1"
MAX_TILT_DEG = 45.0  # steeper than any terrain family (large slopes: 17-26 deg)
PLANAR_TOL = 1e-6  # m, distance of the 4th vertex from the plane of the other three
MAX_COORD = 1e4  # m: coordinates beyond this are garbage, not terrain
MAX_PATCHES = 2002  # 2 initial + 2000 steps (~600 m of walking): the check is ~0.3 ms a patch
MAX_TERRAIN_BYTES = 64 << 20  # a terrain.json of MAX_PATCHES patches is ~1 MB
SIDES = ("L", "R")


class PlannerInputError(ValueError):
    """A planner input was refused (the message says what and where)."""


class InputShapeError(PlannerInputError):
    """Wrong type, shape or missing field."""


class NonFiniteInputError(PlannerInputError):
    """NaN or inf in an input."""


class PatchGeometryError(PlannerInputError):
    """A patch is non-planar, non-convex, degenerate, too small for the foot or too steep."""


class OutOfReachError(PlannerInputError):
    """A patch (or a foot) is beyond the robot's kinematic reach of the previous one."""


class TaskRangeError(PlannerInputError):
    """A gait task (robot, objective, slope, v, T) outside what the release's gait maps cover."""


def _array(value, shape: tuple, where: str) -> np.ndarray:
    """`value` as a float array of `shape`, finite; else the matching error naming `where`.
    Only numbers: strings ('1.5') and booleans, which numpy would convert, are refused."""
    if isinstance(value, (str, bytes, dict)) or value is None:
        raise InputShapeError(f"{where}: expected numbers of shape {shape}, got {type(value).__name__}")
    try:
        if isinstance(value, np.ndarray):
            if value.dtype.kind not in "iuf":
                raise TypeError(f"dtype {value.dtype}")
        else:  # numpy turns [0.0, True] or [0.0, '1'] into floats: look at each element
            obj = np.asarray(value, dtype=object)
            if obj.shape != shape:
                raise InputShapeError(f"{where}: expected shape {shape}, got {obj.shape}")
            if not all(isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, (bool, np.bool_))
                       for x in obj.ravel()):
                raise TypeError("not all numbers")
        a = np.asarray(value, dtype=float)
    except PlannerInputError:
        raise
    except (TypeError, ValueError, OverflowError, RecursionError):
        raise InputShapeError(f"{where}: expected numbers of shape {shape}, got {_short(value)}") from None
    if a.shape != shape:
        raise InputShapeError(f"{where}: expected shape {shape}, got {a.shape}")
    bad = ~np.isfinite(a)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise NonFiniteInputError(f"{where}{list(idx)}: {a[idx]} is not finite")
    if np.abs(a).max(initial=0.0) > MAX_COORD:
        raise PlannerInputError(f"{where}: |value| {np.abs(a).max():.3g} exceeds {MAX_COORD:g}")
    return a


def _short(v) -> str:
    try:
        s = repr(v)
    except (RecursionError, ValueError):  # a deeply nested list, an int too long to print
        return f"<{type(v).__name__}>"
    return s if len(s) < 60 else s[:57] + "..."


def _finite_number(value, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InputShapeError(f"{where}: expected a number, got {type(value).__name__} {_short(value)}")
    try:
        v = float(value)
    except OverflowError:  # an int beyond the float range (10**400)
        raise NonFiniteInputError(f"{where}: {type(value).__name__} beyond the float range") from None
    if not math.isfinite(v):
        raise NonFiniteInputError(f"{where}: {v} is not finite")
    return v


# --- patches ---------------------------------------------------------------------------------
def check_patch_vertices(vertices, where: str, foot: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """(4, 3) vertices of a planar, convex, counter-clockwise (from above) rectangle-like patch."""
    v = _array(vertices, (4, 3), f"{where}.vertices")
    n = np.cross(v[1] - v[0], v[3] - v[0])
    area2 = np.linalg.norm(n)
    edges = np.linalg.norm(np.roll(v, -1, axis=0) - v, axis=1)
    if area2 < 1e-8 or edges.min() < 1e-4:
        raise PatchGeometryError(f"{where}: degenerate patch (edge lengths {np.round(edges, 5).tolist()} m)")
    n = n / area2
    if n[2] <= 0:
        raise PatchGeometryError(f"{where}: vertices are not counter-clockwise seen from above "
                                 f"(normal {np.round(n, 3).tolist()})")
    off = abs(float(n @ (v[2] - v[0])))
    if off > PLANAR_TOL:
        raise PatchGeometryError(f"{where}: not planar (vertex 2 is {off:.3g} m off the plane of the "
                                 f"others; tolerance {PLANAR_TOL:g} m)")
    for i in range(4):  # convex: every corner turns left about the normal
        a, b, c = v[i], v[(i + 1) % 4], v[(i + 2) % 4]
        if float(np.cross(b - a, c - b) @ n) <= 1e-10:
            raise PatchGeometryError(f"{where}: not convex at vertex {(i + 1) % 4}")
    tilt = math.degrees(math.acos(min(1.0, float(n[2]))))
    if tilt > MAX_TILT_DEG:
        raise PatchGeometryError(f"{where}: tilted {tilt:.1f} deg; at most {MAX_TILT_DEG:g} deg")
    # the foot (eq. 14, whole foot inside) must fit: the rectangle's in-plane sides
    short_side = min(edges[0] + edges[2], edges[1] + edges[3]) / 2
    long_side = max(edges[0] + edges[2], edges[1] + edges[3]) / 2
    if short_side < min(foot) or long_side < max(foot):
        raise PatchGeometryError(f"{where}: {long_side:.3f} x {short_side:.3f} m is smaller than the "
                                 f"foot ({max(foot):.3f} x {min(foot):.3f} m)")
    return v


def _make_patch(v: np.ndarray, side: str, index: int) -> Patch:
    n = np.cross(v[1] - v[0], v[3] - v[0])
    n /= np.linalg.norm(n)
    tilt = float(math.acos(min(1.0, float(n[2]))))
    return Patch(vertices=v.copy(), tilt_axis="flat" if tilt < 1e-9 else "custom", tilt_angle=tilt,
                 side=side, index=index)


def patch_side(index: int) -> str:
    """Side of patch `index` of a terrain: 0 left, 1 right initial; steps alternate from left."""
    return SIDES[index % 2]


@dataclass(frozen=True)
class Reach:
    """Kinematic reach between consecutive patches, from the relative-foot polytopes (eq. 15):
    horizontal radius and vertical extent (m) of every foot position the polytopes allow."""

    horizontal: float
    vertical: float
    foot: tuple = (0.0, 0.0)  # (length, width) of the foot rectangle, m

    @staticmethod
    def from_polytopes(polytopes, foot: tuple) -> "Reach":
        h, z = 0.0, 0.0
        for P in (polytopes.right_in_left, polytopes.left_in_right):
            V = P.vertices()
            h = max(h, float(np.linalg.norm(V[:, :2], axis=1).max()))
            z = max(z, float(np.abs(V[:, 2]).max()))
        return Reach(h, z, tuple(float(f) for f in foot))


def _gap_xy(a: np.ndarray, b: np.ndarray) -> float:
    """Lower bound of the horizontal distance between two patches (their xy bounding boxes)."""
    lo_a, hi_a, lo_b, hi_b = a[:, :2].min(0), a[:, :2].max(0), b[:, :2].min(0), b[:, :2].max(0)
    return float(np.linalg.norm(np.maximum(0.0, np.maximum(lo_a - hi_b, lo_b - hi_a))))


def _gap_z(a: np.ndarray, b: np.ndarray) -> float:
    return float(max(0.0, a[:, 2].min() - b[:, 2].max(), b[:, 2].min() - a[:, 2].max()))


def parse_terrain(terrain, reach: Reach | None = None, where: str = "terrain") -> Terrain:
    """A checked Terrain from a Terrain, a terrain.json dict, or a path to terrain.json."""
    if isinstance(terrain, Terrain):
        data = {"terrain_id": terrain.terrain_id, "family": terrain.family, "split": terrain.split,
                "patches": [p.vertices for p in terrain.patches]}
    elif isinstance(terrain, (str, Path)):
        p = Path(terrain)
        try:
            if p.stat().st_size > MAX_TERRAIN_BYTES:
                raise ValueError(f"{p.stat().st_size} bytes; at most {MAX_TERRAIN_BYTES}")
            data = json.loads(p.read_text())
        except RecursionError:
            raise InputShapeError(f"{where}: {p} nests deeper than any terrain.json") from None
        except (OSError, UnicodeDecodeError, ValueError) as e:
            raise InputShapeError(f"{where}: cannot read {p} as JSON ({e})") from None
        where = str(p)
    elif isinstance(terrain, dict):
        data = terrain
    else:
        raise InputShapeError(f"{where}: expected a Terrain, a terrain.json dict or a path, "
                              f"got {type(terrain).__name__}")
    if not isinstance(data, dict):
        raise InputShapeError(f"{where}: expected a JSON object with 'patches', got {type(data).__name__}")
    fmt = data.get("format", TERRAIN_FORMAT)
    if fmt != TERRAIN_FORMAT:
        raise InputShapeError(f"{where}.format: got {_short(fmt)}; allowed: {TERRAIN_FORMAT!r}")
    patches = data.get("patches")
    if not isinstance(patches, (list, tuple)):
        raise InputShapeError(f"{where}.patches: expected a list of 4 x 3 vertex lists, "
                              f"got {type(patches).__name__}")
    if len(patches) < 3:
        raise InputShapeError(f"{where}.patches: {len(patches)} patches; need the 2 initial ones and "
                              f"at least one stepping patch")
    if len(patches) > MAX_PATCHES:
        raise InputShapeError(f"{where}.patches: {len(patches)} patches; at most {MAX_PATCHES} (2 initial + "
                              f"{MAX_PATCHES - 2} steps); plan a longer walk as consecutive terrains")
    for key in ("terrain_id", "family"):
        if key in data and not isinstance(data[key], str):
            raise InputShapeError(f"{where}.{key}: expected a string, got {type(data[key]).__name__}")
    foot = reach.foot if reach is not None else (0.0, 0.0)
    key = _terrain_key(data, patches, reach)
    if key is not None and key in _CHECKED:  # the same terrain checked before: once per terrain
        _CHECKED.move_to_end(key)
        return _CHECKED[key]
    V = [check_patch_vertices(pv, f"{where}.patches[{i}]", foot) for i, pv in enumerate(patches)]
    if reach is not None:
        for i in range(2, len(V)):
            # step k lands next to the stance foot's patch (the previous patch) ...
            gap = _gap_xy(V[i], V[i - 1])
            dz = _gap_z(V[i], V[i - 1])
            if gap > reach.horizontal or dz > reach.vertical:
                raise OutOfReachError(
                    f"{where}.patches[{i}]: {gap:.3f} m horizontally / {dz:.3f} m vertically from "
                    f"patches[{i - 1}]; the foot reaches {reach.horizontal:.3f} m / {reach.vertical:.3f} m "
                    f"(relative-foot polytopes, eq. 15)")
        gap = _gap_xy(V[0], V[1])
        if gap > reach.horizontal or _gap_z(V[0], V[1]) > reach.vertical:
            raise OutOfReachError(f"{where}.patches[0] and [1] (initial): {gap:.3f} m apart; the feet "
                                  f"reach {reach.horizontal:.3f} m")
    tid = str(data.get("terrain_id", "terrain"))
    t = Terrain(terrain_id=tid, family=str(data.get("family", "custom")),
                patches=tuple(_make_patch(v, patch_side(i), i) for i, v in enumerate(V)),
                split=str(data.get("split", "custom")))
    if key is not None:
        _CHECKED[key] = t
        while len(_CHECKED) > 8:
            _CHECKED.popitem(last=False)
    return t


_CHECKED: "OrderedDict[bytes, Terrain]" = OrderedDict()  # digest of a checked terrain -> its Terrain


def _terrain_key(data: dict, patches, reach) -> bytes | None:
    """Digest of everything parse_terrain's answer depends on; None (no caching) unless the
    vertices are plain numbers (strings or booleans must meet the check every time)."""
    try:
        raw = np.asarray(patches)
    except (TypeError, ValueError, OverflowError, RecursionError):
        return None
    if raw.dtype.kind not in "iuf" or raw.ndim != 3:
        return None
    meta = repr((data.get("terrain_id"), data.get("family"), data.get("split"), reach, raw.shape))
    return hashlib.sha256(meta.encode() + np.ascontiguousarray(raw, dtype=float).tobytes()).digest()


def terrain_to_json(t: Terrain) -> dict:
    return {"format": TERRAIN_FORMAT, "terrain_id": t.terrain_id, "family": t.family,
            "patches": [np.round(p.vertices, 12).tolist() for p in t.patches]}


# --- robot state ------------------------------------------------------------------------------
@dataclass
class PlannerState:
    """Where the robot is before a cycle (world frame).

    x: (9,) CoM position [m], CoM velocity [m/s], centroidal angular momentum L [kg m^2/s];
    feet: side -> (3,) foot centre [m]; foot_patch: side -> index into terrain.patches of the
    patch under that foot; step: the cycle index (its landing patch is terrain.patches[2 + step],
    swung by the left foot for even steps)."""

    x: np.ndarray
    feet: dict
    foot_patch: dict
    step: int = 0

    @property
    def swing(self) -> str:
        return SIDES[self.step % 2]


def check_state(state, terrain: Terrain, reach: Reach | None = None, where: str = "state") -> PlannerState:
    """A checked PlannerState (also from a dict with the same keys)."""
    if isinstance(state, dict):
        missing = [k for k in ("x", "feet", "foot_patch") if k not in state]
        if missing:
            raise InputShapeError(f"{where}: missing {missing}; keys: x, feet, foot_patch, step")
        state = PlannerState(x=state["x"], feet=state["feet"], foot_patch=state["foot_patch"],
                             step=state.get("step", 0))
    if not isinstance(state, PlannerState):
        raise InputShapeError(f"{where}: expected a PlannerState or dict, got {type(state).__name__}")
    x = _array(state.x, (9,), f"{where}.x")
    if isinstance(state.step, bool) or not isinstance(state.step, (int, np.integer)):
        raise InputShapeError(f"{where}.step: expected an integer, got {_short(state.step)}")
    step = int(state.step)
    if not 0 <= step < terrain.n_steps:
        raise InputShapeError(f"{where}.step: {step}; the terrain has stepping patches for steps "
                              f"0..{terrain.n_steps - 1}")
    for key in ("feet", "foot_patch"):
        d = getattr(state, key)
        if not isinstance(d, dict) or set(d) != set(SIDES):
            raise InputShapeError(f"{where}.{key}: expected a dict with keys 'L' and 'R', got {_short(d)}")
    feet = {s: _array(state.feet[s], (3,), f"{where}.feet[{s!r}]") for s in SIDES}
    fp = {}
    for s in SIDES:
        i = state.foot_patch[s]
        if isinstance(i, bool) or not isinstance(i, (int, np.integer)):
            raise InputShapeError(f"{where}.foot_patch[{s!r}]: expected a patch index, got {_short(i)}")
        i = int(i)
        if not 0 <= i < len(terrain.patches) or patch_side(i) != s:
            raise InputShapeError(f"{where}.foot_patch[{s!r}]: {i} is not a {s} patch of the terrain "
                                  f"({len(terrain.patches)} patches; {s} patches have "
                                  f"{'even' if s == 'L' else 'odd'} indices)")
        p = terrain.patches[i]
        if not p.contains(feet[s], tol=1e-4):
            raise OutOfReachError(f"{where}.feet[{s!r}]: {np.round(feet[s], 4).tolist()} is not on "
                                  f"terrain.patches[{i}] (its plane and edges, 1e-4 m)")
        fp[s] = i
    if reach is not None:
        d = float(np.linalg.norm(feet["L"][:2] - feet["R"][:2]))
        if d > reach.horizontal + 1e-6:
            raise OutOfReachError(f"{where}.feet: {d:.3f} m apart; the feet reach {reach.horizontal:.3f} m")
        for s in SIDES:
            h = x[2] - feet[s][2]
            if not 0.0 < h < 2.0:
                raise OutOfReachError(f"{where}.x[2]: CoM {h:.3f} m above the {s} foot; expected 0-2 m")
    return PlannerState(x=x, feet=feet, foot_patch=fp, step=step)
