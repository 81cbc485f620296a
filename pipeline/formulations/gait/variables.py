"""Decision variables and constraint rows of the gait transcription (thesis ch. 9.3.2, Fig. 38).

`VariableBlocks` and `ConstraintRows` register the blocks and rows in declaration order (the
layout); `Knots` is the trajectory by knot and leg as CasADi expressions, the one view that the
dynamics, contact, kinematics and cost rows are written against, whichever transcription (the
full one, or the one specialised to a gait pattern) stores the variables.

N_ph phases with the same number of knots, variable time step h_q = T * s_q / N_k with phase
fractions s_q >= s_min (eq. 30c). Knot k in [0, N) belongs to phase q = k // N_k; knot N is the
end of the cycle (periodic, eq. 31).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import casadi as ca
import numpy as np

from pipeline.formulations.gait.config import GaitFormulationConfig
from pipeline.formulations.gait.geometry import terrain_frame
from pipeline.robots.srb import SingleRigidBodyModel


class VariableBlocks:
    """Decision-variable blocks in declaration order (the layout) with their bounds."""

    def __init__(self):
        self.layout, self.blocks, self.lb, self.ub, self.n = {}, [], [], [], 0

    def add(self, name, shape, lb, ub):
        n = int(np.prod(shape))
        s = ca.SX.sym(name, n)
        self.layout[name] = (self.n, shape)
        self.n += n
        self.blocks.append(s)
        self.lb.append(np.broadcast_to(np.asarray(lb, float), shape).ravel())
        self.ub.append(np.broadcast_to(np.asarray(ub, float), shape).ravel())
        return s

    def stacked(self):
        return ca.vertcat(*self.blocks), np.concatenate(self.lb), np.concatenate(self.ub)


class ConstraintRows:
    """Constraint rows g with bounds, grouped by name (group -> row indices)."""

    def __init__(self):
        self.rows, self.lb, self.ub, self.groups, self.n = [], [], [], {}, 0

    def add(self, group, expr, lb, ub):
        expr = ca.vec(expr) if not isinstance(expr, list) else ca.vertcat(*expr)
        n = expr.shape[0]
        self.rows.append(expr)
        self.lb.append(np.broadcast_to(np.asarray(lb, float), (n,)).copy())
        self.ub.append(np.broadcast_to(np.asarray(ub, float), (n,)).copy())
        self.groups.setdefault(group, []).extend(range(self.n, self.n + n))
        self.n += n

    def stacked(self):
        return ca.vertcat(*self.rows), np.concatenate(self.lb), np.concatenate(self.ub)


def body_state_variables(V: VariableBlocks, model: SingleRigidBodyModel, N: int):
    """The body's state over the N + 1 knots, first in every gait NLP's layout: CoM c, c_dot,
    Euler angles Theta (pitch bounded; 3-D: roll, pitch, yaw) and their rates, with bounds."""
    d, nr = model.dim, model.n_rot
    vmax, wmax = model.com_speed_max, model.ang_speed_max
    c_s = V.add("c", (N + 1, d), -np.inf, np.inf)
    cd_s = V.add("c_dot", (N + 1, d), -vmax, vmax)
    rot_lb = -np.pi if nr == 1 else np.array([-model.pitch_bound, -np.pi / 2, -np.pi])
    rot_ub = np.pi if nr == 1 else np.array([model.pitch_bound, np.pi / 2, np.pi])
    th_s = V.add("Theta", (N + 1, nr), rot_lb, rot_ub)
    thd_s = V.add("Theta_dot", (N + 1, nr), -wmax, wmax)
    return c_s, cd_s, th_s, thd_s


def phase_fraction_variables(V: VariableBlocks, cfg: GaitFormulationConfig):
    """s_q >= s_min, the phase durations as fractions of T (eq. 30c)."""
    return V.add("phase_fractions", (cfg.n_phases,), cfg.min_phase_fraction, 1.0)


def full_layout(model: SingleRigidBodyModel, cfg: GaitFormulationConfig) -> tuple[dict, int]:
    """Layout of the full transcription's continuous variables (the order of build_gait_problem)."""
    d, nr, L = model.dim, model.n_rot, model.n_legs
    N = cfg.n_phases * cfg.knots_per_phase
    layout, off = {}, 0
    for name, shape in (("c", (N + 1, d)), ("c_dot", (N + 1, d)), ("Theta", (N + 1, nr)),
                        ("Theta_dot", (N + 1, nr)), ("p", (N + 1, L, d)), ("p_dot", (N, L, d)),
                        ("f", (N, L, d)), ("phase_fractions", (cfg.n_phases,))):
        layout[name] = (off, shape)
        off += int(np.prod(shape))
    return layout, off


@dataclass
class Knots:
    """The trajectory by knot k and leg l as CasADi expressions, with the task parameters.

    C, Cd, Th, Thd (k): CoM, its velocity, Euler angles and their rates; Pf (k, l): foot position;
    Pd (k, l): foot velocity; F (k, l): foot force, None where the transcription has none (a swing
    foot of the NLP specialised to a gait pattern); h[q]: the time step of phase q (Fig. 38);
    v, T, gamma: the task (NLP parameters); tangents, normal: the slope's frame.
    """

    model: SingleRigidBodyModel
    cfg: GaitFormulationConfig
    C: Callable
    Cd: Callable
    Th: Callable
    Thd: Callable
    Pf: Callable
    Pd: Callable
    F: Callable
    h: list
    v: object
    T: object
    gamma: object
    tangents: list
    normal: object

    @property
    def N(self) -> int:
        return self.cfg.n_phases * self.cfg.knots_per_phase

    @property
    def Nk(self) -> int:
        return self.cfg.knots_per_phase


def task_parameters():
    """The NLP parameter vector p = (v, T, gamma): tasks and restarts re-solve the cached solver."""
    return ca.SX.sym("p", 3)


def pdot_bound(model: SingleRigidBodyModel) -> float:
    """World-frame bound on p_dot implied by |p_dot - c_dot| <= foot_speed_max (robot frame)."""
    return model.com_speed_max + model.foot_speed_max


def make_knots(model, cfg, P, body, phase_fractions, Pf, Pd, F, frame=None) -> Knots:
    """Knots over the body-state accessors `body` = (C, Cd, Th, Thd) and the feet's accessors;
    frame: the slope's (tangents, normal) if the caller built the feet on them."""
    v, T, gamma = P[0], P[1], P[2]
    tangents, normal = frame if frame is not None else terrain_frame(gamma, model.dim)
    Nk = cfg.knots_per_phase
    h = [T * phase_fractions[q] / Nk for q in range(cfg.n_phases)]  # variable time step (Fig. 38)
    C, Cd, Th, Thd = body
    return Knots(model=model, cfg=cfg, C=C, Cd=Cd, Th=Th, Thd=Thd, Pf=Pf, Pd=Pd, F=F, h=h,
                 v=v, T=T, gamma=gamma, tangents=tangents, normal=normal)
