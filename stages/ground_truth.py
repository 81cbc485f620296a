"""Stage `ground-truth`: the oracle's expert data D_0 (thesis ch. 6.2.2).

Traditional RHP with a 3-step prediction horizon (`ground_truth.method: baseline`,
`prediction_steps: 3`) rolled out on the TRAIN terrains of each family; the same episode worker
and tables as `rollouts` (pipeline.rhp.rollout), so every cycle carries its verification, the
world-frame oracle inputs (x_init, feet, patches, preview) and targets (x_terminal, footstep,
phase_durations). `oracle-dataset` keeps only the verified cycles.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from pipeline.config import ConfigError, check_range, check_unique
from pipeline.formulations.centroidal import METHODS, FormulationConfig
from pipeline.parallel import Task
from pipeline.rhp.loop import CHAIN_ONLY_KEYS, RHPConfig
from pipeline.rhp.rescue import RESOLVES
from pipeline.rhp.rollout import SCHEMAS, rollout_episode_task, shared_task_params
from pipeline.solvers.nlp import SolverConfig, check_setting_names, with_settings
from pipeline.stage import Stage, StageContext, execute
from pipeline.terrain import FAMILIES


@dataclass
class GroundTruthConfig:
    """Config section `ground_truth`."""

    method: str = "baseline"  # thesis: traditional RHP
    prediction_steps: int = 3  # thesis ch. 6.2.2: a 3-step prediction horizon
    families: list[str] = field(default_factory=lambda: ["moderate", "large"])
    split: str = "train"  # the thesis trains (and reports) on the training terrains
    max_terrains_per_family: int = -1  # -1: every terrain of the split
    # ours: re-solves of a failed cycle from its own start state until one verifies (offline time
    # is unlimited; pipeline.rhp.rescue); [] = the thesis's rollouts
    rescue: list[str] = field(default_factory=list)
    # ours: SolverConfig fields replaced for the ground truth's solves and augment's recoveries (its
    # expert), e.g. {tol: 1.0e-4}; {} = the `solver` section as it is
    solver: dict = field(default_factory=dict)

    def __post_init__(self):
        check_range("ground_truth.method", self.method, choices=METHODS)
        check_range("ground_truth.prediction_steps", self.prediction_steps, lo=0, hi=5)
        if not self.families:
            raise ConfigError(f"ground_truth.families: give at least one of {list(FAMILIES)}")
        for f in self.families:
            check_range("ground_truth.families", f, choices=FAMILIES)
        check_range("ground_truth.split", self.split, choices=("train", "test", "all"))
        for kind in self.rescue:
            check_range("ground_truth.rescue", kind, choices=RESOLVES)
        check_unique("ground_truth.rescue", self.rescue)
        check_setting_names(self.solver, "ground_truth.solver")  # the values: with the solver section, in compute
        if self.max_terrains_per_family == 0 or self.max_terrains_per_family < -1:
            raise ConfigError(f"ground_truth.max_terrains_per_family: got {self.max_terrains_per_family}; "
                              "allowed: a positive count or -1 (all)")


STAGE = Stage(
    name="ground-truth",
    inputs=("terrains", "kinematics"),
    config={"ground_truth": GroundTruthConfig, "rhp": RHPConfig, "formulation": FormulationConfig,
            "solver": SolverConfig},
    outputs=("cycles.parquet", "episodes.parquet", "trajectories.parquet", "failures.parquet"),
    description="oracle ground truth: traditional RHP, 3-step prediction horizon, on the train terrains",
    unused_keys=CHAIN_ONLY_KEYS,  # runs no method with a fallback chain
)


def compute(ctx: StageContext) -> dict:
    gcfg: GroundTruthConfig = ctx.config["ground_truth"]
    patches = ctx.inputs["terrains"].read_table("patches")
    if gcfg.split != "all":
        patches = patches[patches.split == gcfg.split]
    shared = shared_task_params(ctx)
    shared = dict(shared, rhp=dict(shared["rhp"], rescue=list(gcfg.rescue)), method=gcfg.method,
                  prediction_steps=gcfg.prediction_steps,
                  solver=with_settings(shared["solver"], dict(gcfg.solver), "ground_truth.solver"))
    by_terrain = {tid: g.to_dict("records") for tid, g in patches.groupby("terrain_id", sort=True)}
    variant = f"{gcfg.method}-ps{gcfg.prediction_steps}"
    tasks, per_family = [], {}
    for fam in gcfg.families:
        ids = [t for t, rows in by_terrain.items() if rows[0]["family"] == fam]
        if gcfg.max_terrains_per_family > 0:
            ids = ids[:gcfg.max_terrains_per_family]
        per_family[fam] = len(ids)
        tasks += [Task(f"{variant}-{tid}", dict(shared, patches=by_terrain[tid]), affinity=variant) for tid in ids]
    if not tasks:
        raise ConfigError(f"ground_truth: no {gcfg.split} terrain of families {list(gcfg.families)} "
                          f"(terrain.counts, ground_truth.split)")
    tables = ctx.map_tasks(rollout_episode_task, tasks, SCHEMAS)
    ep, cy = tables["episodes"].to_pandas(), tables["cycles"].to_pandas()
    metrics = {"variant": variant, "split": gcfg.split, "n_episodes": int(len(ep)), "n_cycles": int(len(cy)),
               "terrains_per_family": per_family, "families": {}}
    for fam, g in ep.groupby("family"):
        c = cy[cy.family == fam]
        good = c.success & c.verified
        metrics["families"][fam] = {
            "episodes": int(len(g)), "episode_success": float(g.success.mean()),
            "cycles": int(len(c)), "verified_successful_cycles": int(good.sum()),
            "solver_success_but_unverified": int((c.solver_success & ~c.verified).sum()),
            "median_solve_time": float(c.solve_time.median()) if len(c) else None,
        }
    if int((cy.success & cy.verified).sum()) == 0:
        raise RuntimeError(f"ground-truth: none of the {len(cy)} cycles converged and verified")
    return metrics


def run(cfg):
    return execute(STAGE, compute, cfg)
