"""Per-solve numeric data of one RHP cycle (`CycleProblem`, the oracle's `LocalObjective`) and the
NLP parameter vector they fill (`pack_parameters`): like Pinocchio's Data, these change every
solve while the built NLP (the Model) stays."""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from pipeline.formulations.centroidal.config import SIDES

if TYPE_CHECKING:
    from pipeline.formulations.centroidal.build import BuiltNLP
    from pipeline.formulations.centroidal.solution import CentroidalSolution


@dataclass
class CycleProblem:
    """Numeric data of one RHP cycle (all world frame)."""

    x_init: np.ndarray  # (9,) c, c_dot, L
    foot_pos: dict  # side -> (3,) position of the foot centre before the execution step
    foot_rot: dict  # side -> (3,3) patch rotation of that foot (world <- patch)
    landing_rot: list  # per step (3,3)
    landing_A: list  # per step (4,3) edge half-spaces of the landing patch
    landing_b: list  # per step (4,)
    landing_d: list  # per step, plane offset n.p = d
    goal: np.ndarray  # (3,)
    local_objective: "LocalObjective | None" = None  # eq. 25-26 targets (terminal="local_objective")

    @staticmethod
    def from_patches(x_init, foot_pos, foot_patch, landing_patches, goal,
                     local_objective: "LocalObjective | None" = None, lateral_patch_margin: float = 0.0,
                     edge_margins=None) -> "CycleProblem":
        """foot_patch: side -> Patch under that foot; landing_patches: list of Patch per step.
        lateral_patch_margin (m): the landing foot's contact points kept this far inside the patch's
        side edges (the edges along the walking direction x, one of them the seam between the
        left and right rows). edge_margins (ours; FormulationConfig.edge_margins): per landing
        patch, a margin per edge of Patch.halfspaces; the larger of the two applies."""
        A, b, d, R = [], [], [], []
        for j, p in enumerate(landing_patches):
            Ai, bi = p.halfspaces()
            side_edge = np.abs(Ai[:, 1]) > np.abs(Ai[:, 0])  # unit normals
            margin = lateral_patch_margin * side_edge
            if edge_margins is not None:
                margin = np.maximum(margin, edge_margins[j])
            bi = bi - margin
            n, di = p.plane()
            A.append(Ai), b.append(bi), d.append(di), R.append(p.rotation)
        return CycleProblem(x_init=np.asarray(x_init, float),
                            foot_pos={s: np.asarray(v, float) for s, v in foot_pos.items()},
                            foot_rot={s: foot_patch[s].rotation for s in SIDES},
                            landing_rot=R, landing_A=A, landing_b=b, landing_d=d,
                            goal=np.asarray(goal, float), local_objective=local_objective)


@dataclass
class LocalObjective:
    """What the oracle predicts for one cycle (eq. 22): the execution horizon's terminal state x*,
    its footstep p* and phase switching times t~^1 < t~^2 < t~^3 (cumulative), plus the slack
    epsilon of eq. 26 (thesis: 0.6 on moderate slopes, 0.15 on large ones)."""

    x_terminal: np.ndarray  # (9,) x*
    footstep: np.ndarray  # (3,) p*
    switching_times: np.ndarray  # (3,) t~^q
    duration_slack: float = 0.15  # epsilon

    @staticmethod
    def from_solution(sol: "CentroidalSolution", duration_slack: float = 0.15) -> "LocalObjective":
        """The ground truth's targets: execution horizon of a multi-step solve."""
        return LocalObjective(sol.execution_terminal_state.copy(), sol.footsteps[0].copy(),
                              np.cumsum(sol.phase_durations[0]), duration_slack)


def parameter_layout(n_steps: int, terminal: str = "goal", n_com: int = 0, n_foot: int = 0,
                     steep_single_support: bool = False):
    """name -> (offset, size) of the parameter vector (NLP foot labels; see `BuiltNLP.side_map`).
    n_com / n_foot: rows of the CoM (eq. 16) and relative-foot (eq. 15) polytope parameters;
    steep_single_support: each step's single-support lower bound (formulation.steep_single_support)."""
    lay, off = {}, 0
    def add(name, size):
        nonlocal off
        lay[name] = (off, size)
        off += size
    add("x_init", 9)
    for s in SIDES:
        add(f"foot_pos_{s}", 3)
        add(f"foot_rot_{s}", 9)
        add(f"com_A_{s}", 3 * n_com)
        add(f"com_b_{s}", n_com)
        add(f"foot_A_{s}", 3 * n_foot)
        add(f"foot_b_{s}", n_foot)
    for j in range(n_steps):
        add(f"rot_{j}", 9)
        add(f"A_{j}", 12)
        add(f"b_{j}", 4)
        add(f"d_{j}", 1)
        if steep_single_support:
            add(f"ss_min_{j}", 1)
    add("goal", 3)
    if terminal == "local_objective":
        add("x_star", 9)
        add("p_star", 3)
        add("t_tilde", 3)
        add("epsilon", 1)
    return lay, off


def _padded(A: np.ndarray, b: np.ndarray, rows: int) -> tuple[np.ndarray, np.ndarray]:
    """A polytope with `rows` inequalities: extra rows 0 x <= 1 (always satisfied) when the other
    side's polytope of the shared NLP has more facets."""
    A, b = np.asarray(A, float), np.asarray(b, float)
    pad = rows - len(b)
    return np.vstack([A, np.zeros((pad, 3))]), np.r_[b, np.ones(pad)]


def pack_parameters(built: "BuiltNLP", prob: CycleProblem, polytopes=None) -> np.ndarray:
    """The NLP's parameter vector for one cycle: the world's feet put on the NLP's foot labels.
    `polytopes`: this cycle's (eq. 15-16) values if not the built ones (formulation.tilt_polytopes)."""
    shape, poly = built.shape, (built.polytopes if polytopes is None else polytopes)
    lay, n = built.param_layout
    P = np.zeros(n)
    def put(name, val):
        o, s = lay[name]
        P[o:o + s] = np.asarray(val, float).reshape(-1, order="F")  # column-major like casadi reshape
    put("x_init", prob.x_init)
    for s in SIDES:
        lab = built.side_map[s]
        put(f"foot_pos_{lab}", prob.foot_pos[s])
        put(f"foot_rot_{lab}", prob.foot_rot[s])
        for kind, pol in (("com", poly.com(s)), ("foot", poly.foot(s))):
            A, b = _padded(pol.A, pol.b, lay[f"{kind}_b_{lab}"][1])
            put(f"{kind}_A_{lab}", A)
            put(f"{kind}_b_{lab}", b)
    for j in range(shape.n_steps):
        put(f"rot_{j}", prob.landing_rot[j])
        put(f"A_{j}", prob.landing_A[j])
        put(f"b_{j}", prob.landing_b[j])
        put(f"d_{j}", [prob.landing_d[j]])
        if f"ss_min_{j}" in lay:  # the stance patch of step j's single support: where the foot stands
            # before step 0 (the NLP swings its label "L" first), else the previous step's landing
            R = (prob.foot_rot[next(s for s in SIDES if built.side_map[s] == "R")] if j == 0
                 else prob.landing_rot[j - 1])
            put(f"ss_min_{j}", [built.cfg.single_support_min(R)])
    put("goal", prob.goal)
    if shape.terminal == "local_objective":
        lo = prob.local_objective
        if lo is None:
            raise ValueError("terminal=local_objective needs CycleProblem.local_objective")
        put("x_star", lo.x_terminal)
        put("p_star", lo.footstep)
        put("t_tilde", lo.switching_times)
        put("epsilon", [lo.duration_slack])
    return P
