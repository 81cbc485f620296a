"""The real-time iteration's QP on the stage-wise variable order (ours, `rti.layout: stagewise`),
so a structure-exploiting QP solver (HPIPM's Riccati-based interior point) and a convexified
Hessian apply.

Why not a permutation of the reference NLP's variables: its phase durations T and footstep p
(eq. 11c) are single variables that every knot's dynamics (eq. 17) and eq. 12 cost term touch, so
in any order of the reference vector the Hessian and the dynamics Jacobian couple every stage
with them and no [x0 u0 x1 u1 ...] split exists. The stage-wise form
(pipeline.formulations.centroidal.stagewise) carries them as identity-dynamics states, one copy
per stage; this module takes SQP steps on that NLP:

  z = [u_0 | x_1 u_1 | ... | x_N],   rows per stage [gap_s, path_s] (HPIPM's order)

and maps the warm start in and the iterate out (`from_reference` / `to_reference`: the stage-0
copy of the globals), so the cycle's verifier sees the reference vector as for every other
solve. The gap rows x_{s+1} - F(x_s, u_s) are negated here, F(x_s, u_s) - x_{s+1}, because the
HPIPM interface wants -I on x_{s+1}; the multipliers are negated back on the way out.

Hessian options (rti.hessian):
  exact      the Lagrangian's, f + lam' g, as in the reference layout (indefinite in general);
  projected  the same, each stage's (x_s, u_s) block projected onto the PSD cone with its
             eigenvalues floored at rti.hessian_reg (a convex QP: the step is a descent
             direction of the QP model and any convex QP solver takes it);
  cost       the cost's Hessian alone (constraint curvature dropped, a Gauss-Newton-like model:
             eq. 12's tau |c_ddot|^2 terms are bilinear in tau, so it too is projected per
             stage and floored at rti.hessian_reg).
The Lagrangian Hessian of the stage-wise form is block-diagonal by stage (checked when it is
built), so the per-stage projection keeps the structure HPIPM needs.
"""
from __future__ import annotations

import time

import casadi as ca
import numpy as np

HESSIANS = ("exact", "projected", "cost")
LAYOUTS = ("reference", "stagewise")


class StagewiseQPUnsupported(ValueError):
    """The stage-wise QP's Jacobian or Hessian does not have the stage structure HPIPM needs."""


def stagewise_problem(built, hessian: str) -> dict:
    """The stage-wise form of `built` with its SQP derivative Function for `hessian`, the row signs,
    the stage blocks and the QP sparsities; built once and cached on `built` (shared by its views)."""
    key = ("rti_stagewise", hessian)
    if key in built.solvers:
        return built.solvers[key]
    from pipeline.solvers.fatrop import reference_cost, stagewise_of

    t0 = time.perf_counter()
    sw = stagewise_of(built)
    N, nx, nu, ng = sw.N, list(sw.nx), list(sw.nu), list(sw.ng)
    z, p, f, g = sw.nlp["x"], sw.nlp["p"], sw.nlp["f"], sw.nlp["g"]
    n_z, n_g = z.shape[0], g.shape[0]
    # --- stage of each variable and row --------------------------------------------------------
    sizes = np.asarray(nx) + np.asarray(nu)
    z_stage = np.repeat(np.arange(N + 1), sizes)
    z_start = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    gap_n = [nx[s + 1] for s in range(N)] + [0]
    row_stage = np.repeat(np.arange(N + 1), np.asarray(gap_n) + np.asarray(ng))
    sign = np.ones(n_g)
    off = 0
    for s in range(N + 1):
        sign[off:off + gap_n[s]] = -1.0  # gap rows: F(x_s, u_s) - x_{s+1} (HPIPM: -I on x_{s+1})
        off += gap_n[s] + ng[s]
    gs = ca.DM(sign) * g
    lam = ca.SX.sym("lam", n_g)
    J = ca.jacobian(gs, z)
    H = ca.hessian(f, z)[0] if hessian == "cost" else ca.hessian(f + ca.dot(lam, gs), z)[0]
    # --- the stage structure, checked (fatrop / HPIPM would drop or misread other entries) ------
    jr, jc = (np.asarray(v, int) for v in J.sparsity().get_triplet())
    rs, cs = row_stage[jr], z_stage[jc]
    is_gap = np.zeros(n_g, bool)
    off = 0
    for s in range(N + 1):
        is_gap[off:off + gap_n[s]] = True
        off += gap_n[s] + ng[s]
    nxt = is_gap[jr] & (cs == rs + 1)
    in_next_state = nxt & (jc - z_start[np.minimum(cs, N)] < np.asarray(nx)[np.minimum(cs, N)])
    bad = ~((cs == rs) | in_next_state)
    if np.any(bad):
        i = int(np.flatnonzero(bad)[0])
        raise StagewiseQPUnsupported(f"stage-wise QP: row {jr[i]} (stage {rs[i]}) has a Jacobian entry in "
                                     f"variable {jc[i]} (stage {cs[i]}); HPIPM takes rows of one stage only")
    # the x_{s+1} block of each gap row must be exactly -I (the dynamics are explicit in x_{s+1})
    Jf = ca.Function("rti_sw_jac_check", [z, p], [J])
    Jd = np.asarray(Jf(np.random.default_rng(0).normal(size=n_z), np.random.default_rng(1).normal(size=p.shape[0])))
    off = 0
    for s in range(N):
        blk = Jd[off:off + gap_n[s], z_start[s + 1]:z_start[s + 1] + nx[s + 1]]
        if not np.allclose(blk, -np.eye(nx[s + 1])):
            raise StagewiseQPUnsupported(f"stage-wise QP: the gap rows of stage {s} are not -I in x_{s + 1}")
        off += gap_n[s] + ng[s]
    hr, hc = (np.asarray(v, int) for v in H.sparsity().get_triplet())
    if np.any(z_stage[hr] != z_stage[hc]):
        raise StagewiseQPUnsupported("stage-wise QP: the Hessian couples two stages")
    # --- QP Hessian sparsity: the exact one, or dense stage blocks for a projected one ----------
    m = int(sizes.max())
    if hessian == "exact":
        h_sp = H.sparsity()
        proj = None
    else:
        tr, tc = [], []
        for s in range(N + 1):
            idx = np.arange(z_start[s], z_start[s] + sizes[s])
            tr.append(np.repeat(idx, sizes[s]))
            tc.append(np.tile(idx, sizes[s]))
        tr, tc = np.concatenate(tr), np.concatenate(tc)
        h_sp = ca.Sparsity.triplet(n_z, n_z, tr.tolist(), tc.tolist())
        sr, sc = (np.asarray(v, int) for v in h_sp.get_triplet())  # casadi's nonzero order
        proj = {"m": m, "src": (z_stage[hr], hr - z_start[z_stage[hr]], hc - z_start[z_stage[hc]]),
                "dst": (z_stage[sr], sr - z_start[z_stage[sr]], sc - z_start[z_stage[sc]])}
    Hn = ca.vertcat(*H.nonzeros()) if H.nnz() else ca.SX(0, 1)
    Jn = ca.vertcat(*J.nonzeros()) if J.nnz() else ca.SX(0, 1)
    out = {
        "sw": sw, "sign": sign, "N": N, "nx": nx, "nu": nu, "ng": ng,
        "eval": ca.Function("rti_sw_eval", [z, p, lam], [ca.gradient(f, z), gs, Jn, Hn],
                            ["z", "p", "lam_g"], ["grad_f", "g", "jac_nz", "hess_nz"]),
        "f_ref": reference_cost(built),
        "h_sp": h_sp, "a_sp": J.sparsity(), "hess_sp": H.sparsity(), "proj": proj,
        "lbg": np.where(sign > 0, sw.lbg, -sw.ubg), "ubg": np.where(sign > 0, sw.ubg, -sw.lbg),
        "primary": np.isin(np.arange(n_z), sw.x_of_z),
        "build_time": 0.0,
        "totals": {"calls": 0, "iterations": 0, "eval_time": 0.0, "qp_time": 0.0, "qp_failed": 0,
                   "convexify_time": 0.0}}
    out["build_time"] = time.perf_counter() - t0
    built.solvers[key] = out
    return out


def convexify(prob: dict, hess_nz: np.ndarray, reg: float) -> np.ndarray:
    """The nonzeros (in prob['h_sp'] order) of the block-diagonal PSD projection of the Hessian
    with nonzeros `hess_nz`: per stage block, eigenvalues floored at `reg`."""
    P = prob["proj"]
    n_blk = len(prob["nx"])
    B = np.zeros((n_blk, P["m"], P["m"]))
    b, i, j = P["src"]
    np.add.at(B, (b, i, j), hess_nz)
    B = 0.5 * (B + B.transpose(0, 2, 1))
    w, V = np.linalg.eigh(B)
    # a short block is zero-padded to m: the padding's eigenvalues (0) are floored with every
    # other eigenvalue below reg, and a floored eigenspace is reconstructed as reg times its
    # projector whatever basis eigh picked, so the padding never mixes into the block
    w = np.maximum(w, reg)
    Bp = (V * w[:, None, :]) @ V.transpose(0, 2, 1)
    b, i, j = P["dst"]
    return Bp[b, i, j]


def qp_solver(prob: dict, qpsol: str, opts: dict):
    """The casadi conic of the stage-wise QP for `qpsol` with conic options `opts`, cached per
    option set (hpipm: the stage dimensions given, no structure detection)."""
    key = ("qp", qpsol, repr(opts))
    if key not in prob:
        o = dict(opts)
        if qpsol == "hpipm":
            o.update(N=prob["N"], nx=prob["nx"], nu=prob["nu"], ng=prob["ng"])
        prob[key] = ca.conic("rti_sw_qp", qpsol, {"h": prob["h_sp"], "a": prob["a_sp"]}, o)
    return prob[key]
