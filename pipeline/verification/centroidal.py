"""Independent check of a planned horizon with plain numpy.

Nothing here calls CasADi or the NLP's expressions: contact points, friction cones, polytopes and
the Euler residuals of eq. 17 are recomputed from the solution's numbers, the terrain patches
(`Patch` geometry) and the robot / polytope constants.

Checks (max violation each; all must be <= their tolerance):
  continuity: the horizon starts at `x_init`, the previous cycle's executed terminal state (all 9
      components); the first interval's residuals are computed from `x_init`, not from the plan
  dynamics_c, dynamics_cdot, dynamics_L: eq. 17a-c at every knot (L only where modelled)
  unilateral: -f_n at every active contact point (eq. 18 normal part, patch frame)
  friction: |f_t| - mu' f_n per tangential axis (eq. 18, the configured pyramid: mu' = mu (outer)
      or mu / sqrt 2 (inner))
  force_bound: |f_hat| - force_max
  inactive_force: force on a contact point that is not in contact
  footstep_plane / footstep_patch: eq. 14 (with the whole foot inside when configured)
  footstep_polytope: eq. 15
  step_width: |y| of the footstep in the stance foot's frame - max_step_width (ours), when configured
  com_polytope: eq. 16 for every foot in contact at every knot 1..K
  com_height: full-model CoM height band above the stance foot (docs/thesis-reference.md), when configured
  com_height_mf: the multi-fidelity prediction steps' CoM height band (ch. 5 / our extension)
  L_rate: |L_{k+1} - L_k| - L_rate_max tau (docs/thesis-reference.md), when configured
  relaxation: eq. 21b-c, psi+ >= (a+b)^2/4 and psi- >= (a-b)^2/4 for every bilinear term of the
      mf2/mf3 prediction steps, recomputed from the plan's CoM and world forces
  psi_bounds: the trust region 0 <= psi <= psi_max (eq. 21b-c)
  dynamics_L_relaxed: mf2-L/mf3-L, the relaxed L driven by the eq. 21a torque
  junction_L: mf1-L0, |L| at the end of the execution horizon
  phase_durations: bounds of the decision-variable durations (eq. 11c), fixed prediction
      durations (ch. 5.1), and eq. 26 for a locally-guided solve
  state_bounds: |L| and CoM velocity bounds

Reported, never failing (`VerificationReport.cone`): violations of the TRUE friction cone
|f_t| <= mu f_n over the execution horizon, per contact point and per foot (resultant), in N.
With the outer pyramid a point can legally reach |f_t| = sqrt(2) mu f_n at a pyramid corner.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

DEFAULT_TOLERANCES = {
    "continuity": 1e-9, "dynamics_c": 1e-5, "dynamics_cdot": 1e-4, "dynamics_L": 1e-4,
    "unilateral": 1e-3, "friction": 1e-3, "force_bound": 1e-3, "inactive_force": 1e-9,
    "footstep_plane": 1e-5, "footstep_patch": 1e-5, "footstep_polytope": 1e-5, "step_width": 1e-5,
    "com_polytope": 1e-5, "com_height": 1e-5, "com_height_mf": 1e-5, "L_rate": 1e-5,
    "relaxation": 1e-5, "psi_bounds": 1e-6, "dynamics_L_relaxed": 1e-4, "junction_L": 1e-6,
    "phase_durations": 1e-6, "state_bounds": 1e-5,
}
# (lever index, force index) of the bilinear terms of l x f, in the formulation's order
_PAIRS = ((1, 2), (2, 1), (2, 0), (0, 2), (0, 1), (1, 0))


@dataclass
class VerificationReport:
    violations: dict  # check -> max violation (<= 0 or small is fine)
    tolerances: dict
    passed: bool
    failed_checks: list = field(default_factory=list)
    scope: str = "all"  # "all" steps or "execution" only
    cone: dict = field(default_factory=dict)  # true-cone violations [N] (reported, not checked)

    def summary(self) -> str:
        if self.passed:
            return "ok"
        return "; ".join(f"{k}={self.violations[k]:.3g}" for k in self.failed_checks)


def _contact_points(p, R, offsets, point):
    return p[None, :] if point else p[None, :] + offsets @ R.T


def _tangential_excess(f: np.ndarray, mu: float) -> np.ndarray:
    """|f_t| - mu f_n of patch-frame forces (n, 3)."""
    return np.hypot(f[:, 0], f[:, 1]) - mu * f[:, 2]


def verify_solution(sol, patches_by_step, foot_pos, foot_patch, robot, polytopes, cfg,
                    x_init=None, tolerances=None, steps=None, local_objective=None) -> VerificationReport:
    """Check `sol` (a CentroidalSolution).

    patches_by_step: landing Patch per step of the horizon; foot_pos / foot_patch: side -> initial
    foot centre / Patch before the execution step; cfg: the FormulationConfig (bounds); x_init: the
    state the horizon must start from (the previous cycle's executed terminal state; default: the
    plan's own first knot, which makes `continuity` vacuous); steps: how many steps to check
    (default all; the execution horizon is steps=1); local_objective: the LocalObjective of a
    locally-guided solve, whose eq. 26 bounds on the switching times are checked too."""
    unknown = set(tolerances or {}) - set(DEFAULT_TOLERANCES)
    if unknown:
        raise ValueError(f"verify_solution: unknown tolerance key(s) {sorted(unknown)}; "
                         f"allowed: {sorted(DEFAULT_TOLERANCES)}")
    tol = dict(DEFAULT_TOLERANCES)
    tol.update(tolerances or {})
    n = sol.n_steps if steps is None else min(steps, sol.n_steps)
    Nk = sol.knots_per_phase
    m, g = robot.mass, robot.gravity
    offsets = robot.contact_offsets
    pred = cfg.prediction_settings(sol.method)
    viol = {k: -np.inf for k in tol}
    cone = {"point": -np.inf, "foot": -np.inf}

    def upd(k, v):
        v = float(np.max(v)) if np.size(v) else -np.inf
        if not np.isfinite(v) and not np.isneginf(v):
            v = np.inf  # NaN / +inf is a failure
        viol[k] = max(viol[k], v)

    x_start = np.asarray(sol.states[0] if x_init is None else x_init, float)
    upd("continuity", np.abs(sol.states[0] - x_start))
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
        if cfg.max_step_width > 0:
            upd("step_width", abs((Rs.T @ (p - ps))[1]) - cfg.max_step_width)
        # eq. 11c: duration bounds (decision variables only)
        T = sol.phase_durations[j]
        if model == "centroidal":
            for q in range(3):
                lo, hi = cfg.phase_bounds(q)
                upd("phase_durations", max(lo - T[q], T[q] - hi))
            upd("phase_durations", cfg.single_support_min(Rs) - T[1])  # on this step's stance patch
        else:
            upd("phase_durations", np.abs(T - np.asarray(cfg.prediction_phase_durations)))
        if j == 0 and local_objective is not None:  # eq. 26 on the switching times t^q
            tq, tt, eps = np.cumsum(T), np.asarray(local_objective.switching_times), local_objective.duration_slack
            upd("phase_durations", np.max(np.r_[(1 - eps) * tt - tq, tq - (1 + eps) * tt]))
        for q in range(3):
            contacts = [stance] if q == 1 else [stance, swing]  # stance first, as the formulation
            geo = {s: ((p, R_land) if (s == swing and q == 2) else feet[s]) for s in contacts}
            tau = T[q] / Nk
            for k in range(Nk):
                x = x_start if i == 0 else sol.states[i]
                xn = sol.states[i + 1]
                c, cd, L = x[:3], x[3:6], x[6:9]
                fp = sol.forces_patch[i]
                ftot = np.zeros(3)
                torque = np.zeros(3)
                world = []  # (contact point, world force) in the formulation's order
                for s in ("L", "R"):
                    if s not in contacts:
                        upd("inactive_force", np.abs(fp[(0 if s == "L" else 4):][:4]))
                for s in contacts:
                    slots = fp[(0 if s == "L" else 4):][:4]
                    pos, R = geo[s]
                    cps = _contact_points(pos, R, offsets, point)
                    used = slots[:len(cps)]
                    if len(cps) < 4:
                        upd("inactive_force", np.abs(slots[len(cps):]))
                    fl = used  # eq. 18 in the patch frame (forces are stored in it)
                    fw = used @ R.T  # world force with the rotation of the terrain's Patch
                    upd("unilateral", -fl[:, 2])
                    upd("friction", np.abs(fl[:, :2]) - cfg.pyramid_mu * fl[:, 2:3])
                    upd("force_bound", np.abs(fl) - cfg.force_max * (4 if point else 1))
                    if j == 0:
                        cone["point"] = max(cone["point"], float(_tangential_excess(fl, cfg.mu).max()))
                        cone["foot"] = max(cone["foot"], float(_tangential_excess(fl.sum(0, keepdims=True),
                                                                                  cfg.mu)[0]))
                    ftot += fw.sum(0)
                    torque += np.cross(cps - c, fw).sum(0)
                    world.append((s, cps, fw))
                acc = ftot / m + np.array([0, 0, -g])
                upd("dynamics_c", np.abs(xn[:3] - (c + tau * cd)))  # eq. 17a
                upd("dynamics_cdot", np.abs(xn[3:6] - (cd + tau * acc)))  # eq. 17b
                if model == "centroidal":
                    upd("dynamics_L", np.abs(xn[6:9] - (L + tau * torque)))  # eq. 17c
                    upd("state_bounds", np.abs(xn[6:9]) - cfg.L_max)
                    if cfg.bound_L_rate:
                        upd("L_rate", np.abs(xn[6:9] - L) - cfg.L_rate_max * tau)
                upd("state_bounds", [cfg.com_vel_x[0] - xn[3], xn[3] - cfg.com_vel_x[1]])
                upd("state_bounds", np.abs(xn[4:6]) - cfg.com_vel_yz)
                # eq. 16 on knot i+1 for every foot in contact
                for s, (pos, R) in geo.items():
                    upd("com_polytope", polytopes.com(s).violation(R.T @ (xn[:3] - pos)))
                pos, R = feet[stance]
                z = (R.T @ (xn[:3] - pos))[2]
                if model != "centroidal":
                    lo, hi = pred.com_height
                    upd("com_height_mf", max(lo - z, z - hi))
                elif cfg.bound_com_height:
                    upd("com_height", max(cfg.com_height[0] - z, z - cfg.com_height[1]))
                if model in ("mf2", "mf3"):
                    _check_relaxation(upd, sol, i, c, world, tau, cfg, point)
                i += 1
        if j == 0 and n > 1 and pred.junction_L_zero:
            upd("junction_L", np.abs(sol.states[i, 6:9]))
        feet[swing] = (p, R_land)
    failed = [k for k in tol if not (viol[k] <= tol[k])]
    return VerificationReport(violations=viol, tolerances=tol, passed=not failed, failed_checks=failed,
                              scope="all" if n == sol.n_steps else f"{n} steps", cone=cone)


def _check_relaxation(upd, sol, i, c, world, tau, cfg, point) -> None:
    """eq. 21b-c and the trust region on interval i of an mf2/mf3 step, and (mf2-L/mf3-L) the
    relaxed L recursion, from the plan's CoM and world forces (lever arms normalised by
    lever_scale, forces by force_scale, x4 for a point foot)."""
    fs = cfg.force_scale * (4 if point else 1)
    a, b = [], []
    for _, cps, fw in world:
        for pc, f in zip(cps, fw):
            lev, fn = (pc - c) / cfg.lever_scale, f / fs
            for ia, ib in _PAIRS:
                a.append(lev[ia])
                b.append(fn[ib])
    a, b = np.asarray(a), np.asarray(b)
    psi = sol.psi[i]
    if psi is None or psi.shape != (len(a), 2):
        upd("relaxation", np.inf)
        return
    upd("relaxation", np.r_[0.25 * (a + b) ** 2 - psi[:, 0], 0.25 * (a - b) ** 2 - psi[:, 1]])
    upd("psi_bounds", np.r_[-psi.reshape(-1), psi.reshape(-1) - cfg.psi_max])
    lrel = None if sol.relaxed_L is None else sol.relaxed_L[i]
    if lrel is not None:  # mf2-L / mf3-L: L_{k+1} = L_k + tau * scale * relaxed torque
        ab = psi[:, 0] - psi[:, 1]
        torque = np.array([sum(ab[6 * t + 2 * ax] - ab[6 * t + 2 * ax + 1] for t in range(len(ab) // 6))
                           for ax in range(3)])
        L_prev = sol.relaxed_L[i - 1] if i > 0 and sol.relaxed_L[i - 1] is not None else sol.states[i, 6:9]
        upd("dynamics_L_relaxed", np.abs(lrel - (L_prev + tau * cfg.lever_scale * fs * torque)))
        upd("state_bounds", np.abs(lrel) - cfg.L_max)
