"""fatrop (a Riccati-based interior-point solver for optimal control, through CasADi) on the
stage-wise form of the centroidal NLP (`pipeline.formulations.centroidal.stagewise`).

The structure is given to CasADi explicitly (`structure_detection: manual`, nx / nu / ng per
stage): `auto` guesses it from the Jacobian's sparsity and can return a wrong answer. A solve
takes and returns vectors in the reference NLP's layout, so warm starts, `unpack` and the
verifier are the same as for IPOPT; its objective is the reference NLP's cost at the returned
point. fatrop's options are checked against fatrop's own option registry before work.
"""
from __future__ import annotations

import ctypes
import difflib
import os
import time

import casadi as ca
import numpy as np

from pipeline.checks import ConfigError
from pipeline.solvers.result import SolveResult

# fatrop 1.1.8's registered options (fatrop_ocp_c_option_type >= 0), for the error message only:
# the check itself asks the library
KNOWN_OPTIONS = (
    "acceptable_iter", "alpha_min_frac", "alpha_red_factor", "barrier_tol_factor", "bound_frac",
    "bound_mult_reset_treshold", "bound_push", "compl_inf_tol", "constr_mult_reset_treshold", "constr_viol_tol",
    "delta", "delta_c_stripe", "delta_w0", "delta_wmin", "eta_phi", "filter_reset_trigger", "gamma_phi",
    "gamma_theta", "kappa_c", "kappa_soc", "kappa_wmin", "kappa_wplus", "kappa_wplusem", "lam_max",
    "linsol_diagnostic", "linsol_increased_accuracy", "linsol_it_ref", "linsol_lu_fact_tol",
    "linsol_perturbed_mode", "linsol_perturbed_mode_param", "max_filter_resets", "max_iter", "max_soc",
    "max_soft_resto_iters", "mu_allow_fast_monotone_decrease", "mu_init", "mu_linear_decrease_factor",
    "mu_superlinear_decrease_power", "obj_max_incr", "print_level", "resto_failure_feasibility_treshold",
    "s_phi", "s_theta", "soft_rest_pd_error_reduction_factor", "tau_min", "theta_max", "theta_max_fact",
    "theta_min", "theta_min_fact", "tiny_step_tol", "tiny_step_y_tol", "tol", "tol_acceptable", "tolerance",
    "watchdog_shortened_iter_trigger", "watchdog_trial_iter_max")
_TYPES = {0: "a number", 1: "an integer", 2: "true/false", 3: "a string"}
_option_type_fn = None


def _option_type(name: str) -> int:
    """fatrop's type code of option `name` (0 double, 1 int, 2 bool, 3 string; -1: no such
    option), asked from the library CasADi loads (the same call CasADi makes at solve time)."""
    global _option_type_fn
    if _option_type_fn is None:
        lib = ctypes.CDLL(os.path.join(os.path.dirname(ca.__file__), "libfatrop.so"))
        fn = lib.fatrop_ocp_c_option_type
        fn.argtypes, fn.restype = [ctypes.c_char_p], ctypes.c_int
        _option_type_fn = fn
    return int(_option_type_fn(str(name).encode()))


def _type_ok(code: int, v) -> bool:
    if code == 0:
        return isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v)
    if code == 1:
        return isinstance(v, int) and not isinstance(v, bool)
    if code == 2:
        return isinstance(v, bool)
    return isinstance(v, str)


def fatrop_options(cfg) -> dict:
    """The option dict handed to fatrop for a SolverConfig (ours, then `solver.extra`)."""
    return {"max_iter": int(cfg.max_iter), "tol": float(cfg.tol), "constr_viol_tol": float(cfg.constr_viol_tol),
            "print_level": int(cfg.print_level), **cfg.extra}


def check_fatrop_options(cfg) -> None:
    """Every option handed to fatrop is one fatrop registers, with a value of its type; an
    unknown name would otherwise fail inside every solve (CasADi sets options at solve time)."""
    for k, v in fatrop_options(cfg).items():
        where = f"solver.extra.{k}" if k in cfg.extra else f"solver ({k})"
        code = _option_type(k)
        if code < 0:
            near = difflib.get_close_matches(str(k), KNOWN_OPTIONS, n=4)
            raise ConfigError(f"{where}: got {v!r}; fatrop has no option {k!r}"
                              + (f" (close: {near})" if near else "") + f"; allowed: {list(KNOWN_OPTIONS)}")
        if not _type_ok(code, v):
            raise ConfigError(f"{where}: got {v!r}; fatrop's {k!r} takes {_TYPES.get(code, 'another type')}")


def stagewise_of(built):
    """The stage-wise form of `built`, built once and shared by its views (`for_swing`)."""
    from pipeline.formulations.centroidal.stagewise import build_stagewise

    if "stagewise" not in built.solvers:
        built.solvers["stagewise"] = build_stagewise(built)
    return built.solvers["stagewise"]


def get_fatrop_solver(built, cfg):
    """casadi nlpsol('fatrop') of `built`'s stage-wise form, cached per option set."""
    sw = stagewise_of(built)
    fopts = fatrop_options(cfg)
    key = ("fatrop", repr(sorted(fopts.items())))
    if key not in sw.solvers:
        opts = {"expand": True, "print_time": False, "error_on_fail": False, **sw.structure(), "fatrop": fopts}
        sw.solvers[key] = ca.nlpsol("rhp_fatrop", "fatrop", sw.nlp, opts)
    return sw.solvers[key]


def reference_cost(built):
    """The reference NLP's cost as a Function of (x, p)."""
    if "cost_fn" not in built.solvers:
        built.solvers["cost_fn"] = ca.Function("ref_cost", [built.nlp["x"], built.nlp["p"]], [built.nlp["f"]])
    return built.solvers["cost_fn"]


def solve_fatrop(built, cfg, p, x0):
    """One fatrop solve of `built` from x0 (reference layout). Never raises for solver trouble."""
    try:
        S = get_fatrop_solver(built, cfg)
        sw = stagewise_of(built)
    except Exception as e:  # noqa: BLE001 - recorded outcome (e.g. an mf horizon has no stage-wise form)
        return SolveResult("build_error", False, 0, 0.0, None, np.nan, None, None, False, repr(e))
    t0 = time.perf_counter()
    try:
        out = S(x0=sw.from_reference(x0), p=p, lbx=sw.lbz, ubx=sw.ubz, lbg=sw.lbg, ubg=sw.ubg)
        wall = time.perf_counter() - t0
        st = S.stats()
    except Exception as e:  # noqa: BLE001
        return SolveResult("exception", False, 0, time.perf_counter() - t0, None, np.nan, None, None, False, repr(e))
    ok = bool(st.get("success", False))
    status = "Succeeded" if ok else f"fatrop_return_{st.get('return_status', 'unknown')}"
    z = np.asarray(out["x"]).reshape(-1)
    x = sw.to_reference(z)
    if not np.all(np.isfinite(x)):
        ok = False
    f = float(reference_cost(built)(x, p)) if np.all(np.isfinite(x)) else np.nan
    lam_g = sw.lam_g_to_reference(np.asarray(out["lam_g"]).reshape(-1), built.n_g)
    lam_x = sw.lam_x_to_reference(np.asarray(out["lam_x"]).reshape(-1))
    return SolveResult(status, ok, int(st.get("iter_count", -1)), wall, x, f, lam_g, lam_x, False)
