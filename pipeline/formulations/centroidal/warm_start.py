"""Initial guesses: cold (forces carrying the body weight) and the shifted / same-side warm start."""
from __future__ import annotations

import numpy as np

from pipeline.formulations.centroidal.build import BuiltNLP
from pipeline.formulations.centroidal.config import SIDES, other
from pipeline.formulations.centroidal.problem import CycleProblem
from pipeline.formulations.centroidal.solution import CentroidalSolution


def _project_on_patch(p, A, b, R, d, margin):
    """A point near p on the patch plane, inside the patch shrunk by `margin`."""
    A, b = np.asarray(A), np.asarray(b)
    g = np.asarray(p, float).copy()
    for _ in range(20):
        viol = A @ g - (b - margin)
        k = int(np.argmax(viol))
        if viol[k] <= 0:
            break
        g = g - viol[k] * A[k]
    n = R[:, 2]
    return g - (n @ g - d) * n


def _skew(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def _rollout_knot(x, target, t_to_go, tau, pts_rot, robot, cfg):
    """One Euler step of a dynamically consistent guess. Every contact force points from its
    contact point to the CoM (zero moment about the CoM, so L stays ~0), with magnitudes
    (non-negative least squares) matching the total force that would steer the CoM to `target`
    in `t_to_go`; returns (next state (9,), patch forces per contact point)."""
    from scipy.optimize import nnls

    m, g = robot.mass, robot.gravity
    c, cd, L = x[:3], x[3:6], x[6:9]
    T = max(t_to_go, tau)
    a = np.clip(2.0 * (target - c - cd * T) / T ** 2, -3.0, 3.0)
    F = m * (a + np.array([0, 0, g]))
    U = np.array([(c - pc) / np.linalg.norm(c - pc) for pc, _ in pts_rot]).T  # (3, n)
    alpha = nnls(np.vstack([U, 0.1 * np.ones((1, U.shape[1]))]), np.r_[F, 0.1 * F[2]])[0]
    fhat, ftot, torque = [], np.zeros(3), np.zeros(3)
    for (pc, R), u, al in zip(pts_rot, U.T, alpha):
        fh = R.T @ (al * u)
        fh[2] = np.clip(fh[2], 0.0, cfg.force_max)
        fh[:2] = np.clip(fh[:2], -cfg.pyramid_mu * fh[2], cfg.pyramid_mu * fh[2])
        fw = R @ fh
        fhat.append(fh)
        ftot += fw
        torque += np.cross(pc - c, fw)
    acc = ftot / m + np.array([0, 0, -g])
    xn = np.r_[c + tau * cd, cd + tau * acc, L + tau * torque]  # eq. 17a-c
    return xn, fhat


def _match_momentum_rates(f_hat: dict, geo: dict, x: np.ndarray, x_next: np.ndarray, tau: float,
                          robot, cfg) -> dict:
    """Copied contact forces moved (least change, world frame) so that the knot's force and torque
    reproduce the copied momentum rates (eq. 17b-c): a copied step's forces act at other contact
    points relative to the CoM, which alone leaves ~10 in the angular-momentum rows of the guess.
    Then projected back into the friction pyramid and force bound."""
    pts, Rs, fw = [], [], []
    for s, f in f_hat.items():
        p, R = geo[s]
        offs = [np.zeros(3)] if f.shape[0] == 1 else robot.contact_offsets
        for o, fr in zip(offs, f):
            pts.append(p + R @ o), Rs.append(R), fw.append(R @ fr)
    c = x[:3]
    A = np.zeros((6, 3 * len(pts)))
    for i, pc in enumerate(pts):
        A[:3, 3 * i:3 * i + 3] = np.eye(3)
        A[3:, 3 * i:3 * i + 3] = _skew(pc - c)
    m = robot.mass
    b = np.r_[m * ((x_next[3:6] - x[3:6]) / tau + np.array([0, 0, robot.gravity])),
              (x_next[6:9] - x[6:9]) / tau]
    fv = np.concatenate(fw)
    fv = fv - A.T @ np.linalg.solve(A @ A.T + 1e-9 * np.eye(6), A @ fv - b)
    out, i = {}, 0
    for s, f in f_hat.items():
        rows = []
        for _ in range(f.shape[0]):
            fh = Rs[i].T @ fv[3 * i:3 * i + 3]
            fh[2] = np.clip(fh[2], 0.0, cfg.force_max * (4 if f.shape[0] == 1 else 1))
            fh[:2] = np.clip(fh[:2], -cfg.pyramid_mu * fh[2], cfg.pyramid_mu * fh[2])
            rows.append(fh)
            i += 1
        out[s] = np.array(rows)
    return out


def _source_steps(previous, n_new: int, initial_feet: dict | None):
    """For each new step j: (previous step index, translation) to copy from, or None.

    Steps 1.. of the previous horizon become 0..; the last new step copies the previous step with
    the same swing side (two steps back), translated by the stance foot's displacement."""
    out = []
    for j in range(n_new):
        if j + 1 < previous.n_steps:
            out.append((j + 1, np.zeros(3)))
        elif previous.n_steps >= 2:
            js = previous.n_steps - 2
            stance_then = (previous.footsteps[js - 1] if js >= 1 else
                           (None if initial_feet is None else initial_feet[other(previous.swing_sides[js])]))
            if stance_then is None:
                out.append(None)
                continue
            out.append((js, previous.footsteps[-1] - np.asarray(stance_then)))
        else:
            out.append(None)
    return out


def _put_acceleration(built: BuiltNLP, x0: np.ndarray, tag: str, contacts, geo: dict, robot) -> None:
    """The lifted c_ddot of knot `tag` consistent with the forces already in x0."""
    ftot = sum(geo[s][1] @ built.get_forces(x0, tag, s).reshape(-1, 3).sum(0) for s in contacts)
    built.put(x0, f"a_{tag}", ftot / robot.mass + np.array([0.0, 0.0, -robot.gravity]))


def initial_guess(built: BuiltNLP, prob: CycleProblem, previous: CentroidalSolution | None = None,
                  stride: float = 0.45, rollout: bool = False,
                  translate: np.ndarray | None = None) -> np.ndarray:
    """Primal guess.

    Cold (no `previous`): footsteps `stride` ahead of the same foot projected on their patches,
    CoM interpolated 0.75 m above the feet, forces carrying the body weight (the authors' code: ~40 %
    fewer iterations), L = 0, mid-range durations.
    Warm: the previous cycle's horizon shifted by one step (steps 1.. become 0..), and the new last
    step a translated copy of the previous step with the same swing foot."""
    sh, cfg, robot = built.shape, built.cfg, built.robot
    x0 = np.zeros(built.n_x)
    Nk = cfg.knots_per_phase
    K = 3 * Nk
    n = sh.n_steps
    margin = 0.5 * np.hypot(robot.foot_length, robot.foot_width) + 0.02
    if previous is None:
        src = [None] * n
    elif translate is not None:
        src = [(j, np.asarray(translate, float)) for j in range(n)]
    else:
        src = _source_steps(previous, n, getattr(previous, "initial_feet", None))
    feet = dict(prob.foot_pos)
    rots = dict(prob.foot_rot)
    c_prev = prob.x_init[:3].copy()
    x_state = prob.x_init.copy()
    for j in range(n):
        info = built.step_info[j]
        swing = sh.swing_side(j)
        stance = other(swing)
        A, b, R, d = prob.landing_A[j], prob.landing_b[j], prob.landing_rot[j], prob.landing_d[j]
        if src[j] is not None:
            js, delta = src[j]
            p = _project_on_patch(previous.footsteps[js] + delta, A, b, R, d, margin)
            Tj = previous.phase_durations[js].copy()
        else:
            p = _project_on_patch(feet[swing] + np.array([stride, 0, 0]), A, b, R, d, margin)
            Tj = np.array([0.3, 0.9, 0.3])
        Tj = np.array([np.clip(Tj[q], *cfg.phase_bounds(q)) for q in range(3)])
        built.put(x0, f"p_{j}", p)
        if info["model"] == "centroidal":
            built.put(x0, f"T_{j}", Tj)
        else:
            Tj = np.asarray(cfg.prediction_phase_durations, float)
        targets = [feet[stance] + np.array([0, 0, 0.75]),
                   0.5 * (feet[stance] + p) + np.array([0, 0, 0.75]),
                   0.5 * (feet[stance] + p) + np.array([0, 0, 0.75])]
        shifted = src[j] is not None and (src[j][0] == j + 1 or translate is not None)
        i = 0
        for q in range(3):
            contacts = info["phases"][q]["contacts"]
            tau = Tj[q] / Nk
            c0 = c_prev.copy()
            n_pts = info["n_pts"]
            nc = len(contacts) * n_pts
            geo = {s_: ((p, R) if (s_ == swing and q == 2) else (feet[s_], rots[s_])) for s_ in contacts}
            for k in range(Nk):
                tag = f"{j}_{q}_{k}"
                if rollout and not shifted:  # force-consistent rollout (tried: more iterations)
                    pts_rot = []
                    for s_ in contacts:
                        pf, Rf = geo[s_]
                        offs = [np.zeros(3)] if n_pts == 1 else robot.contact_offsets
                        pts_rot += [(pf + Rf @ o, Rf) for o in offs]
                    x_state, fh = _rollout_knot(x_state, targets[q], (Nk - k) * tau, tau, pts_rot, robot, cfg)
                    built.put(x0, f"x_{tag}", x_state[:info["nx"]])
                    for ci, s_ in enumerate(contacts):
                        built.put_forces(x0, tag, s_, np.array(fh[ci * n_pts:(ci + 1) * n_pts]))
                    _put_acceleration(built, x0, tag, contacts, geo, robot)
                    i += 1
                    continue
                if src[j] is not None:
                    js, delta = src[j]
                    row = js * K + i
                    xs = previous.states[row + 1].copy()
                    xs[:3] += delta
                    xs = np.where(np.isnan(xs), 0.0, xs)
                else:
                    a = (k + 1) / Nk
                    c = (1 - a) * c0 + a * targets[q]
                    v = (targets[q] - c0) / (Nk * tau)
                    xs = np.r_[c, np.clip(v, [cfg.com_vel_x[0], -1, -1], [cfg.com_vel_x[1], 1, 1]), 0, 0, 0]
                built.put(x0, f"x_{tag}", xs[:info["nx"]])
                fk = {}
                for s in contacts:
                    f = np.zeros((n_pts, 3))
                    f[:, 2] = robot.weight / nc
                    if src[j] is not None:
                        base = 0 if s == "L" else 4
                        pf = previous.forces_patch[row, base:base + 4]
                        if previous.contact_rotations is not None:
                            # keep the world force, not the patch-frame one: the same patch-frame
                            # force on a differently tilted patch tilts the world force and adds
                            # ~100 Nm of torque (eq. 17c residuals ~20 in the guess)
                            R_old = previous.contact_rotations[row, SIDES.index(s)]
                            pf = pf @ R_old.T @ geo[s][1]
                        if previous.point_feet[row]:
                            pf = np.repeat(pf[:1] / 4, 4, axis=0)
                        cand = pf.sum(0, keepdims=True) if n_pts == 1 else pf.copy()
                        if np.any(cand[:, 2] > 0):
                            f = cand
                    fk[s] = f
                if src[j] is not None and info["model"] == "centroidal":
                    fk = _match_momentum_rates(fk, geo, x_state, xs, tau, robot, cfg)
                for s in contacts:
                    built.put_forces(x0, tag, s, fk[s])
                _put_acceleration(built, x0, tag, contacts, geo, robot)
                if f"psi_{tag}" in built.var_index and src[j] is not None:
                    ps = previous.psi[js * K + i]
                    if ps is not None and ps.shape == built.get(x0, f"psi_{tag}").shape:
                        built.put(x0, f"psi_{tag}", ps)
                x_state = np.r_[xs, np.zeros(9 - len(xs))][:9] if len(xs) >= 9 else np.r_[xs[:6], x_state[6:9]]
                i += 1
            c_prev = x_state[:3]
        feet[swing] = p
        rots[swing] = R
    return np.clip(x0, built.lbx, built.ubx)


def guide_towards(built: BuiltNLP, prob: CycleProblem, x0: np.ndarray) -> np.ndarray:
    """Ours (rhp.lg_guess "oracle"): a locally-guided guess moved to the oracle's local objective
    (eq. 22): the footstep at p* projected on its patch, the phase durations from t~ (within their
    bounds, eq. 11c), and every knot's state shifted by its share of the gap to x* so the execution
    horizon ends at x* (eq. 25); forces as in `x0`. The thesis names warm-starting the execution
    horizon as the next lever for LG-RHP's speed (ch. 10.2). A copy; `x0` is not changed."""
    lo = prob.local_objective
    if lo is None or built.shape.n_steps != 1:
        raise ValueError("guide_towards: needs a locally-guided problem (a local objective, 1 step)")
    cfg, robot, Nk = built.cfg, built.robot, built.cfg.knots_per_phase
    x = np.array(x0, float)
    margin = 0.5 * np.hypot(robot.foot_length, robot.foot_width) + 0.02  # as initial_guess's footsteps
    built.put(x, "p_0", _project_on_patch(lo.footstep, prob.landing_A[0], prob.landing_b[0], prob.landing_rot[0],
                                          prob.landing_d[0], margin))
    T = np.diff(np.r_[0.0, np.asarray(lo.switching_times, float)])  # t~ are cumulative (eq. 26)
    built.put(x, "T_0", [np.clip(T[q], *cfg.phase_bounds(q)) for q in range(3)])
    gap = np.asarray(lo.x_terminal, float) - built.get(x, f"x_0_2_{Nk - 1}")
    K = 3 * Nk
    for i in range(K):
        tag = f"x_0_{i // Nk}_{i % Nk}"
        built.put(x, tag, built.get(x, tag) + (i + 1) / K * gap)
    return np.clip(x, built.lbx, built.ubx)
