"""Warm-started real-time iteration (ours, `lg-rti`): a fixed number of full SQP steps on the same
NLP the cycle would hand to IPOPT (same variables, constraints and costs; for the locally-guided
cycle the eq. 25 terminal cost and the eq. 26 duration bounds), from the warm start the RHP loop
builds (the same-swing-side previous solution, translated, and its multipliers).

Each step linearises the constraints and takes the exact Hessian of the Lagrangian
f + lam_g' g at the current iterate, and solves

    min_dx  1/2 dx' H dx + grad_f' dx   s.t.  lbg - g <= J dx <= ubg - g,  lbx - x <= dx <= ubx - x

with a CasADi conic solver; the QP's multipliers are the next iterate's (full step, no line
search: the warm start is meant to sit in the region of local convergence). The plan is accepted
only after the cycle's independent verification (pipeline.rhp.cycle.plan_cycle); a failed QP or a
rejected plan falls back to the full IPOPT solve from the same warm start.

With `layout: stagewise` the same steps are taken on the stage-wise form of the NLP
(pipeline.solvers.rti_qp), where the Hessian can be convexified per stage (`hessian: projected |
cost`) and the stage-structured HPIPM solves the QP; the iterate is mapped back to this layout
before the verifier.

With `com_rows: near` (ours, reference layout) each QP keeps only the CoM-polytope rows (eq. 16)
within `com_row_margin` of their bound at the current iterate, and every other row. A dropped
row that the step violates, linearised, joins the QP and the QP is solved again, so a step is
returned only once it is feasible for every row (a KKT point of the full QP, the dropped rows'
multipliers zero); the cycle's verifier checks the plan against the full polytopes as for every
other solve.

The derivative functions (one SX Function for f, grad f, g, its Jacobian and the full Hessian) and
the QP solver are built once per NLP and cached beside it, in `BuiltNLP.solvers` (shared by both
swing-side views of one build, like the IPOPT instances).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from pipeline.checks import ConfigError, check_range
from pipeline.solvers.result import SolveResult
from pipeline.solvers import rti_qp
from pipeline.solvers.rti_qp import HESSIANS, LAYOUTS

# CasADi conic plugins that take a general sparse QP, and hpipm, which needs the variables
# ordered stage-wise [x0 u0 x1 u1 ...]: only with layout stagewise (pipeline.solvers.rti_qp)
QPSOLS = ("piqp", "proxqp", "osqp", "qrqp", "daqp", "hpipm")
STAGEWISE_QPSOLS = ("hpipm",)
HPIPM_INF = 1e4  # hpipm's stand-in for an infinite bound (see _qp_options)
RTI_STATUS = "RTI_Done"  # every QP of the fixed number of steps solved (not yet verified)
RTI_QP_FAILED = "RTI_QP_Failed"
COM_ROWS = ("all", "near")  # rti.com_rows: every CoM-polytope row in the QP, or those near their bound
COM_ROW_VIOL = 1e-8  # a dropped CoM row violated by more than this at the QP step joins the QP
COM_ROW_ROUNDS = 6  # re-solves with the violated rows added before the QP counts as failed


def qp_step(S, **args):
    """One QP of an SQP step: (step, lam_a, lam_x, status, ok, error); a solver exception or a
    non-finite answer is a failed step."""
    try:
        out = S(**args)
        st = S.stats()
        status, ok = str(st.get("return_status", "unknown")), bool(st.get("success", False))
    except Exception as e:  # noqa: BLE001 - a QP solver exception is a failed step
        return None, None, None, "exception", False, repr(e)
    if not ok:
        return None, None, None, status, False, ""
    d, lam_a, lam_x = (np.asarray(out[k]).reshape(-1) for k in ("x", "lam_a", "lam_x"))
    ok = bool(np.all(np.isfinite(d)) and np.all(np.isfinite(lam_a)) and np.all(np.isfinite(lam_x)))
    return d, lam_a, lam_x, status, ok, ""


def tally(tot: dict, done: int, ok: bool, t_eval: float, t_qp: float, t_cvx: float | None = None) -> None:
    """Add one RTI call to the NLP's running totals (rti_totals)."""
    tot["calls"] += 1
    tot["iterations"] += done
    tot["eval_time"] += t_eval
    tot["qp_time"] += t_qp
    if t_cvx is not None:
        tot["convexify_time"] += t_cvx
    tot["qp_failed"] += int(not ok)


def qp_failed(done, n_it, wall, error, statuses, t_eval, t_qp, t_cvx: float = 0.0) -> "RTIResult":
    """The result of an RTI call whose QP `done + 1` failed (the cycle falls back to IPOPT)."""
    return RTIResult(RTI_QP_FAILED, False, done, wall, None, np.nan, None, None, True,
                     error or f"QP {done + 1}/{n_it}: {statuses[-1]}", t_eval, t_qp, tuple(statuses), t_cvx)


@dataclass
class RTIConfig:
    """Config section `rti:` (ours; off by default: the thesis solves each cycle to convergence)."""

    enabled: bool = False
    iterations: int = 4  # SQP steps per cycle (picked with bench-rhp --rti-iterations 2 3 4 5)
    qpsol: str = "piqp"  # one of QPSOLS
    qpsol_options: dict = field(default_factory=dict)  # handed to casadi.conic verbatim, e.g. {piqp: {eps_abs: 1e-7}}
    # the QP's variable order: the reference NLP's, or the stage-wise form's (rti_qp; hpipm and a
    # convexified Hessian need it)
    layout: str = "reference"
    hessian: str = "exact"  # exact | projected | cost (rti_qp's docstring); all but exact need layout stagewise
    hessian_reg: float = 1e-6  # floor of the projected Hessian's eigenvalues (projected, cost)
    # ours: the QP's CoM-polytope rows (eq. 16): all, or near (those within com_row_margin of
    # their bound at the iterate; a violated dropped row joins and the QP is re-solved)
    com_rows: str = "all"
    com_row_margin: float = 0.05  # m, the CoM rows' units (unit normals in the foot frame)

    def __post_init__(self):
        if not isinstance(self.enabled, bool):
            raise ConfigError(f"rti.enabled: got {self.enabled!r}; allowed: true, false")
        if isinstance(self.iterations, bool) or not isinstance(self.iterations, int):
            raise ConfigError(f"rti.iterations: got {self.iterations!r}; must be an integer >= 1 and <= 50")
        check_range("rti.iterations", self.iterations, lo=1, hi=50)
        check_range("rti.qpsol", self.qpsol, choices=QPSOLS)
        check_range("rti.layout", self.layout, choices=LAYOUTS)
        check_range("rti.hessian", self.hessian, choices=HESSIANS)
        check_range("rti.hessian_reg", self.hessian_reg, lo=0.0, hi=1e3)
        if self.qpsol in STAGEWISE_QPSOLS and self.layout != "stagewise":
            raise ConfigError(f"rti.layout: got {self.layout!r}; rti.qpsol {self.qpsol!r} needs the stage-wise "
                              f"variable order: allowed: ['stagewise'] (or a qpsol in {[q for q in QPSOLS if q not in STAGEWISE_QPSOLS]})")
        if self.hessian != "exact" and self.layout != "stagewise":
            raise ConfigError(f"rti.layout: got {self.layout!r}; rti.hessian {self.hessian!r} projects the "
                              "Hessian per stage block: allowed: ['stagewise'] (or rti.hessian 'exact')")
        check_range("rti.com_rows", self.com_rows, choices=COM_ROWS)
        check_range("rti.com_row_margin", self.com_row_margin, lo=0.0, hi=10.0)
        if self.com_rows != "all" and self.layout != "reference":
            raise ConfigError(f"rti.layout: got {self.layout!r}; rti.com_rows {self.com_rows!r} selects rows of the "
                              "reference NLP's QP: allowed: ['reference'] (or rti.com_rows 'all')")
        if not isinstance(self.qpsol_options, dict):
            raise ConfigError(f"rti.qpsol_options: got {self.qpsol_options!r}; give a mapping of casadi "
                              f"conic options for {self.qpsol}")
        why = _conic_rejects(self.qpsol, self.qpsol_options)
        if why is not None:
            raise ConfigError(f"rti.qpsol_options: got {self.qpsol_options!r}; {self.qpsol} rejects them: {why}")


_VERDICTS: dict = {}


def _qp_options(qpsol: str, options: dict) -> dict:
    opts = {"error_on_fail": False, "print_time": False}
    if qpsol == "qrqp":  # quiet unless asked: qrqp prints every iteration by default
        opts.update(print_iter=False, print_header=False, print_info=False)
    if qpsol == "hpipm":
        # casadi's hpipm interface boxes every variable and row, an infinite bound as +-inf (1e8
        # by default): such far slacks stall its complementarity test (100 iterations, status 1
        # on the smoke cycle); a step bound of 1e4 never binds (|dz| ~ 5e2 there)
        opts["inf"] = HPIPM_INF
    opts.update(_plain(options))
    return opts


def _plain(v):
    """OmegaConf containers and tuples as the dicts / lists casadi's option parser takes."""
    if hasattr(v, "items"):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    return v


def _conic_rejects(qpsol: str, options: dict) -> str | None:
    """casadi's complaint about `options` for plugin `qpsol` (None: accepted), from building and
    solving a 2-variable QP with them (milliseconds): unknown option names fail at construction."""
    key = (qpsol, repr(_plain(options)))
    if key not in _VERDICTS:
        try:
            S = ca.conic("rti_option_check", qpsol, {"h": ca.Sparsity.diag(2), "a": ca.Sparsity.dense(1, 2)},
                         _qp_options(qpsol, options))
            S(h=ca.DM.eye(2), g=ca.DM([1.0, 1.0]), a=ca.DM([[1.0, 1.0]]), lba=-1.0, uba=1.0)
            _VERDICTS[key] = None
        except RuntimeError as e:
            lines = [ln.strip() for ln in str(e).strip().splitlines() if ln.strip()]
            _VERDICTS[key] = lines[-1] if lines else repr(e)
    return _VERDICTS[key]


@dataclass
class RTIResult(SolveResult):
    """A SolveResult with the split of the RTI's time (s) and each QP's status."""

    eval_time: float = 0.0  # f, grad f, g, J, H evaluations (and f at the last iterate)
    qp_time: float = 0.0  # the conic solver calls
    qp_statuses: tuple = ()
    convexify_time: float = 0.0  # the per-stage PSD projection of the Hessian (rti_qp.convexify)


def rti_functions(built) -> dict:
    """The SX derivative Function of `built`'s NLP, built once and cached on it: (x, p, lam_g) ->
    (f, grad f, g, dg/dx, the full symmetric Hessian of f + lam_g' g)."""
    if "rti_functions" not in built.solvers:
        t0 = time.perf_counter()
        nlp = built.nlp
        x, p, f, g = nlp["x"], nlp["p"], nlp["f"], nlp["g"]
        lam_g = ca.SX.sym("lam_g", g.shape[0])
        J = ca.jacobian(g, x)
        H = ca.hessian(f + ca.dot(lam_g, g), x)[0]  # exact Hessian of the Lagrangian
        built.solvers["rti_functions"] = {
            "eval": ca.Function("rti_eval", [x, p, lam_g], [f, ca.gradient(f, x), g, J, H],
                                ["x", "p", "lam_g"], ["f", "grad_f", "g", "jac_g", "hess_l"]),
            "f": ca.Function("rti_f", [x, p], [f], ["x", "p"], ["f"]),
            "h_sp": H.sparsity(), "a_sp": J.sparsity(),
            "build_time": time.perf_counter() - t0,
            "totals": {"calls": 0, "iterations": 0, "eval_time": 0.0, "qp_time": 0.0, "qp_failed": 0,
                       "qp_rows": 0, "qp_resolves": 0}}
    return built.solvers["rti_functions"]


def rti_totals(built, cfg: RTIConfig | None = None) -> dict:
    """Cumulative counters of the RTI solves of `built` in this process (for the benchmark); with
    a stage-wise `cfg`, those of its stage-wise problem (one per Hessian option)."""
    if cfg is not None and cfg.layout == "stagewise":
        return dict(rti_qp.stagewise_problem(built, cfg.hessian)["totals"])
    return dict(rti_functions(built)["totals"])


def get_qp_solver(built, cfg: RTIConfig):
    fn = rti_functions(built)
    key = ("rti_qp", cfg.qpsol, repr(_plain(cfg.qpsol_options)))
    if key not in built.solvers:
        built.solvers[key] = ca.conic("rti_qp", cfg.qpsol, {"h": fn["h_sp"], "a": fn["a_sp"]},
                                      _qp_options(cfg.qpsol, cfg.qpsol_options))
    return built.solvers[key]


def com_row_mask(built) -> np.ndarray:
    """The CoM-polytope rows (eq. 16) of `built`'s constraint vector (both swing-side views share
    the row order), cached on it."""
    if "rti_com_rows" not in built.solvers:
        mask = np.concatenate([np.full(n, t.startswith("com_"), bool) for t, n in built.g_tags])
        if len(mask) != built.n_g:
            raise ValueError(f"g_tags cover {len(mask)} rows, the NLP has {built.n_g}")
        built.solvers["rti_com_rows"] = mask
    return built.solvers["rti_com_rows"]


_REDUCED_CACHE = 64  # row-set QP solvers kept per NLP (each a casadi conic, ~1 ms to build)


def _reduced_solver(built, cfg: RTIConfig, rows: np.ndarray):
    """(A's sparsity on `rows`, the nonzero map into the full A's, the conic) for the row set."""
    fn = rti_functions(built)
    cache = built.solvers.setdefault(("rti_reduced", cfg.qpsol, repr(_plain(cfg.qpsol_options))), {})
    key = rows.tobytes()
    if key not in cache:
        if len(cache) >= _REDUCED_CACHE:
            cache.pop(next(iter(cache)))
        sub, nz = fn["a_sp"].sub(rows.tolist(), list(range(built.n_x)))
        cache[key] = (sub, np.asarray(nz, int),
                      ca.conic("rti_qp_rows", cfg.qpsol, {"h": fn["h_sp"], "a": sub}, _qp_options(cfg.qpsol, cfg.qpsol_options)))
    return cache[key]


def reduced_qp_step(built, cfg: RTIConfig, H, grad_f, J, g, x, lam_g, lam_x):
    """qp_step with cfg.com_rows 'near': the QP on the rows other than the CoM polytopes' and the
    CoM rows within cfg.com_row_margin of their bound at x; a dropped row the step violates (linearised, g + J dx) joins and the QP is
    solved again. Returns qp_step's tuple with the multipliers on every row (zero on the dropped
    ones), the rows of the last QP and the number of re-solves."""
    com = com_row_mask(built)
    lo, hi = built.lbg - g, built.ubg - g
    # by slack alone: an interior point's multipliers of inactive rows are ~mu / slack, not zero
    # (1e-5 on the smoke cycle), and an active row has slack ~0 at a converged warm start
    keep = ~com | (np.minimum(hi, -lo) < cfg.com_row_margin)
    Jd = ca.DM(J)
    jac_nz = np.asarray(Jd.nonzeros())
    for rnd in range(COM_ROW_ROUNDS):
        rows = np.flatnonzero(keep)
        sub, nz, S = _reduced_solver(built, cfg, rows)
        d, la, lx, status, ok, err = qp_step(S, h=H, g=grad_f, a=ca.DM(sub, jac_nz[nz]), lba=lo[rows], uba=hi[rows],
                                             lbx=built.lbx - x, ubx=built.ubx - x, x0=np.zeros_like(x),
                                             lam_a0=lam_g[rows], lam_x0=lam_x)
        if not ok:
            return d, la, lx, status, ok, err, len(rows), rnd
        lin = np.asarray(Jd @ d).reshape(-1)
        viol = ~keep & ((lin > hi + COM_ROW_VIOL) | (lin < lo - COM_ROW_VIOL))
        if not viol.any():
            full = np.zeros(built.n_g)
            full[rows] = la
            return d, full, lx, status, True, "", len(rows), rnd
        keep |= viol
    return (None, None, None, "com_rows_not_settled", False,
            f"dropped CoM rows still violated after {COM_ROW_ROUNDS} QPs", len(rows), COM_ROW_ROUNDS - 1)


def solve_rti(built, cfg: RTIConfig, p: np.ndarray, x0: np.ndarray, lam_g0=None, lam_x0=None,
              iterations: int | None = None) -> RTIResult:
    """`iterations` (default cfg.iterations) full SQP steps from (x0, lam_g0, lam_x0). Never raises
    for solver trouble: a failed QP ends it with status RTI_QP_Failed (success False)."""
    if cfg.layout == "stagewise":
        return solve_rti_stagewise(built, cfg, p, x0, lam_g0, lam_x0, iterations)
    n_it = int(cfg.iterations if iterations is None else iterations)
    t0 = time.perf_counter()
    try:
        fn = rti_functions(built)
        S = get_qp_solver(built, cfg) if cfg.com_rows == "all" else None
        if cfg.com_rows != "all":
            com_row_mask(built)
    except Exception as e:  # noqa: BLE001 - recorded outcome
        return RTIResult("build_error", False, 0, time.perf_counter() - t0, None, np.nan, None, None, True, repr(e))
    tot = fn["totals"]
    x = np.asarray(x0, float).copy()
    lam_g = np.zeros(built.n_g) if lam_g0 is None else np.asarray(lam_g0, float).copy()
    lam_x = np.zeros(built.n_x) if lam_x0 is None else np.asarray(lam_x0, float).copy()
    t_eval = t_qp = 0.0
    statuses, ok, error, done = [], True, "", 0
    for _ in range(n_it):
        t1 = time.perf_counter()
        _, grad_f, g, J, H = fn["eval"](x, p, lam_g)
        g = np.asarray(g).reshape(-1)
        t2 = time.perf_counter()
        t_eval += t2 - t1
        if cfg.com_rows == "near":
            dx, new_g, new_x, status, qp_ok, err, n_rows, n_re = reduced_qp_step(built, cfg, H, grad_f, J, g, x,
                                                                                 lam_g, lam_x)
            tot["qp_rows"] += n_rows
            tot["qp_resolves"] += n_re
        else:
            dx, new_g, new_x, status, qp_ok, err = qp_step(S, h=H, g=grad_f, a=J, lba=built.lbg - g, uba=built.ubg - g,
                                                           lbx=built.lbx - x, ubx=built.ubx - x, x0=np.zeros_like(x),
                                                           lam_a0=lam_g, lam_x0=lam_x)
        error = err or error
        t_qp += time.perf_counter() - t2
        statuses.append(status)
        if not qp_ok:
            ok = False
            break
        x, lam_g, lam_x = x + dx, new_g, new_x
        done += 1
    t1 = time.perf_counter()
    f = float(fn["f"](x, p)) if ok else np.nan
    t_eval += time.perf_counter() - t1
    tally(tot, done, ok, t_eval, t_qp)
    wall = time.perf_counter() - t0
    if not ok:
        return qp_failed(done, n_it, wall, error, statuses, t_eval, t_qp)
    return RTIResult(RTI_STATUS, True, done, wall, x, f, lam_g, lam_x, True, "", t_eval, t_qp, tuple(statuses))


def solve_rti_stagewise(built, cfg: RTIConfig, p: np.ndarray, x0: np.ndarray, lam_g0=None, lam_x0=None,
                        iterations: int | None = None) -> RTIResult:
    """solve_rti on the stage-wise form (rti_qp): the warm start mapped in (the globals copied to
    every stage, the multipliers of the reference rows kept, the identity rows' set to zero), the
    same full SQP steps with cfg.hessian, the iterate and multipliers mapped back to the reference
    layout. Never raises for solver trouble."""
    n_it = int(cfg.iterations if iterations is None else iterations)
    t0 = time.perf_counter()
    try:
        prob = rti_qp.stagewise_problem(built, cfg.hessian)
        S = rti_qp.qp_solver(prob, cfg.qpsol, _qp_options(cfg.qpsol, cfg.qpsol_options))
    except Exception as e:  # noqa: BLE001 - recorded outcome (e.g. a horizon with no stage-wise form)
        return RTIResult("build_error", False, 0, time.perf_counter() - t0, None, np.nan, None, None, True, repr(e))
    sw, sign, tot = prob["sw"], prob["sign"], prob["totals"]
    z = sw.from_reference(x0)
    lam_g = np.zeros(len(sign))
    if lam_g0 is not None:
        sel = sw.g_ref_rows >= 0
        lam_g[sel] = np.asarray(lam_g0, float).reshape(-1)[sw.g_ref_rows[sel]]
        lam_g *= sign  # the multipliers of the sign-flipped gap rows
    lam_x = np.zeros(len(z))
    if lam_x0 is not None:  # bounds live on the primary (stage-0) copy of the globals only
        lam_x[prob["primary"]] = sw.from_reference(np.asarray(lam_x0, float))[prob["primary"]]
    h_sp, a_sp = prob["h_sp"], prob["a_sp"]
    lbg, ubg = prob["lbg"], prob["ubg"]
    t_eval = t_qp = t_cvx = 0.0
    statuses, ok, error, done = [], True, "", 0
    for _ in range(n_it):
        t1 = time.perf_counter()
        grad_f, g, jac_nz, hess_nz = (np.asarray(v).reshape(-1) for v in prob["eval"](z, p, lam_g))
        t2 = time.perf_counter()
        t_eval += t2 - t1
        if cfg.hessian != "exact":
            hess_nz = rti_qp.convexify(prob, hess_nz, cfg.hessian_reg)
        t3 = time.perf_counter()
        t_cvx += t3 - t2
        dz, new_g, new_x, status, qp_ok, err = qp_step(S, h=ca.DM(h_sp, hess_nz), g=grad_f, a=ca.DM(a_sp, jac_nz),
                                                       lba=lbg - g, uba=ubg - g, lbx=sw.lbz - z, ubx=sw.ubz - z,
                                                       x0=np.zeros_like(z), lam_a0=lam_g, lam_x0=lam_x)
        error = err or error
        t_qp += time.perf_counter() - t3
        statuses.append(status)
        if not qp_ok:
            ok = False
            break
        z, lam_g, lam_x = z + dz, new_g, new_x
        done += 1
    t1 = time.perf_counter()
    x = sw.to_reference(z)
    f = float(prob["f_ref"](x, p)) if ok else np.nan
    t_eval += time.perf_counter() - t1
    tally(tot, done, ok, t_eval, t_qp, t_cvx)
    wall = time.perf_counter() - t0
    if not ok:
        return qp_failed(done, n_it, wall, error, statuses, t_eval, t_qp, t_cvx)
    lam_g_ref = sw.lam_g_to_reference(sign * lam_g, built.n_g)
    return RTIResult(RTI_STATUS, True, done, wall, x, f, lam_g_ref, sw.lam_x_to_reference(lam_x), True, "",
                     t_eval, t_qp, tuple(statuses), t_cvx)
