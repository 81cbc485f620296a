"""Centroidal dynamics, forward Euler (eq. 17a-c)."""
from __future__ import annotations

import casadi as ca


def euler_dynamics(model, x, F, W, geo, tau, m, grav, offsets, point_feet, G, acc_var):
    """Forward Euler (eq. 17a-c); mf models keep 17a-b only (state c, c_dot). World forces are
    R f_hat, i.e. (R G) w for generator weights (the foot's shared edges). Returns the next state
    (c_ddot in 17b is the lifted variable `acc_var`), the force expression of c_ddot (which the
    caller ties to `acc_var`) and the world forces."""
    c, cd = x[:3], x[3:6]
    ftot = 0
    torque = 0
    world = {}
    for s, f in F.items():
        foot = geo[s]
        world[s] = []
        for r, pc in enumerate(foot.points(offsets, point_feet)):
            fw = foot.edges(G) @ W[s][r, :].T if s in W else foot.R @ f[r, :].T  # world force
            world[s].append((pc, fw))
            ftot = ftot + fw
            if model == "centroidal":
                torque = torque + ca.cross(pc - c, fw)
    acc = ftot / m + grav  # c_ddot
    c_next = c + tau * cd  # eq. 17a
    cd_next = cd + tau * acc_var  # eq. 17b
    if model == "centroidal":
        L_next = x[6:9] + tau * torque  # eq. 17c
        return ca.vertcat(c_next, cd_next, L_next), acc, world
    return ca.vertcat(c_next, cd_next), acc, world
