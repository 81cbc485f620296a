"""Decision variables: the registry of variable blocks with bounds (`Vars`), the constraint registry
(`Cons`), foot placements with their shared derived expressions (`Foot`), and the variable blocks
of eq. 11 (phase durations, state bounds)."""
from __future__ import annotations

import casadi as ca
import numpy as np

from pipeline.formulations.centroidal.config import NX_FULL, FormulationConfig


class Vars:
    """Decision-variable registry: blocks with bounds and offsets."""

    @staticmethod
    def _expand(v, size):
        v = np.asarray(v, float).reshape(-1)
        return np.full(size, v[0]) if v.size == 1 else np.tile(v, size // v.size)

    def __init__(self):
        self.syms, self.lb, self.ub, self.index = [], [], [], {}
        self.n = 0

    def add(self, name, shape, lb=-np.inf, ub=np.inf):
        rows, cols = (shape, 1) if isinstance(shape, int) else shape
        x = ca.SX.sym(name, rows * cols)
        self.syms.append(x)
        size = rows * cols
        self.lb.append(self._expand(lb, size))
        self.ub.append(self._expand(ub, size))
        self.index[name] = (self.n, rows, cols)
        self.n += size
        # row-major (rows x cols) view: element (r, c) = x[r * cols + c]
        return ca.reshape(x, cols, rows).T if cols > 1 else x


class Cons:
    def __init__(self):
        self.g, self.lb, self.ub, self.tags = [], [], [], []

    def add(self, expr, lb, ub, tag):
        expr = ca.vec(expr)
        n = expr.shape[0]
        self.g.append(expr)
        self.lb.append(np.full(n, lb, float) if np.ndim(lb) == 0 else np.asarray(lb, float).reshape(-1))
        self.ub.append(np.full(n, ub, float) if np.ndim(ub) == 0 else np.asarray(ub, float).reshape(-1))
        self.tags.append((tag, n))


class Foot:
    """A foot placement in the SX graph (position p, rotation R) with the expressions derived
    from it built once and shared by every knot that uses the foot: its contact points, the
    friction pyramid's edges in world axes (R G) and the CoM polytope in world axes (K R^T).
    Rebuilt per knot they made every knot's derivatives recompute them (the Lagrangian Hessian
    and constraint Jacobian have an entry per such product). Unpacks as (p, R)."""

    def __init__(self, p, R):
        self.p, self.R = p, R
        self._memo = {}

    def __iter__(self):
        return iter((self.p, self.R))

    def points(self, offsets, point_feet: bool) -> list:
        key = ("points", point_feet)
        if key not in self._memo:
            self._memo[key] = [self.p] if point_feet else [self.p + self.R @ ca.DM(o) for o in offsets]
        return self._memo[key]

    def edges(self, G: ca.DM):
        """(3, 4) world-frame edges of the friction pyramid: world force = edges @ w."""
        if "edges" not in self._memo:
            self._memo["edges"] = self.R @ G
        return self._memo["edges"]

    def com_rows(self, side: str, K):
        """K R^T: the CoM polytope of this foot (NLP label `side`) acting on world c - p."""
        key = ("com", side)
        if key not in self._memo:
            self._memo[key] = K @ self.R.T
        return self._memo[key]


def rot3(vec9):
    return ca.reshape(vec9, 3, 3)  # column-major


def duration_variables(V: Vars, cfg: FormulationConfig, j: int, model: str):
    """Phase durations: decision variables with bounds (eq. 11c) or fixed (ch. 5.1, mf)."""
    if model == "centroidal":
        lb = [cfg.phase_bounds(q)[0] for q in range(3)]
        ub = [cfg.phase_bounds(q)[1] for q in range(3)]
        T = V.add(f"T_{j}", 3, lb, ub)
        return [T[0], T[1], T[2]], None
    d = list(cfg.prediction_phase_durations)
    return d, d


def state_bounds(cfg: FormulationConfig, nx: int):
    big = 1e3
    lb = [-big, -big, -big, cfg.com_vel_x[0], -cfg.com_vel_yz, -cfg.com_vel_yz]
    ub = [big, big, big, cfg.com_vel_x[1], cfg.com_vel_yz, cfg.com_vel_yz]
    if nx == NX_FULL:
        lb += [-cfg.L_max] * 3
        ub += [cfg.L_max] * 3
    return lb, ub
