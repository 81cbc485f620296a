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

Two warm starts are offered per gait region:
  * "mean" (thesis ch. 9.4.3): the region's mean normalised trajectory, primal only;
  * "knn": the inverse-distance weighted mean of the k training solutions of the region nearest
    to the task in (v, T) (inputs standardised by the region's spread), primal and dual: every
    training solution is re-solved once with the region's fixed-gait NLP (warm, a few iterations)
    so that its constraint / bound multipliers share one layout, and IPOPT starts from the
    weighted multipliers (warm_start_init_point, small mu_init).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.formulations.gait import (GaitFormulationConfig, cached_gait_nlp,
                                        cached_problem, random_initial_guess, solve,
                                        terrain_frame)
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


def mean_trajectories(samples: list, model, knots_per_phase: int, objective: str | None = None,
                      cfg: GaitFormulationConfig | None = None) -> dict:
    """samples: dicts with keys traj, v, T, slope_rad (optimal solutions of the MINLP).

    Returns {gait_key: {"gait_pattern": canonical matrix, "n": count, <NT_FIELDS>: mean arrays}}.
    Samples whose pattern is a 4-phase representative of the gait are aligned to the most frequent
    4-phase rotation in the region (so the knot-wise mean is meaningful).
    With `objective` (and the formulation `cfg`), each region also gets the k-NN warm-start data:
    "X" (n, 2) task descriptors (v, T), "samples" {field: (n, ...)} normalised trajectories,
    "lam_g" / "lam_x" (n, ...) multipliers of the region's fixed-gait NLP (see module doc).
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
        normed, aligned = [], []
        for smp in group:
            al = align_to(smp["traj"], G0, knots_per_phase, smp["v"], smp["T"], smp["slope_rad"])
            if al is None:
                continue
            normed.append(normalise(al, model, smp["v"], smp["T"], smp["slope_rad"]))
            aligned.append((smp, al))
        if not normed:
            continue
        mean = {k: np.mean([nt[k] for nt in normed], axis=0) for k in NT_FIELDS}
        mean["gait_pattern"] = G0
        mean["n"] = len(normed)
        if objective is not None:
            knn = knn_region_data(aligned, G0, model, objective, cfg or GaitFormulationConfig(
                knots_per_phase=knots_per_phase, n_phases=G0.shape[1]))
            if knn is not None:
                mean.update(knn)
        out[key] = mean
    return out


def knn_region_data(aligned, G0, model, objective, cfg):
    """Re-solve each aligned training solution with the region's NLP: primal-dual in one layout."""
    prob = cached_gait_nlp(model, objective, G0, cfg)
    X, nts, lg, lx = [], [], [], []
    for smp, al in aligned:
        v, T, sl = smp["v"], smp["T"], smp["slope_rad"]
        r = solve(prob, v, T, sl, prob.pack(al, sl), gait_pattern=G0)
        if not r.success or r.cost > smp.get("cost", np.inf) * (1 + 1e-3) + 1e-9:
            continue  # keep only re-solves that stay at the training optimum
        X.append([v, T])
        nts.append(normalise(r.trajectory, model, v, T, sl))
        lg.append(r.lam_g)
        lx.append(r.lam_x)
    if not X:
        return None
    return {"X": np.asarray(X, float),
            "samples": {k: np.stack([nt[k] for nt in nts]) for k in NT_FIELDS},
            "lam_g": np.stack(lg), "lam_x": np.stack(lx)}


def knn_warm_start(region: dict, v: float, T: float, k: int = 3):
    """Inverse-distance weighted mean of the k nearest training solutions of the region in
    standardised (v, T): (normalised trajectory, lam_g, lam_x, indices, weights)."""
    X = np.asarray(region["X"], float)
    scale = X.std(axis=0)
    scale = np.where(scale > 1e-9, scale, 1.0)
    dist = np.linalg.norm((X - [v, T]) / scale, axis=1)
    idx = np.argsort(dist)[:max(1, min(k, len(X)))]
    w = 1.0 / (dist[idx] + 1e-3)
    w = w / w.sum()
    S = region["samples"]
    nt = {f: np.tensordot(w, np.asarray(S[f])[idx], axes=1) for f in NT_FIELDS}
    lam_g = np.tensordot(w, np.asarray(region["lam_g"])[idx], axes=1)
    lam_x = np.tensordot(w, np.asarray(region["lam_x"])[idx], axes=1)
    return nt, lam_g, lam_x, idx, w


KNN_FIELDS = ("X", "lam_g", "lam_x")


def export_mean_trajectories(means: dict, path) -> None:
    """npz without pickle: '<i>/<field>' arrays plus a JSON index in 'index'; regions with k-NN
    data also hold '<i>/X' (v [m/s], T [s]), '<i>/lam_g', '<i>/lam_x', '<i>/is_training' (1: a
    training solution, 0: added by densify_knn_regions) and '<i>/samples/<field>'."""
    import json
    arrays, index = {}, []
    for i, (key, m) in enumerate(sorted(means.items())):
        has_knn = "X" in m
        index.append({"i": i, "gait_key": key, "n": int(m["n"]), "knn": has_knn})
        arrays[f"{i}/gait_pattern"] = np.asarray(m["gait_pattern"], int)
        for k in NT_FIELDS:
            arrays[f"{i}/{k}"] = np.asarray(m[k], float)
        if has_knn:
            for k in KNN_FIELDS:
                arrays[f"{i}/{k}"] = np.asarray(m[k], float)
            arrays[f"{i}/is_training"] = np.asarray(m.get("is_training", np.ones(len(m["X"]))), float)
            for k in NT_FIELDS:
                arrays[f"{i}/samples/{k}"] = np.asarray(m["samples"][k], float)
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
            if e.get("knn"):
                for k in KNN_FIELDS:
                    m[k] = z[f"{i}/{k}"]
                # 1: a training solution, 0: added by densify_knn_regions (releases before it: all 1)
                m["is_training"] = z[f"{i}/is_training"] if f"{i}/is_training" in z.files else np.ones(len(m["X"]))
                m["samples"] = {k: z[f"{i}/samples/{k}"] for k in NT_FIELDS}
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
    lam_g: np.ndarray | None = None  # the solve's multipliers (densify_knn_regions stores them)
    lam_x: np.ndarray | None = None


def warm_start_guess(prob, mean: dict, v, T, slope_rad) -> np.ndarray:
    tr = denormalise(mean, prob.model, v, T, slope_rad)
    return np.clip(prob.pack(tr, slope_rad), prob.lbx, prob.ubx)


# primal-dual warm start (init "knn"): start at the interpolated multipliers with a small barrier
# parameter. Measured on 6 interpolated tasks each (reduced NLP, tol 1e-6), median iterations:
# half-cheetah gallop J1 16 (primal mean, default options) -> 7, J2 30 -> 8, ANYmal J3 16 -> 5;
# every solve at the reference cost. (With mu_init 1e-2 the duals are discarded: 24-35 iterations.)
WARM_IPOPT = {"warm_start_init_point": "yes", "mu_strategy": "monotone", "mu_init": 1e-8,
              "warm_start_bound_push": 1e-6, "warm_start_mult_bound_push": 1e-6,
              "warm_start_slack_bound_push": 1e-6}
INITS = ("random", "mean", "knn")


def fixed_gait_nlp(model, objective: str, gait_pattern, cfg: GaitFormulationConfig, init: str):
    """The (per-process cached) reduced NLP that fixed_gait_to solves for this pattern and init:
    "knn" re-solves with IPOPT's warm-start options (WARM_IPOPT), the other inits without. Building
    it takes ~1 s for ANYmal; Planner.warm_up builds every published region's ahead of queries."""
    return cached_gait_nlp(model, objective, gait_pattern, cfg, {"ipopt": dict(WARM_IPOPT)} if init == "knn" else None)


def fixed_gait_to(model, objective: str, v: float, T: float, slope_rad: float, gait_pattern,
                  init: str = "random", mean: dict | None = None, rng=None,
                  cfg: GaitFormulationConfig | None = None, spread: str = "bounds",
                  k: int = 3, nlp: str = "reduced") -> WarmTOResult:
    """The TO with the gait pattern fixed (ch. 9.4.3), initialised
    * "random": uniformly within the variable bounds (spread="bounds"; positions within the
      stride +- 1 m) or in a box around the task's motion (spread="task");
    * "mean": from the gait region's mean trajectory (`mean`, thesis);
    * "knn": from the k nearest training solutions of the region, primal and dual.
    nlp="reduced" (default) solves the NLP specialised to the pattern (gait.build_gait_nlp);
    nlp="full" the full transcription with the pattern imposed through bounds (for comparison).
    """
    cfg = cfg or GaitFormulationConfig()
    if init not in INITS:
        raise ValueError(f"fixed-gait TO init: got {init!r}; allowed: {list(INITS)}")
    if nlp not in ("reduced", "full"):
        raise ValueError(f"fixed-gait TO nlp: got {nlp!r}; allowed: ['reduced', 'full']")
    if init in ("mean", "knn"):
        if mean is None:
            raise ValueError(f"init={init!r} needs the gait region's warm-start data (`mean`)")
        G = np.asarray(mean["gait_pattern"], int)
    else:
        G = np.asarray(gait_pattern, int)
    kw = {}
    if init == "knn":
        if "X" not in mean:
            raise ValueError("init='knn' needs a region with k-NN data (mean_trajectories(..., objective=))")
        if nlp != "reduced":
            raise ValueError("init='knn' carries the reduced NLP's multipliers: use nlp='reduced'")
        nt, lam_g, lam_x, _, _ = knn_warm_start(mean, v, T, k)
        kw = dict(lam_g0=lam_g, lam_x0=lam_x)
    prob = fixed_gait_nlp(model, objective, G, cfg, init) if nlp == "reduced" else \
        cached_problem(model, objective, "fixed", cfg)
    if init == "knn":
        x0 = warm_start_guess(prob, dict(nt, gait_pattern=G), v, T, slope_rad)
    elif init == "mean":
        x0 = warm_start_guess(prob, mean, v, T, slope_rad)
    else:
        x0 = random_initial_guess(prob, v, T, slope_rad, rng or np.random.default_rng(0), spread=spread)
    if nlp == "full" and init != "random":
        lbx, ubx, _, _ = prob.bounds_for_gait(G, slope_rad)
        x0 = np.clip(x0, lbx, ubx)
    res = solve(prob, v, T, slope_rad, x0, gait_pattern=G, **kw)
    return WarmTOResult(init=init, success=res.success, cost=res.cost, wall_time=res.wall_time,
                        iterations=res.iterations, gait_pattern=G, trajectory=res.trajectory,
                        status=res.status, lam_g=res.lam_g, lam_x=res.lam_x)


def verified(w: WarmTOResult, model, objective: str, v: float, T: float, slope_rad: float,
             cfg: GaitFormulationConfig, tol: float) -> bool:
    """A fixed-gait TO result that succeeded and passes the independent gait verifier
    (dynamics, bounds, phase durations and its reported cost; pipeline.gait.verify)."""
    from pipeline.gait.verify import CostWeights, verify_gait_trajectory

    return bool(w.success and verify_gait_trajectory(
        w.trajectory, model, v, T, slope_rad, cfg.knots_per_phase, tol=tol,
        min_phase_fraction=cfg.min_phase_fraction, objective=objective, reported_cost=w.cost,
        weights=CostWeights.of(cfg))["ok"])


def densify_knn_regions(means: dict, predict, points, model, objective: str, slope_rad: float,
                        cfg: GaitFormulationConfig, verify_tol: float, k: int = 3) -> dict:
    """Ours: more k-NN warm-start data than the training solutions. At each (v, T) of
    `points` the map's gait (`predict`: (n, 2) -> gait keys) is solved by the k-NN warm-started
    fixed-gait TO of that gait's region (what the planner runs online), verified independently
    (pipeline.gait.verify), and added to the region's k-NN data; the region's mean trajectory
    (thesis) and its `n` stay the training solutions'. Points nearest the data come first, so each
    solve starts from close neighbours. A region's "is_training" marks which rows are training
    solutions. Modifies `means` in place; returns counts and the solves' iterations."""
    pts = np.asarray(points, float).reshape(-1, 2)
    regions = {key: m for key, m in means.items() if "X" in m}
    for m in regions.values():
        m.setdefault("is_training", np.ones(len(m["X"])))
    rep = {"points": len(pts), "added": 0, "not_verified": 0, "no_region": 0, "iterations": []}
    if not regions or not len(pts):
        return rep
    X_all = np.vstack([m["X"] for m in regions.values()])
    scale = np.where(np.ptp(X_all, axis=0) > 1e-9, np.ptp(X_all, axis=0), 1.0)
    order = np.argsort([np.min(np.linalg.norm((X_all - x) / scale, axis=1)) for x in pts], kind="stable")
    keys = predict(pts)
    for i in order:
        v, T = float(pts[i, 0]), float(pts[i, 1])
        m = regions.get(keys[i])
        if m is None:
            rep["no_region"] += 1
            continue
        w = fixed_gait_to(model, objective, v, T, slope_rad, None, "knn", mean=m, cfg=cfg, k=k)
        if not verified(w, model, objective, v, T, slope_rad, cfg, verify_tol):
            rep["not_verified"] += 1
            continue
        nt = normalise(w.trajectory, model, v, T, slope_rad)
        m["X"] = np.vstack([m["X"], [[v, T]]])
        m["samples"] = {f: np.concatenate([m["samples"][f], np.asarray(nt[f])[None]]) for f in NT_FIELDS}
        m["lam_g"] = np.vstack([m["lam_g"], np.asarray(w.lam_g, float).reshape(1, -1)])
        m["lam_x"] = np.vstack([m["lam_x"], np.asarray(w.lam_x, float).reshape(1, -1)])
        m["is_training"] = np.append(m["is_training"], 0.0)
        rep["added"] += 1
        rep["iterations"].append(int(w.iterations))
    return rep
