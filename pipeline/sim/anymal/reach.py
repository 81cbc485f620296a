"""Leg reach of a gait plan: are the planned footholds inside the URDF legs' workspace?

The SRB model's kinematics (eq. 34) is a box (REFERENCE: 0.5 x 0.2 x 0.14 m) around each nominal
foot in the base frame; the real leg reaches a hip-centred ball. For every stance knot of the plan:
hip (HFE joint) in the world = c + R(Theta) (hip_b - com_b), with hip_b, com_b the HFE joint
and the CoM in the base frame in the SRDF standing posture (the posture the SRB model's nominal
feet come from); reach ratio = |foothold + lift n - hip| / the leg's length with a straight
knee (|HFE -> FOOT| at KFE = 0). A ratio > 1 is a foothold no posture reaches.
"""
from __future__ import annotations

import numpy as np

from pipeline.formulations.gait import rotation
from pipeline.sim.anymal.plan import LEGS, GaitPlan


def leg_geometry() -> dict:
    """Hips (HFE, base frame, relative to the CoM, standing posture) and straight-leg lengths."""
    from pipeline.robots.quadruped import anymal_urdf_properties

    props = anymal_urdf_properties()
    return {"hips": props["hips"], "lengths": props["leg_lengths"]}


def plan_reach(plan: GaitPlan) -> dict:
    """Largest reach ratio over the stance knots of cycle 0, with its leg."""
    geo = leg_geometry()
    worst, leg_w = 0.0, ""
    K = len(plan.t) - 1
    for k in range(K):
        st = plan.in_contact(0.5 * (plan.t[k] + plan.t[k + 1]))
        R = rotation(plan.Theta[k], 3, np)
        for l in range(4):
            if not st[l]:
                continue
            hip = plan.c[k] + R @ geo["hips"][l]
            r = float(np.linalg.norm(plan.p[k, l] + plan.lift - hip) / geo["lengths"][l])
            if r > worst:
                worst, leg_w = r, LEGS[l]
    return {"reach_ratio_max": worst, "reach_leg": leg_w}
