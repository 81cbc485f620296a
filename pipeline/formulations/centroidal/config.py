"""Formulation settings (config group `formulation/`) and the horizon shape: what the symbolic
NLP depends on (thesis ch. 4.4, ch. 5)."""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from pipeline.checks import ConfigError, check_range

# The thesis's methods (ch. 4.4 baseline, ch. 5.2 candidates mf1-3) and ours, named apart:
#   mf1-L0: mf1 whose execution horizon ends with L = 0 (the prediction horizon has no L model);
#   mf2-L / mf3-L: mf2 / mf3 whose relaxed torque (eq. 21a) drives an explicit, bounded and
#   penalised angular momentum across the prediction horizon, with a strong psi cost;
#   baseline-wb: the baseline planned for whole-body execution (pipeline/sim): landing contact
#   points `wb_lateral_patch_margin` off the patch's side edges, the CoM `wb_com_height` above
#   the stance foot and the friction pyramid at `wb_mu_scale` x mu (FormulationConfig.for_method).
# mf1-L0 / mf2-L / mf3-L use the `ext_*` settings of FormulationConfig instead of the thesis's values.
THESIS_METHODS = ("baseline", "mf1", "mf2", "mf3")
EXTENSION_METHODS = ("mf1-L0", "mf2-L", "mf3-L", "baseline-wb")
METHODS = THESIS_METHODS + EXTENSION_METHODS
TERMINALS = ("goal", "local_objective")
STEP_MODELS = ("centroidal", "mf1", "mf2", "mf3")
SIDES = ("L", "R")
N_PHASES = 3  # per step
NX_FULL, NX_LIN = 9, 6


@dataclass
class FormulationConfig:
    """Config group `formulation/` (docs/thesis-reference.md: humanoid centroidal TO, multi-fidelity)."""

    knots_per_phase: int = 8  # N_k
    mu: float = 0.3  # eq. 18
    force_max: float = 400.0  # |f_hat| per component, N
    local_objective_weight: float = 1.0e4  # eq. 25 (REFERENCE: 1e4)
    friction_cone: str = "generators"  # eq. 18 as pyramid-edge weights (bounds) or "rows" (4 rows per point)
    friction_pyramid: str = "outer"  # "outer": eq. 18 as written, |f_t1|, |f_t2| <= mu f_n (corners reach
    #   sqrt(2) mu); "inner": mu / sqrt(2) per axis, inside the true cone |f_t| <= mu f_n
    L_max: float = 5.0  # |L| per component
    bound_L_rate: bool = True  # REFERENCE: |dL/dt| <= L_rate_max per component (full model knots)
    L_rate_max: float = 5.0
    bound_com_height: bool = False  # REFERENCE: CoM height above the stance foot, in its frame. Off:
    #   it breaks feasibility of the methods without a full-model prediction horizon (LG-RHP with a
    #   learned oracle: 6 of 6 failing demo episodes complete with it off; mf2-L/mf3-L 0/4 -> 4/4)
    com_height: tuple = (0.6, 0.8)
    com_vel_x: tuple = (0.0, 1.5)
    com_vel_yz: float = 1.5
    double_support: tuple = (0.05, 0.5)  # phase-duration bounds, s
    single_support: tuple = (0.7, 1.2)
    steep_single_support: float | None = None  # s, ours (thesis: off): the single support's lower bound
    #   while its stance patch is steeper than the pyramid's friction angle. There eq. 18 makes the CoM
    #   speed up downhill by g T tan(theta - atan mu) over the swing (pipeline.terrain.slope), which the
    #   thesis's 0.7 s cannot give on patches sloping outward past ~19.5 deg; elsewhere the thesis's gait
    goal: tuple = (30.0, 0.0, 0.75)  # x_g position (eq. 13)
    terminal_weights: tuple = (10.0, 10.0, 0.0)  # on (x, y, z) of the terminal CoM
    foot_inside_patch: bool = True  # all 4 contact points on the patch, else only the centre (eq. 14)
    lateral_patch_margin: float = 0.0  # m, landing contact points this far inside the patch's side
    #   edges (ours; thesis 0: on the patch). The whole-body swing foot and shin need clearance from
    #   the seam to the neighbouring, often higher, patch (pipeline/sim, README)
    seam_clearance: float = 0.0  # m, ours (thesis: 0 = off): where the other column's patch rises more than
    #   `seam_rise` above the landing patch at the seam, the landing contact points keep at least this
    #   far from the seam edge (Terrain.seam_rise). Talos's shin (leg_*_4_link) reaches 7.4 cm inward of
    #   the leg and 7.5 cm above the sole, and meets such a wall beside the foot in PyBullet
    seam_rise: float = 0.05  # m: the wall height from which seam_clearance applies
    front_clearance: float = 0.0  # m, ours (thesis: 0 = off): where the next patch of the landing patch's
    #   column stands more than `front_rise` above it at its front edge, the landing contact points keep at
    #   least this far from that edge (Terrain.front_rise). On large terrains that wall is up to ~30 cm
    #   high, and the stance shin meets it as the knee moves forward over the toes
    front_rise: float = 0.05  # m: the wall height from which front_clearance applies
    max_step_width: float = 0.0  # m, ours (thesis: none; 0 = off): the footstep's lateral offset from the
    #   stance foot in its frame, |y| <= this. Eq. 15's polytope is the convex hull of flat-sole samples and
    #   lets feet land 0.5-0.64 m apart; in single support the swing hip then sits at its roll limit
    prediction_phase_durations: tuple = (0.2, 0.5, 0.2)  # mf1-3 prediction horizon, fixed
    mf_com_height: tuple = (0.65, 0.75)  # mf1-3 prediction: CoM height in the stance-foot frame (REFERENCE)
    psi_max: float = 0.55  # trust region of eq. 21b-c (normalised)
    psi_weight: float = 1000.0  # mf2/mf3: weight of the psi+/psi- squares in the running cost (ch. 5.2.2
    #   "we penalize the magnitude of the auxiliary variables", no weight given). Measured on 20 + 20
    #   demo terrains: weight 1 fails every episode at cycle 1-2; 1000 gives mf2/mf3 75 / 100 % on
    #   moderate and 50 / 55 % of large-slope windows, the thesis's Table 2/5 range (72-79 / 37-40 %)
    # mf1-L0, mf2-L and mf3-L use these instead:
    ext_com_height: tuple = (0.5, 0.9)  # REFERENCE's 0.65-0.75 is often infeasible on slopes; with
    #   bound_com_height on, use the full model's band here (0.6-0.8), else mf2-L/mf3-L fail (README)
    ext_psi_weight: float = 1000.0  # keeps psi+- on the lower bounds of eq. 21b-c, so psi+ - psi- ~ a*b
    #   (eq. 21a) is tight; with weight 1 the relaxation is loose and acts as a free torque
    # baseline-wb (ours) uses these (measured in PyBullet, 1 kHz, the 7 moderate / 11 large test
    #   episodes of the demo; README, pipeline/sim/talos_controller.py): no fall, moderate: baseline
    #   3/7, margin 0.05 + band 0.7-0.85 6/7, and planned with 0.9 mu 7/7; walked past the large
    #   slope: 1/11, 0/11, 2/11 (6 of the 11 0.9-mu large plans end before it: the RHP fails)
    wb_lateral_patch_margin: float = 0.05  # m: swing sole and shin clear the seam to the next patch
    wb_com_height: tuple = (0.7, 0.85)  # m above the stance foot: no straight stance knee, no 0.6 m squat
    wb_mu_scale: float = 0.9  # planned with 0.9 mu (0.27) on terrain of mu 0.3: the tracking QP and
    #   the simulated contacts keep a friction reserve (the plans' forces sit on the pyramid's edge)
    tilt_polytopes: bool = False  # ours (thesis: False): each foot's polytopes (eq. 15-16) sampled with
    #   the sole at the orientation of the patch it stands on at the cycle's start, under an upright
    #   base (pipeline.kinematics.polytopes.tilted_polytopes); flat patches keep the given polytopes
    tilt_polytope_samples: int = 3000  # accepted samples per tilted polytope set (cached per rotation)
    lever_scale: float = 1.5  # max leg length used to normalise lever arms (eq. 20-21)
    force_scale: float = 400.0  # normalises forces in eq. 20-21

    def __post_init__(self):
        check_range("formulation.knots_per_phase", self.knots_per_phase, lo=1, hi=50)
        check_range("formulation.mu", self.mu, lo=0.01, hi=2.0)
        check_range("formulation.force_max", self.force_max, lo=1.0, hi=1e5)
        check_range("formulation.lateral_patch_margin", self.lateral_patch_margin, lo=0.0, hi=0.2)
        check_range("formulation.seam_clearance", self.seam_clearance, lo=0.0, hi=0.3)
        check_range("formulation.seam_rise", self.seam_rise, lo=0.0, hi=1.0)
        check_range("formulation.front_clearance", self.front_clearance, lo=0.0, hi=0.3)
        check_range("formulation.front_rise", self.front_rise, lo=0.0, hi=1.0)
        check_range("formulation.tilt_polytope_samples", self.tilt_polytope_samples, lo=100, hi=100000)
        check_range("formulation.wb_lateral_patch_margin", self.wb_lateral_patch_margin, lo=0.0, hi=0.2)
        check_range("formulation.max_step_width", self.max_step_width, lo=0.0, hi=2.0)
        check_range("formulation.wb_mu_scale", self.wb_mu_scale, lo=0.1, hi=1.0)
        check_range("formulation.com_vel_yz", self.com_vel_yz, lo=0.0, hi=10.0)  # |c_dot_y|, |c_dot_z| bound, m/s
        check_range("formulation.L_max", self.L_max, lo=0.0, hi=1e3)
        check_range("formulation.psi_max", self.psi_max, lo=0.0, hi=10.0)
        # cost weights far beyond these make IPOPT's problem badly scaled (no solve converges)
        check_range("formulation.psi_weight", self.psi_weight, lo=0.0, hi=1e6)
        check_range("formulation.ext_psi_weight", self.ext_psi_weight, lo=0.0, hi=1e6)
        check_range("formulation.L_rate_max", self.L_rate_max, lo=0.0, hi=1e3)
        check_range("formulation.local_objective_weight", self.local_objective_weight, lo=0.0, hi=1e8)
        check_range("formulation.lever_scale", self.lever_scale, lo=0.1, hi=10.0)
        check_range("formulation.force_scale", self.force_scale, lo=1.0, hi=1e5)
        for key in ("double_support", "single_support", "com_vel_x", "mf_com_height", "ext_com_height", "com_height",
                    "wb_com_height"):
            v = tuple(getattr(self, key))
            if len(v) != 2 or v[0] > v[1]:
                raise ConfigError(f"formulation.{key}: must be [lo, hi] with lo <= hi, got {list(v)}")
        if self.steep_single_support is not None:
            check_range("formulation.steep_single_support", self.steep_single_support, lo=0.05,
                        hi=float(self.single_support[1]))
        if self.double_support[0] <= 0:
            raise ConfigError("formulation.double_support: lower bound must be > 0")
        if len(tuple(self.prediction_phase_durations)) != 3 or min(self.prediction_phase_durations) <= 0:
            raise ConfigError("formulation.prediction_phase_durations: three positive durations")
        check_range("formulation.friction_cone", self.friction_cone, choices=("generators", "rows"))
        check_range("formulation.friction_pyramid", self.friction_pyramid, choices=("outer", "inner"))
        if len(tuple(self.goal)) != 3 or len(tuple(self.terminal_weights)) != 3:
            raise ConfigError("formulation.goal / formulation.terminal_weights: three numbers each")

    def phase_bounds(self, phase: int) -> tuple[float, float]:
        """Bounds of a phase duration variable (eq. 11c): the single support's lower bound is the
        steep one when `steep_single_support` is set (the per-step bound is `single_support_min`)."""
        if phase != 1:
            return tuple(self.double_support)
        lo, hi = self.single_support
        return (lo if self.steep_single_support is None else min(lo, self.steep_single_support), hi)

    def single_support_min(self, stance_rotation) -> float:
        """Lower bound of a single support whose stance patch has this rotation (world <- patch,
        its last column the normal): `steep_single_support` on a patch steeper than atan(pyramid_mu),
        else the thesis's single_support[0]."""
        lo = float(self.single_support[0])
        if self.steep_single_support is None:
            return lo
        n_z = min(1.0, float(stance_rotation[2][2]))
        return min(lo, float(self.steep_single_support)) if math.acos(n_z) > math.atan(self.pyramid_mu) else lo

    @property
    def pyramid_mu(self) -> float:
        """Per-axis coefficient of the linearised pyramid (eq. 18): mu, or mu / sqrt(2) (inner)."""
        return self.mu if self.friction_pyramid == "outer" else self.mu / math.sqrt(2.0)

    def edge_margins(self, terrain, landing) -> list[np.ndarray] | None:
        """Per landing patch, a margin (m) per edge of Patch.halfspaces: the seam edge's
        (`seam_clearance`) and the front edge's (`front_clearance`) where the wall beside or ahead
        rises high enough (ours); None when both are off."""
        if self.seam_clearance <= 0 and self.front_clearance <= 0:
            return None
        out = []
        for p in landing:
            A = p.halfspaces()[0]
            side_edge = np.abs(A[:, 1]) > np.abs(A[:, 0])  # unit outward normals
            seam = side_edge & (np.sign(A[:, 1]) == (-1.0 if p.side == "L" else 1.0))  # faces y = 0
            front = ~side_edge & (A[:, 0] > 0)
            m = np.zeros(len(A))
            if self.seam_clearance > 0 and terrain.seam_rise(p) > self.seam_rise:
                m[seam] = self.seam_clearance
            if self.front_clearance > 0 and terrain.front_rise(p) > self.front_rise:
                m[front] = self.front_clearance
            out.append(m)
        return out

    def for_method(self, method: str) -> "FormulationConfig":
        """The settings `method` plans with: baseline-wb (ours) replaces the side margin, turns
        the CoM height band on with its own values and scales mu; every other method plans with
        these. Idempotent: the derived settings remember the method they were derived for (an
        attribute, not a field: not in asdict, the config or the NLP cache key), so applying it
        again returns them unchanged instead of scaling mu twice."""
        check_range("method", method, choices=METHODS)
        if method != "baseline-wb" or getattr(self, "_derived_for", None) == method:
            return self
        out = replace(self, lateral_patch_margin=self.wb_lateral_patch_margin, bound_com_height=True,
                      com_height=tuple(self.wb_com_height), mu=self.wb_mu_scale * self.mu)
        out._derived_for = method
        return out

    def prediction_settings(self, method: str) -> "PredictionSettings":
        """How `method`'s prediction horizon is modelled (thesis ch. 5.2, or our extension)."""
        check_range("method", method, choices=METHODS)
        ext = method in ("mf1-L0", "mf2-L", "mf3-L")
        return PredictionSettings(
            model=base_model(method),
            com_height=tuple(self.ext_com_height if ext else self.mf_com_height),
            psi_weight=self.ext_psi_weight if ext else self.psi_weight,
            relaxed_L=method in ("mf2-L", "mf3-L"),
            junction_L_zero=method == "mf1-L0")


@dataclass(frozen=True)
class PredictionSettings:
    model: str  # step model of the prediction steps: centroidal, mf1, mf2, mf3
    com_height: tuple  # CoM height band in the stance-foot frame (mf steps)
    psi_weight: float  # weight of sum psi^2 (eq. 20-21 cost)
    relaxed_L: bool  # explicit L driven by the relaxed torque (mf2-L, mf3-L)
    junction_L_zero: bool  # execution horizon ends with L = 0 (mf1-L0)


def base_model(method: str) -> str:
    """Prediction-step model of a method: "mf2-L" -> "mf2", "baseline" -> "centroidal"."""
    return "centroidal" if method.startswith("baseline") else method.split("-")[0]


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
        return "centroidal" if j == 0 else base_model(self.method)

    def swing_side(self, j: int) -> str:
        return SIDES[(SIDES.index(self.first_swing) + j) % 2]


def other(side: str) -> str:
    return "R" if side == "L" else "L"
