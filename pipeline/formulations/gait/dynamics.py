"""Single-rigid-body dynamics of the gait cycle, written once for both transcriptions: the
cycle's timing and gauge (eq. 30c), the Newton-Euler equations with forward Euler (eq. 32) and the
periodic task constraints (eq. 31). Which feet carry a force and which move is the caller's."""
from __future__ import annotations

from typing import Callable, Iterable

import casadi as ca
import numpy as np

from pipeline.formulations.gait.geometry import body_rate, cross, rotation
from pipeline.formulations.gait.variables import Knots
from pipeline.robots.srb import SingleRigidBodyModel


def body_constants(model: SingleRigidBodyModel):
    """(mass, gravity, inertia (n_rot x n_rot), its inverse) of the single rigid body (eq. 32)."""
    nr = model.n_rot
    Iner = np.asarray(model.inertia, dtype=float).reshape(nr, nr)
    return model.mass, model.g, Iner, np.linalg.inv(Iner)


def cycle_rows(add, kn: Knots, phase_fractions) -> None:
    """eq. 30c: the timings sum to T (fractions sum to 1); gauge: the cycle starts at tangential
    position 0 (translation invariance), in 3-D also at y = 0."""
    add("timings", ca.sum1(phase_fractions), 1.0, 1.0)
    add("gauge", ca.dot(kn.tangents[0], kn.C(0)), 0.0, 0.0)
    if kn.model.dim == 3:
        add("gauge", kn.C(0)[1], 0.0, 0.0)


def newton_euler_rows(add, kn: Knots, loaded: Callable[[int], Iterable[int]],
                      moving: Callable[[int], Iterable[int]]) -> None:
    """eq. 32, forward Euler with the step h_q of the knot's phase. loaded(k): the legs whose
    force acts at knot k; moving(k): the legs whose position integrates p_dot (the others are
    pinned by construction)."""
    model = kn.model
    d = model.dim
    m, g0, Iner, Iinv = body_constants(model)
    gvec = np.zeros(d)
    gvec[-1] = -g0
    C, Cd, Th, Thd = kn.C, kn.Cd, kn.Th, kn.Thd
    for k in range(kn.N):
        hk = kn.h[k // kn.Nk]
        fk = [(l, kn.F(k, l)) for l in loaded(k)]
        fsum = sum((f for _, f in fk), ca.DM.zeros(d))
        tau = sum((cross(kn.Pf(k, l) - C(k), f, d) for l, f in fk),  # eq. 32b (world)
                  ca.DM.zeros(1 if d == 2 else 3))
        add("dyn", C(k + 1) - C(k) - hk * Cd(k), 0.0, 0.0)
        add("dyn", Cd(k + 1) - Cd(k) - hk * (fsum / m + gvec), 0.0, 0.0)  # eq. 32a
        add("dyn", Th(k + 1) - Th(k) - hk * Thd(k), 0.0, 0.0)
        if d == 2:
            add("dyn", Thd(k + 1) - Thd(k) - hk * float(Iinv[0, 0]) * tau, 0.0, 0.0)
        else:
            R = rotation(Th(k), d)
            w0 = body_rate(Th(k), Thd(k), d)
            w1 = body_rate(Th(k + 1), Thd(k + 1), d)
            wdot = ca.mtimes(Iinv, R.T @ tau - cross(w0, ca.mtimes(Iner, w0), d))
            add("dyn", w1 - w0 - hk * wdot, 0.0, 0.0)  # eq. 32b in the base frame
        for l in moving(k):
            add("dyn", kn.Pf(k + 1, l) - kn.Pf(k, l) - hk * kn.Pd(k, l), 0.0, 0.0)


def foot_return(kn: Knots, l: int):
    """eq. 31c, read relative to the base: the feet return to their initial positions in the frame
    travelling with the task (a literal P_T = P_0 would pin the stride to the kinematic box)."""
    return kn.Pf(kn.N, l) - kn.Pf(0, l) - kn.v * kn.T * kn.tangents[0]


def periodic_task_rows(add, kn: Knots, feet_return: Callable = foot_return) -> None:
    """eq. 31: c_T = c_0 + v T t, Theta_T = Theta_0 and the feet's return feet_return(kn, l) (an
    expression, or None where the transcription makes it hold by construction); with
    cfg.periodic_velocity also c_dot_T = c_dot_0, Theta_dot_T = Theta_dot_0."""
    N = kn.N
    add("task", kn.C(N) - kn.C(0) - kn.v * kn.T * kn.tangents[0], 0.0, 0.0)  # eq. 31a
    add("task", kn.Th(N) - kn.Th(0), 0.0, 0.0)  # eq. 31b
    for l in range(kn.model.n_legs):
        row = feet_return(kn, l)
        if row is not None:
            add("task", row, 0.0, 0.0)  # eq. 31c
    if kn.cfg.periodic_velocity:
        add("task", kn.Cd(N) - kn.Cd(0), 0.0, 0.0)
        add("task", kn.Thd(N) - kn.Thd(0), 0.0, 0.0)
