"""Independent check of a planned horizon with plain numpy (issue 3, item 4).

Nothing here calls CasADi or the NLP's expressions: contact points, friction cones, polytopes and
the Euler residuals of eq. 17 are recomputed from the solution's numbers, the terrain patches
(`Patch` geometry) and the robot / polytope constants.

Checks (max violation each; all must be <= their tolerance):
  dynamics_c, dynamics_cdot, dynamics_L: eq. 17a-c at every knot (L only where modelled)
  unilateral: -f_n at every active contact point (eq. 18 normal part, patch frame)
  friction: |f_t| - mu f_n per tangential axis (eq. 18, linearised pyramid)
  force_bound: |f_hat| - force_max
  inactive_force: force on a contact point that is not in contact
  footstep_plane / footstep_patch: eq. 14 (with the whole foot inside when configured)
  footstep_polytope: eq. 15
  com_polytope: eq. 16 for every foot in contact at every knot 1..K
  phase_durations: bounds of the decision-variable durations (eq. 11c)
  state_bounds: |L| and CoM velocity bounds
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

DEFAULT_TOLERANCES = {
    "dynamics_c": 1e-5, "dynamics_cdot": 1e-4, "dynamics_L": 1e-4,
    "unilateral": 1e-3, "friction": 1e-3, "force_bound": 1e-3, "inactive_force": 1e-9,
    "footstep_plane": 1e-5, "footstep_patch": 1e-5, "footstep_polytope": 1e-5,
    "com_polytope": 1e-5, "com_height_mf": 1e-5, "phase_durations": 1e-6, "state_bounds": 1e-5,
}


@dataclass
class VerificationReport:
    violations: dict  # check -> max violation (<= 0 or small is fine)
    tolerances: dict
    passed: bool
    failed_checks: list = field(default_factory=list)
    scope: str = "all"  # "all" steps or "execution" only

    def summary(self) -> str:
        if self.passed:
            return "ok"
        return "; ".join(f"{k}={self.violations[k]:.3g}" for k in self.failed_checks)


def _contact_points(p, R, offsets, point):
    return p[None, :] if point else p[None, :] + offsets @ R.T


def verify_solution(sol, patches_by_step, foot_pos, foot_patch, robot, polytopes, cfg,
                    x_init=None, tolerances=None, steps=None, local_objective=None) -> VerificationReport:
    """Check `sol` (a CentroidalSolution).

    patches_by_step: landing Patch per step of the horizon; foot_pos / foot_patch: side -> initial
    foot centre / Patch before the execution step; cfg: the FormulationConfig (bounds); steps: how
    many steps to check (default all; the execution horizon is steps=1); local_objective: the
    LocalObjective of a locally-guided solve, whose eq. 26 duration bounds are checked too."""
    tol = dict(DEFAULT_TOLERANCES)
    tol.update(tolerances or {})
    n = sol.n_steps if steps is None else min(steps, sol.n_steps)
    Nk = sol.knots_per_phase
    m, g = robot.mass, robot.gravity
    offsets = robot.contact_offsets
    viol = {k: -np.inf for k in tol}
    def upd(k, v):
        v = float(np.max(v)) if np.size(v) else -np.inf
        if not np.isfinite(v) and not np.isneginf(v):
            v = np.inf  # NaN / +inf is a failure
        viol[k] = max(viol[k], v)

    if x_init is not None:
        upd("dynamics_c", np.abs(sol.states[0] - np.asarray(x_init))[:6])
    feet = {s: (np.asarray(foot_pos[s], float), foot_patch[s].rotation) for s in ("L", "R")}
    i = 0  # interval index
    for j in range(n):
        swing = sol.swing_sides[j]
        stance = "R" if swing == "L" else "L"
        model = sol.step_models[j]
        patch = patches_by_step[j]
        R_land = patch.rotation
        p = sol.footsteps[j]
        point = model == "mf3"
        # eq. 14: on the plane, inside the edges
        nrm, d = patch.plane()
        upd("footstep_plane", abs(nrm @ p - d))
        A, b = patch.halfspaces()
        pts = _contact_points(p, R_land, offsets, point or not cfg.foot_inside_patch)
        upd("footstep_patch", (pts @ A.T - b).max())
        # eq. 15: footstep in the stance foot's polytope
        ps, Rs = feet[stance]
        upd("footstep_polytope", polytopes.foot(swing).violation(Rs.T @ (p - ps)))
        # eq. 11c: duration bounds (decision variables only)
        T = sol.phase_durations[j]
        if model == "centroidal":
            for q in range(3):
                lo, hi = cfg.phase_bounds(q)
                upd("phase_durations", max(lo - T[q], T[q] - hi))
        else:
            upd("phase_durations", np.abs(T - np.asarray(cfg.prediction_phase_durations)))
        if j == 0 and local_objective is not None:  # eq. 26
            tt, eps = np.asarray(local_objective.phase_durations), local_objective.duration_slack
            upd("phase_durations", np.max(np.r_[(1 - eps) * tt - T, T - (1 + eps) * tt]))
        for q in range(3):
            contacts = [stance] if q == 1 else ["L", "R"]
            geo = {s: ((p, R_land) if (s == swing and q == 2) else feet[s]) for s in contacts}
            tau = T[q] / Nk
            for k in range(Nk):
                x, xn = sol.states[i], sol.states[i + 1]
                c, cd, L = x[:3], x[3:6], x[6:9]
                fp = sol.forces_patch[i]
                ftot = np.zeros(3)
                torque = np.zeros(3)
                for s in ("L", "R"):
                    base = 0 if s == "L" else 4
                    slots = fp[base:base + 4]
                    if s not in contacts:
                        upd("inactive_force", np.abs(slots))
                        continue
                    pos, R = geo[s]
                    cps = _contact_points(pos, R, offsets, point)
                    used = slots[:len(cps)]
                    if len(cps) < 4:
                        upd("inactive_force", np.abs(slots[len(cps):]))
                    fl = used  # eq. 18 in the patch frame (forces are stored in it)
                    fw = used @ R.T  # world force with the rotation of the terrain's Patch
                    upd("unilateral", -fl[:, 2])
                    upd("friction", np.abs(fl[:, :2]) - cfg.mu * fl[:, 2:3])
                    upd("force_bound", np.abs(fl) - cfg.force_max * (4 if point else 1))
                    ftot += fw.sum(0)
                    torque += np.cross(cps - c, fw).sum(0)
                acc = ftot / m + np.array([0, 0, -g])
                upd("dynamics_c", np.abs(xn[:3] - (c + tau * cd)))  # eq. 17a
                upd("dynamics_cdot", np.abs(xn[3:6] - (cd + tau * acc)))  # eq. 17b
                if model == "centroidal":
                    upd("dynamics_L", np.abs(xn[6:9] - (L + tau * torque)))  # eq. 17c
                    upd("state_bounds", np.abs(xn[6:9]) - cfg.L_max)
                upd("state_bounds", [cfg.com_vel_x[0] - xn[3], xn[3] - cfg.com_vel_x[1]])
                upd("state_bounds", np.abs(xn[4:6]) - cfg.com_vel_yz)
                # eq. 16 on knot i+1 for every foot in contact
                for s, (pos, R) in geo.items():
                    upd("com_polytope", polytopes.com(s).violation(R.T @ (xn[:3] - pos)))
                if model != "centroidal":
                    pos, R = geo[stance]
                    z = (R.T @ (xn[:3] - pos))[2]
                    upd("com_height_mf", max(cfg.mf_com_height[0] - z, z - cfg.mf_com_height[1]))
                i += 1
        feet[swing] = (p, R_land)
    failed = [k for k in tol if not (viol[k] <= tol[k])]
    return VerificationReport(violations=viol, tolerances=tol, passed=not failed, failed_checks=failed,
                              scope="all" if n == sol.n_steps else f"{n} steps")
