"""Gait selection from a release (thesis ch. 9.4.3): the gait map gives the gait pattern and class
probabilities for a task (v, T); the fixed-gait periodic TO is warm-started from the gait region's
published solutions (k-NN primal-dual by default, the region mean as in the thesis, or none)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pipeline.formulations.gait import GaitFormulationConfig
from pipeline.gait.export import load_gait_map
from pipeline.gait.patterns import gait_name
from pipeline.gait.verify import verify_gait_trajectory
from pipeline.gait.warmstart import fixed_gait_nlp, fixed_gait_to, load_mean_trajectories
from pipeline.planner.inputs import InputShapeError, NonFiniteInputError, TaskRangeError
from pipeline.robots.srb import SingleRigidBodyModel

WARM_STARTS = ("knn", "mean", "none")  # "none": random initial guess within the bounds


def model_from_json(d: dict) -> SingleRigidBodyModel:
    """A SingleRigidBodyModel from its published fields (arrays as lists)."""
    kw = dict(d)
    for k in ("inertia", "nominal_feet", "box_half", "body_size"):
        kw[k] = np.asarray(kw[k], float)
    for k in ("hips", "leg_reach"):  # optional (hip-centred reach, ours); absent in older releases
        kw[k] = None if kw.get(k) is None else np.asarray(kw[k], float)
    kw["legs"] = tuple(kw["legs"])
    kw["com_height_bounds"] = tuple(kw["com_height_bounds"])
    return SingleRigidBodyModel(**kw).check()


def model_to_json(m: SingleRigidBodyModel) -> dict:
    out = {}
    for k, v in m.__dict__.items():
        out[k] = np.asarray(v).tolist() if isinstance(v, (np.ndarray, tuple)) else v
    return out


@dataclass
class GaitGroup:
    name: str
    model: str
    objective: str
    slope_deg: float
    v_range: tuple
    T_range: tuple
    formulation: GaitFormulationConfig
    folder: Path
    verify_tol: float = 1e-4
    _map: object = field(default=None, repr=False)
    _regions: dict | None = field(default=None, repr=False)

    @property
    def gait_map(self):
        if self._map is None:
            self._map = load_gait_map(self.folder)
        return self._map

    @property
    def regions(self) -> dict:
        if self._regions is None:
            self._regions = load_mean_trajectories(self.folder / "mean_trajectories.npz")
        return self._regions


@dataclass
class GaitSelection:
    """select_gait's answer (gait-map class keys: rows = legs, '|'-separated, 1 = in contact)."""

    robot: str
    objective: str
    slope_deg: float
    v: float
    T: float
    gait_key: str
    gait_name: str
    gait_pattern: np.ndarray  # (legs, phases) of the periodic TO
    probabilities: dict  # gait key -> probability
    warm_start: str
    success: bool  # IPOPT success and the numpy verifier passed
    verified: bool
    status: str
    cost: float
    solve_time: float  # s, the TO solve
    select_time: float  # s, map + warm start + solve
    iterations: int
    trajectory: dict  # c, c_dot, Theta, Theta_dot, p, p_dot, f, phase_durations (world/terrain frame)

    def summary(self) -> dict:
        return {"robot": self.robot, "objective": self.objective, "slope_deg": self.slope_deg, "v": self.v,
                "T": self.T, "gait": self.gait_name, "gait_key": self.gait_key,
                "probabilities": {k: round(p, 4) for k, p in self.probabilities.items()},
                "warm_start": self.warm_start, "success": self.success, "cost": self.cost,
                "solve_time_s": round(self.solve_time, 4), "iterations": self.iterations}


def find_group(groups: list[GaitGroup], robot, objective, slope) -> GaitGroup:
    if not isinstance(robot, str) or robot not in {g.model for g in groups}:
        raise TaskRangeError(f"select_gait(robot={robot!r}): the release has gait maps for "
                             f"{sorted({g.model for g in groups})}")
    if not isinstance(objective, str) or objective not in {g.objective for g in groups if g.model == robot}:
        raise TaskRangeError(f"select_gait(objective={objective!r}): {robot} maps exist for "
                             f"{sorted({g.objective for g in groups if g.model == robot})}")
    slope = _number(slope, "slope")
    cands = [g for g in groups if g.model == robot and g.objective == objective]
    for g in cands:
        if abs(g.slope_deg - slope) <= 1e-6:
            return g
    raise TaskRangeError(f"select_gait(slope={slope:g}): {robot} {objective} maps exist for slopes "
                         f"{sorted(g.slope_deg for g in cands)} deg (no interpolation between maps)")


def _number(v, name) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise InputShapeError(f"select_gait({name}={v!r}): expected a number")
    try:
        v = float(v)
    except OverflowError:  # an int beyond the float range (10**400)
        raise NonFiniteInputError(f"select_gait({name}=<{len(str(v)) if v.bit_length() < 14000 else 'many'} "
                                  f"digits>): beyond the float range") from None
    if not math.isfinite(v):
        raise NonFiniteInputError(f"select_gait({name}={v}): not finite")
    return v


def check_task(group: GaitGroup, v, T) -> tuple[float, float]:
    v, T = _number(v, "v"), _number(T, "T")
    for name, val, (lo, hi), unit in (("v", v, group.v_range, "m/s"), ("T", T, group.T_range, "s")):
        if not lo - 1e-9 <= val <= hi + 1e-9:
            raise TaskRangeError(f"select_gait({name}={val:g}): outside the {group.name} map's range "
                                 f"[{lo:g}, {hi:g}] {unit} (the map does not extrapolate)")
    return v, T


def _init_for(region: dict, warm_start: str) -> str:
    init = {"knn": "knn", "mean": "mean", "none": "random"}[warm_start]
    if init == "knn" and "X" not in region:
        init = "mean"  # a region without re-solved neighbours: the thesis's mean start
    return init


def build_region_nlps(group: GaitGroup, model: SingleRigidBodyModel, warm_start: str = "knn") -> int:
    """Build (and cache) the fixed-gait NLP that `select` solves for each of the group's regions,
    so that no query pays a build; returns how many regions."""
    for region in group.regions.values():
        fixed_gait_nlp(model, group.objective, np.asarray(region["gait_pattern"], int), group.formulation,
                       _init_for(region, warm_start))
    return len(group.regions)


def select(group: GaitGroup, model: SingleRigidBodyModel, v: float, T: float, warm_start: str = "knn",
           k: int = 3, seed: int = 0) -> GaitSelection:
    import time

    t0 = time.perf_counter()
    gm = group.gait_map
    p = gm.predict_proba([[v, T]])[0]
    probs: dict = {}
    for i in np.argsort(-p, kind="stable"):
        probs[gm.classes[i]] = probs.get(gm.classes[i], 0.0) + float(p[i])
    key = max(probs, key=probs.get)
    region = group.regions.get(key)
    if region is None:
        raise TaskRangeError(f"select_gait: the map predicts {key!r}, which has no published warm start "
                             f"in {group.name}")
    G = np.asarray(region["gait_pattern"], int)
    init = _init_for(region, warm_start)
    slope_rad = math.radians(group.slope_deg)
    r = fixed_gait_to(model, group.objective, v, T, slope_rad, G, init, mean=region,
                      rng=np.random.default_rng(seed), cfg=group.formulation, k=k)
    ok = bool(r.success)
    ver = bool(ok and verify_gait_trajectory(r.trajectory, model, v, T, slope_rad,
                                             group.formulation.knots_per_phase, tol=group.verify_tol,
                                             min_phase_fraction=group.formulation.min_phase_fraction)["ok"])
    return GaitSelection(robot=group.model, objective=group.objective, slope_deg=group.slope_deg, v=v, T=T,
                         gait_key=key, gait_name=gait_name(G, group.model), gait_pattern=G,
                         probabilities=probs, warm_start=warm_start if init != "mean" or warm_start == "mean"
                         else "mean (region has no k-NN data)", success=ok and ver, verified=ver,
                         status=r.status, cost=float(r.cost), solve_time=float(r.wall_time),
                         select_time=time.perf_counter() - t0, iterations=int(r.iterations),
                         trajectory=r.trajectory)
