"""Independent numpy check of a gait trajectory (no CasADi): eq. 31-38 re-evaluated on the knots.

The trajectory dict holds c, c_dot, Theta, Theta_dot, p (N+1 knots), p_dot, f (N knots),
phase_durations (N_ph) and gait_pattern (n_legs x N_ph); the explicit-Euler transcription of
ch. 9.3.2 is re-implemented here from the equations, not from the CasADi expressions.

Cost (eq. 36-38, `gait_cost`): recomputed from the trajectory with the transcription's
quadrature (forward Euler over knots k = 0..N-1, step h_q = t_q / N_k of the knot's phase). The
cost the search reports and the gait map is built on is the thesis's cost; a reported cost that
differs from the recomputed one by more than `cost_rtol` (relative) fails the `cost` check.
Where the formulation's *minimised* objective deviates from the thesis (see `gait_cost`), the
verifier recomputes that too and returns it as `minimised_cost` (informational).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.robots.srb import SingleRigidBodyModel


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
    # written out: np.cross costs ~0.1 ms per 3-vector pair, ~40 % of a 3-D check
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


@dataclass(frozen=True)
class CostWeights:
    """The cost constants of eq. 36-38 (defaults: gait.GaitFormulationConfig's)."""

    j2_scale: float = 1e6  # eq. 37: "we scale all of them by 10^6"
    j3_w1: float = 1e-2  # eq. 38
    j3_w2: float = 1e6
    force_regularization: float = 1e-3  # not in the thesis: J2's minimised objective only

    @classmethod
    def of(cls, cfg) -> "CostWeights":
        """From a GaitFormulationConfig (or anything with the same fields)."""
        return cls(**{k: float(getattr(cfg, k)) for k in ("j2_scale", "j3_w1", "j3_w2",
                                                           "force_regularization")})


def _terrain(slope_rad, d):
    if d == 2:
        return [np.array([np.cos(slope_rad), np.sin(slope_rad)])], \
            np.array([-np.sin(slope_rad), np.cos(slope_rad)])
    return [np.array([np.cos(slope_rad), 0, np.sin(slope_rad)]), np.array([0.0, 1.0, 0.0])], \
        np.array([-np.sin(slope_rad), 0, np.cos(slope_rad)])


def gait_cost(traj: dict, model: SingleRigidBodyModel, objective: str, v: float, slope_rad: float,
              knots_per_phase: int, weights: CostWeights | None = None) -> dict:
    """Eq. 36-38 recomputed from the trajectory (numpy): {'cost': the thesis's cost,
    'minimised_cost': what the transcription minimises, in the same units, 'J1': eq. 36}.

    * J1 (eq. 36): int sum_l |f_l|^2 dt.
    * J2 (eq. 37): 1e6 int (v_t - v)^2 + v_n^2 + (theta - gamma)^2 + theta_dot^2 dt (3-D: the
      Euler angles' distance to the slope-aligned attitude (0, -gamma, 0) and all rates).
      Deviation: the transcription minimises J2 + force_regularization * 1e6 * J1 / (m g)^2
      (a small force term that makes the forces unique where J2 is flat); minimised_cost is that.
    * J3 (eq. 38): int w1 |F|^2 + w2 ((v_t - v)^2 + v_n^2 + |Theta - Theta_ref|^2 + |Theta_dot|^2
      + sum_l (P_y,l - Pbar_y,l)^2) dt with Theta_ref the slope-aligned attitude (the thesis
      writes Theta^2: identical on flat ground, its only J3 case) and P_y,l the lateral foot
      offset in the base frame relative to the CoM, Pbar its nominal value (2-D: no lateral term).
    Scaling the minimised objective by a positive constant (the transcription's internal
    1/(m g)^2) does not change the minimiser; it is not applied here.
    """
    w = weights or CostWeights()
    d, L = model.dim, model.n_legs
    cd = np.asarray(traj["c_dot"], float)
    th, thd = np.asarray(traj["Theta"], float), np.asarray(traj["Theta_dot"], float)
    f = np.asarray(traj["f"], float)
    dur = np.asarray(traj["phase_durations"], float)
    N = f.shape[0]
    h = np.repeat(dur / knots_per_phase, knots_per_phase)[:N]  # step of each knot's phase
    J1 = float(np.sum(h * np.sum(f ** 2, axis=(1, 2))))  # eq. 36
    if objective == "J1":
        return {"cost": J1, "minimised_cost": J1, "J1": J1}
    tang, normal = _terrain(slope_rad, d)
    vt, vn = cd[:N] @ tang[0], cd[:N] @ normal
    ref = np.array([slope_rad]) if d == 2 else np.array([0.0, -slope_rad, 0.0])
    att = np.sum((th[:N] - ref) ** 2, axis=1) + np.sum(thd[:N] ** 2, axis=1)
    track = (vt - v) ** 2 + vn ** 2 + att
    if objective == "J2":
        J2 = w.j2_scale * float(np.sum(h * track))  # eq. 37
        reg = w.force_regularization * w.j2_scale * J1 / (model.mass * model.g) ** 2
        return {"cost": J2, "minimised_cost": J2 + reg, "J1": J1}
    if objective != "J3":
        raise ValueError(f"objective: got {objective!r}; allowed: ['J1', 'J2', 'J3']")
    lat = np.zeros(N)
    if d == 3:
        p, c = np.asarray(traj["p"], float), np.asarray(traj["c"], float)
        for k in range(N):
            RT = _R(th[k]).T
            for l in range(L):
                lat[k] += ((RT @ (p[k, l] - c[k]))[1] - model.nominal_feet[l][1]) ** 2
    J3 = w.j3_w1 * J1 + w.j3_w2 * float(np.sum(h * (track + lat)))  # eq. 38
    return {"cost": J3, "minimised_cost": J3, "J1": J1}


CHECKS = ("timings", "dynamics_linear", "dynamics_angular", "periodicity", "friction",
          "unilateral", "force_bound", "swing_force", "stance_on_ground", "stance_motion",
          "penetration", "kinematics", "reach", "swing_speed", "com_height", "attitude", "speed_bounds",
          "cost")


def verify_gait_trajectory(traj: dict, model: SingleRigidBodyModel, v: float, T: float,
                           slope_rad: float, knots_per_phase: int, tol: float = 1e-4,
                           min_phase_fraction: float = 0.1, objective: str | None = None,
                           reported_cost: float | None = None,
                           weights: CostWeights | None = None, cost_rtol: float = 1e-6) -> dict:
    """Return {'ok': bool, 'max_violation': {check: value}, 'failed': [checks], 'cost': ...}.

    Constraint checks are absolute (forces relative to m g) against `tol`. With `objective`,
    the cost of eq. 36-38 is recomputed (`gait_cost`); with `reported_cost` too, the `cost`
    check is the relative difference |reported - recomputed| / |recomputed|, failed above
    `cost_rtol` (a reported cost that is not the trajectory's cost would mislabel the map).
    """
    d, L = model.dim, model.n_legs
    c, cd = np.asarray(traj["c"], float), np.asarray(traj["c_dot"], float)
    th, thd = np.asarray(traj["Theta"], float), np.asarray(traj["Theta_dot"], float)
    p, pd, f = np.asarray(traj["p"], float), np.asarray(traj["p_dot"], float), np.asarray(traj["f"], float)
    G = np.asarray(traj["gait_pattern"]).reshape(L, -1)
    dur = np.asarray(traj["phase_durations"], float)
    Nph = G.shape[1]
    N = Nph * knots_per_phase
    nr = model.n_rot
    want = {"c": (N + 1, d), "c_dot": (N + 1, d), "Theta": (N + 1, nr), "Theta_dot": (N + 1, nr),
            "p": (N + 1, L, d), "p_dot": (N, L, d), "f": (N, L, d), "phase_durations": (Nph,)}
    for k, shp in want.items():
        arr = {"c": c, "c_dot": cd, "Theta": th, "Theta_dot": thd, "p": p, "p_dot": pd, "f": f,
               "phase_durations": dur}[k]
        if arr.shape != shp:
            raise ValueError(f"gait trajectory {k!r}: shape {arr.shape}, expected {shp} "
                             f"({Nph} phases x {knots_per_phase} knots, {L} legs, dim {d})")
    if reported_cost is not None and objective is None:
        raise ValueError("verify_gait_trajectory: reported_cost needs the objective it was computed with")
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
    viol = {k: 0.0 for k in CHECKS}
    if not all(np.isfinite(a).all() for a in (c, cd, th, thd, p, pd, f, dur)):
        viol = {k: float("inf") for k in CHECKS}  # NaN compares False: fail every check loudly
        return {"ok": False, "max_violation": viol, "failed": ["finite"] + list(CHECKS), "cost": None}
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
            # the force bound of the transcription (thesis 3-D: "max. 500 N"), per component
            viol["force_bound"] = max(viol["force_bound"],
                                      (np.abs(f[k, l]).max() - model.f_max) / F_scale)
            for tv in t_hat:  # eq. 33
                viol["friction"] = max(viol["friction"], (abs(tv @ f[k, l]) - model.mu * fn) / F_scale)
            sigma = n_hat @ p[k, l]
            viol["penetration"] = max(viol["penetration"], -sigma)  # eq. 35b
            rel = RT @ (p[k, l] - c[k]) - model.nominal_feet[l]  # eq. 34
            viol["kinematics"] = max(viol["kinematics"], (np.abs(rel) - model.box_half).max())
            if model.hips is not None:  # hip-centred reach (ours)
                viol["reach"] = max(viol["reach"], float(np.linalg.norm(RT @ (p[k, l] - c[k]) - model.hips[l])
                                                         - model.leg_reach[l]))
            if G[l, q] == 0:  # eq. 35c: no force on a swinging foot
                viol["swing_force"] = max(viol["swing_force"], np.abs(f[k, l]).max() / F_scale)
                sp = RT @ (pd[k, l] - cd[k])
                viol["swing_speed"] = max(viol["swing_speed"], np.abs(sp).max() - model.foot_speed_max)
            else:  # eq. 35d: stance foot on the ground and not moving
                viol["stance_on_ground"] = max(viol["stance_on_ground"], abs(sigma))
                viol["stance_motion"] = max(viol["stance_motion"], np.abs(pd[k, l]).max(),
                                            np.abs(p[k + 1, l] - p[k, l]).max())
        # CoM height along the normal and attitude bands of the transcription (_posture_rows)
        hn = n_hat @ c[k]
        h_lo, h_hi = model.com_height_bounds
        viol["com_height"] = max(viol["com_height"], h_lo - hn, hn - h_hi)
        if d == 2:
            viol["attitude"] = max(viol["attitude"], abs(th[k][0] - slope_rad) - model.pitch_bound)
        else:  # roll bounded by pitch_bound, pitch by pi/2 (variable bounds)
            viol["attitude"] = max(viol["attitude"], abs(th[k][0]) - model.pitch_bound,
                                   abs(th[k][1]) - np.pi / 2)
        # foot kinematics along the swing (Euler)
        viol["dynamics_linear"] = max(viol["dynamics_linear"],
                                      np.abs(p[k + 1] - p[k] - h * pd[k]).max())
    # eq. 31 (periodic task)
    shift = v * T * t_hat[0]
    per = [c[N] - c[0] - shift, th[N] - th[0], (p[N] - p[0] - shift[None, :]).ravel()]
    if "periodic_velocity" not in traj or traj.get("periodic_velocity", True):
        per += [cd[N] - cd[0], thd[N] - thd[0]]
    viol["periodicity"] = max(np.abs(np.concatenate(per)).max(), 0.0)
    viol["speed_bounds"] = max(np.abs(cd).max() - model.com_speed_max,
                               np.abs(thd).max() - model.ang_speed_max)
    cost = None
    if objective is not None:  # eq. 36-38 from the trajectory
        cost = gait_cost(traj, model, objective, v, slope_rad, knots_per_phase, weights)
        if reported_cost is not None:
            ref = abs(cost["cost"])
            diff = abs(float(reported_cost) - cost["cost"])
            viol["cost"] = diff / ref if ref > 0 else diff
            if not np.isfinite(viol["cost"]):
                viol["cost"] = float("inf")
    viol = {k: float(max(v_, 0.0)) for k, v_ in viol.items()}
    failed = [k for k, v_ in viol.items() if v_ > (cost_rtol if k == "cost" else tol)]
    return {"ok": not failed, "max_violation": viol, "failed": failed, "cost": cost}


def verify_result(res, model, objective: str, v: float, T: float, slope_rad: float,
                  cfg, fcfg=None) -> dict:
    """The independent numpy check of one solve of the gait search (`cfg`: its GaitSearchConfig): constraints (eq. 30-35, bounds) and the
    reported cost against eq. 36-38 recomputed from the trajectory (1e-6 relative)."""
    fcfg = fcfg or cfg.formulation()
    return verify_gait_trajectory(res.trajectory, model, v, T, slope_rad, cfg.knots_per_phase,
                                  tol=cfg.verify_tol, min_phase_fraction=fcfg.min_phase_fraction,
                                  objective=objective, reported_cost=res.cost,
                                  weights=CostWeights.of(fcfg))
