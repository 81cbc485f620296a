"""A solved horizon as plain numpy (`CentroidalSolution`, world frame) and `unpack`."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.formulations.centroidal.build import BuiltNLP
from pipeline.formulations.centroidal.config import SIDES
from pipeline.formulations.centroidal.problem import CycleProblem


CONTACT_SLOTS = 8  # 4 per foot: L0..L3, R0..R3


@dataclass
class CentroidalSolution:
    """A solved horizon as plain numpy (world frame)."""

    method: str
    swing_sides: list  # per step
    step_models: list
    phase_durations: np.ndarray  # (n_steps, 3)
    footsteps: np.ndarray  # (n_steps, 3)
    knots_per_phase: int
    states: np.ndarray  # (K+1, 9), L = NaN where not modelled; row 0 = x_init
    forces_patch: np.ndarray  # (K, 8, 3) patch-frame forces (zeros where inactive)
    active: np.ndarray  # (K, 8) bool
    point_feet: np.ndarray  # (K,) bool: interval uses point feet (force in slot 0 of each foot)
    psi: list  # per interval array or None
    cost: float
    x: np.ndarray  # raw primal vector
    lam_g: np.ndarray | None = None
    lam_x: np.ndarray | None = None
    initial_feet: dict | None = None  # side -> foot centre before the execution step
    contact_rotations: np.ndarray | None = None  # (K, 2, 3, 3) patch rotation under L / R per interval
    relaxed_L: list | None = None  # per interval: knot L of the relaxed angular model (mf2-L/mf3-L) or None

    @property
    def n_steps(self) -> int:
        return len(self.swing_sides)

    def step_knots(self, j: int) -> slice:
        """Slice of knot rows (into `states`, inclusive of start knot) of step j."""
        K = 3 * self.knots_per_phase
        return slice(j * K, (j + 1) * K + 1)

    def time_grid(self) -> np.ndarray:
        taus = np.repeat(self.phase_durations.reshape(-1) / self.knots_per_phase, self.knots_per_phase)
        return np.r_[0.0, np.cumsum(taus)]

    @property
    def execution_states(self) -> np.ndarray:
        return self.states[self.step_knots(0)]

    @property
    def execution_terminal_state(self) -> np.ndarray:
        return self.states[3 * self.knots_per_phase].copy()

    @property
    def execution_duration(self) -> float:
        return float(self.phase_durations[0].sum())


def unpack(built: BuiltNLP, x: np.ndarray, x_init: np.ndarray, cost: float,
           lam_g=None, lam_x=None, initial_feet: dict | None = None,
           problem: CycleProblem | None = None) -> CentroidalSolution:
    sh, cfg = built.shape, built.cfg
    Nk = cfg.knots_per_phase
    n = sh.n_steps
    K = 3 * Nk * n
    states = np.full((K + 1, 9), np.nan)
    states[0] = x_init
    Fp = np.zeros((K, CONTACT_SLOTS, 3))
    active = np.zeros((K, CONTACT_SLOTS), bool)
    point = np.zeros(K, bool)
    psi, lrel = [], []
    T = np.zeros((n, 3))
    steps = np.zeros((n, 3))
    rots = None
    if problem is not None:  # rotation of the patch under each foot, per interval (warm starts)
        rots = np.zeros((K, 2, 3, 3))
        foot_rot = dict(problem.foot_rot)
    i = 0
    for j, info in enumerate(built.step_info):
        steps[j] = built.get(x, f"p_{j}")
        if info["model"] == "centroidal":
            T[j] = built.get(x, f"T_{j}")
        else:
            T[j] = cfg.prediction_phase_durations
        for q, ph in enumerate(info["phases"]):
            for k in range(Nk):
                tag = f"{j}_{q}_{k}"
                xs = built.get(x, f"x_{tag}")
                states[i + 1, :len(xs)] = xs
                point[i] = info["n_pts"] == 1
                for s in ph["contacts"]:
                    f = built.get_forces(x, tag, s).reshape(info["n_pts"], 3)
                    base = 0 if s == "L" else 4
                    Fp[i, base:base + info["n_pts"]] = f
                    active[i, base:base + info["n_pts"]] = True
                psi.append(built.get(x, f"psi_{tag}") if f"psi_{tag}" in built.var_index else None)
                lrel.append(built.get(x, f"lrel_{tag}") if f"lrel_{tag}" in built.var_index else None)
                if rots is not None:
                    for si, side in enumerate(SIDES):
                        landed = side == info["swing"] and q == 2
                        rots[i, si] = problem.landing_rot[j] if landed else foot_rot[side]
                i += 1
        if rots is not None:
            foot_rot[info["swing"]] = problem.landing_rot[j]
    return CentroidalSolution(method=sh.method, swing_sides=[sh.swing_side(j) for j in range(n)],
                              step_models=[sh.step_model(j) for j in range(n)], phase_durations=T,
                              footsteps=steps, knots_per_phase=Nk, states=states, forces_patch=Fp,
                              active=active, point_feet=point, psi=psi, cost=float(cost),
                              x=np.asarray(x, float).copy(),
                              lam_g=None if lam_g is None else np.asarray(lam_g, float).copy(),
                              lam_x=None if lam_x is None else np.asarray(lam_x, float).copy(),
                              initial_feet=None if initial_feet is None else
                              {k: np.asarray(v, float).copy() for k, v in initial_feet.items()},
                              contact_rotations=rots, relaxed_L=lrel)
