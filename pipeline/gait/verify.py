"""Independent numpy check of a gait trajectory (no CasADi): eq. 31-35 re-evaluated on the knots.

The trajectory dict holds c, c_dot, Theta, Theta_dot, p (N+1 knots), p_dot, f (N knots),
phase_durations (N_ph) and gait_pattern (n_legs x N_ph); the explicit-Euler transcription of
ch. 9.3.2 is re-implemented here from the equations, not from the CasADi expressions.
"""
from __future__ import annotations

import numpy as np

from pipeline.robots.half_cheetah import SingleRigidBodyModel


def _R(theta):
    theta = np.atleast_1d(theta)
    if theta.size == 1:
        c, s = np.cos(theta[0]), np.sin(theta[0])
        return np.array([[c, -s], [s, c]])
    phi, th, psi = theta
    Rx = np.array([[1, 0, 0], [0, np.cos(phi), -np.sin(phi)], [0, np.sin(phi), np.cos(phi)]])
    Ry = np.array([[np.cos(th), 0, np.sin(th)], [0, 1, 0], [-np.sin(th), 0, np.cos(th)]])
    Rz = np.array([[np.cos(psi), -np.sin(psi), 0], [np.sin(psi), np.cos(psi), 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def _omega(theta, theta_dot):
    if np.size(theta) == 1:
        return np.atleast_1d(theta_dot).astype(float)
    phi, th, _ = theta
    E = np.array([[1, 0, -np.sin(th)],
                  [0, np.cos(phi), np.sin(phi) * np.cos(th)],
                  [0, -np.sin(phi), np.cos(phi) * np.cos(th)]])
    return E @ theta_dot


def _cross(a, b):
    if a.shape[-1] == 2:
        return np.array([a[0] * b[1] - a[1] * b[0]])
    return np.cross(a, b)


def verify_gait_trajectory(traj: dict, model: SingleRigidBodyModel, v: float, T: float,
                           slope_rad: float, knots_per_phase: int, tol: float = 1e-4,
                           min_phase_fraction: float = 0.1) -> dict:
    """Return {'ok': bool, 'max_violation': {check: value}, 'failed': [checks]}."""
    d, L = model.dim, model.n_legs
    c, cd = np.asarray(traj["c"]), np.asarray(traj["c_dot"])
    th, thd = np.asarray(traj["Theta"]), np.asarray(traj["Theta_dot"])
    p, pd, f = np.asarray(traj["p"]), np.asarray(traj["p_dot"]), np.asarray(traj["f"])
    G = np.asarray(traj["gait_pattern"]).reshape(L, -1)
    dur = np.asarray(traj["phase_durations"], float)
    Nph = G.shape[1]
    N = Nph * knots_per_phase
    assert c.shape == (N + 1, d) and f.shape == (N, L, d), (c.shape, f.shape)
    if d == 2:
        t_hat = [np.array([np.cos(slope_rad), np.sin(slope_rad)])]
        n_hat = np.array([-np.sin(slope_rad), np.cos(slope_rad)])
    else:
        t_hat = [np.array([np.cos(slope_rad), 0, np.sin(slope_rad)]), np.array([0.0, 1.0, 0.0])]
        n_hat = np.array([-np.sin(slope_rad), 0, np.cos(slope_rad)])
    gvec = np.zeros(d)
    gvec[-1] = -model.g
    I = np.asarray(model.inertia, float).reshape(model.n_rot, model.n_rot)
    F_scale = model.mass * model.g
    viol = {k: 0.0 for k in ("timings", "dynamics_linear", "dynamics_angular", "periodicity",
                             "friction", "unilateral", "swing_force", "stance_on_ground",
                             "stance_motion", "penetration", "kinematics", "swing_speed")}
    # eq. 30c
    viol["timings"] = max(abs(dur.sum() - T), max(0.0, (min_phase_fraction * T - dur.min())))
    for k in range(N):
        q = k // knots_per_phase
        h = dur[q] / knots_per_phase
        fs = f[k].sum(axis=0)
        tau = sum(_cross(p[k, l] - c[k], f[k, l]) for l in range(L))  # eq. 32b
        r_lin = np.concatenate([c[k + 1] - c[k] - h * cd[k],
                                (cd[k + 1] - cd[k] - h * (fs / model.mass + gvec))])  # eq. 32a
        viol["dynamics_linear"] = max(viol["dynamics_linear"], np.abs(r_lin).max())
        w0, w1 = _omega(th[k], thd[k]), _omega(th[k + 1], thd[k + 1])
        tau_b = _R(th[k]).T @ tau if d == 3 else tau
        wdot = np.linalg.solve(I, tau_b - (_cross(w0, I @ w0) if d == 3 else 0.0))
        r_ang = np.concatenate([th[k + 1] - th[k] - h * thd[k], w1 - w0 - h * wdot])
        viol["dynamics_angular"] = max(viol["dynamics_angular"], np.abs(r_ang).max())
        RT = _R(th[k]).T
        for l in range(L):
            fn = n_hat @ f[k, l]
            viol["unilateral"] = max(viol["unilateral"], -fn / F_scale)  # eq. 35a
            for tv in t_hat:  # eq. 33
                viol["friction"] = max(viol["friction"], (abs(tv @ f[k, l]) - model.mu * fn) / F_scale)
            sigma = n_hat @ p[k, l]
            viol["penetration"] = max(viol["penetration"], -sigma)  # eq. 35b
            rel = RT @ (p[k, l] - c[k]) - model.nominal_feet[l]  # eq. 34
            viol["kinematics"] = max(viol["kinematics"], (np.abs(rel) - model.box_half).max())
            if G[l, q] == 0:  # eq. 35c: no force on a swinging foot
                viol["swing_force"] = max(viol["swing_force"], np.abs(f[k, l]).max() / F_scale)
                sp = RT @ (pd[k, l] - cd[k])
                viol["swing_speed"] = max(viol["swing_speed"], np.abs(sp).max() - model.foot_speed_max)
            else:  # eq. 35d: stance foot on the ground and not moving
                viol["stance_on_ground"] = max(viol["stance_on_ground"], abs(sigma))
                viol["stance_motion"] = max(viol["stance_motion"], np.abs(pd[k, l]).max(),
                                            np.abs(p[k + 1, l] - p[k, l]).max())
        # foot kinematics along the swing (Euler)
        viol["dynamics_linear"] = max(viol["dynamics_linear"],
                                      np.abs(p[k + 1] - p[k] - h * pd[k]).max())
    # eq. 31 (periodic task)
    shift = v * T * t_hat[0]
    per = [c[N] - c[0] - shift, th[N] - th[0], (p[N] - p[0] - shift[None, :]).ravel()]
    if "periodic_velocity" not in traj or traj.get("periodic_velocity", True):
        per += [cd[N] - cd[0], thd[N] - thd[0]]
    viol["periodicity"] = max(np.abs(np.concatenate(per)).max(), 0.0)
    viol = {k: float(max(v_, 0.0)) for k, v_ in viol.items()}
    failed = [k for k, v_ in viol.items() if v_ > tol]
    return {"ok": not failed, "max_violation": viol, "failed": failed}
