"""The outcome of one NLP solve, whichever solver ran it (pipeline.solvers.nlp, .fatrop)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class SolveResult:
    status: str
    success: bool
    iterations: int
    wall_time: float
    x: np.ndarray | None
    f: float
    lam_g: np.ndarray | None
    lam_x: np.ndarray | None
    warm: bool
    error: str = ""
