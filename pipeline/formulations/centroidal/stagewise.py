"""The centroidal NLP (eq. 11-18, 25-26) in stage-wise (optimal-control) form, for a solver that
factorises the KKT system stage by stage (fatrop's Riccati recursion).

Built from a `BuiltNLP` (the reference NLP that IPOPT solves) by re-reading its constraint
blocks stage by stage, so both are one formulation; nothing of eq. 11-18 is written twice
except the split of eq. 12's running cost below. Layout, for N = n_steps * 3 * N_k intervals:

  stage 0:         no state                     u_0 = G, controls of knot 1
  stage s (1..N-1): x_s = (c, c_dot, L)_s, G_s   u_s = controls of knot s+1 (w, c_ddot)
  stage N:         x_N = (c, c_dot, L)_N, G_N   no controls

G = (T_0, p_0, ..., T_{n-1}, p_{n-1}) are the phase durations (eq. 11c) and footsteps of every
step, carried as states with identity dynamics G_{s+1} = G_s, so each stage sees its own copy.
The knot-0 state is the parameter x_init (eq. 11b) inside stage 0's dynamics. Constraint rows
per stage: first the gap-closing rows x_{s+1} - F(x_s, u_s) (eq. 17 for the state, identity for
G) with coefficient +1 on x_{s+1}, as fatrop's manual structure needs, then the path rows of the
stage: c_ddot and force rows of knot s+1 (eq. 18), the CoM polytopes of knot s (eq. 16), the
|dL/dt| bound of knot s+1 with L_{s+1} written as F(x_s, u_s), and at stage 0 the footstep rows
(eq. 14-15) and eq. 26. Bounds of the G copies are kept on stage 0 only (identity dynamics carry
them). Every solution maps back to the reference NLP's vector (`to_reference`), so the existing
`unpack` and verifier see the same format.
"""
from __future__ import annotations

import re
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from pipeline.formulations.centroidal.config import N_PHASES, NX_FULL

_KNOT = re.compile(r"^(x|a|w|f)_(\d+)_(\d+)_(\d+)(?:_([LR]))?$")
_GLOBAL = re.compile(r"^(T|p)_(\d+)$")
# reference constraint blocks: tag prefix -> role
_KNOT_ROWS = {"dyn": "gap", "acc": "control", "fmax": "control", "fric": "control", "Lrate": "rate",
              "com": "state", "comz": "state"}
_STEP_ROWS = ("plane", "patch", "relfoot", "stepw", "eq26", "ssmin")


class StagewiseUnsupported(ValueError):
    """The reference NLP has a piece the stage-wise form does not carry (e.g. mf prediction steps)."""


@dataclass
class StagewiseNLP:
    """The stage-wise NLP: the symbolic problem, its bounds, fatrop's structure and the maps
    between its vector z and the reference vector x."""

    nlp: dict  # {'x', 'p', 'f', 'g'}
    lbz: np.ndarray
    ubz: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    nx: list  # per stage, N + 1 entries
    nu: list
    ng: list
    z_of_x: np.ndarray  # z[i] = x[z_of_x[i]] (every z entry is one reference entry)
    x_of_z: np.ndarray  # x[i] = z[x_of_z[i]] (the primary copy: globals from stage 0)
    g_ref_rows: np.ndarray  # stage-wise row -> reference row (-1: identity rows of G)
    build_time: float
    solvers: dict = field(default_factory=dict)

    @property
    def N(self) -> int:
        return len(self.nx) - 1

    def from_reference(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(x, float).reshape(-1)[self.z_of_x]

    def to_reference(self, z: np.ndarray) -> np.ndarray:
        return np.asarray(z, float).reshape(-1)[self.x_of_z]

    def lam_g_to_reference(self, lam: np.ndarray, n_g_ref: int) -> np.ndarray:
        out = np.zeros(n_g_ref)
        sel = self.g_ref_rows >= 0
        out[self.g_ref_rows[sel]] = np.asarray(lam, float).reshape(-1)[sel]
        return out

    def lam_x_to_reference(self, lam: np.ndarray) -> np.ndarray:
        return self.to_reference(lam)

    def structure(self) -> dict:
        return {"structure_detection": "manual", "N": self.N, "nx": list(self.nx), "nu": list(self.nu),
                "ng": list(self.ng)}


def _knot_number(j, q, k, Nk) -> int:
    return (int(j) * N_PHASES + int(q)) * Nk + int(k) + 1


def build_stagewise(built) -> StagewiseNLP:
    """The stage-wise form of `built` (a BuiltNLP whose steps all use the centroidal model)."""
    t0 = time.perf_counter()
    if any(info["model"] != "centroidal" for info in built.step_info):
        raise StagewiseUnsupported(f"stage-wise form: method {built.shape.method!r} has prediction steps "
                                   "without the centroidal model; only all-centroidal horizons (baseline) are carried")
    Nk, n_steps = built.cfg.knots_per_phase, built.shape.n_steps
    N = n_steps * N_PHASES * Nk
    x_ref, P = built.nlp["x"], built.nlp["p"]
    n_ref = x_ref.shape[0]
    # --- classify the reference variables ----------------------------------------------------
    state_idx = {n: None for n in range(1, N + 1)}  # knot -> reference indices of its state
    ctrl_idx = {n: [] for n in range(1, N + 1)}  # knot -> reference indices of its controls
    glob_idx = []
    for name, (o, r, c) in sorted(built.var_index.items(), key=lambda kv: kv[1][0]):
        idx = list(range(o, o + r * c))
        m = _KNOT.match(name)
        if m:
            n = _knot_number(m.group(2), m.group(3), m.group(4), Nk)
            if m.group(1) == "x":
                if len(idx) != NX_FULL:
                    raise StagewiseUnsupported(f"stage-wise form: state {name} has {len(idx)} entries, not 9")
                state_idx[n] = idx
            else:
                ctrl_idx[n] += idx
            continue
        if _GLOBAL.match(name):
            glob_idx += idx
            continue
        raise StagewiseUnsupported(f"stage-wise form: variable block {name!r} has no stage")
    nG = len(glob_idx)
    # --- stage-wise symbols ------------------------------------------------------------------
    X = [None] + [ca.SX.sym(f"X_{s}", NX_FULL) for s in range(1, N + 1)]
    Gs = [ca.SX.sym(f"G_{s}", nG) for s in range(N + 1)]
    U = [ca.SX.sym(f"u_{s}", len(ctrl_idx[s + 1])) for s in range(N)] + [ca.SX.sym("u_N", 0)]
    z_parts, z_of_x = [], []
    for s in range(N + 1):
        xs = Gs[0] if s == 0 else ca.vertcat(X[s], Gs[s])
        z_parts += [xs, U[s]]
        z_of_x += ([] if s == 0 else state_idx[s]) + glob_idx + (ctrl_idx[s + 1] if s < N else [])
    z = ca.vertcat(*z_parts)
    z_of_x = np.asarray(z_of_x, int)
    # stage 0 has no state: G_0 is its first control (fatrop then sees the footstep rows as
    # constraints on controls, never on a free initial state)
    nx = [0] + [NX_FULL + nG] * N
    nu = [nG + len(ctrl_idx[1])] + [len(ctrl_idx[s + 1]) for s in range(1, N)] + [0]
    x_of_z = np.full(n_ref, -1, int)
    for i in range(len(z_of_x) - 1, -1, -1):  # the first (stage-0) copy of a global wins
        x_of_z[z_of_x[i]] = i
    if np.any(x_of_z < 0):
        raise StagewiseUnsupported("stage-wise form: some reference variables have no stage")

    def sub_vector(s, state_next=None):
        """Reference symbols -> stage-s symbols (state of knot s, s+1, controls of knot s+1, G_s)."""
        rep = [x_ref[i] for i in range(n_ref)]
        for a, i in enumerate(glob_idx):
            rep[i] = Gs[s][a]
        if s >= 1:
            for a, i in enumerate(state_idx[s]):
                rep[i] = X[s][a]
        if s < N:
            nxt = X[s + 1] if state_next is None else state_next
            for a, i in enumerate(state_idx[s + 1]):
                rep[i] = nxt[a]
            for a, i in enumerate(ctrl_idx[s + 1]):
                rep[i] = U[s][a]
        return ca.vertcat(*rep)

    # --- assign the reference rows to stages -----------------------------------------------
    g_ref = built.nlp["g"]
    lbg_ref, ubg_ref = np.asarray(built.lbg, float), np.asarray(built.ubg, float)
    gap = {}  # stage -> reference rows of its dynamics
    path = {s: [] for s in range(N + 1)}  # stage -> [(role, reference rows)]
    off = 0
    for tag, n_rows in built.g_tags:
        rows = list(range(off, off + n_rows))
        off += n_rows
        head = tag.split("_", 1)[0]
        if head in _KNOT_ROWS:
            parts = tag.split("_")
            n = _knot_number(parts[1], parts[2], parts[3], Nk)
            role = _KNOT_ROWS[head]
            if role == "gap":
                gap[n - 1] = rows
            elif role == "state":
                path[n].append((role, rows))
            else:  # control / rate rows of knot n live with the interval n-1 -> n
                path[n - 1].append((role, rows))
        elif head in _STEP_ROWS:
            path[0].append(("step", rows))
        else:
            raise StagewiseUnsupported(f"stage-wise form: constraint block {tag!r} has no stage")
    if sorted(gap) != list(range(N)):
        raise StagewiseUnsupported("stage-wise form: not one dynamics block per interval")
    # --- stage-wise rows ---------------------------------------------------------------------
    g_parts, lbg, ubg, g_rows, ng = [], [], [], [], []
    for s in range(N + 1):
        rep = sub_vector(s)
        if s < N:
            d = ca.substitute(g_ref[gap[s]], x_ref, rep)  # X_{s+1} - F(x_s, u_s): eq. 17
            g_parts += [d, Gs[s + 1] - Gs[s]]  # identity dynamics of G
            lbg += [lbg_ref[gap[s]], np.zeros(nG)]
            ubg += [ubg_ref[gap[s]], np.zeros(nG)]
            g_rows += gap[s] + [-1] * nG
            F_next = -ca.substitute(d, X[s + 1], ca.DM.zeros(NX_FULL))  # F(x_s, u_s)
        n_path = 0
        for role, rows in path[s]:
            r = sub_vector(s, F_next) if role == "rate" else rep  # L_{s+1} - L_s via F (|dL/dt| bound)
            g_parts.append(ca.substitute(g_ref[rows], x_ref, r))
            lbg.append(lbg_ref[rows])
            ubg.append(ubg_ref[rows])
            g_rows += rows
            n_path += len(rows)
        ng.append(n_path)
    g = ca.vertcat(*g_parts)
    if ca.depends_on(g, x_ref):
        raise StagewiseUnsupported("stage-wise form: a constraint row still couples non-neighbouring stages")
    # --- cost: eq. 12 split so each term sees one stage, plus the terminal term ----------------
    lay = built.param_layout[0]
    par = {k: P[o:o + sz] for k, (o, sz) in lay.items()}

    def T_of(s, j):
        return Gs[s][6 * j:6 * j + 3]

    def p_of(s, j):
        return Gs[s][6 * j + 3:6 * j + 6]

    f = 0
    for n in range(1, N + 1):
        j, q = divmod((n - 1) // Nk, N_PHASES)
        a = U[n - 1][-3:]  # c_ddot of knot n: the last control block (BuiltNLP order: w..., a)
        f = f + T_of(n - 1, j)[q] / Nk * ca.dot(a, a)  # eq. 12, tau |c_ddot|^2 on stage n-1
        L = X[n][6:9]
        f = f + T_of(n, j)[q] / Nk * ca.dot(L, L)  # eq. 12, tau |L|^2 on stage n
    if built.shape.terminal == "local_objective":
        from pipeline.formulations.centroidal.costs import local_objective_terms
        from pipeline.formulations.centroidal.variables import Cons

        f = f + local_objective_terms(Cons(), built.cfg, X[N], p_of(N, 0), T_of(N, 0), par)  # eq. 25
    else:
        w = ca.DM(built.cfg.terminal_weights)
        e = X[N][:3] - par["goal"]
        f = f + ca.dot(w, e * e)  # eq. 13
    # --- bounds ------------------------------------------------------------------------------
    lbx, ubx = np.asarray(built.lbx, float), np.asarray(built.ubx, float)
    lbz, ubz = lbx[z_of_x].copy(), ubx[z_of_x].copy()
    copy = np.ones(len(z_of_x), bool)
    copy[x_of_z] = False  # later copies of G: unbounded
    lbz[copy], ubz[copy] = -np.inf, np.inf
    sw = StagewiseNLP(nlp={"x": z, "p": P, "f": f, "g": g}, lbz=lbz, ubz=ubz,
                      lbg=np.concatenate(lbg), ubg=np.concatenate(ubg), nx=nx, nu=nu, ng=ng,
                      z_of_x=z_of_x, x_of_z=x_of_z, g_ref_rows=np.asarray(g_rows, int),
                      build_time=0.0)
    _check_against_reference(built, sw)
    sw.build_time = time.perf_counter() - t0
    return sw


def _check_against_reference(built, sw: StagewiseNLP, seed: int = 0) -> None:
    """At a random point with equal G copies the stage-wise cost and every row except the
    |dL/dt| rows (rewritten through the dynamics) equal the reference NLP's, and the Lagrangian
    Hessian is block-diagonal by stage (fatrop drops entries outside the blocks silently)."""
    rng = np.random.default_rng(seed)
    x = rng.normal(size=built.n_x)
    p = rng.normal(size=built.nlp["p"].shape[0])
    fr = ca.Function("ref", [built.nlp["x"], built.nlp["p"]], [built.nlp["f"], built.nlp["g"]])
    fs = ca.Function("sw", [sw.nlp["x"], sw.nlp["p"]], [sw.nlp["f"], sw.nlp["g"]])
    f1, g1 = (np.asarray(v).reshape(-1) for v in fr(x, p))
    f2, g2 = (np.asarray(v).reshape(-1) for v in fs(sw.from_reference(x), p))
    if not np.isclose(f1[0], f2[0], rtol=1e-10, atol=1e-8):
        raise AssertionError(f"stage-wise cost {f2[0]} != reference {f1[0]}")
    rate = np.zeros(built.n_g, bool)
    off = 0
    for tag, n in built.g_tags:
        rate[off:off + n] = tag.startswith("Lrate_")
        off += n
    sel = (sw.g_ref_rows >= 0)
    sel &= ~rate[np.where(sel, sw.g_ref_rows, 0)]
    if not np.allclose(g2[sel], g1[sw.g_ref_rows[sel]], rtol=1e-10, atol=1e-8):
        raise AssertionError("stage-wise rows differ from the reference rows")
    z, g = sw.nlp["x"], sw.nlp["g"]
    lam = ca.SX.sym("lam", g.shape[0])
    H = ca.hessian(sw.nlp["f"] + ca.dot(lam, g), z)[0].sparsity()
    blocks = np.repeat(np.arange(len(sw.nx)), np.asarray(sw.nx) + np.asarray(sw.nu))
    r, c = H.get_triplet()
    if np.any(blocks[np.asarray(r, int)] != blocks[np.asarray(c, int)]):
        raise AssertionError("stage-wise Lagrangian Hessian couples two stages")
