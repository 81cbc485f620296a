"""Multi-step centroidal trajectory optimisation (thesis ch. 4.4, eq. 11-18) and its multi-fidelity
prediction horizons (ch. 5, eq. 19-21), built once per horizon shape as a CasADi NLP.

Horizon vocabulary (our reading of the issue / thesis):
  * execution_horizon: always ONE step (3 phases) modelled with the full centroidal dynamics.
  * prediction_horizon: `prediction_steps` further steps. "baseline with 1 prediction step" is a
    2-step NLP (execution step + 1 predicted step); "the execution horizon alone" is
    prediction_steps = 0, a 1-step NLP.
  * method: "baseline" (centroidal model everywhere, phase durations free), "mf1" (prediction
    horizon with linear CoM dynamics only, eq. 17a-b + 19), "mf2" (linear CoM dynamics plus the
    convex relaxation of the angular dynamics eq. 20-21, rectangular feet), "mf3" (as mf2 with point
    feet). In mf1-3 the prediction-horizon phase durations are fixed constants.
  * execution -> prediction junction: in mf2/mf3 the relaxed torque (eq. 21a) drives a bounded,
    penalised angular momentum that starts from the execution horizon's terminal L
    (`_relaxed_angular_momentum`); before a step without any L model (mf1) the execution horizon
    ends with L = 0 (`_junction_angular_momentum`). Without either, the terminal L of the execution
    horizon was free and the next cycle started from a state it could not recover from.

Each step = 3 phases: pre-swing double support, swing (single support), post-landing double
support (Fig. 12). A phase has N_k Euler intervals of length tau = duration / N_k (eq. 17). The
state at knot 0 is the parameter x_init (eq. 11b); states x_1..x_K are variables.

Pieces (one function per concept): `_variables`, `_dynamics_*`, `_contact_constraints`,
`_kinematics_constraints`, `_costs`; `build_nlp` assembles them. Parameters of the NLP (so a
cycle only re-solves): x_init, the two initial foot positions and patch rotations, per step the
landing patch (rotation, 4 edge half-spaces, plane offset), the goal, and the kinematic polytopes.

Feet by role, not by side: the symbolic NLP is built once per horizon shape with the execution
step swinging foot "L" of the NLP, and the polytopes (eq. 15-16) are parameters, so the same NLP,
its derivatives and IPOPT instances serve both swing sides; `BuiltNLP.for_swing("R")` is a view
that maps the world's feet onto the NLP's (names, step info, parameter packing). Halving the
builds matters because each worker process builds every shape it meets (~1 s each).

Forces are decision variables in each contact patch's own frame (f_hat), world force = R f_hat, so
the linearised friction cone (eq. 18) and unilaterality are linear in the variables.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from pipeline.checks import ConfigError, check_range
from pipeline.kinematics.polytopes import KinematicPolytopes
from pipeline.robots.talos import RobotModel

METHODS = ("baseline", "mf1", "mf2", "mf3")
TERMINALS = ("goal", "local_objective")
STEP_MODELS = ("centroidal", "mf1", "mf2", "mf3")
SIDES = ("L", "R")
N_PHASES = 3  # per step
NX_FULL, NX_LIN = 9, 6


@dataclass
class FormulationConfig:
    """Config group `formulation/` (REFERENCE.md, Humanoid centroidal TO and Multi-fidelity)."""

    knots_per_phase: int = 8  # N_k
    mu: float = 0.3  # eq. 18
    force_max: float = 400.0  # |f_hat| per component, N
    local_objective_weight: float = 1.0e4  # eq. 25 (REFERENCE: 1e4)
    friction_cone: str = "generators"  # eq. 18 as pyramid-edge weights (bounds) or "rows" (4 rows per point)
    L_max: float = 5.0  # |L| per component
    com_vel_x: tuple = (0.0, 1.5)
    com_vel_yz: float = 1.5
    double_support: tuple = (0.05, 0.5)  # phase-duration bounds, s
    single_support: tuple = (0.7, 1.2)
    goal: tuple = (30.0, 0.0, 0.75)  # x_g position (eq. 13)
    terminal_weights: tuple = (10.0, 10.0, 0.0)  # on (x, y, z) of the terminal CoM
    foot_inside_patch: bool = True  # all 4 contact points on the patch, else only the centre (eq. 14)
    prediction_phase_durations: tuple = (0.2, 0.5, 0.2)  # mf1-3 prediction horizon, fixed
    mf_com_height: tuple = (0.5, 0.9)  # mf prediction: CoM height in the stance-foot frame (REFERENCE: 0.65-0.75 was infeasible on slopes)
    psi_max: float = 0.55  # trust region of eq. 21b-c (normalised)
    psi_weight: float = 1000.0  # weight of the eq. 20-21 cost tau * sum psi^2: it keeps psi+- on the lower bounds of
    #   eq. 21b-c, so psi+ - psi- ~ a*b (eq. 21a) is tight; with 1 the relaxation is loose (mf2 fails like mf1)
    mf_relaxed_L: bool = True  # mf2/mf3: integrate the relaxed torque (eq. 21a) into a bounded, penalised L
    mf_junction_L: str = "zero"  # L at the end of the execution horizon when the next step has no L:
    #   "zero" (constraint L_T = 0), "cost" (held-L cost T_pred |L_T|^2), "none" (unconstrained)
    lever_scale: float = 1.5  # max leg length used to normalise lever arms (eq. 20-21)
    force_scale: float = 400.0  # normalises forces in eq. 20-21

    def __post_init__(self):
        check_range("formulation.knots_per_phase", self.knots_per_phase, lo=1, hi=50)
        check_range("formulation.mu", self.mu, lo=0.01, hi=2.0)
        check_range("formulation.force_max", self.force_max, lo=1.0)
        check_range("formulation.L_max", self.L_max, lo=0.0)
        check_range("formulation.psi_max", self.psi_max, lo=0.0)
        check_range("formulation.psi_weight", self.psi_weight, lo=0.0)
        check_range("formulation.local_objective_weight", self.local_objective_weight, lo=0.0)
        for key in ("double_support", "single_support", "com_vel_x", "mf_com_height"):
            v = tuple(getattr(self, key))
            if len(v) != 2 or v[0] > v[1]:
                raise ConfigError(f"formulation.{key}: must be [lo, hi] with lo <= hi, got {list(v)}")
        if self.double_support[0] <= 0:
            raise ConfigError("formulation.double_support: lower bound must be > 0")
        if len(tuple(self.prediction_phase_durations)) != 3 or min(self.prediction_phase_durations) <= 0:
            raise ConfigError("formulation.prediction_phase_durations: three positive durations")
        check_range("formulation.mf_junction_L", self.mf_junction_L, choices=("zero", "cost", "none"))
        check_range("formulation.friction_cone", self.friction_cone, choices=("generators", "rows"))
        if len(tuple(self.goal)) != 3 or len(tuple(self.terminal_weights)) != 3:
            raise ConfigError("formulation.goal / formulation.terminal_weights: three numbers each")

    def phase_bounds(self, phase: int) -> tuple[float, float]:
        return tuple(self.single_support if phase == 1 else self.double_support)


@dataclass(frozen=True)
class HorizonShape:
    """Everything the symbolic NLP depends on (cache key with the config and robot)."""

    method: str  # METHODS
    prediction_steps: int  # n - 1
    knots_per_phase: int
    first_swing: str  # "L" or "R": swing foot of the execution step
    terminal: str = "goal"  # "goal": eq. 13 towards the far goal; "local_objective": eq. 25-26 (ch. 6.2.3)

    def __post_init__(self):
        check_range("rhp.method", self.method, choices=METHODS)
        check_range("rhp.prediction_steps", self.prediction_steps, lo=0, hi=5)
        check_range("rhp.first_swing", self.first_swing, choices=SIDES)
        check_range("terminal", self.terminal, choices=TERMINALS)
        if self.terminal == "local_objective" and self.prediction_steps != 0:
            raise ConfigError("terminal=local_objective: the locally-guided RHP plans the execution "
                              f"horizon only (prediction_steps 0), got prediction_steps={self.prediction_steps}")

    @property
    def n_steps(self) -> int:
        return 1 + self.prediction_steps

    def step_model(self, j: int) -> str:
        return "centroidal" if (j == 0 or self.method == "baseline") else self.method

    def swing_side(self, j: int) -> str:
        return SIDES[(SIDES.index(self.first_swing) + j) % 2]


def other(side: str) -> str:
    return "R" if side == "L" else "L"


# ------------------------------------------------------------------------------------------------
# Per-solve problem data (numeric) and the parameter vector
# ------------------------------------------------------------------------------------------------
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
                     local_objective: "LocalObjective | None" = None) -> "CycleProblem":
        """foot_patch: side -> Patch under that foot; landing_patches: list of Patch per step."""
        A, b, d, R = [], [], [], []
        for p in landing_patches:
            Ai, bi = p.halfspaces()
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
    its footstep p* and phase durations t~, plus the slack epsilon of eq. 26."""

    x_terminal: np.ndarray  # (9,) x*
    footstep: np.ndarray  # (3,) p*
    phase_durations: np.ndarray  # (3,) t~
    duration_slack: float = 0.15  # epsilon (REFERENCE: 0.15 large slopes, thesis 0.6 moderate)

    @staticmethod
    def from_solution(sol: "CentroidalSolution", duration_slack: float = 0.15) -> "LocalObjective":
        """The ground truth's targets: execution horizon of a multi-step solve."""
        return LocalObjective(sol.execution_terminal_state.copy(), sol.footsteps[0].copy(),
                              sol.phase_durations[0].copy(), duration_slack)


def _param_layout(n_steps: int, terminal: str = "goal", n_com: int = 0, n_foot: int = 0):
    """name -> (offset, size) of the parameter vector (NLP foot labels; see `BuiltNLP.side_map`).
    n_com / n_foot: rows of the CoM (eq. 16) and relative-foot (eq. 15) polytope parameters."""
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


def pack_parameters(built: "BuiltNLP", prob: CycleProblem) -> np.ndarray:
    """The NLP's parameter vector for one cycle: the world's feet put on the NLP's foot labels."""
    shape, poly = built.shape, built.polytopes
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
    put("goal", prob.goal)
    if shape.terminal == "local_objective":
        lo = prob.local_objective
        if lo is None:
            raise ValueError("terminal=local_objective needs CycleProblem.local_objective")
        put("x_star", lo.x_terminal)
        put("p_star", lo.footstep)
        put("t_tilde", lo.phase_durations)
        put("epsilon", [lo.duration_slack])
    return P


# ------------------------------------------------------------------------------------------------
# Symbolic assembly helpers
# ------------------------------------------------------------------------------------------------
class _Vars:
    """Decision-variable registry: blocks with bounds and offsets."""

    @staticmethod
    def _expand(v, size):
        v = np.asarray(v, float).reshape(-1)
        return np.full(size, v[0]) if v.size == 1 else np.tile(v, size // v.size)

    def __init__(self):
        self.syms, self.lb, self.ub, self.index = [], [], [], {}
        self.n = 0

    def add(self, name, shape, lb=-np.inf, ub=np.inf):
        rows, cols = (shape, 1) if isinstance(shape, int) else shape
        x = ca.SX.sym(name, rows * cols)
        self.syms.append(x)
        size = rows * cols
        self.lb.append(self._expand(lb, size))
        self.ub.append(self._expand(ub, size))
        self.index[name] = (self.n, rows, cols)
        self.n += size
        # row-major (rows x cols) view: element (r, c) = x[r * cols + c]
        return ca.reshape(x, cols, rows).T if cols > 1 else x


class _Cons:
    def __init__(self):
        self.g, self.lb, self.ub, self.tags = [], [], [], []

    def add(self, expr, lb, ub, tag):
        expr = ca.vec(expr)
        n = expr.shape[0]
        self.g.append(expr)
        self.lb.append(np.full(n, lb, float) if np.ndim(lb) == 0 else np.asarray(lb, float).reshape(-1))
        self.ub.append(np.full(n, ub, float) if np.ndim(ub) == 0 else np.asarray(ub, float).reshape(-1))
        self.tags.append((tag, n))


class _Foot:
    """A foot placement in the SX graph (position p, rotation R) with the expressions derived
    from it built once and shared by every knot that uses the foot: its contact points, the
    friction pyramid's edges in world axes (R G) and the CoM polytope in world axes (K R^T).
    Rebuilt per knot they made every knot's derivatives recompute them (the Lagrangian Hessian
    and constraint Jacobian have an entry per such product). Unpacks as (p, R)."""

    def __init__(self, p, R):
        self.p, self.R = p, R
        self._memo = {}

    def __iter__(self):
        return iter((self.p, self.R))

    def points(self, offsets, point_feet: bool) -> list:
        key = ("points", point_feet)
        if key not in self._memo:
            self._memo[key] = [self.p] if point_feet else [self.p + self.R @ ca.DM(o) for o in offsets]
        return self._memo[key]

    def edges(self, G: ca.DM):
        """(3, 4) world-frame edges of the friction pyramid: world force = edges @ w."""
        if "edges" not in self._memo:
            self._memo["edges"] = self.R @ G
        return self._memo["edges"]

    def com_rows(self, side: str, K):
        """K R^T: the CoM polytope of this foot (NLP label `side`) acting on world c - p."""
        key = ("com", side)
        if key not in self._memo:
            self._memo[key] = K @ self.R.T
        return self._memo[key]


def _rot(vec9):
    return ca.reshape(vec9, 3, 3)  # column-major


# ------------------------------------------------------------------------------------------------
# Built NLP
# ------------------------------------------------------------------------------------------------
@dataclass
class BuiltNLP:
    shape: HorizonShape
    cfg: FormulationConfig
    robot: RobotModel
    nlp: dict  # {'x','p','f','g'}
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    var_index: dict  # name -> (offset, rows, cols)
    step_info: list  # per step dict: model, swing, n_contacts per phase, names
    build_time: float
    g_tags: list
    polytopes: KinematicPolytopes = None  # values of the polytope parameters (eq. 15-16)
    param_layout: tuple = None  # (name -> (offset, size), size) of the parameter vector
    side_map: dict = field(default_factory=lambda: {s: s for s in SIDES})  # world foot -> NLP foot label
    solvers: dict = field(default_factory=dict)  # cached casadi nlpsol Functions (shared by views)

    def for_swing(self, first_swing: str) -> "BuiltNLP":
        """This NLP with the execution step swinging `first_swing`: a view that shares the
        symbolic NLP, its derivatives and solvers, with names and step info in world feet."""
        check_range("first_swing", first_swing, choices=SIDES)
        if first_swing == self.shape.first_swing:
            return self
        to_world = {self.side_map[s]: other(s) for s in SIDES}  # NLP label -> world foot of the view
        w2w = {w: to_world[self.side_map[w]] for w in SIDES}  # this object's world foot -> the view's
        def rename(name):
            return name[:-1] + w2w[name[-1]] if name[-2:] in ("_L", "_R") else name
        steps = [dict(info, swing=w2w[info["swing"]],
                      phases=[dict(ph, contacts=[w2w[c] for c in ph["contacts"]]) for ph in info["phases"]])
                 for info in self.step_info]
        return replace(self, shape=replace(self.shape, first_swing=first_swing),
                       var_index={rename(k): v for k, v in self.var_index.items()},
                       g_tags=[(rename(t), n) for t, n in self.g_tags], step_info=steps,
                       side_map={w: lab for lab, w in to_world.items()})

    @property
    def n_x(self) -> int:
        return len(self.lbx)

    @property
    def n_g(self) -> int:
        return len(self.lbg)

    def shift_duals(self, prev: "BuiltNLP", lam_g: np.ndarray, lam_x: np.ndarray):
        """Multipliers of `prev`'s solution shifted by one step (step j+1 -> j, last step
        repeated), when every step of both NLPs has the same block layout (baseline); else None."""
        a, b = prev.step_info, self.step_info
        if len(a) != len(b) or lam_g is None or lam_x is None:
            return None
        sizes = lambda info: (info["x_end"] - info["x_start"], info["g_end"] - info["g_start"])
        if len({sizes(i) for i in a + b}) != 1:
            return None
        src = list(range(1, len(a))) + [len(a) - 1]
        lg = np.concatenate([lam_g[a[j]["g_start"]:a[j]["g_end"]] for j in src])
        lx = np.concatenate([lam_x[a[j]["x_start"]:a[j]["x_end"]] for j in src])
        if lg.size != self.n_g or lx.size != self.n_x:
            return None
        return lg, lx

    def get_forces(self, x: np.ndarray, tag: str, side: str) -> np.ndarray:
        """Patch-frame forces (n_pts, 3) of foot `side` at knot `tag` from the primal vector."""
        if f"w_{tag}_{side}" in self.var_index:
            return self.get(x, f"w_{tag}_{side}") @ friction_generators(self.cfg.mu).T
        return self.get(x, f"f_{tag}_{side}")

    def put_forces(self, x: np.ndarray, tag: str, side: str, f_hat: np.ndarray) -> None:
        if f"w_{tag}_{side}" in self.var_index:
            self.put(x, f"w_{tag}_{side}", generator_weights(f_hat, self.cfg.mu))
        else:
            self.put(x, f"f_{tag}_{side}", f_hat)

    def get(self, x: np.ndarray, name: str) -> np.ndarray:
        o, r, c = self.var_index[name]
        v = np.asarray(x[o:o + r * c]).reshape(-1)
        return v.reshape(r, c) if c > 1 else v

    def put(self, x: np.ndarray, name: str, value) -> None:
        o, r, c = self.var_index[name]
        x[o:o + r * c] = np.broadcast_to(np.asarray(value, float), (r, c) if c > 1 else (r,)).reshape(-1)


def _contacts_of_phase(model: str, swing: str, phase: int) -> list[str]:
    """Feet in contact in phase (0 pre-swing DS, 1 swing SS, 2 post-landing DS), stance foot first:
    every step then orders its blocks by role, so a step's multipliers carry over to the step
    that swings the same foot in the next cycle (`BuiltNLP.shift_duals`)."""
    stance = other(swing)
    return [stance] if phase == 1 else [stance, swing]


def build_nlp(shape: HorizonShape, cfg: FormulationConfig, robot: RobotModel,
              polytopes: KinematicPolytopes) -> BuiltNLP:
    """Assemble the NLP (eq. 11) for one horizon shape. The symbolic NLP always swings its foot
    "L" first; another first swing is a view of it (`BuiltNLP.for_swing`). The polytopes enter as
    parameters (their values travel with the BuiltNLP into `pack_parameters`)."""
    if shape.first_swing != "L":
        return build_nlp(replace(shape, first_swing="L"), cfg, robot, polytopes).for_swing(shape.first_swing)
    t0 = time.perf_counter()
    n_com = max(len(polytopes.com(s).b) for s in SIDES)
    n_foot = max(len(polytopes.foot(s).b) for s in SIDES)
    lay, n_p = param_layout = _param_layout(shape.n_steps, shape.terminal, n_com, n_foot)
    P = ca.SX.sym("p", n_p)
    par = {k: P[o:o + s] for k, (o, s) in lay.items()}
    V, C = _Vars(), _Cons()
    Nk = cfg.knots_per_phase
    m, g0 = robot.mass, robot.gravity
    grav = ca.DM([0, 0, -g0])
    offsets = robot.contact_offsets
    cost = 0
    step_info = []

    # feet: side -> _Foot (position and rotation expressions of the foot's current placement)
    feet = {s: _Foot(par[f"foot_pos_{s}"], _rot(par[f"foot_rot_{s}"])) for s in SIDES}
    G = ca.DM(friction_generators(cfg.mu))
    x_prev = par["x_init"]  # eq. 11b: x_0 = x_init
    L_rel = x_prev[6:9]  # angular momentum carried into a relaxed prediction step (mf2/mf3)
    for j in range(shape.n_steps):
        model = shape.step_model(j)
        swing = shape.swing_side(j)
        stance = other(swing)
        nx = NX_FULL if model == "centroidal" else NX_LIN
        point_feet = model == "mf3"
        n_pts = 1 if point_feet else 4
        info = {"model": model, "swing": swing, "nx": nx, "n_pts": n_pts, "phases": [],
                "x_start": V.n, "g_start": sum(n for _, n in C.tags)}
        # --- variables ------------------------------------------------------------------------
        T, fixed_T = _variables_durations(V, cfg, j, model)
        p_land = V.add(f"p_{j}", 3)  # footstep of step j (centre of the foot)
        R_land = _rot(par[f"rot_{j}"])
        land = _Foot(p_land, R_land)
        # --- contact constraints on the footstep (eq. 14) --------------------------------------
        _footstep_on_patch(C, cfg, robot, p_land, R_land, par[f"A_{j}"], par[f"b_{j}"], par[f"d_{j}"], j,
                           point_feet)
        # --- relative footstep polytope (eq. 15) ------------------------------------------------
        _relative_footstep(C, par, n_foot, swing, p_land, feet[stance], j)
        for q in range(N_PHASES):
            contacts = _contacts_of_phase(model, swing, q)
            tau = T[q] / Nk
            ph = {"contacts": contacts, "fixed_T": fixed_T[q] if fixed_T else None}
            info["phases"].append(ph)
            for k in range(Nk):
                tag = f"{j}_{q}_{k}"
                X = V.add(f"x_{tag}", nx, *_state_bounds(cfg, nx))
                fmax = cfg.force_max * (4 if point_feet else 1)  # a point foot carries 4 corners
                F, W = _contact_forces(V, C, cfg, contacts, n_pts, fmax, tag, G)  # eq. 18 + force bounds
                # positions / rotations of feet in contact in this phase
                geo = {s: land if (s == swing and q == 2) else feet[s] for s in contacts}
                # c_ddot lifted into its own variables, tied to the forces by a linear row: the
                # same NLP (same IPOPT iterates), but eq. 12's tau |c_ddot|^2 and eq. 17b's
                # tau c_ddot no longer put a dense (weights x weights) block per knot in the
                # Lagrangian Hessian (PS1 N_k 8: 51k instead of 182k instructions, IPOPT
                # time per iteration -20 to -30 %)
                A = V.add(f"a_{tag}", 3)
                x_next, acc, world = _dynamics(model, x_prev, F, W, geo, tau, m, grav, offsets, point_feet, G, A)
                C.add(A - acc, 0.0, 0.0, f"acc_{tag}")  # c_ddot = sum f / m + g
                acc = A
                C.add(X - x_next, 0.0, 0.0, f"dyn_{tag}")  # eq. 17 (and 17a-b only for mf)
                # CoM polytopes of every foot in contact (eq. 16), on the new knot
                _com_polytopes(C, par, n_com, X[:3], geo, tag)
                if model != "centroidal":
                    _mf_com_height(C, cfg, X[:3], geo[stance], tag)
                # running cost (eq. 12 / 19) and the relaxation (eq. 20-21)
                cost = cost + _running_cost(model, tau, acc, X, nx)  # eq. 12 sums knots k = 1..N_k
                if model in ("mf2", "mf3"):
                    fs = cfg.force_scale * (4 if point_feet else 1)
                    J_psi, torque_n = _angular_relaxation(V, C, cfg, x_prev[:3], world, tau, tag, force_scale=fs)
                    cost = cost + J_psi
                    if cfg.mf_relaxed_L:
                        L_rel, J_L = _relaxed_angular_momentum(V, C, cfg, L_rel, torque_n, tau, tag,
                                                               cfg.lever_scale * fs)
                        cost = cost + J_L
                x_prev = X
                if model == "centroidal":
                    L_rel = X[6:9]
        if (model == "centroidal" and j + 1 < shape.n_steps and shape.step_model(j + 1) != "centroidal"
                and not (cfg.mf_relaxed_L and shape.step_model(j + 1) in ("mf2", "mf3"))):
            cost = cost + _junction_angular_momentum(C, cfg, x_prev, shape.n_steps - 1 - j, j)
        feet[swing] = land
        info["x_end"], info["g_end"] = V.n, sum(n for _, n in C.tags)
        step_info.append(info)
    if shape.terminal == "local_objective":
        # the shape has one step (checked in HorizonShape): T, p_land are the execution step's
        cost = cost + _local_objective(C, cfg, x_prev, p_land, ca.vertcat(*T), par)
    else:  # terminal cost (eq. 13)
        w = ca.DM(cfg.terminal_weights)
        e = x_prev[:3] - par["goal"]
        cost = cost + ca.dot(w, e * e)

    x_all = ca.vertcat(*V.syms)
    g_all = ca.vertcat(*C.g)
    nlp = {"x": x_all, "p": P, "f": cost, "g": g_all}
    built = BuiltNLP(shape=shape, cfg=cfg, robot=robot, nlp=nlp,
                     lbx=np.concatenate(V.lb), ubx=np.concatenate(V.ub),
                     lbg=np.concatenate(C.lb), ubg=np.concatenate(C.ub), var_index=V.index,
                     step_info=step_info, build_time=time.perf_counter() - t0, g_tags=C.tags,
                     polytopes=polytopes, param_layout=param_layout)
    return built


# --- pieces --------------------------------------------------------------------------------------
def _variables_durations(V: _Vars, cfg: FormulationConfig, j: int, model: str):
    """Phase durations: decision variables with bounds (eq. 11c) or fixed (ch. 5.1, mf)."""
    if model == "centroidal":
        lb = [cfg.phase_bounds(q)[0] for q in range(3)]
        ub = [cfg.phase_bounds(q)[1] for q in range(3)]
        T = V.add(f"T_{j}", 3, lb, ub)
        return [T[0], T[1], T[2]], None
    d = list(cfg.prediction_phase_durations)
    return d, d


def _state_bounds(cfg: FormulationConfig, nx: int):
    big = 1e3
    lb = [-big, -big, -big, cfg.com_vel_x[0], -cfg.com_vel_yz, -cfg.com_vel_yz]
    ub = [big, big, big, cfg.com_vel_x[1], cfg.com_vel_yz, cfg.com_vel_yz]
    if nx == NX_FULL:
        lb += [-cfg.L_max] * 3
        ub += [cfg.L_max] * 3
    return lb, ub


def _footstep_on_patch(C, cfg, robot, p, R, A12, b4, d1, j, point_feet):
    """eq. 14: n.p = d and S p <= s; with foot_inside_patch every contact point is inside."""
    n = R[:, 2]
    C.add(ca.dot(n, p) - d1, 0.0, 0.0, f"plane_{j}")
    A = ca.reshape(A12, 4, 3)
    if cfg.foot_inside_patch and not point_feet:
        for c, o in enumerate(robot.contact_offsets):
            C.add(A @ (p + R @ ca.DM(o)) - b4, -np.inf, 0.0, f"patch_{j}_{c}")
    else:
        C.add(A @ p - b4, -np.inf, 0.0, f"patch_{j}")


def _relative_footstep(C, par, n_foot, swing, p, stance_geo, j):
    """eq. 15: R_i (p^i - p^{i-1}) <= r_i in the stance-foot frame (polytope of the swing foot)."""
    ps, Rs = stance_geo
    A = ca.reshape(par[f"foot_A_{swing}"], n_foot, 3)
    C.add(A @ (Rs.T @ (p - ps)) - par[f"foot_b_{swing}"], -np.inf, 0.0, f"relfoot_{j}")


def friction_generators(mu: float) -> np.ndarray:
    """(3, 4) edges (+-mu, +-mu, 1) of the linearised friction pyramid (eq. 18) in the patch frame.
    Their non-negative combinations are exactly {|f_t1| <= mu f_n, |f_t2| <= mu f_n, f_n >= 0}."""
    return np.array([[mu, mu, -mu, -mu], [mu, -mu, mu, -mu], [1.0, 1.0, 1.0, 1.0]])


def generator_weights(f_hat: np.ndarray, mu: float) -> np.ndarray:
    """(n, 4) weights w >= 0 with G w = f_hat for patch-frame forces (n, 3) inside the pyramid
    (projected onto it first): the product of the two 1-D splits f_t = mu f_n (w+ - w-)."""
    f = np.atleast_2d(np.asarray(f_hat, float)).copy()
    fn = np.maximum(f[:, 2], 0.0)
    safe = np.where(fn > 0, fn, 1.0)
    a = np.clip(f[:, 0] / (mu * safe), -1, 1)
    b = np.clip(f[:, 1] / (mu * safe), -1, 1)
    pa, pb = np.stack([(1 + a) / 2, (1 - a) / 2], 1), np.stack([(1 + b) / 2, (1 - b) / 2], 1)
    # column order of friction_generators: (+,+), (+,-), (-,+), (-,-)
    w = np.stack([pa[:, 0] * pb[:, 0], pa[:, 0] * pb[:, 1], pa[:, 1] * pb[:, 0], pa[:, 1] * pb[:, 1]], 1)
    return w * fn[:, None]


def _contact_forces(V, C, cfg, contacts, n_pts, fmax, tag, G: ca.DM) -> tuple[dict, dict]:
    """Patch-frame contact forces f_hat (n_pts, 3) per foot in contact, and the generator weights
    w (n_pts, 4) per foot ({} for "rows").

    cfg.friction_cone == "generators": f_hat = G w with w >= 0 on the pyramid's 4 edges, so the
    friction cone and unilaterality (eq. 18) are variable bounds, and only the normal force bound
    f_n = sum w <= force_max stays a row (|f_t| <= mu f_n <= force_max follows for mu <= 1).
    "rows": f_hat are the variables, f_n >= 0 and |f| <= force_max bounds, eq. 18 as 4 rows each.
    Both describe the same set; generators cut the inequality rows ~4x (IPOPT adds a slack and a
    multiplier per row)."""
    F, W = {}, {}
    if cfg.friction_cone == "generators":  # G = friction_generators(cfg.mu)
        for s in contacts:
            W[s] = V.add(f"w_{tag}_{s}", (n_pts, 4), 0.0, fmax)
            F[s] = (G @ W[s].T).T  # (n_pts, 3)
            C.add(ca.sum2(W[s]), -np.inf, fmax, f"fmax_{tag}_{s}")
        return F, W
    for s in contacts:
        lb_f = np.tile([-fmax, -fmax, 0.0], n_pts)
        ub_f = np.full(3 * n_pts, fmax)
        F[s] = V.add(f"f_{tag}_{s}", (n_pts, 3), lb_f, ub_f)
    mu, rows = cfg.mu, []
    for f in F.values():
        for r in range(f.shape[0]):
            fx, fy, fz = f[r, 0], f[r, 1], f[r, 2]
            rows += [fx - mu * fz, -fx - mu * fz, fy - mu * fz, -fy - mu * fz]
    C.add(ca.vertcat(*rows), -np.inf, 0.0, f"fric_{tag}")
    return F, W


def _dynamics(model, x, F, W, geo, tau, m, grav, offsets, point_feet, G, acc_var):
    """Forward Euler (eq. 17a-c); mf models keep 17a-b only (state c, c_dot). World forces are
    R f_hat, i.e. (R G) w for generator weights (the foot's shared edges). Returns the next state
    (c_ddot in 17b is the lifted variable `acc_var`), the force expression of c_ddot (which the
    caller ties to `acc_var`) and the world forces."""
    c, cd = x[:3], x[3:6]
    ftot = 0
    torque = 0
    world = {}
    for s, f in F.items():
        foot = geo[s]
        world[s] = []
        for r, pc in enumerate(foot.points(offsets, point_feet)):
            fw = foot.edges(G) @ W[s][r, :].T if s in W else foot.R @ f[r, :].T  # world force
            world[s].append((pc, fw))
            ftot = ftot + fw
            if model == "centroidal":
                torque = torque + ca.cross(pc - c, fw)
    acc = ftot / m + grav  # c_ddot
    c_next = c + tau * cd  # eq. 17a
    cd_next = cd + tau * acc_var  # eq. 17b
    if model == "centroidal":
        L_next = x[6:9] + tau * torque  # eq. 17c
        return ca.vertcat(c_next, cd_next, L_next), acc, world
    return ca.vertcat(c_next, cd_next), acc, world


def _com_polytopes(C, par, n_com, c, geo, tag):
    """eq. 16: K_l (R_l^T (c - p_l)) <= k_l for every foot l in contact."""
    for s, foot in geo.items():
        K = ca.reshape(par[f"com_A_{s}"], n_com, 3)
        C.add(foot.com_rows(s, K) @ (c - foot.p) - par[f"com_b_{s}"], -np.inf, 0.0, f"com_{tag}_{s}")


def _mf_com_height(C, cfg, c, stance_geo, tag):
    """Multi-fidelity prediction: CoM height in the stance-foot frame (REFERENCE.md)."""
    p, R = stance_geo
    C.add((R.T @ (c - p))[2], cfg.mf_com_height[0], cfg.mf_com_height[1], f"mfz_{tag}")


def _relaxed_angular_momentum(V, C, cfg, L_prev, torque_n, tau, tag, scale):
    """Relaxed angular dynamics of mf2/mf3: L_{k+1} = L_k + tau * (sum of eq. 21a terms) * scale
    (lever_scale * force_scale undoes the normalisation), |L| <= L_max, cost tau |L_{k+1}|^2 as in
    eq. 12. Convex (linear) in the variables; L starts from the execution horizon's terminal L, so
    the junction is continuous. Kept in its own variables `lrel_*` (the step's state stays (c, c_dot))."""
    L = V.add(f"lrel_{tag}", 3, -cfg.L_max, cfg.L_max)
    C.add(L - (L_prev + tau * scale * torque_n), 0.0, 0.0, f"dynrel_{tag}")
    return L, tau * ca.dot(L, L)


def _junction_angular_momentum(C, cfg, x_T, n_pred_steps, j):
    """Execution -> relaxed prediction junction: the prediction models (ch. 5.2) carry no L, so
    the L reached at the end of the execution horizon would be free in the cost (eq. 12 only sees
    it with the weight tau of the last, possibly 0.05 s, knot) and the next cycle would start from
    an angular momentum it cannot absorb. "zero": L_T = 0 (a conservative end); "cost": the eq. 12
    term of L held constant over the prediction horizon, T_pred |L_T|^2."""
    L = x_T[6:9]
    if cfg.mf_junction_L == "zero":
        C.add(L, 0.0, 0.0, f"junctionL_{j}")
        return 0
    if cfg.mf_junction_L == "cost":
        return n_pred_steps * float(sum(cfg.prediction_phase_durations)) * ca.dot(L, L)
    return 0


def _local_objective(C, cfg, x_T, p1, T, par):
    """Locally-guided RHP (ch. 6.2.3): eq. 25 terminal cost w (|x_T - x*|^2 + |p^1 - p*|^2)
    towards the oracle's targets, and eq. 26 (1 - eps) t~ <= t <= (1 + eps) t~ on the execution
    step's phase durations T (rows: t~ and eps are parameters)."""
    e_x, e_p = x_T - par["x_star"], p1 - par["p_star"]
    t_tilde, eps = par["t_tilde"], par["epsilon"]
    C.add(T - (1 - eps) * t_tilde, 0.0, np.inf, "eq26_lo")
    C.add(T - (1 + eps) * t_tilde, -np.inf, 0.0, "eq26_hi")
    return cfg.local_objective_weight * (ca.dot(e_x, e_x) + ca.dot(e_p, e_p))


def _running_cost(model, tau, acc, x, nx):
    """eq. 12: tau (c_ddot^T c_ddot + L^T L); eq. 19 for the linear model."""
    J = ca.dot(acc, acc)
    if model == "centroidal":
        L = x[6:9]
        J = J + ca.dot(L, L)
    return tau * J


def _angular_relaxation(V, C, cfg, c, world, tau, tag, force_scale):
    """eq. 20-21: every bilinear term a*b of (p_c - c) x f is written psi+ - psi- with
    psi+ >= (a+b)^2/4, psi- >= (a-b)^2/4, psi in [0, psi_max] (trust region at psi = 0); lever arms
    normalised by lever_scale and forces by force_scale (x4 for a point foot, which carries the
    force of 4 corners). The cost adds psi_weight * tau * sum psi^2: the relaxation only holds
    psi+ - psi- = a*b when psi+- sit on their lower bounds, which this cost enforces (with weight
    1 the terminal cost dominates and psi+ - psi- becomes a free torque, i.e. mf2 ~ mf1). Returns
    (cost, normalised relaxed torque sum_c (l x f) from eq. 21a) for `_relaxed_angular_momentum`."""
    pairs = ((1, 2), (2, 1), (2, 0), (0, 2), (0, 1), (1, 0))  # (lever idx, force idx) of l x f
    terms_a, terms_b = [], []
    for s, lst in world.items():
        for pc, fw in lst:
            l = (pc - c) / cfg.lever_scale
            f = fw / force_scale
            for a, b in pairs:
                terms_a.append(l[a])
                terms_b.append(f[b])
    n = len(terms_a)
    psi = V.add(f"psi_{tag}", (n, 2), 0.0, cfg.psi_max)  # columns: psi+, psi-
    a, b = ca.vertcat(*terms_a), ca.vertcat(*terms_b)
    C.add(psi[:, 0] - 0.25 * (a + b) ** 2, 0.0, np.inf, f"psip_{tag}")  # eq. 21b
    C.add(psi[:, 1] - 0.25 * (a - b) ** 2, 0.0, np.inf, f"psim_{tag}")  # eq. 21c
    ab = psi[:, 0] - psi[:, 1]  # eq. 21a: a*b ~ psi+ - psi-
    # (l x f)_x = l_y f_z - l_z f_y, ... : pairs 6i+0/6i+1 -> x, 6i+2/6i+3 -> y, 6i+4/6i+5 -> z
    torque = ca.vertcat(*[sum(ab[6 * i + 2 * ax] - ab[6 * i + 2 * ax + 1] for i in range(n // 6))
                          for ax in range(3)])
    return cfg.psi_weight * tau * ca.sumsqr(psi), torque


# ------------------------------------------------------------------------------------------------
# Solutions as plain numpy
# ------------------------------------------------------------------------------------------------
CONTACT_SLOTS = 8  # 4 per foot: L0..L3, R0..R3


@dataclass
class CentroidalSolution:
    """A solved horizon as plain numpy (world frame)."""

    method: str
    swing_sides: list  # per step
    step_models: list
    phase_durations: np.ndarray  # (n_steps, 3)
    footsteps: np.ndarray  # (n_steps, 3)
    knots_per_phase: int
    states: np.ndarray  # (K+1, 9), L = NaN where not modelled; row 0 = x_init
    forces_patch: np.ndarray  # (K, 8, 3) patch-frame forces (zeros where inactive)
    active: np.ndarray  # (K, 8) bool
    point_feet: np.ndarray  # (K,) bool: interval uses point feet (force in slot 0 of each foot)
    psi: list  # per interval array or None
    cost: float
    x: np.ndarray  # raw primal vector
    lam_g: np.ndarray | None = None
    lam_x: np.ndarray | None = None
    initial_feet: dict | None = None  # side -> foot centre before the execution step
    contact_rotations: np.ndarray | None = None  # (K, 2, 3, 3) patch rotation under L / R per interval

    @property
    def n_steps(self) -> int:
        return len(self.swing_sides)

    def step_knots(self, j: int) -> slice:
        """Slice of knot rows (into `states`, inclusive of start knot) of step j."""
        K = 3 * self.knots_per_phase
        return slice(j * K, (j + 1) * K + 1)

    def time_grid(self) -> np.ndarray:
        taus = np.repeat(self.phase_durations.reshape(-1) / self.knots_per_phase, self.knots_per_phase)
        return np.r_[0.0, np.cumsum(taus)]

    @property
    def execution_states(self) -> np.ndarray:
        return self.states[self.step_knots(0)]

    @property
    def execution_terminal_state(self) -> np.ndarray:
        return self.states[3 * self.knots_per_phase].copy()

    @property
    def execution_duration(self) -> float:
        return float(self.phase_durations[0].sum())


def unpack(built: BuiltNLP, x: np.ndarray, x_init: np.ndarray, cost: float,
           lam_g=None, lam_x=None, initial_feet: dict | None = None,
           problem: CycleProblem | None = None) -> CentroidalSolution:
    sh, cfg = built.shape, built.cfg
    Nk = cfg.knots_per_phase
    n = sh.n_steps
    K = 3 * Nk * n
    states = np.full((K + 1, 9), np.nan)
    states[0] = x_init
    Fp = np.zeros((K, CONTACT_SLOTS, 3))
    active = np.zeros((K, CONTACT_SLOTS), bool)
    point = np.zeros(K, bool)
    psi = []
    T = np.zeros((n, 3))
    steps = np.zeros((n, 3))
    rots = None
    if problem is not None:  # rotation of the patch under each foot, per interval (warm starts)
        rots = np.zeros((K, 2, 3, 3))
        foot_rot = dict(problem.foot_rot)
    i = 0
    for j, info in enumerate(built.step_info):
        steps[j] = built.get(x, f"p_{j}")
        if info["model"] == "centroidal":
            T[j] = built.get(x, f"T_{j}")
        else:
            T[j] = cfg.prediction_phase_durations
        for q, ph in enumerate(info["phases"]):
            for k in range(Nk):
                tag = f"{j}_{q}_{k}"
                xs = built.get(x, f"x_{tag}")
                states[i + 1, :len(xs)] = xs
                point[i] = info["n_pts"] == 1
                for s in ph["contacts"]:
                    f = built.get_forces(x, tag, s).reshape(info["n_pts"], 3)
                    base = 0 if s == "L" else 4
                    Fp[i, base:base + info["n_pts"]] = f
                    active[i, base:base + info["n_pts"]] = True
                psi.append(built.get(x, f"psi_{tag}") if f"psi_{tag}" in built.var_index else None)
                if rots is not None:
                    for si, side in enumerate(SIDES):
                        landed = side == info["swing"] and q == 2
                        rots[i, si] = problem.landing_rot[j] if landed else foot_rot[side]
                i += 1
        if rots is not None:
            foot_rot[info["swing"]] = problem.landing_rot[j]
    return CentroidalSolution(method=sh.method, swing_sides=[sh.swing_side(j) for j in range(n)],
                              step_models=[sh.step_model(j) for j in range(n)], phase_durations=T,
                              footsteps=steps, knots_per_phase=Nk, states=states, forces_patch=Fp,
                              active=active, point_feet=point, psi=psi, cost=float(cost),
                              x=np.asarray(x, float).copy(),
                              lam_g=None if lam_g is None else np.asarray(lam_g, float).copy(),
                              lam_x=None if lam_x is None else np.asarray(lam_x, float).copy(),
                              initial_feet=None if initial_feet is None else
                              {k: np.asarray(v, float).copy() for k, v in initial_feet.items()},
                              contact_rotations=rots)


# ------------------------------------------------------------------------------------------------
# Initial guesses (cold and shifted warm start)
# ------------------------------------------------------------------------------------------------
def _project_on_patch(p, A, b, R, d, margin):
    """A point near p on the patch plane, inside the patch shrunk by `margin`."""
    A, b = np.asarray(A), np.asarray(b)
    g = np.asarray(p, float).copy()
    for _ in range(20):
        viol = A @ g - (b - margin)
        k = int(np.argmax(viol))
        if viol[k] <= 0:
            break
        g = g - viol[k] * A[k]
    n = R[:, 2]
    return g - (n @ g - d) * n


def _skew(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def _rollout_knot(x, target, t_to_go, tau, pts_rot, robot, cfg):
    """One Euler step of a dynamically consistent guess. Every contact force points from its
    contact point to the CoM (zero moment about the CoM, so L stays ~0), with magnitudes
    (non-negative least squares) matching the total force that would steer the CoM to `target`
    in `t_to_go`; returns (next state (9,), patch forces per contact point)."""
    from scipy.optimize import nnls

    m, g = robot.mass, robot.gravity
    c, cd, L = x[:3], x[3:6], x[6:9]
    T = max(t_to_go, tau)
    a = np.clip(2.0 * (target - c - cd * T) / T ** 2, -3.0, 3.0)
    F = m * (a + np.array([0, 0, g]))
    U = np.array([(c - pc) / np.linalg.norm(c - pc) for pc, _ in pts_rot]).T  # (3, n)
    alpha = nnls(np.vstack([U, 0.1 * np.ones((1, U.shape[1]))]), np.r_[F, 0.1 * F[2]])[0]
    fhat, ftot, torque = [], np.zeros(3), np.zeros(3)
    for (pc, R), u, al in zip(pts_rot, U.T, alpha):
        fh = R.T @ (al * u)
        fh[2] = np.clip(fh[2], 0.0, cfg.force_max)
        fh[:2] = np.clip(fh[:2], -cfg.mu * fh[2], cfg.mu * fh[2])
        fw = R @ fh
        fhat.append(fh)
        ftot += fw
        torque += np.cross(pc - c, fw)
    acc = ftot / m + np.array([0, 0, -g])
    xn = np.r_[c + tau * cd, cd + tau * acc, L + tau * torque]  # eq. 17a-c
    return xn, fhat


def _match_momentum_rates(f_hat: dict, geo: dict, x: np.ndarray, x_next: np.ndarray, tau: float,
                          robot, cfg) -> dict:
    """Copied contact forces moved (least change, world frame) so that the knot's force and torque
    reproduce the copied momentum rates (eq. 17b-c): a copied step's forces act at other contact
    points relative to the CoM, which alone leaves ~10 in the angular-momentum rows of the guess.
    Then projected back into the friction pyramid and force bound."""
    pts, Rs, fw = [], [], []
    for s, f in f_hat.items():
        p, R = geo[s]
        offs = [np.zeros(3)] if f.shape[0] == 1 else robot.contact_offsets
        for o, fr in zip(offs, f):
            pts.append(p + R @ o), Rs.append(R), fw.append(R @ fr)
    c = x[:3]
    A = np.zeros((6, 3 * len(pts)))
    for i, pc in enumerate(pts):
        A[:3, 3 * i:3 * i + 3] = np.eye(3)
        A[3:, 3 * i:3 * i + 3] = _skew(pc - c)
    m = robot.mass
    b = np.r_[m * ((x_next[3:6] - x[3:6]) / tau + np.array([0, 0, robot.gravity])),
              (x_next[6:9] - x[6:9]) / tau]
    fv = np.concatenate(fw)
    fv = fv - A.T @ np.linalg.solve(A @ A.T + 1e-9 * np.eye(6), A @ fv - b)
    out, i = {}, 0
    for s, f in f_hat.items():
        rows = []
        for _ in range(f.shape[0]):
            fh = Rs[i].T @ fv[3 * i:3 * i + 3]
            fh[2] = np.clip(fh[2], 0.0, cfg.force_max * (4 if f.shape[0] == 1 else 1))
            fh[:2] = np.clip(fh[:2], -cfg.mu * fh[2], cfg.mu * fh[2])
            rows.append(fh)
            i += 1
        out[s] = np.array(rows)
    return out


def _source_steps(previous, n_new: int, initial_feet: dict | None):
    """For each new step j: (previous step index, translation) to copy from, or None.

    Steps 1.. of the previous horizon become 0..; the last new step copies the previous step with
    the same swing side (two steps back), translated by the stance foot's displacement."""
    out = []
    for j in range(n_new):
        if j + 1 < previous.n_steps:
            out.append((j + 1, np.zeros(3)))
        elif previous.n_steps >= 2:
            js = previous.n_steps - 2
            stance_then = (previous.footsteps[js - 1] if js >= 1 else
                           (None if initial_feet is None else initial_feet[other(previous.swing_sides[js])]))
            if stance_then is None:
                out.append(None)
                continue
            out.append((js, previous.footsteps[-1] - np.asarray(stance_then)))
        else:
            out.append(None)
    return out


def _put_acceleration(built: BuiltNLP, x0: np.ndarray, tag: str, contacts, geo: dict, robot) -> None:
    """The lifted c_ddot of knot `tag` consistent with the forces already in x0."""
    ftot = sum(geo[s][1] @ built.get_forces(x0, tag, s).reshape(-1, 3).sum(0) for s in contacts)
    built.put(x0, f"a_{tag}", ftot / robot.mass + np.array([0.0, 0.0, -robot.gravity]))


def initial_guess(built: BuiltNLP, prob: CycleProblem, previous: CentroidalSolution | None = None,
                  stride: float = 0.45, rollout: bool = False,
                  translate: np.ndarray | None = None) -> np.ndarray:
    """Primal guess.

    Cold (no `previous`): footsteps `stride` ahead of the same foot projected on their patches,
    CoM interpolated 0.75 m above the feet, forces carrying the body weight (REFERENCE.md: ~40 %
    fewer iterations), L = 0, mid-range durations.
    Warm: the previous cycle's horizon shifted by one step (steps 1.. become 0..), and the new last
    step a translated copy of the previous step with the same swing foot."""
    sh, cfg, robot = built.shape, built.cfg, built.robot
    x0 = np.zeros(built.n_x)
    Nk = cfg.knots_per_phase
    K = 3 * Nk
    n = sh.n_steps
    margin = 0.5 * np.hypot(robot.foot_length, robot.foot_width) + 0.02
    if previous is None:
        src = [None] * n
    elif translate is not None:
        src = [(j, np.asarray(translate, float)) for j in range(n)]
    else:
        src = _source_steps(previous, n, getattr(previous, "initial_feet", None))
    feet = dict(prob.foot_pos)
    rots = dict(prob.foot_rot)
    c_prev = prob.x_init[:3].copy()
    x_state = prob.x_init.copy()
    for j in range(n):
        info = built.step_info[j]
        swing = sh.swing_side(j)
        stance = other(swing)
        A, b, R, d = prob.landing_A[j], prob.landing_b[j], prob.landing_rot[j], prob.landing_d[j]
        if src[j] is not None:
            js, delta = src[j]
            p = _project_on_patch(previous.footsteps[js] + delta, A, b, R, d, margin)
            Tj = previous.phase_durations[js].copy()
        else:
            p = _project_on_patch(feet[swing] + np.array([stride, 0, 0]), A, b, R, d, margin)
            Tj = np.array([0.3, 0.9, 0.3])
        Tj = np.array([np.clip(Tj[q], *cfg.phase_bounds(q)) for q in range(3)])
        built.put(x0, f"p_{j}", p)
        if info["model"] == "centroidal":
            built.put(x0, f"T_{j}", Tj)
        else:
            Tj = np.asarray(cfg.prediction_phase_durations, float)
        targets = [feet[stance] + np.array([0, 0, 0.75]),
                   0.5 * (feet[stance] + p) + np.array([0, 0, 0.75]),
                   0.5 * (feet[stance] + p) + np.array([0, 0, 0.75])]
        shifted = src[j] is not None and (src[j][0] == j + 1 or translate is not None)
        i = 0
        for q in range(3):
            contacts = info["phases"][q]["contacts"]
            tau = Tj[q] / Nk
            c0 = c_prev.copy()
            n_pts = info["n_pts"]
            nc = len(contacts) * n_pts
            geo = {s_: ((p, R) if (s_ == swing and q == 2) else (feet[s_], rots[s_])) for s_ in contacts}
            for k in range(Nk):
                tag = f"{j}_{q}_{k}"
                if rollout and not shifted:  # force-consistent rollout (tried: more iterations)
                    pts_rot = []
                    for s_ in contacts:
                        pf, Rf = geo[s_]
                        offs = [np.zeros(3)] if n_pts == 1 else robot.contact_offsets
                        pts_rot += [(pf + Rf @ o, Rf) for o in offs]
                    x_state, fh = _rollout_knot(x_state, targets[q], (Nk - k) * tau, tau, pts_rot, robot, cfg)
                    built.put(x0, f"x_{tag}", x_state[:info["nx"]])
                    for ci, s_ in enumerate(contacts):
                        built.put_forces(x0, tag, s_, np.array(fh[ci * n_pts:(ci + 1) * n_pts]))
                    _put_acceleration(built, x0, tag, contacts, geo, robot)
                    i += 1
                    continue
                if src[j] is not None:
                    js, delta = src[j]
                    row = js * K + i
                    xs = previous.states[row + 1].copy()
                    xs[:3] += delta
                    xs = np.where(np.isnan(xs), 0.0, xs)
                else:
                    a = (k + 1) / Nk
                    c = (1 - a) * c0 + a * targets[q]
                    v = (targets[q] - c0) / (Nk * tau)
                    xs = np.r_[c, np.clip(v, [cfg.com_vel_x[0], -1, -1], [cfg.com_vel_x[1], 1, 1]), 0, 0, 0]
                built.put(x0, f"x_{tag}", xs[:info["nx"]])
                fk = {}
                for s in contacts:
                    f = np.zeros((n_pts, 3))
                    f[:, 2] = robot.weight / nc
                    if src[j] is not None:
                        base = 0 if s == "L" else 4
                        pf = previous.forces_patch[row, base:base + 4]
                        if previous.contact_rotations is not None:
                            # keep the world force, not the patch-frame one: the same patch-frame
                            # force on a differently tilted patch tilts the world force and adds
                            # ~100 Nm of torque (eq. 17c residuals ~20 in the guess)
                            R_old = previous.contact_rotations[row, SIDES.index(s)]
                            pf = pf @ R_old.T @ geo[s][1]
                        if previous.point_feet[row]:
                            pf = np.repeat(pf[:1] / 4, 4, axis=0)
                        cand = pf.sum(0, keepdims=True) if n_pts == 1 else pf.copy()
                        if np.any(cand[:, 2] > 0):
                            f = cand
                    fk[s] = f
                if src[j] is not None and info["model"] == "centroidal":
                    fk = _match_momentum_rates(fk, geo, x_state, xs, tau, robot, cfg)
                for s in contacts:
                    built.put_forces(x0, tag, s, fk[s])
                _put_acceleration(built, x0, tag, contacts, geo, robot)
                if f"psi_{tag}" in built.var_index and src[j] is not None:
                    ps = previous.psi[js * K + i]
                    if ps is not None and ps.shape == built.get(x0, f"psi_{tag}").shape:
                        built.put(x0, f"psi_{tag}", ps)
                x_state = np.r_[xs, np.zeros(9 - len(xs))][:9] if len(xs) >= 9 else np.r_[xs[:6], x_state[6:9]]
                i += 1
            c_prev = x_state[:3]
        feet[swing] = p
        rots[swing] = R
    return np.clip(x0, built.lbx, built.ubx)
