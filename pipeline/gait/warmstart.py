"""Per-gait mean trajectories (thesis ch. 9.4.3) and the warm-started fixed-gait TO.

Time normalisation: every phase has the same number of knots, so knot index k is the normalised
phase time. Trajectories are stored relative to the task so that tasks with different (v, T, gamma)
can be averaged and re-scaled:
  * positions in the terrain frame (tangential s, [lateral,] normal n); the tangential CoM and feet
    positions minus the nominal progression v * t_k; feet relative to the CoM;
  * velocities: tangential CoM velocity minus v; forces divided by m g;
  * phase fractions s_q (durations / T).
Before averaging, each trajectory is cyclically shifted so that its gait pattern matches the
region's canonical pattern (a shifted gait is the same periodic motion).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.formulations.gait_minlp import (GaitFormulationConfig, cached_problem,
                                              random_initial_guess, solve, terrain_frame)
from pipeline.gait.patterns import canonical, pattern_key


def _frame(slope_rad, d):
    tang, normal = terrain_frame(slope_rad, d, np)
    B = np.stack(tang + [normal], axis=0) if d == 3 else np.stack([tang[0], normal], axis=0)
    if d == 3:  # rows: tangent, lateral, normal
        B = np.stack([tang[0], tang[1], normal], axis=0)
    return B  # world -> terrain coordinates: B @ x


def shift_trajectory(traj: dict, shift: int, knots_per_phase: int, v: float, T: float,
                     slope_rad: float) -> dict:
    """Start the periodic motion `shift` phases later (phases rotate left by `shift`)."""
    if shift % traj["gait_pattern"].shape[1] == 0:
        return traj
    Nph = traj["gait_pattern"].shape[1]
    d = traj["c"].shape[1]
    k0 = shift * knots_per_phase
    tang = terrain_frame(slope_rad, d, np)[0][0]
    N = Nph * knots_per_phase
    out = dict(traj)
    for key in ("c", "c_dot", "Theta", "Theta_dot", "p"):
        a = np.asarray(traj[key])[:N]
        b = np.concatenate([a[k0:], a[:k0]], axis=0)
        if key in ("c", "p"):  # positions after the wrap advance by one stride
            adv = v * T * tang
            b = b.copy()
            if key == "c":
                b[N - k0:] += adv
            else:
                b[N - k0:] += adv[None, :]
        end = b[:1].copy()
        if key in ("c", "p"):
            end = end + (v * T * tang if key == "c" else v * T * tang[None, :])
        out[key] = np.concatenate([b, end], axis=0)
        if key in ("c", "p"):  # re-gauge: tangential CoM position starts at 0
            pass
    for key in ("p_dot", "f"):
        a = np.asarray(traj[key])
        out[key] = np.concatenate([a[k0:], a[:k0]], axis=0)
    out["gait_pattern"] = np.roll(traj["gait_pattern"], -shift, axis=1)
    out["phase_durations"] = np.roll(traj["phase_durations"], -shift)
    out["phase_fractions"] = np.roll(np.asarray(traj["phase_durations"]) / T, -shift)
    s0 = tang @ out["c"][0]
    out["c"] = out["c"] - s0 * tang
    out["p"] = out["p"] - s0 * tang
    return out


def align_to(traj: dict, target_pattern, knots_per_phase, v, T, slope_rad, mirror=False):
    """Cyclically shift `traj` so its gait pattern equals target_pattern (None if impossible)."""
    G = np.asarray(traj["gait_pattern"])
    for s in range(G.shape[1]):
        if np.array_equal(np.roll(G, -s, axis=1), target_pattern):
            return shift_trajectory(traj, s, knots_per_phase, v, T, slope_rad)
    return None


def normalise(traj: dict, model, v: float, T: float, slope_rad: float) -> dict:
    d = model.dim
    B = _frame(slope_rad, d)
    N = traj["f"].shape[0]
    s = np.asarray(traj["phase_durations"]) / T
    Nk = N // len(s)
    t = np.concatenate([[0.0], np.cumsum(np.repeat(s / Nk, Nk))])  # normalised time in [0, 1]
    prog = v * T * t  # nominal tangential progression
    c = traj["c"] @ B.T
    c[:, 0] -= prog
    p = np.einsum("ij,klj->kli", B, traj["p"]) - (traj["c"] @ B.T)[:, None, :]
    cd = traj["c_dot"] @ B.T
    cd[:, 0] -= v
    pd = np.einsum("ij,klj->kli", B, traj["p_dot"])
    f = np.einsum("ij,klj->kli", B, traj["f"]) / (model.mass * model.g)
    theta = np.asarray(traj["Theta"], float).copy()
    if d == 2:
        theta[:, 0] -= slope_rad
    else:
        theta[:, 1] += slope_rad
    return {"c": c, "c_dot": cd, "Theta": theta, "Theta_dot": np.asarray(traj["Theta_dot"]),
            "p": p, "p_dot": pd, "f": f, "phase_fractions": s}


def denormalise(nt: dict, model, v: float, T: float, slope_rad: float) -> dict:
    d = model.dim
    B = _frame(slope_rad, d)
    s = np.asarray(nt["phase_fractions"], float)
    s = s / s.sum()
    N = nt["f"].shape[0]
    Nk = N // len(s)
    t = np.concatenate([[0.0], np.cumsum(np.repeat(s / Nk, Nk))])
    c_t = np.asarray(nt["c"], float).copy()
    c_t[:, 0] += v * T * t
    c = c_t @ B
    p = np.einsum("kli,ij->klj", np.asarray(nt["p"]) + c_t[:, None, :], B)
    cd_t = np.asarray(nt["c_dot"], float).copy()
    cd_t[:, 0] += v
    theta = np.asarray(nt["Theta"], float).copy()
    if d == 2:
        theta[:, 0] += slope_rad
    else:
        theta[:, 1] -= slope_rad
    return {"c": c, "c_dot": cd_t @ B, "Theta": theta, "Theta_dot": np.asarray(nt["Theta_dot"]),
            "p": p, "p_dot": np.einsum("kli,ij->klj", np.asarray(nt["p_dot"]), B),
            "f": np.einsum("kli,ij->klj", np.asarray(nt["f"]), B) * model.mass * model.g,
            "phase_fractions": s}


NT_FIELDS = ("c", "c_dot", "Theta", "Theta_dot", "p", "p_dot", "f", "phase_fractions")


def mean_trajectories(samples: list, model, knots_per_phase: int) -> dict:
    """samples: dicts with keys traj, v, T, slope_rad (optimal solutions of the MINLP).

    Returns {gait_key: {"gait_pattern": canonical matrix, "n": count, <NT_FIELDS>: mean arrays}}.
    Samples whose pattern is a 4-phase representative of the gait are aligned to the most frequent
    4-phase rotation in the region (so the knot-wise mean is meaningful).
    """
    mirror = model.n_legs == 4
    groups: dict = {}
    for smp in samples:
        key = pattern_key(smp["traj"]["gait_pattern"], mirror=mirror)
        groups.setdefault(key, []).append(smp)
    out = {}
    for key, group in groups.items():
        # the region's 4-phase representative: the most frequent canonical 4-phase pattern
        reps = {}
        for smp in group:
            rk = tuple(canonical(smp["traj"]["gait_pattern"]).ravel())
            reps[rk] = reps.get(rk, 0) + 1
        rep_flat = max(reps, key=reps.get)
        G0 = np.array(rep_flat, int).reshape(np.asarray(group[0]["traj"]["gait_pattern"]).shape)
        normed = []
        for smp in group:
            al = align_to(smp["traj"], G0, knots_per_phase, smp["v"], smp["T"], smp["slope_rad"])
            if al is None:
                continue
            normed.append(normalise(al, model, smp["v"], smp["T"], smp["slope_rad"]))
        if not normed:
            continue
        mean = {k: np.mean([nt[k] for nt in normed], axis=0) for k in NT_FIELDS}
        mean["gait_pattern"] = G0
        mean["n"] = len(normed)
        out[key] = mean
    return out


def export_mean_trajectories(means: dict, path) -> None:
    """npz without pickle: '<i>/<field>' arrays plus a JSON index in 'index'."""
    import json
    arrays, index = {}, []
    for i, (key, m) in enumerate(sorted(means.items())):
        index.append({"i": i, "gait_key": key, "n": int(m["n"])})
        arrays[f"{i}/gait_pattern"] = np.asarray(m["gait_pattern"], int)
        for k in NT_FIELDS:
            arrays[f"{i}/{k}"] = np.asarray(m[k], float)
    arrays["index"] = np.frombuffer(json.dumps(index).encode(), dtype=np.uint8)
    np.savez(path, **arrays)


def load_mean_trajectories(path) -> dict:
    import json
    with np.load(path, allow_pickle=False) as z:
        index = json.loads(bytes(z["index"]).decode())
        out = {}
        for e in index:
            i = e["i"]
            m = {k: z[f"{i}/{k}"] for k in NT_FIELDS}
            m["gait_pattern"] = z[f"{i}/gait_pattern"]
            m["n"] = e["n"]
            out[e["gait_key"]] = m
    return out


# ------------------------------------------------------------------------------------------
# warm-started fixed-gait TO (ch. 9.4.3)


@dataclass
class WarmTOResult:
    init: str  # "random" | "mean"
    success: bool
    cost: float
    wall_time: float
    iterations: int
    gait_pattern: np.ndarray
    trajectory: dict
    status: str


def warm_start_guess(prob, mean: dict, v, T, slope_rad) -> np.ndarray:
    tr = denormalise(mean, prob.model, v, T, slope_rad)
    return np.clip(prob.pack(tr), prob.lbx, prob.ubx)


WARM_IPOPT = {"warm_start_init_point": "yes", "mu_init": 1e-2, "warm_start_bound_push": 1e-6,
              "warm_start_mult_bound_push": 1e-6, "warm_start_slack_bound_push": 1e-6}


def fixed_gait_to(model, objective: str, v: float, T: float, slope_rad: float, gait_pattern,
                  init: str = "random", mean: dict | None = None, rng=None,
                  cfg: GaitFormulationConfig | None = None, warm_ipopt: bool = False,
                  spread: str = "bounds") -> WarmTOResult:
    """The TO with the gait pattern fixed, initialised randomly or from the region's mean."""
    cfg = cfg or GaitFormulationConfig()
    if init == "mean":
        if mean is None:
            raise ValueError("init='mean' needs the gait region's mean trajectory")
        G = np.asarray(mean["gait_pattern"], int)
        opts = {"ipopt": dict(WARM_IPOPT)} if warm_ipopt else None
        prob = cached_problem(model, objective, "fixed", cfg, opts)
        x0 = warm_start_guess(prob, mean, v, T, slope_rad)
    else:
        G = np.asarray(gait_pattern, int)
        prob = cached_problem(model, objective, "fixed", cfg)
        x0 = random_initial_guess(prob, v, T, slope_rad, rng or np.random.default_rng(0), spread=spread)
    res = solve(prob, v, T, slope_rad, x0, gait_pattern=G)
    return WarmTOResult(init=init, success=res.success, cost=res.cost, wall_time=res.wall_time,
                        iterations=res.iterations, gait_pattern=G, trajectory=res.trajectory,
                        status=res.status)
