"""Reachability polytopes from sampled Talos standing configurations (thesis ch. 4.3 assumption 6,
Fig. 13; eq. 15-16; docs/thesis-reference.md, Kinematic polytopes).

Sampling: the base is upright at the origin, hip yaw is 0 (footstep yaw is zero, ch. 4.4.1), hip
roll / hip pitch / knee are uniform within the URDF limits and the ankle is solved so that the sole
is flat (ankle pitch = -(hip pitch + knee), ankle roll = -hip roll; a configuration whose ankle
angles leave the limits is rejected, and flatness is checked on the forward kinematics). For each
sample we record the CoM in both sole frames and each sole in the other's frame, keep the samples
with feet >= `min_lateral` apart laterally, <= `max_forward` apart forward and CoM >= `min_com_height`
above both soles, and take convex hulls.

A hull of thousands of samples has hundreds of triangular facets; every facet is one inequality at
every knot of the TO, so the hull is reduced to at most `max_facets` inequalities by keeping
well-spread facet normals (farthest-point selection weighted by facet area) with their offsets set
to the support value of the samples: the result is an outer approximation that still contains every
sample (exact hull when max_facets >= number of merged facets).
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull

from pipeline.checks import check_range

POLYTOPE_NAMES = ("com_in_left", "com_in_right", "right_in_left", "left_in_right")



# table layout of KinematicPolytopes.to_rows(): one row per inequality a.x <= b; built on first
# use (module __getattr__) so that the slim planner imports the polytopes without pyarrow
def __getattr__(name):
    if name == "POLYTOPE_SCHEMA":
        import pyarrow as pa

        globals()[name] = pa.schema([("polytope", pa.string()), ("row", pa.int32()),
                                     ("a", pa.list_(pa.float64(), 3)), ("b", pa.float64())])
        return globals()[name]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


@dataclass
class KinematicsConfig:
    """Config group `kinematics/` (docs/thesis-reference.md, Kinematic polytopes)."""

    n_samples: int = 18000  # accepted samples (authors: ~18 000; smoke: a few thousand)
    min_lateral: float = 0.18  # feet at least this far apart laterally
    max_forward: float = 0.35  # |forward offset| of one foot in the other's frame
    min_com_height: float = 0.3  # CoM above each sole
    max_facets_com: int = 24  # inequalities per CoM polytope
    max_facets_foot: int = 16  # inequalities per relative-foot polytope
    max_tries_factor: int = 50  # give up after n_samples * factor draws
    foot_margin: float = 0.0  # relative-footstep polytopes (eq. 15) shrunk by this on every facet
    #   (the authors' code: a "0.05 m side margin"; 0.05 on every facet makes the first step infeasible from
    #   feet 0.2 m apart, see README; off by default)

    def __post_init__(self):
        check_range("kinematics.n_samples", self.n_samples, lo=50)
        check_range("kinematics.min_lateral", self.min_lateral, lo=0.0, hi=1.0)
        check_range("kinematics.max_forward", self.max_forward, lo=0.01, hi=2.0)
        check_range("kinematics.min_com_height", self.min_com_height, lo=0.0, hi=1.5)
        check_range("kinematics.max_facets_com", self.max_facets_com, lo=4)
        check_range("kinematics.max_facets_foot", self.max_facets_foot, lo=4)
        check_range("kinematics.max_tries_factor", self.max_tries_factor, lo=1)
        check_range("kinematics.foot_margin", self.foot_margin, lo=0.0, hi=0.2)


@dataclass(frozen=True)
class Polytope:
    """{x : A x <= b}, x expressed in a contact (sole) frame: x = R^T (c - p) (eq. 15-16)."""

    A: np.ndarray  # (m, 3), unit rows
    b: np.ndarray  # (m,)
    name: str = ""

    def violation(self, x: np.ndarray) -> np.ndarray:
        """max_i (A x - b)_i for each row of x (N, 3) -> (N,); <= 0 inside."""
        x = np.atleast_2d(x)
        return (x @ self.A.T - self.b).max(axis=1)

    def contains(self, x: np.ndarray, tol: float = 1e-9) -> np.ndarray:
        return self.violation(x) <= tol

    def vertices(self) -> np.ndarray:
        """Vertices of the (bounded) polytope, for plotting."""
        from scipy.spatial import HalfspaceIntersection
        interior = self.chebyshev_center()
        hs = HalfspaceIntersection(np.hstack([self.A, -self.b[:, None]]), interior)
        return hs.intersections

    def chebyshev_center(self) -> np.ndarray:
        from scipy.optimize import linprog
        norms = np.linalg.norm(self.A, axis=1)
        res = linprog(np.r_[0, 0, 0, -1.0], A_ub=np.hstack([self.A, norms[:, None]]), b_ub=self.b,
                      bounds=[(None, None)] * 3 + [(0, None)])
        return res.x[:3]


def project_com(c, feet: dict, polytopes: "KinematicPolytopes", margin: float = 0.0):
    """The CoM nearest to `c` (world, m) that the CoM polytope of every foot in `feet` (side ->
    (position, patch rotation); eq. 16, K R^T (c - p) <= k) holds at least `margin` inside, and the
    distance moved. A measured CoM a few mm outside a polytope makes every cycle NLP infeasible
    from its first knot on; `c` itself (distance 0) when it holds the margin already (a CoM inside
    but nearer a facet than `margin` is moved too)."""
    from scipy.optimize import minimize

    c = np.asarray(c, float)
    G = np.vstack([polytopes.com(s).A @ np.asarray(R).T for s, (p, R) in feet.items()])
    h = np.concatenate([polytopes.com(s).b - margin + polytopes.com(s).A @ np.asarray(R).T @ np.asarray(p, float)
                        for s, (p, R) in feet.items()])
    if (G @ c - h).max() <= 0:
        return c.copy(), 0.0
    res = minimize(lambda z: float((z - c) @ (z - c)), c, jac=lambda z: 2 * (z - c), method="SLSQP",
                   constraints=[{"type": "ineq", "fun": lambda z: h - G @ z, "jac": lambda z: -G}],
                   options={"ftol": 1e-12, "maxiter": 100})
    z = np.asarray(res.x, float)
    if not res.success or (G @ z - h).max() > 1e-7:
        return c.copy(), float("inf")  # no point holds the margin in every polytope
    return z, float(np.linalg.norm(z - c))


@dataclass(frozen=True)
class KinematicPolytopes:
    """The four polytopes of thesis Fig. 13: CoM in the left / right sole frame (eq. 16), the right
    sole in the left sole frame and the left sole in the right sole frame (eq. 15)."""

    com_in_left: Polytope
    com_in_right: Polytope
    right_in_left: Polytope
    left_in_right: Polytope

    def com(self, side: str) -> Polytope:
        return self.com_in_left if side == "L" else self.com_in_right

    def foot(self, moving: str) -> Polytope:
        """Polytope of foot `moving` in the other foot's frame."""
        return self.right_in_left if moving == "R" else self.left_in_right

    def to_arrays(self) -> dict[str, np.ndarray]:
        out = {}
        for n in POLYTOPE_NAMES:
            P = getattr(self, n)
            out[f"{n}_A"], out[f"{n}_b"] = P.A, P.b
        return out

    @classmethod
    def from_arrays(cls, arrays) -> "KinematicPolytopes":
        return cls(**{n: Polytope(np.asarray(arrays[f"{n}_A"], float), np.asarray(arrays[f"{n}_b"], float), n)
                      for n in POLYTOPE_NAMES})

    def save(self, path) -> None:
        np.savez(path, **self.to_arrays())

    @classmethod
    def load(cls, path) -> "KinematicPolytopes":
        with np.load(path) as z:
            return cls.from_arrays(dict(z))

    def to_rows(self) -> list[dict]:
        """One row per inequality (for a parquet table)."""
        rows = []
        for n in POLYTOPE_NAMES:
            P = getattr(self, n)
            for i in range(len(P.b)):
                rows.append({"polytope": n, "row": i, "a": P.A[i].tolist(), "b": float(P.b[i])})
        return rows

    @classmethod
    def from_rows(cls, rows) -> "KinematicPolytopes":
        by = {n: [] for n in POLYTOPE_NAMES}
        for r in rows:
            by[r["polytope"]].append((int(r["row"]), r["a"], r["b"]))
        ps = {}
        for n, lst in by.items():
            lst.sort()
            ps[n] = Polytope(np.array([a for _, a, _ in lst], float), np.array([b for *_, b in lst], float), n)
        return cls(**ps)


def _yaw_and_ankle(R_s: np.ndarray, hip_roll: float, pitch_sum: float):
    """(hip yaw, ankle pitch, ankle roll) that give the sole the orientation R_s under an upright
    base, for the sampled hip roll and hip pitch + knee `pitch_sum`; None if none exists.

    Talos' leg: R_sole = Rz(q1) Rx(q2) Ry(q3 + q4 + q5) Rx(q6). Rx(q6) keeps the sole's x axis u,
    so u = Rz(q1) Rx(q2) Ry(theta) e_x fixes theta (its z component: -sin(theta) cos(q2) = u_z)
    and then q1 (its heading); q6 is what is left. With R_s = I: q1 = 0, q5 = -(q3 + q4),
    q6 = -q2 (the flat-sole sampler)."""
    u = R_s[:, 0]
    c2 = np.cos(hip_roll)
    st = -u[2] / c2
    if abs(st) > 1.0:
        return None
    theta = float(np.arcsin(st))
    wx, wy = np.cos(theta), st * np.sin(hip_roll)
    q1 = float(np.arctan2(u[1], u[0]) - np.arctan2(wy, wx))
    cz, sz, cx, sx, cy, sy = np.cos(q1), np.sin(q1), c2, np.sin(hip_roll), np.cos(theta), st
    Rz = np.array([[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]])
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, cx, -sx], [0.0, sx, cx]])
    Ry = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
    M = (Rz @ Rx @ Ry).T @ R_s
    q6 = float(np.arctan2(M[2, 1], M[2, 2]))
    return q1, theta - pitch_sum, q6


def sample_standing_configurations(cfg: KinematicsConfig, rng: np.random.Generator,
                                   sole_rotation: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Accepted samples: dict of (N, 3) arrays named as POLYTOPE_NAMES.

    `sole_rotation` (ours; None: the thesis's flat soles): both soles at this orientation (a
    patch's rotation) under the upright base; hip yaw, ankle pitch and ankle roll are solved for
    it (`_yaw_and_ankle`) and must lie within the limits, and the samples are expressed in the
    tilted sole frames (x = R^T (c - p), as the TO applies them)."""
    import pinocchio as pin

    from pipeline.robots.talos import load_talos_pinocchio

    model, _ = load_talos_pinocchio()
    data = model.createData()
    fl, fr = model.getFrameId("left_sole_link"), model.getFrameId("right_sole_link")
    leg = {}
    for side in ("left", "right"):
        idx = []
        for j in range(1, 7):
            jid = model.getJointId(f"leg_{side}_{j}_joint")
            idx.append(model.joints[jid].idx_q)
        leg[side] = np.array(idx)
    lo, hi = model.lowerPositionLimit, model.upperPositionLimit
    q0 = pin.neutral(model)
    R_s = None if sole_rotation is None else np.asarray(sole_rotation, float)
    R_target = np.eye(3) if R_s is None else R_s
    out = {n: [] for n in POLYTOPE_NAMES}
    n_acc, n_try = 0, 0
    max_tries = cfg.n_samples * cfg.max_tries_factor
    while n_acc < cfg.n_samples and n_try < max_tries:
        n_try += 1
        q = q0.copy()
        ok = True
        for side in ("left", "right"):
            i = leg[side]
            q[i[0]] = 0.0  # hip yaw: footstep yaw is zero (ch. 4.4.1)
            for j in (1, 2, 3):  # hip roll, hip pitch, knee
                q[i[j]] = rng.uniform(lo[i[j]], hi[i[j]])
            if R_s is None:
                q[i[4]] = -(q[i[2]] + q[i[3]])  # ankle pitch: sole parallel to the ground
                q[i[5]] = -q[i[1]]  # ankle roll
            else:
                sol = _yaw_and_ankle(R_s, q[i[1]], q[i[2]] + q[i[3]])
                if sol is None:
                    ok = False
                    break
                q[i[0]], q[i[4]], q[i[5]] = sol
            if not all(lo[i[k]] <= q[i[k]] <= hi[i[k]] for k in (0, 4, 5)):
                ok = False
        if not ok:
            continue
        pin.framesForwardKinematics(model, data, q)
        ML, MR = data.oMf[fl], data.oMf[fr]
        if (np.abs(ML.rotation - R_target).max() > 1e-6 or np.abs(MR.rotation - R_target).max() > 1e-6):
            continue  # the sole orientation did not hold (should not happen)
        pL, pR = ML.translation.copy(), MR.translation.copy()
        c = pin.centerOfMass(model, data, q, False)
        d = pR - pL
        if -d[1] < cfg.min_lateral or abs(d[0]) > cfg.max_forward:
            continue
        if c[2] - pL[2] < cfg.min_com_height or c[2] - pR[2] < cfg.min_com_height:
            continue
        out["com_in_left"].append(R_target.T @ (c - pL))
        out["com_in_right"].append(R_target.T @ (c - pR))
        out["right_in_left"].append(R_target.T @ (pR - pL))
        out["left_in_right"].append(R_target.T @ (pL - pR))
        n_acc += 1
    if n_acc < 10:
        raise RuntimeError(f"only {n_acc} admissible configurations in {n_try} draws")
    return {n: np.array(v) for n, v in out.items()}


def hull_polytope(points: np.ndarray, max_facets: int, name: str = "") -> Polytope:
    """Convex hull of `points` as A x <= b, reduced to <= max_facets rows (outer approximation
    containing every point; see module docstring)."""
    hull = ConvexHull(points)
    normals = hull.equations[:, :3]  # offsets are recomputed from the samples below
    # facet areas, to weight the choice of normals
    tri = points[hull.simplices]
    areas = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    # merge (nearly) coplanar triangles
    uniq, area_u = [], []
    for n, a in sorted(zip(normals, areas), key=lambda t: -t[1]):
        for k, u in enumerate(uniq):
            if u @ n > 1 - 1e-6:
                area_u[k] += a
                break
        else:
            uniq.append(n)
            area_u.append(a)
    U, W = np.array(uniq), np.array(area_u)
    if len(U) > max_facets:
        chosen = [int(np.argmax(W))]
        dmin = 1 - U @ U[chosen[0]]
        while len(chosen) < max_facets:
            k = int(np.argmax(dmin * np.sqrt(W)))
            chosen.append(k)
            dmin = np.minimum(dmin, 1 - U @ U[k])
        U = U[chosen]
    V = points[hull.vertices]
    b = (V @ U.T).max(axis=0)  # support values: every sample satisfies U x <= b
    return Polytope(A=U, b=b, name=name)


def compute_polytopes(cfg: KinematicsConfig, rng: np.random.Generator, sole_rotation: np.ndarray | None = None):
    """Sample, hull, reduce. Returns (KinematicPolytopes, samples dict). `sole_rotation`: see
    sample_standing_configurations (ours; None: flat soles)."""
    samples = sample_standing_configurations(cfg, rng, sole_rotation)
    ps = {}
    for n in POLYTOPE_NAMES:
        m = cfg.max_facets_com if n.startswith("com") else cfg.max_facets_foot
        ps[n] = hull_polytope(samples[n], m, n)
        if not n.startswith("com") and cfg.foot_margin > 0:  # unit facet normals: shift b inwards
            ps[n] = Polytope(A=ps[n].A, b=ps[n].b - cfg.foot_margin * np.linalg.norm(ps[n].A, axis=1), name=n)
    return KinematicPolytopes(**ps), samples


@functools.lru_cache(maxsize=4)
def default_polytopes(n_samples: int = 3000, seed: int = 0, foot_margin: float = 0.0) -> KinematicPolytopes:
    """A small, deterministic set from the URDF (a second or two): tests and fallback."""
    cfg = KinematicsConfig(n_samples=n_samples, foot_margin=foot_margin)
    return compute_polytopes(cfg, np.random.default_rng(seed))[0]


def plot_polytopes(polytopes: KinematicPolytopes, samples: dict, path, max_points: int = 3000) -> None:
    """Figure: the four hulls (edges of the reduced polytopes) with the samples, three projections."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from scipy.spatial import ConvexHull as CH

    fig, axes = plt.subplots(4, 3, figsize=(12, 14))
    for r, n in enumerate(POLYTOPE_NAMES):
        P = getattr(polytopes, n)
        S = samples[n][:max_points]
        V = P.vertices()
        for c, (i, j) in enumerate(((0, 1), (0, 2), (1, 2))):
            ax = axes[r, c]
            ax.scatter(S[:, i], S[:, j], s=1, alpha=0.3, label="samples")
            h = CH(V[:, [i, j]])
            loop = np.r_[h.vertices, h.vertices[:1]]
            ax.plot(V[loop, i], V[loop, j], "r-", lw=1.5, label="polytope")
            ax.set_xlabel("xyz"[i] + " [m]")
            ax.set_ylabel("xyz"[j] + " [m]")
            ax.set_title(f"{n} ({len(P.b)} facets)")
            ax.set_aspect("equal", adjustable="datalim")
    axes[0, 0].legend(loc="best", fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


@functools.lru_cache(maxsize=256)
def _tilted_set(rot_key: tuple, n_samples: int, max_com: int, max_foot: int) -> "KinematicPolytopes":
    R = np.array(rot_key, float).reshape(3, 3)
    cfg = KinematicsConfig(n_samples=n_samples, max_facets_com=max_com, max_facets_foot=max_foot)
    return compute_polytopes(cfg, np.random.default_rng(0), R)[0]


def tilted_polytopes(base: "KinematicPolytopes", rotations: dict, n_samples: int = 3000) -> "KinematicPolytopes":
    """Ours: per foot, the polytopes sampled with the sole at `rotations[side]` (the patch it stands
    on) under an upright base: the CoM polytope of that foot (eq. 16) and the other foot's
    polytope in its frame (eq. 15). A flat patch (R = I) keeps `base`'s. Facet counts are capped
    at `base`'s, so the sets fit the NLP built for `base`; cached per rotation (rounded to 1e-6).
    Why: the flat-sole samples let a plan put the CoM where a Talos with a level trunk cannot
    reach on a tilted patch (docs/history.md, 2026-12-21)."""
    out = {}
    for side, (com_name, foot_name) in {"L": ("com_in_left", "right_in_left"),
                                        "R": ("com_in_right", "left_in_right")}.items():
        R = np.asarray(rotations[side], float)
        if np.abs(R - np.eye(3)).max() < 1e-9:
            src = base
        else:
            src = _tilted_set(tuple(np.round(R, 6).ravel()), int(n_samples), len(base.com(side).b),
                              len(base.foot("R" if side == "L" else "L").b))
        out[com_name], out[foot_name] = getattr(src, com_name), getattr(src, foot_name)
    return KinematicPolytopes(**out)
