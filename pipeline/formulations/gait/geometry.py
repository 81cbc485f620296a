"""Rigid-body and terrain geometry of the gait models; CasADi and numpy share the formulas
through `xp`.

Terrain: a slope of angle gamma about the lateral axis; tangent t = (cos g, [0,] sin g), normal
n = (-sin g, [0,] cos g); clearance sigma(p) = n . p (the slope passes through the origin).
Conventions: 2-D pitch theta is counter-clockwise in the x-z plane (aligned with the slope at
theta = gamma); 3-D uses ZYX Euler angles (roll, pitch, yaw), R = Rz Ry Rx, aligned at
pitch = -gamma.
"""
from __future__ import annotations

import casadi as ca
import numpy as np


def rotation(theta, dim, xp=ca):
    """Base-to-world rotation R(Theta)."""
    if dim == 2:
        c, s = xp.cos(theta[0]), xp.sin(theta[0])
        return _mat(xp, [[c, -s], [s, c]])
    phi, th, psi = theta[0], theta[1], theta[2]
    cf, sf, ct, st = xp.cos(phi), xp.sin(phi), xp.cos(th), xp.sin(th)
    cp, sp = xp.cos(psi), xp.sin(psi)
    return _mat(xp, [[cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf],
                     [sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf],
                     [-st, ct * sf, ct * cf]])


def body_rate(theta, theta_dot, dim, xp=ca):
    """Body angular velocity omega = E(Theta) Theta_dot (ZYX Euler); 2-D: theta_dot."""
    if dim == 2:
        return theta_dot
    phi, th = theta[0], theta[1]
    a, b, c = theta_dot[0], theta_dot[1], theta_dot[2]
    return _vec(xp, [a - xp.sin(th) * c,
                     xp.cos(phi) * b + xp.sin(phi) * xp.cos(th) * c,
                     -xp.sin(phi) * b + xp.cos(phi) * xp.cos(th) * c])


def cross(a, b, dim, xp=ca):
    """a x b; 2-D: the scalar y-axis moment, counter-clockwise in x-z."""
    if dim == 2:
        return _vec(xp, [a[0] * b[1] - a[1] * b[0]])
    return _vec(xp, [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def terrain_frame(gamma, dim, xp=ca):
    """Tangent(s) and normal of the slope (eq. 33, 35b)."""
    c, s = xp.cos(gamma), xp.sin(gamma)
    if dim == 2:
        return [_vec(xp, [c, s])], _vec(xp, [-s, c])
    return [_vec(xp, [c, 0.0, s]), _vec(xp, [0.0, 1.0, 0.0])], _vec(xp, [-s, 0.0, c])


def aligned_pitch(gamma, dim):
    """Orientation Theta aligned with the slope (the reference of J2's (theta - gamma))."""
    return [gamma] if dim == 2 else [0.0, -gamma, 0.0]


def _mat(xp, rows):
    if xp is ca:
        return ca.vertcat(*[ca.horzcat(*r) for r in rows])
    return np.array(rows, dtype=float)


def _vec(xp, items):
    if xp is ca:
        return ca.vertcat(*items)
    return np.array(items, dtype=float)
