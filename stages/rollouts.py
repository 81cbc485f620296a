"""Stage `rollouts`: traditional / multi-fidelity RHP episodes over the terrains, in parallel."""
from __future__ import annotations

from dataclasses import dataclass, field

from pipeline.config import ConfigError, check_range, check_unique
from pipeline.formulations.centroidal import FormulationConfig
from pipeline.parallel import Task
from pipeline.formulations.centroidal import METHODS
from pipeline.rhp.loop import CHAIN_ONLY_KEYS, RHPConfig
from pipeline.rhp.records import large_slope_window
from pipeline.rhp.rollout import SCHEMAS, rollout_episode_task, shared_task_params
from pipeline.solvers.nlp import SolverConfig
from pipeline.terrain import FAMILIES, split_of, terrain_from_rows, terrain_ids
from pipeline.stage import Stage, StageContext, execute


@dataclass
class RunSpec:
    """One RHP variant: method (baseline, mf1, mf2, mf3) x prediction steps, on some families."""

    method: str = "baseline"
    prediction_steps: int = 1
    families: list[str] = field(default_factory=lambda: ["moderate", "large"])


@dataclass
class RolloutsConfig:
    runs: list[RunSpec] = field(default_factory=lambda: [RunSpec()])
    split: str = "all"  # terrain split rolled out: train, test or all
    max_terrains_per_family: int = -1  # -1: every terrain of the split

    def __post_init__(self):
        if not self.runs:
            raise ConfigError("rollouts.runs: give at least one {method, prediction_steps, families}")
        for i, r in enumerate(self.runs):
            check_range(f"rollouts.runs[{i}].method", r.method, choices=METHODS)
            check_range(f"rollouts.runs[{i}].prediction_steps", r.prediction_steps, lo=0, hi=5)
            for f in r.families:
                check_range(f"rollouts.runs[{i}].families", f, choices=FAMILIES)
            if not r.families:
                raise ConfigError(f"rollouts.runs[{i}].families: empty; name at least one of {list(FAMILIES)}")
            check_unique(f"rollouts.runs[{i}].families", r.families)
            same = [j for j in range(i) if (self.runs[j].method, self.runs[j].prediction_steps)
                    == (r.method, r.prediction_steps)]  # the same task ids: list its families once
            if same:
                raise ConfigError(f"rollouts.runs[{i}]: repeats {r.method} with prediction_steps "
                                  f"{r.prediction_steps} of rollouts.runs[{same[0]}]; merge their families")
        check_range("rollouts.split", self.split, choices=("train", "test", "all"))
        if self.max_terrains_per_family == 0 or self.max_terrains_per_family < -1:
            raise ConfigError(f"rollouts.max_terrains_per_family: got {self.max_terrains_per_family}; "
                              "allowed: a positive count or -1 (all)")


# per-episode run time relative to baseline PS1 (a scheduling hint, never changes results):
# episode times of the demo rollouts on one worker (mf1 fails early, but its cycles are slow)
# and the horizon's growth ~ (1 + prediction_steps)^1.5 (bench-rhp: PS2 1.8x, PS3 3.4x of PS1)
_METHOD_COST = {"baseline": 1.0, "mf1": 1.2, "mf2": 1.6, "mf3": 1.0}


def episode_cost(method: str, prediction_steps: int) -> float:
    return _METHOD_COST.get(method, 1.0) * ((1 + prediction_steps) / 2) ** 1.5


def check_large_slope_reached(by_terrain: dict, rcfg: RolloutsConfig, rhp: RHPConfig) -> None:
    """Before any work: every large-slope episode must contain its thesis window (ch. 7.4), i.e.
    its last cycle comes at or after the one that takes the foot off the large slope; otherwise a
    "large slope" result would be measured on moderate slopes."""
    for run in rcfg.runs:
        if "large" not in run.families:
            continue
        n = 1 + run.prediction_steps
        for tid, rows in by_terrain.items():
            if rows[0]["family"] != "large":
                continue
            terrain = terrain_from_rows(rows)
            n_cycles = min(rhp.max_cycles, terrain.n_steps - n + 1)
            win = large_slope_window(terrain.large_step, n, n_cycles)
            if win is None or win[1] > n_cycles - 1:
                raise ConfigError(
                    f"rollouts: terrain {tid} has its large slope at step {terrain.large_step}, but "
                    f"{run.method} with {run.prediction_steps} prediction steps runs {n_cycles} cycles "
                    f"(rhp.max_cycles {rhp.max_cycles}, {terrain.n_steps} steps): the large-slope window "
                    f"{win} is not reached. Set terrain.large_last_step <= {n_cycles - 3} or raise rhp.max_cycles.")


def check_terrains_match(typed: dict) -> None:
    """Before any input is built: every run's families have terrains in `rollouts.split`."""
    rcfg, tcfg = typed["rollouts"], typed["terrain"]
    for i, r in enumerate(rcfg.runs):
        for f in r.families:
            ids = [t for fam, t in terrain_ids(tcfg.counts, tcfg.test_counts) if fam == f]
            if not ids:
                raise ConfigError(f"rollouts.runs[{i}].families: no {f!r} terrains are sampled (terrain.counts: "
                                  f"{dict(tcfg.counts)}); give terrain.counts.{f} a positive count or drop {f!r}")
            if rcfg.split != "all" and not any(split_of(t, tcfg.test_fraction) == rcfg.split for t in ids):
                raise ConfigError(f"rollouts.split: none of the {len(ids)} {f!r} terrains is in split "
                                  f"{rcfg.split!r} (terrain.test_fraction {tcfg.test_fraction}); sample more or "
                                  f"use rollouts.split=all")


STAGE = Stage(
    name="rollouts",
    inputs=("terrains", "kinematics"),
    config={"rollouts": RolloutsConfig, "rhp": RHPConfig, "formulation": FormulationConfig,
            "solver": SolverConfig},
    outputs=("cycles.parquet", "episodes.parquet", "trajectories.parquet", "failures.parquet"),
    description="RHP episodes (baseline / mf1-3 x prediction steps): per-cycle, per-episode, trajectories",
    check=check_terrains_match,
    unused_keys=CHAIN_ONLY_KEYS,  # runs no method with a fallback chain
)


def compute(ctx: StageContext) -> dict:
    rcfg: RolloutsConfig = ctx.config["rollouts"]
    patches = ctx.inputs["terrains"].read_table("patches")
    if rcfg.split != "all":
        patches = patches[patches.split == rcfg.split]
    shared = shared_task_params(ctx)
    by_terrain = {tid: g.to_dict("records") for tid, g in patches.groupby("terrain_id", sort=True)}
    check_large_slope_reached(by_terrain, rcfg, ctx.config["rhp"])
    tasks = []
    for run in rcfg.runs:
        for fam in run.families:
            ids = [t for t, rows in by_terrain.items() if rows[0]["family"] == fam]
            if rcfg.max_terrains_per_family > 0:
                ids = ids[:rcfg.max_terrains_per_family]
            for tid in ids:
                params = dict(shared, patches=by_terrain[tid], method=run.method,
                              prediction_steps=run.prediction_steps)
                # affinity: episodes of one variant share its built NLPs (pipeline.rhp.loop cache)
                tasks.append(Task(f"{run.method}-ps{run.prediction_steps}-{tid}", params,
                                  cost=episode_cost(run.method, run.prediction_steps),
                                  affinity=f"{run.method}-ps{run.prediction_steps}"))
    if not tasks:
        raise ConfigError("rollouts: no terrain matches rollouts.runs[*].families and rollouts.split")
    tables = ctx.map_tasks(rollout_episode_task, tasks, SCHEMAS)
    ep = tables["episodes"].to_pandas()
    cy = tables["cycles"].to_pandas()
    summary = {}
    for (m, ps), g in ep.groupby(["method", "prediction_steps"]):
        c = cy[(cy.method == m) & (cy.prediction_steps == ps)]
        summary[f"{m}-ps{ps}"] = {"episodes": int(len(g)), "episode_success": float(g.success.mean()),
                                  "cycles": int(len(c)), "cycle_success": float(c.success.mean()) if len(c) else None,
                                  "median_solve_time": float(c.solve_time.median()) if len(c) else None}
    unverified = int((cy.solver_success & ~cy.verified).sum())
    return {"runs": summary, "n_episodes": int(len(ep)), "n_cycles": int(len(cy)),
            "solver_success_but_unverified": unverified}


def run(cfg):
    return execute(STAGE, compute, cfg)
