"""NLP solver option sets and a solve() that never raises on solver failure."""
from pipeline.solvers.nlp import SolveResult, SolverConfig, get_solver, solve

__all__ = ["SolveResult", "SolverConfig", "get_solver", "solve"]
