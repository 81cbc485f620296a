"""Random initial guesses for the gait problems (Bonmin restarts, the random-initialisation
baseline of thesis ch. 9.4.3)."""
from __future__ import annotations

import numpy as np

from pipeline.formulations.gait.geometry import aligned_pitch, terrain_frame
from pipeline.formulations.gait.problem import GaitProblem


def random_initial_guess(prob: GaitProblem, v: float, T: float, slope_rad: float,
                         rng: np.random.Generator, gait_pattern=None,
                         spread: str = "task") -> np.ndarray:
    """A random point. spread="task": every variable drawn uniformly in a box around the task's
    motion range (Bonmin restarts); spread="bounds": uniform within the variable bounds (positions
    within the stride +- 1 m), the thesis's "random initialisation" baseline of ch. 9.4.3.

    The phase fractions are random (>= s_min, summing to 1); the binaries random in {0, 1}.
    """
    if spread == "bounds":
        return _within_bounds(prob, v, T, rng)
    m, cfg = prob.model, prob.cfg
    d, L, N = m.dim, m.n_legs, prob.n_knots
    tang, normal = terrain_frame(slope_rad, d, np)
    traj = {}
    h0 = m.nominal_height
    span = v * T
    s_along = rng.uniform(-0.2, span + 0.2, size=(N + 1,))
    c = (s_along[:, None] * tang[0][None, :]
         + rng.uniform(h0 - 0.1, h0 + 0.1, (N + 1, 1)) * normal[None, :])
    if d == 3:
        c[:, 1] += rng.uniform(-0.05, 0.05, N + 1)
    traj["c"] = c
    traj["c_dot"] = rng.uniform(-1, 1, (N + 1, d)) + v * tang[0]
    nr = m.n_rot
    th = rng.uniform(-0.2, 0.2, (N + 1, nr))
    th += np.array(aligned_pitch(slope_rad, d))[None, :]
    traj["Theta"] = th
    traj["Theta_dot"] = rng.uniform(-1, 1, (N + 1, nr))
    feet = (c[:, None, :] + m.nominal_feet[None, :, :]
            + rng.uniform(-1, 1, (N + 1, L, d)) * m.box_half)
    traj["p"] = feet
    traj["p_dot"] = rng.uniform(-1, 1, (N, L, d)) * m.foot_speed_max * 0.5
    fz = rng.uniform(0, 2 * m.mass * m.g / L, (N, L))
    f = rng.uniform(-0.3, 0.3, (N, L, d)) * fz[..., None]
    f += fz[..., None] * normal[None, None, :]
    traj["f"] = f
    s = rng.dirichlet(np.ones(cfg.n_phases))
    s = cfg.min_phase_fraction + s * (1 - cfg.n_phases * cfg.min_phase_fraction)
    traj["phase_fractions"] = s
    if "gait_pattern" in prob.layout:
        traj["gait_pattern"] = (rng.random((L, cfg.n_phases)) < 0.5).astype(float) \
            if gait_pattern is None else np.asarray(gait_pattern, float)
    x0 = prob.pack(traj, slope_rad)
    return np.clip(x0, prob.lbx, prob.ubx)


def _within_bounds(prob: GaitProblem, v: float, T: float, rng: np.random.Generator) -> np.ndarray:
    lo, hi = prob.lbx.copy(), prob.ubx.copy()
    span = abs(v) * T + 1.0
    lo = np.where(np.isfinite(lo), lo, -span)
    hi = np.where(np.isfinite(hi), hi, span)
    x0 = rng.uniform(lo, hi)
    s = rng.dirichlet(np.ones(prob.cfg.n_phases))
    prob.put(x0, "phase_fractions", prob.cfg.min_phase_fraction
             + s * (1 - prob.cfg.n_phases * prob.cfg.min_phase_fraction))
    if "gait_pattern" in prob.layout:
        prob.put(x0, "gait_pattern", (rng.random((prob.model.n_legs, prob.cfg.n_phases)) < 0.5))
    return x0
