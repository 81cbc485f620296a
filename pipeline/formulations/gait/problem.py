"""Built gait problems: the CasADi solver with its variable layout and bounds.

`GaitProblem` is the full transcription (mode "minlp": Lambda a decision variable; mode "fixed":
Lambda given through `bounds_for_gait`); `GaitNLP` the fixed-gait NLP specialised to one pattern.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pipeline.formulations.gait.config import GaitFormulationConfig
from pipeline.formulations.gait.contacts import gait_bounds
from pipeline.formulations.gait.geometry import terrain_frame
from pipeline.robots.srb import SingleRigidBodyModel


@dataclass
class GaitProblem:
    """A built (cached) gait NLP/MINLP: CasADi solver, variable layout and bounds."""

    model: SingleRigidBodyModel
    objective: str
    mode: str
    cfg: GaitFormulationConfig
    solver: object
    layout: dict  # name -> (offset, shape)
    n_x: int
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    row_groups: dict  # group -> list of g row indices (fixed mode: rows with gait-dependent bounds)
    discrete: list
    cost_fn: object  # x, p -> (reported cost, internal cost)
    pattern_cut_rows: int = 0
    solver_opts: dict = field(default_factory=dict)

    @property
    def n_knots(self) -> int:
        return self.cfg.n_phases * self.cfg.knots_per_phase

    # ---- layout helpers
    def get(self, x: np.ndarray, name: str) -> np.ndarray:
        off, shape = self.layout[name]
        n = int(np.prod(shape))
        return np.asarray(x[off:off + n]).reshape(shape)

    def put(self, x: np.ndarray, name: str, value) -> None:
        off, shape = self.layout[name]
        n = int(np.prod(shape))
        x[off:off + n] = np.broadcast_to(np.asarray(value, dtype=float), shape).ravel()

    def unpack(self, x: np.ndarray) -> dict:
        out = {k: self.get(x, k).copy() for k in self.layout}
        if "gait_pattern" in out:
            out["gait_pattern"] = np.rint(out["gait_pattern"]).astype(int)
        return out

    def pack(self, traj: dict, slope_rad: float = 0.0) -> np.ndarray:
        x = np.zeros(self.n_x)
        for k in self.layout:
            if k in traj:
                self.put(x, k, traj[k])
        return x

    def trajectory(self, x: np.ndarray, p: np.ndarray) -> dict:
        """The solution as a trajectory dict (full transcription layout)."""
        return self.unpack(x)

    def params(self, v: float, T: float, slope_rad: float) -> np.ndarray:
        return np.array([v, T, slope_rad], dtype=float)

    def bounds_for_gait(self, gait_pattern: np.ndarray, slope_rad: float = 0.0):
        """lbx, ubx, lbg, ubg imposing eq. 35c-d for a given gait pattern (fixed mode)."""
        assert self.mode == "fixed"
        G = np.asarray(gait_pattern, dtype=float).reshape(self.model.n_legs, self.cfg.n_phases)
        lbx, ubx, lbg, ubg = self.lbx.copy(), self.ubx.copy(), self.lbg.copy(), self.ubg.copy()
        gait_bounds(self.layout, self.row_groups, G, self.cfg.knots_per_phase, lbx, ubx, lbg, ubg)
        return lbx, ubx, lbg, ubg


@dataclass
class GaitNLP(GaitProblem):
    """Fixed-gait TO for one gait pattern with the contact logic solved by construction:

    * a swing foot has no force variable (eq. 35c), a stance foot no velocity variable and one
      foothold per contact (eq. 35d): its position is the foothold on the slope, sigma(p) = 0
      exactly, so no clearance, no-slip or big-M rows;
    * friction (eq. 33) and unilaterality (eq. 35a) only on stance feet, the swing-speed bound
      and non-penetration (eq. 35b) only on free foot positions.
    `expand_fn(x, p)` maps the reduced vector to the full transcription's layout (`full`),
    `pack(traj)` maps a full trajectory (warm start) to the reduced vector.
    """

    gait_pattern: np.ndarray = None
    full: dict = None  # full layout (name -> (offset, shape))
    n_full: int = 0
    expand_fn: object = None
    structure: dict = None

    def trajectory(self, x: np.ndarray, p: np.ndarray) -> dict:
        xf = np.asarray(self.expand_fn(x, p)).ravel()
        out = {}
        for k, (off, shape) in self.full.items():
            out[k] = xf[off:off + int(np.prod(shape))].reshape(shape).copy()
        out["gait_pattern"] = np.asarray(self.gait_pattern, int).copy()
        return out

    def pack(self, traj: dict, slope_rad: float = 0.0) -> np.ndarray:
        """Reduced vector from a full trajectory dict (footholds: mean pinned in-plane position)."""
        x = np.zeros(self.n_x)
        for k in ("c", "c_dot", "Theta", "Theta_dot", "phase_fractions"):
            if k in traj:
                self.put(x, k, traj[k])
        if "p" in traj:
            self._pack_feet(x, np.asarray(traj["p"], float), slope_rad)
        st = self.structure
        L = self.model.n_legs
        stance = st["stance"]
        sw = [(k, l) for l in range(L) for k in range(stance.shape[0]) if not stance[k, l]]
        stn = [(k, l) for l in range(L) for k in range(stance.shape[0]) if stance[k, l]]
        if "p_dot" in traj and sw:
            pd = np.asarray(traj["p_dot"], float)
            self.put(x, "p_dot_swing", np.array([pd[k, l] for k, l in sw]))
        if "f" in traj and stn:
            f = np.asarray(traj["f"], float)
            self.put(x, "f_stance", np.array([f[k, l] for k, l in stn]))
        return x

    def _pack_feet(self, x: np.ndarray, p: np.ndarray, slope_rad: float) -> None:
        """Footholds: the mean in-plane coordinates of their pinned knots; free positions as is."""
        d, L = self.model.dim, self.model.n_legs
        tang, _ = terrain_frame(slope_rad, d, np)
        Tm = np.stack(tang, axis=0)  # (d-1, d): in-plane coordinates on the slope
        st = self.structure
        hold = st["hold"]
        acc = np.zeros((st["n_hold"], d - 1))
        cnt = np.zeros(st["n_hold"])
        free = []
        for l in range(L):
            for k in range(hold.shape[0]):
                if hold[k, l] >= 0:
                    acc[hold[k, l]] += Tm @ p[k, l]
                    cnt[hold[k, l]] += 1
                else:
                    free.append(p[k, l])
        if st["n_hold"]:
            self.put(x, "foothold", acc / np.maximum(cnt, 1)[:, None])
        if free:
            self.put(x, "p_free", np.array(free))

    def unpack(self, x: np.ndarray) -> dict:
        raise TypeError("GaitNLP: use trajectory(x, p) (foot positions depend on the slope)")
