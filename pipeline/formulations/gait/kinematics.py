"""Kinematic rows of the gait transcription: the body's posture over the slope, the box of every
foot in the base frame (eq. 34) with the model's hip-centred reach, and the swing-foot speed."""
from __future__ import annotations

from typing import Callable, Iterable

import casadi as ca
import numpy as np

from pipeline.formulations.gait.geometry import rotation
from pipeline.formulations.gait.variables import Knots


def posture_rows(add, kn: Knots) -> None:
    """CoM height above the slope (along its normal) and, in 2-D, pitch about the slope-aligned
    attitude (model.com_height_bounds, model.pitch_bound)."""
    model = kn.model
    h_lo, h_hi = model.com_height_bounds
    for k in range(kn.N):
        add("height", ca.dot(kn.normal, kn.C(k)), h_lo, h_hi)
    if model.dim == 2:
        for k in range(kn.N):
            add("attitude", kn.Th(k)[0] - kn.gamma, -model.pitch_bound, model.pitch_bound)


def kinematic_rows(add, kn: Knots) -> None:
    """eq. 34: |R^T (p_l - c) - p~_l| <= b for every foot at every knot; and, where the model has
    hips (ours, SingleRigidBodyModel.hips), |R^T (p_l - c) - hip_l| <= leg_reach_l."""
    model = kn.model
    for k in range(kn.N):
        RT = rotation(kn.Th(k), model.dim).T
        for l in range(model.n_legs):
            add("kinematics", ca.mtimes(RT, kn.Pf(k, l) - kn.C(k)) - model.nominal_feet[l],
                -model.box_half, model.box_half)
            if model.hips is not None:
                r = ca.mtimes(RT, kn.Pf(k, l) - kn.C(k)) - model.hips[l]
                add("reach", ca.dot(r, r), -np.inf, float(model.leg_reach[l]) ** 2)


def swing_speed_rows(add, kn: Knots, swinging: Callable[[int], Iterable[int]], lam=None) -> None:
    """Swing-foot speed relative to the base, in the base frame: |R^T (p_dot_l - c_dot)| <= the
    model's foot_speed_max (the authors' code: 2.5 m/s), on the legs swinging(k) at knot k. A
    stance foot (p_dot = 0) is exempt: lam(l, q) (the MINLP's contact binary) relaxes the rows by
    big-M; without lam the caller relaxes them through bounds or leaves stance feet out."""
    model = kn.model
    vf, vmax = model.foot_speed_max, model.com_speed_max
    for k in range(kn.N):
        RT = rotation(kn.Th(k), model.dim).T
        for l in swinging(k):
            rel = ca.mtimes(RT, kn.Pd(k, l) - kn.Cd(k))
            if lam is None:
                add("foot_speed", rel, -vf, vf)
            else:
                lam_lq = lam(l, k // kn.Nk)
                add("foot_speed", rel - (vf + 2 * vmax) * lam_lq, -np.inf, vf)
                add("foot_speed", rel + (vf + 2 * vmax) * lam_lq, -vf, np.inf)
