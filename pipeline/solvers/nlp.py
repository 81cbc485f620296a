"""IPOPT (MUMPS) / fatrop option sets, warm starts, and a failure-tolerant `solve`.

Solver facts measured here: `expand=True` (SX) is 2.5-3.5x faster; warm start with the shifted
previous solution, `warm_start_init_point` and `mu_init` 1e-4; `mumps_pivot_order`.
A solver failure (or an exception inside CasADi) is a recorded outcome, never an exception.
"""
from __future__ import annotations

import contextlib
import io
import os
import sys
import tempfile
import time
from dataclasses import dataclass, field, fields

import casadi as ca
import numpy as np

from pipeline.checks import ConfigError, check_range
from pipeline.solvers.result import SolveResult

SOLVERS = ("ipopt", "fatrop")
SUCCESS_STATUSES = ("Solve_Succeeded", "Solved_To_Acceptable_Level", "Succeeded")


@dataclass
class SolverConfig:
    """Config group `solver/`."""

    name: str = "ipopt"
    max_iter: int = 500
    tol: float = 1e-6
    constr_viol_tol: float = 1e-6
    acceptable: bool = False  # accept "Solved_To_Acceptable_Level" as success
    warm_start: bool = True  # shifted previous solution as x0
    warm_start_duals: bool = True  # also pass lam_g0 / lam_x0 (same-layout previous solve)
    warm_mu_init: float = 1e-3  # measured on moderate terrains, N_k 8: 1e-3 with push 1e-4 best
    warm_bound_push: float = 1e-4  # IPOPT warm_start_{bound,mult_bound,slack_bound}_push
    mumps_pivot_order: int = 0  # 0 (AMD) measured ~15 % faster than the default here; -1: IPOPT default
    # IPOPT's default gradient-based scaling shrinks the cost (weights up to 1e4, eq. 12-13, 25)
    # by its largest gradient; unscaled, PS1 at N_k 8 takes 32.5 instead of 39 iterations (and
    # PS3 46.5 instead of 52.5, mf3 28 instead of 37), measured on the bench terrains. The
    # termination test on the unscaled constraint violation is the same either way.
    nlp_scaling_method: str = "none"
    max_wall_time: float = 60.0  # s per solve (IPOPT max_wall_time); 0 = none
    print_level: int = 0
    extra: dict = field(default_factory=dict)  # further solver options, e.g. {"mu_strategy": "adaptive"}

    def __post_init__(self):
        check_range("solver.name", self.name, choices=SOLVERS)
        check_range("solver.max_iter", self.max_iter, lo=1)
        check_range("solver.tol", self.tol, lo=1e-12, hi=1.0)
        check_range("solver.constr_viol_tol", self.constr_viol_tol, lo=1e-12, hi=1.0)
        check_range("solver.warm_mu_init", self.warm_mu_init, lo=1e-12, hi=10.0)
        check_range("solver.warm_bound_push", self.warm_bound_push, lo=1e-12, hi=0.5)
        check_range("solver.mumps_pivot_order", self.mumps_pivot_order, lo=-1, hi=7)
        check_range("solver.nlp_scaling_method", self.nlp_scaling_method,
                    choices=("none", "gradient-based"))  # equilibration-based needs HSL's MC19
        check_range("solver.max_wall_time", self.max_wall_time, lo=0.0)
        check_range("solver.print_level", self.print_level, lo=0, hi=12)
        if not isinstance(self.extra, dict):
            raise ConfigError(f"solver.extra: got {self.extra!r}; give a mapping of solver options")
        if self.name == "ipopt":
            check_ipopt_options(self)
        elif self.name == "fatrop":  # fatrop's own option registry, before work
            from pipeline.solvers.fatrop import check_fatrop_options

            check_fatrop_options(self)


def _ipopt_rejects(opts_repr: str, ipopt: dict) -> str | None:
    """IPOPT's own complaint about `ipopt` (None: accepted), from building a one-variable NLP
    with them: casadi checks every name against IPOPT's registered options (and IPOPT each
    value against the option's valid settings) when the solver is built, in about 5 ms."""
    if opts_repr in _OPTION_VERDICTS:
        return _OPTION_VERDICTS[opts_repr]
    x = ca.SX.sym("x")
    out = tempfile.TemporaryFile(mode="w+b")
    sys.stdout.flush()
    saved = os.dup(1)
    os.dup2(out.fileno(), 1)  # IPOPT prints the reason (valid settings) to stdout, not into the error
    said_py = io.StringIO()  # casadi's python build prints IPOPT's messages through sys.stdout
    try:
        with contextlib.redirect_stdout(said_py):
            S = ca.nlpsol("option_check", "ipopt", {"x": x, "f": (x - 1) ** 2},
                          {"ipopt": ipopt, "print_time": False, "error_on_fail": False})
            # some options fail only when the solve starts (a linear_solver not built into this
            # IPOPT, e.g. ma27 without HSL): one solve of the one-variable NLP (~5 ms) shows them
            S(x0=0.0)
            status = str(S.stats().get("return_status", ""))
        verdict = None if status != "Invalid_Option" else (
            "a solve with these options returns Invalid_Option (e.g. a linear_solver not built into "
            "this IPOPT; built here: mumps, spral)")
    except RuntimeError as e:
        verdict = str(e)
    finally:
        sys.stdout.flush()
        _fflush_c_stdout()  # IPOPT writes through C stdio: its buffer must reach `out` first
        os.dup2(saved, 1)
        os.close(saved)
    if verdict is not None:
        out.seek(0)
        text = said_py.getvalue() + out.read().decode(errors="replace")
        said = " ".join(line.strip() for line in text.splitlines()
                        if line.strip() and not line.startswith("#"))
        reason = verdict.strip().splitlines()[-1].split(": ", 1)[-1] if "No such" in verdict else ""
        verdict = "; ".join(p for p in (reason, said[:400]) if p) or verdict.strip().splitlines()[-1]
    out.close()
    _OPTION_VERDICTS[opts_repr] = verdict
    return verdict


_OPTION_VERDICTS: dict[str, str | None] = {}


def _fflush_c_stdout() -> None:
    try:
        import ctypes

        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):
        pass


def check_ipopt_options(cfg: "SolverConfig") -> None:
    """Every option handed to IPOPT (ours and `solver.extra`), cold and warm, is one IPOPT knows,
    with a valid value: checked before work, so a misspelt option does not turn every solve into
    a `build_error` row of a run that exits 0."""
    for warm in (False, True):
        ipopt = dict(_options(cfg, warm)["ipopt"])
        # quiet unless the user set them: their own sb / print_level are checked like any key
        ipopt.update({k: v for k, v in (("sb", "yes"), ("print_level", 0)) if k not in cfg.extra})
        if _ipopt_rejects(repr(sorted(ipopt.items(), key=lambda t: t[0])), ipopt) is None:
            continue
        base = {k: v for k, v in ipopt.items() if k not in cfg.extra}
        for k, v in cfg.extra.items():  # name the offending key
            why = _ipopt_rejects(repr(sorted(dict(base, **{k: v}).items())), dict(base, **{k: v}))
            if why is not None:
                raise ConfigError(f"solver.extra.{k}: got {v!r}; IPOPT rejects it: {why}")
        why = _ipopt_rejects(repr(sorted(ipopt.items(), key=lambda t: t[0])), ipopt)
        raise ConfigError(f"solver: IPOPT rejects the option set{' (warm start)' if warm else ''}: {why}")


def _options(cfg: SolverConfig, warm: bool) -> dict:
    if cfg.name == "ipopt":
        ip = {"max_iter": cfg.max_iter, "tol": cfg.tol, "constr_viol_tol": cfg.constr_viol_tol,
              "print_level": cfg.print_level, "linear_solver": "mumps", "sb": "yes",
              "nlp_scaling_method": cfg.nlp_scaling_method}
        if cfg.mumps_pivot_order >= 0:
            ip["mumps_pivot_order"] = cfg.mumps_pivot_order
        if cfg.max_wall_time > 0:
            ip["max_wall_time"] = cfg.max_wall_time
        if warm:
            ip["warm_start_init_point"] = "yes"
            ip["mu_init"] = cfg.warm_mu_init
            ip["warm_start_bound_push"] = cfg.warm_bound_push
            ip["warm_start_mult_bound_push"] = cfg.warm_bound_push
            ip["warm_start_slack_bound_push"] = cfg.warm_bound_push
        ip.update(cfg.extra)
        return {"expand": True, "print_time": False, "ipopt": ip, "error_on_fail": False}
    # fatrop: on the stage-wise form, structure given explicitly (pipeline.solvers.fatrop)
    from pipeline.solvers.fatrop import fatrop_options

    return {"fatrop": fatrop_options(cfg)}


def derivative_functions(built) -> dict:
    """grad_f, jac_g and the (upper-triangular) Lagrangian Hessian of `built`'s SX NLP, generated
    once and handed to every IPOPT instance of it (cold, warm, other options): generating them is
    ~90 % of an nlpsol construction (0.9 s of 1.0 s at PS1, N_k 8), which every worker process
    otherwise repeats per instance."""
    if "derivatives" not in built.solvers:
        nlp = built.nlp
        x, p, f, g = nlp["x"], nlp["p"], nlp["f"], nlp["g"]
        lam_f, lam_g = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", g.shape[0])
        hess = ca.triu(ca.hessian(lam_f * f + ca.dot(lam_g, g), x)[0])
        built.solvers["derivatives"] = {
            "grad_f": ca.Function("nlp_grad_f", [x, p], [f, ca.gradient(f, x)], ["x", "p"], ["f", "grad_f_x"]),
            "jac_g": ca.Function("nlp_jac_g", [x, p], [g, ca.jacobian(g, x)], ["x", "p"], ["g", "jac_g_x"]),
            "hess_lag": ca.Function("nlp_hess_l", [x, p, lam_f, lam_g], [hess], ["x", "p", "lam_f", "lam_g"],
                                    ["triu_hess_gamma_x_x"])}
    return built.solvers["derivatives"]


def get_solver(built, cfg: SolverConfig, warm: bool):
    """casadi nlpsol for `built` (a BuiltNLP), cached on it per (solver, warm, options)."""
    if cfg.name == "fatrop":  # the stage-wise form's solver (cached on it)
        from pipeline.solvers.fatrop import get_fatrop_solver

        return get_fatrop_solver(built, cfg)
    key = (cfg.name, warm, repr(sorted(_options(cfg, warm).items(), key=lambda t: t[0])))
    if key not in built.solvers:
        opts = _options(cfg, warm)
        if cfg.name == "ipopt" and isinstance(built.nlp["x"], ca.SX):
            opts.update(derivative_functions(built))
        built.solvers[key] = ca.nlpsol(f"rhp_{cfg.name}", cfg.name, built.nlp, opts)
    return built.solvers[key]


def solve(built, cfg: SolverConfig, p: np.ndarray, x0: np.ndarray, lam_g0=None, lam_x0=None,
          warm: bool = False) -> SolveResult:
    """Solve once. Never raises for solver trouble: the status string says what happened."""
    if cfg.name == "fatrop":  # the primal guess only: fatrop takes no multipliers here
        from pipeline.solvers.fatrop import solve_fatrop

        return solve_fatrop(built, cfg, p, x0)
    warm = bool(warm and cfg.name == "ipopt")
    try:
        S = get_solver(built, cfg, warm)
    except Exception as e:  # noqa: BLE001 - recorded outcome
        return SolveResult("build_error", False, 0, 0.0, None, np.nan, None, None, warm, repr(e))
    args = dict(x0=x0, p=p, lbx=built.lbx, ubx=built.ubx, lbg=built.lbg, ubg=built.ubg)
    if warm and cfg.warm_start_duals and lam_g0 is not None and lam_x0 is not None:
        args["lam_g0"], args["lam_x0"] = lam_g0, lam_x0
    t0 = time.perf_counter()
    try:
        out = S(**args)
        wall = time.perf_counter() - t0
        st = S.stats()
    except Exception as e:  # noqa: BLE001
        return SolveResult("exception", False, 0, time.perf_counter() - t0, None, np.nan, None, None,
                           warm, repr(e))
    status = str(st.get("return_status", "unknown"))
    ok = bool(st.get("success", False))
    if status == "Solved_To_Acceptable_Level":
        ok = cfg.acceptable
    x = np.asarray(out["x"]).reshape(-1)
    if not np.all(np.isfinite(x)):
        ok = False
    return SolveResult(status, ok, int(st.get("iter_count", -1)), wall, x, float(out["f"]),
                       np.asarray(out["lam_g"]).reshape(-1), np.asarray(out["lam_x"]).reshape(-1), warm)


def check_setting_names(over: dict, where: str) -> None:
    """Every key of `over` is a SolverConfig field; else fails naming `where` and the fields."""
    names = [f.name for f in fields(SolverConfig)]
    for k in over or {}:
        if k not in names:
            raise ConfigError(f"{where}: {k!r} is not a solver setting; allowed: {names}")


def with_settings(base: dict, over: dict, where: str) -> dict:
    """`base` (a solver section as a dict) with `over`'s SolverConfig fields replaced; a name that is
    no field, or a value SolverConfig refuses, fails naming `where`."""
    check_setting_names(over, where)
    merged = dict(base, **(over or {}))
    try:
        SolverConfig(**merged)
    except ConfigError as e:
        raise ConfigError(f"{where}: {e}") from None
    return merged
