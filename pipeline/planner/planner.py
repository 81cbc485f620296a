"""`Planner`: a published release loaded for online use (numpy, casadi, safetensors only).

    from pipeline.planner import Planner
    planner = Planner.load("artifacts/publish")           # the LATEST release, hashes verified
    for cycle in planner.plan_episode("pipeline/planner/sample_terrain.json", n_cycles=4):
        print(cycle.summary())

Modes of a cycle: "lg-lookahead" (ours, default when the release has an oracle): lg-fallback,
with an LG plan kept only if the next cycle's LG solve from its end verifies (else the traditional
RHP re-plans the cycle; pipeline.rhp.guided); "lg-fallback" (ours): the locally-guided
1-step NLP (thesis ch. 6.2.3, eq. 25-26) towards the oracle's local objective, and on a failed
solve or verification the links of the release's fallback chain (pipeline.rhp.guided);
"lg": the LG cycle alone; "lg-gated" (ours, an ensemble oracle): lg-fallback, with the cycles the
ensemble disagrees on planned by the traditional RHP first (pipeline.rhp.guided); "baseline"
(default without an oracle): the baseline RHP as the offline rollouts run it (method / prediction
steps from planner.json, or the arguments).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from pipeline.formulations.centroidal import FormulationConfig, HorizonShape, METHODS
from pipeline.kinematics.polytopes import KinematicPolytopes, project_com
from pipeline.planner import cycle as cyc
from pipeline.planner.gait import (GaitGroup, WARM_STARTS, build_region_nlps, check_task, find_group, model_from_json,
                                   select)
from pipeline.planner.inputs import (InputShapeError, PlannerInputError, PlannerState, Reach, check_state,
                                     parse_terrain)
from pipeline.planner.oracle import ReleaseOracle
from pipeline.planner.release import ReleaseError, load_json, load_npz, resolve_release, verify_release
from pipeline.robots.talos import RobotModel
from pipeline.solvers.nlp import SolverConfig

MODES = ("lg-lookahead", "lg-fallback", "lg", "lg-gated", "baseline")
SHIPPED_RELEASE = Path(__file__).resolve().parents[2] / "releases" / "demo"  # `make release-demo` refreshes it


def _tuples(d: dict) -> dict:
    return {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}


@dataclass(frozen=True)
class ReleaseContents:
    """What a verified release holds, as the planner uses it (the model: constant across solves)."""

    folder: Path
    manifest: dict
    robot: RobotModel
    polytopes: KinematicPolytopes
    formulation: FormulationConfig
    solver: SolverConfig
    rhp: dict  # planner.json's rhp settings (baseline method, fallback chain, eq. 26 slack per family)
    gait_groups: list = field(default_factory=list)
    gait_models: dict = field(default_factory=dict)
    oracle: object = None  # ReleaseOracle, or None for a release without one


class Planner:
    """A published release loaded for online planning.

    Build it with `Planner.load(path)` (every file's sha256 checked). Locomotion: `plan_episode`
    runs the receding-horizon loop on a terrain and yields one `CycleResult` per cycle;
    `plan_cycle` plans one cycle from a `PlannerState`. Gaits: `select_gait` picks the gait map's
    pattern for a task and solves its warm-started periodic TO. Terrains and states are JSON-like
    dicts (pipeline/planner/schema/planner-input.schema.json) or the parsed objects; bad inputs raise
    PlannerInputError subclasses naming the field."""

    def __init__(self, contents: ReleaseContents):
        c = contents
        self.folder, self.manifest = c.folder, c.manifest
        self.robot, self.polytopes, self.fcfg, self.scfg, self.rhp_cfg = c.robot, c.polytopes, c.formulation, c.solver, c.rhp
        self.gait_groups, self.gait_models = c.gait_groups, c.gait_models
        self.oracle = c.oracle  # ReleaseOracle: the family's network (pipeline.planner.oracle)
        rhp = c.rhp
        self.reach = Reach.from_polytopes(c.polytopes, (c.robot.foot_length, c.robot.foot_width))
        from pipeline.rhp.loop import RELEASED_KEYS, RHPConfig  # numpy + casadi (the loop the rollouts run)

        rc = {k: (tuple(v) if isinstance(v, list) else v) for k, v in rhp.items()
              if k in RELEASED_KEYS and k != "fallback_chain"}
        # lg-fallback's links (pipeline.rhp.guided); a release from before the chain named one RHP
        rc["fallback_chain"] = list(rhp.get("fallback_chain") or
                                    [f"{rhp.get('fallback_method', 'baseline')}-{int(rhp.get('fallback_prediction_steps', 1))}"])
        self.rcfg = RHPConfig(**rc)
        self._memory = cyc.Memory()

    # --- loading ------------------------------------------------------------------------------
    @classmethod
    def load(cls, path=None, rhp: dict | None = None) -> "Planner":
        """Load a release (a release folder, a publish artifact, or a folder with LATEST; default:
        the demo release shipped in the repository, releases/demo): every file's sha256 and the
        schema version are checked first (ReleaseError names the file). `rhp`: released RHP
        settings to plan with instead of the release's (see `with_rhp`)."""
        if path is None:
            path = SHIPPED_RELEASE
            if not path.is_dir():
                raise ReleaseError(f"{path}: no shipped release here (an installed package has none); "
                                   "give Planner.load the path of a release, e.g. artifacts/publish")
        folder = resolve_release(path)
        man = verify_release(folder)
        robot = RobotModel(**load_json(folder / "robot.json"))
        polytopes = KinematicPolytopes.from_arrays(load_npz(folder / "polytopes.npz"))
        pj = load_json(folder / "planner.json")
        try:
            fcfg = FormulationConfig(**_tuples(pj["formulation"]))
            scfg = SolverConfig(**pj["solver"])
            released = dict(pj["rhp"])
        except (KeyError, TypeError, ValueError) as e:
            raise ReleaseError(f"{folder / 'planner.json'}: unusable settings ({e})") from None
        groups, models = [], {}
        gi = folder / "gait" / "index.json"
        if gi.is_file():
            for g in load_json(gi)["groups"]:
                groups.append(GaitGroup(name=g["name"], model=g["model"], objective=g["objective"],
                                        slope_deg=float(g["slope_deg"]), v_range=tuple(g["v_range"]),
                                        T_range=tuple(g["T_range"]),
                                        formulation=_gait_formulation(g["formulation"]),
                                        folder=folder / "gait" / g["name"], verify_tol=float(g.get("verify_tol", 1e-4))))
                if g["model"] not in models:
                    models[g["model"]] = model_from_json(load_json(folder / "gait" / "models" / f"{g['model']}.json"))
        oracle = None
        fams = man.get("oracle_families") or []
        if fams:
            oracle = ReleaseOracle.load(folder / "oracle", list(fams))
        planner = cls(ReleaseContents(folder, man, robot, polytopes, fcfg, scfg, released, groups, models, oracle))
        return planner.with_rhp(**rhp) if rhp else planner

    def with_rhp(self, **settings) -> "Planner":
        """Plan with some released RHP settings replaced, e.g. `with_rhp(lg_max_iter=60)` (the keys
        of planner.json's `rhp`: pipeline.rhp.loop.RELEASED_KEYS); an unknown key or a bad value
        fails naming it. The plans kept for reuse are dropped. Returns the planner."""
        from pipeline.rhp.loop import RELEASED_KEYS

        unknown = sorted(k for k in settings if k not in RELEASED_KEYS)
        if unknown:
            raise PlannerInputError(f"rhp settings {unknown}: allowed {list(RELEASED_KEYS)}")
        self.rcfg = replace(self.rcfg, **settings)  # RHPConfig checks each value (ConfigError names it)
        self._memory = cyc.Memory()
        return self

    @property
    def name(self) -> str:
        return str(self.manifest.get("name", ""))

    # --- inputs -------------------------------------------------------------------------------
    def check_terrain(self, terrain):
        """The checked Terrain (PlannerInputError subclasses on bad input; see planner.inputs)."""
        return parse_terrain(terrain, self.reach)

    def initial_state(self, terrain) -> PlannerState:
        """The RHP's start (as run_episode): CoM initial_com above the feet at (0, +-initial_foot_y)."""
        t = self.check_terrain(terrain)
        y = float(self.rhp_cfg["initial_foot_y"])
        pl, pr = t.initial_left, t.initial_right
        feet = {"L": np.array([0.0, y, pl.height_at(0.0, y)]), "R": np.array([0.0, -y, pr.height_at(0.0, -y)])}
        x = np.r_[np.asarray(self.rhp_cfg["initial_com"], float), np.zeros(6)]
        x[2] += 0.5 * (feet["L"][2] + feet["R"][2])
        return PlannerState(x=x, feet=feet, foot_patch={"L": 0, "R": 1}, step=0)

    def resolve_method(self, mode=None, method=None, prediction_steps=None) -> tuple[str, str, int]:
        """(mode, method, prediction_steps) with the release's defaults filled in, checked: the
        allowed values are named in the error (callers that drive their own loop use it too)."""
        return (self._mode(mode),) + self._baseline_shape(method, prediction_steps)

    def _mode(self, mode):
        mode = mode or ("lg-lookahead" if self.oracle is not None else "baseline")
        if mode not in MODES:
            raise InputShapeError(f"mode: got {mode!r}; allowed: {list(MODES)}")
        if mode != "baseline" and self.oracle is None:
            raise InputShapeError(f"mode {mode!r} needs an oracle; release {self.name!r} has none "
                                  f"(mode='baseline' plans without one)")
        if mode == "lg-gated":
            single = [f for f in self.oracle.families
                      if getattr(self.oracle.network_for(f), "ensemble_spread", None) is None]
            if single:
                raise InputShapeError(f"mode 'lg-gated': the oracles of {single} in release {self.name!r} are single "
                                      f"networks without ensemble members to compare (oracle.ensemble >= 2); "
                                      f"use mode 'lg-fallback'")
        return mode

    # --- planning -----------------------------------------------------------------------------
    def plan_cycle(self, state, terrain, mode: str | None = None, method: str | None = None,
                   prediction_steps: int | None = None) -> cyc.CycleResult:
        """One RHP cycle from `state` on `terrain` (validated first). Consecutive calls on the same
        terrain warm-start like the offline loop (solve two cycles back, same swing foot)."""
        t = self.check_terrain(terrain)
        st = check_state(state, t, self.reach)
        mode, method, ps = self.resolve_method(mode, method, prediction_steps)
        key = (t.terrain_id, tuple(np.round(np.concatenate([p.vertices.ravel() for p in t.patches]), 9)))
        if self._memory.terrain_key != key or self._memory.last_step != st.step - 1:
            self._memory = cyc.Memory(terrain_key=key)
        return self._cycle(st, t, mode, method, ps, self._memory)

    def rhp(self, *args, **kwargs):
        """Deprecated alias of `plan_episode` (kept for one release)."""
        import warnings

        warnings.warn("Planner.rhp is deprecated; use Planner.plan_episode", DeprecationWarning, stacklevel=2)
        return self.plan_episode(*args, **kwargs)

    def plan_episode(self, terrain, n_cycles: int | None = None, mode: str | None = None, method: str | None = None,
                     prediction_steps: int | None = None, state=None):
        """Run the receding-horizon loop from the initial state (or `state`); yields each
        CycleResult, stops after n_cycles (default: as many as the terrain has patches for) or at
        a failed cycle."""
        t = self.check_terrain(terrain)
        mode, method, ps = self.resolve_method(mode, method, prediction_steps)
        st = self.initial_state(t) if state is None else check_state(state, t, self.reach)
        from pipeline.rhp.cycle import N_PREVIEW

        n_avail = t.n_steps - st.step - (ps if mode == "baseline" else N_PREVIEW - 1)
        if n_cycles is not None and (isinstance(n_cycles, bool) or not isinstance(n_cycles, (int, np.integer))
                                     or n_cycles < 1):
            raise InputShapeError(f"rhp(n_cycles={n_cycles!r}): expected a positive integer")
        n = n_avail if n_cycles is None else min(int(n_cycles), n_avail)
        memory = cyc.Memory()
        for _ in range(max(0, n)):
            r = self._cycle(st, t, mode, method, ps, memory)
            yield r
            if not r.success:
                return
            st = r.next_state

    def _baseline_shape(self, method, prediction_steps):
        method = self.rhp_cfg["method"] if method is None else method
        ps = self.rhp_cfg["prediction_steps"] if prediction_steps is None else prediction_steps
        if method not in METHODS:
            raise InputShapeError(f"method: got {method!r}; allowed: {list(METHODS)}")
        if isinstance(ps, bool) or not isinstance(ps, (int, np.integer)) or not 0 <= ps <= 5:
            raise InputShapeError(f"prediction_steps: got {ps!r}; allowed: 0..5")
        return method, int(ps)

    def _cycle(self, st: PlannerState, t, mode, method, ps, memory: cyc.Memory) -> cyc.CycleResult:
        """run_episode's loop body for one cycle (same calls, same order)."""
        from pipeline.rhp.cycle import N_PREVIEW, plan_cycle, stance_polytopes
        from pipeline.rhp.guided import GUIDED_METHODS, link_shape, plan_guided_cycle

        i, swing = st.step, st.swing
        feet = {s: st.feet[s].copy() for s in ("L", "R")}
        foot_patch = {s: t.patches[st.foot_patch[s]] for s in ("L", "R")}
        Nk, rc = self.fcfg.knots_per_phase, self.rcfg
        t_start, x, start_shift = time.perf_counter(), st.x, 0.0
        if rc.start_projection > 0:  # ours: a measured CoM just outside eq. 16 moved inside first
            c, d = project_com(st.x[:3], {s: (feet[s], foot_patch[s].rotation) for s in feet},
                               stance_polytopes(self.fcfg, self.polytopes, foot_patch), rc.start_projection_margin)
            if 0 < d <= rc.start_projection:
                x, start_shift = np.r_[c, st.x[3:]], d
        projection_time = time.perf_counter() - t_start
        lo, oracle_time, lg_status, link, gated, spread = None, 0.0, "", "", False, math.nan
        if mode in GUIDED_METHODS:
            if 2 + i + N_PREVIEW > len(t.patches):
                raise InputShapeError(f"state.step: {i}; the oracle needs {N_PREVIEW} patches from the landing "
                                      f"patch on (terrain.patches[{2 + i}..{1 + i + N_PREVIEW}]), the terrain has "
                                      f"{len(t.patches)}")
            try:
                net = self.oracle.network_for(t.family) if hasattr(self.oracle, "network_for") else self.oracle
            except ValueError as e:  # UnknownFamilyError: another family's oracle and eq. 26 slack
                raise InputShapeError(str(e)) from None
            g = plan_guided_cycle(mode, net, t, i, x, swing, feet, foot_patch, rc, self.fcfg, self.scfg,
                                  self.robot, self.polytopes, memory.same_side, memory.previous, memory.prev_built,
                                  ahead=memory.ahead,
                                  time_budget=None if memory.previous is None else memory.previous.execution_duration)
            att, lo, oracle_time, spent, lg_status = g.attempt, g.local_objective, g.oracle_time, g.wall_time, g.lg_status
            att.iterations = g.iterations
            link, gated, spread = ("" if g.link == "lg" else g.link), g.gated, g.oracle_spread
        else:
            t0 = time.perf_counter()
            shape = HorizonShape(method, ps, Nk, swing)
            att = plan_cycle(shape, t, i, x, feet, foot_patch, rc, self.fcfg, self.scfg, self.robot, self.polytopes,
                             memory.same_side, memory.previous, memory.prev_built)
            spent = time.perf_counter() - t0
        res, sol, rep, ok = att.res, att.sol, att.rep, att.ok
        K = 3 * Nk
        nan3 = np.full(3, np.nan)
        nxt = None
        if ok:
            ex = sol.execution_states
            tg = sol.time_grid()[: ex.shape[0]]
            com, vel, L = ex[:, :3].copy(), ex[:, 3:6].copy(), ex[:, 6:9].copy()
            forces, active = sol.forces_patch[:K].copy(), sol.active[:K].copy()
            step, T = sol.footsteps[0].copy(), sol.phase_durations[0].copy()
            new_feet, new_patch = dict(feet), dict(st.foot_patch)
            new_feet[swing] = step.copy()
            new_patch[swing] = 2 + i
            if i + 1 < t.n_steps:
                nxt = PlannerState(x=sol.execution_terminal_state, feet=new_feet, foot_patch=new_patch, step=i + 1)
            sh = att.built.shape  # the offline loop's bookkeeping: this solve warm-starts later cycles
            memory.same_side[(swing, sh.method, sh.prediction_steps, sh.terminal)] = (sol, sol.initial_feet)
            memory.previous, memory.prev_built, memory.last_step = sol, att.built, i
        else:
            tg = np.full(K + 1, np.nan)
            com = vel = L = np.full((K + 1, 3), np.nan)
            forces, active = np.full((K, 8, 3), np.nan), np.zeros((K, 8), bool)
            step, T = nan3, nan3
        lo_d = None if lo is None else {"x_terminal": lo.x_terminal.tolist(), "footstep": lo.footstep.tolist(),
                                        "switching_times": np.asarray(lo.switching_times).tolist(),
                                        "duration_slack": float(lo.duration_slack)}
        if att.built is not None:
            meth, n_pred = att.built.shape.method, att.built.shape.prediction_steps
        else:  # nothing was built (rhp.fallback_budget left no time): the shape of the link not started
            meth, n_pred = link_shape(link)
        return cyc.CycleResult(
            step=i, swing_side=swing, mode=mode, method=meth,
            prediction_steps=n_pred, status=res.status, success=ok,
            verified=bool(rep is not None and rep.passed), verification="no solution" if rep is None else rep.summary(),
            solve_time=float(spent + projection_time), iterations=int(att.iterations), time=tg, com=com, com_vel=vel,
            L=L, forces_patch=forces, active=active, footstep=step, phase_durations=T,
            cost=float(res.f) if np.isfinite(res.f) else math.nan, local_objective=lo_d, lg_status=lg_status,
            fallback_used=bool(link), fallback_link=link, oracle_time=float(oracle_time), gated=bool(gated),
            oracle_spread=float(spread), warm_start=bool(att.warm),
            retried_cold=bool(att.retried), start_shift=float(start_shift),
            next_state=nxt, solution=sol if ok else None)

    # --- gait selection -----------------------------------------------------------------------
    def gait_tasks_range(self) -> list[dict]:
        return [{"robot": g.model, "objective": g.objective, "slope_deg": g.slope_deg, "v_range": list(g.v_range),
                 "T_range": list(g.T_range)} for g in self.gait_groups]

    def select_gait(self, robot: str, objective: str, slope: float, v: float, T: float,
                    warm_start: str = "knn"):
        """Gait pattern + class probabilities from the gait map, and the warm-started periodic TO
        (thesis ch. 9.4.3). slope in degrees; v in m/s; T (gait cycle) in s."""
        g, v, T = self.check_gait_task(robot, objective, slope, v, T, warm_start)
        return select(g, self.gait_models[g.model], v, T, warm_start)

    def check_gait_task(self, robot, objective, slope, v, T, warm_start: str = "knn"):
        """select_gait's input checks alone: (gait group, v, T) or a PlannerInputError subclass."""
        if not self.gait_groups:
            raise PlannerInputError(f"release {self.name!r} has no gait maps")
        if not isinstance(warm_start, str) or warm_start not in WARM_STARTS:
            raise InputShapeError(f"select_gait(warm_start={warm_start!r}): allowed {list(WARM_STARTS)}")
        g = find_group(self.gait_groups, robot, objective, slope)
        v, T = check_task(g, v, T)
        return g, v, T

    def warm_up(self, gaits: bool = True, warm_start: str = "knn") -> float:
        """Build the default cycle NLP and its IPOPT instances now (the first plan_cycle otherwise
        pays it) and, with `gaits`, every gait map region's fixed-gait NLP for `warm_start` (the
        first select_gait of a gait otherwise pays ~1 s for ANYmal); returns seconds."""
        from pipeline.rhp.cycle import get_nlp, guided_solver
        from pipeline.solvers.nlp import get_solver

        if not isinstance(warm_start, str) or warm_start not in WARM_STARTS:  # before any build
            raise InputShapeError(f"warm_up(warm_start={warm_start!r}): allowed {list(WARM_STARTS)}")
        t0 = time.perf_counter()
        Nk = self.fcfg.knots_per_phase
        if self.oracle is not None:
            shape, scfg = HorizonShape("baseline", 0, Nk, "L", terminal="local_objective"), \
                guided_solver(self.scfg, self.rcfg)
        else:
            m, ps = self._baseline_shape(None, None)
            shape, scfg = HorizonShape(m, ps, Nk, "L"), self.scfg
        built = get_nlp(shape, self.fcfg, self.robot, self.polytopes)
        for warm in (False, True):
            get_solver(built, scfg, warm)
        if gaits:
            for g in self.gait_groups:
                build_region_nlps(g, self.gait_models[g.model], warm_start)
        return time.perf_counter() - t0


def _gait_formulation(d: dict):
    from pipeline.formulations.gait import GaitFormulationConfig

    return GaitFormulationConfig(**d)
