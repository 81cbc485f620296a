"""Stage `rhp-diagnosis`: why RHP cycles fail, and what locally-guided RHP can reach at best.

1. Failure anatomy (pipeline.rhp.anatomy): every failed cycle of the ground truth, the rollouts
   (baseline 1 / 2 prediction steps) and lg-rollouts (lg, lg-fallback), re-solved from its own start
   state: "solver" if some re-solve verifies, else "not found".
2. Perfect-oracle ceiling (pipeline.rhp.perfect_oracle): LG-RHP driven by the ground truth's own
   targets (`replay`, train terrains) or by a ground-truth solve from its current state (`expert`,
   any terrain), at the family's eq. 26 slack and at the slacks of `diagnosis.ceiling_slacks`;
   and (ours, `diagnosis.ceiling_noise`) the train split's ceiling again with Gaussian noise of
   `diagnosis.noise_sd` x scale on its targets, per output group: how much of the trained oracle's
   gap an error of its size explains, and which output's error costs the most.
The report puts both beside the trained oracle and the ground truth on the same terrains.
"""
from __future__ import annotations

import dataclasses

from dataclasses import dataclass, field

import pandas as pd
import pyarrow as pa

from pipeline.config import ConfigError, check_range, check_unique
from pipeline.formulations.centroidal import FormulationConfig
from pipeline.parallel import Task
from pipeline.rhp.anatomy import ANATOMY_SCHEMA, anatomy_task
from pipeline.rhp.diagnosis import anatomy_table, episode_rates, to_markdown
from pipeline.rhp.loop import RHPConfig
from pipeline.rhp.perfect_oracle import NOISE_GROUPS, ORACLE_KINDS
from pipeline.rhp.report import large_slope_section
from pipeline.rhp.rescue import RESOLVES
from pipeline.rhp.rollout import SCHEMAS, rollout_with_variant, shared_task_params
from pipeline.solvers.nlp import SolverConfig
from pipeline.stage import Stage, StageContext, execute
from pipeline.terrain import FAMILIES

# the target noise at scale 1: the hold-out RMSE of the large oracle fitted on 235 medium train
# terrains (learning-curve, 2026-12-23), per output in physical units; the footstep's from its
# eq. 23 border coefficients times the patch size, rounded
NOISE_SD = {"com": [0.021, 0.018, 0.035], "velocity": [0.024, 0.026, 0.030], "momentum": [0.0087, 0.0039, 0.0011],
            "footstep": [0.03, 0.03, 0.0], "switching_times": [0.007, 0.10, 0.11]}
SLACK_OFF = 1e3  # "off": eq. 26's bounds (1 +- eps) t~ never bind; the phase-duration bounds remain
GT_COLUMNS = ["terrain_id", "cycle", "success", "x_terminal", "footstep", "phase_durations"]


@dataclass
class DiagnosisConfig:
    """Config section `diagnosis`."""

    anatomy: bool = True
    anatomy_methods: list[str] = field(default_factory=lambda: ["baseline", "lg", "lg-fallback"])
    max_failures_per_run: int = -1  # failed cycles analysed per (source, method, PH, family); -1: all
    ceiling: bool = True
    ceiling_families: list[str] = field(default_factory=lambda: ["moderate", "large"])
    ceiling_oracles: dict = field(default_factory=lambda: {"train": "replay", "test": "expert"})
    ceiling_slacks: list = field(default_factory=lambda: ["family"])  # "family" (rhp.lg_slack), a number, "off"
    expert_prediction_steps: int = 3
    expert_rescue: list[str] = field(default_factory=lambda: ["cold", "perturbed", "iterations_x3",
                                                              "more_prediction"])
    max_terrains_per_family: int = -1  # per split, ceiling episodes
    ceiling_noise: list[str] = field(default_factory=list)  # "<group or all>:<scale>", e.g. "all:1.0"
    noise_sd: dict = field(default_factory=lambda: dict(NOISE_SD))  # per group: a number or 3 (x, y, z)
    noise_seed: int = 0

    def noise_variants(self) -> list[tuple[str, list[str], float]]:
        """(label, groups, scale) of every `ceiling_noise` entry, each checked."""
        out = []
        for e in self.ceiling_noise:
            g, sep, sc = str(e).partition(":")
            check_range("diagnosis.ceiling_noise (group)", g, choices=("all",) + NOISE_GROUPS)
            try:
                scale = float(sc) if sep else None
            except ValueError:
                scale = None
            if scale is None:
                raise ConfigError(f"diagnosis.ceiling_noise: got {e!r}; allowed: '<group>:<scale>' with group one "
                                  f"of {['all', *NOISE_GROUPS]} and scale a number >= 0 (e.g. 'all:1.0')")
            check_range("diagnosis.ceiling_noise (scale)", scale, lo=0.0, hi=10.0)
            out.append((str(e), list(NOISE_GROUPS) if g == "all" else [g], scale))
        return out

    def __post_init__(self):
        self.noise_variants()  # every entry parses, before work
        check_unique("diagnosis.ceiling_noise", [str(e) for e in self.ceiling_noise])
        if sorted(self.noise_sd) != sorted(NOISE_GROUPS):
            raise ConfigError(f"diagnosis.noise_sd: got groups {sorted(self.noise_sd)}; allowed: exactly "
                              f"{list(NOISE_GROUPS)}")
        for g, v in dict(self.noise_sd).items():
            vals = [v] if isinstance(v, (int, float)) else (list(v) if hasattr(v, "__iter__") and
                                                            not isinstance(v, str) else None)
            if vals is None or len(vals) not in (1, 3):
                raise ConfigError(f"diagnosis.noise_sd.{g}: got {v!r}; allowed: a number or 3 numbers >= 0")
            for x in vals:
                check_range(f"diagnosis.noise_sd.{g}", x, lo=0.0, hi=1.0)
        for m in self.anatomy_methods:
            check_range("diagnosis.anatomy_methods", m, choices=("baseline", "lg", "lg-fallback"))
        check_unique("diagnosis.anatomy_methods", self.anatomy_methods)
        for f in self.ceiling_families:
            check_range("diagnosis.ceiling_families", f, choices=FAMILIES)
        check_unique("diagnosis.ceiling_families", self.ceiling_families)
        for split, kind in dict(self.ceiling_oracles).items():
            check_range("diagnosis.ceiling_oracles (key)", split, choices=("train", "test"))
            check_range(f"diagnosis.ceiling_oracles.{split}", kind, choices=ORACLE_KINDS)
        for s in self.ceiling_slacks:
            if s not in ("family", "off"):
                check_range("diagnosis.ceiling_slacks", s, lo=0.0, hi=0.99)
        check_unique("diagnosis.ceiling_slacks", [str(s) for s in self.ceiling_slacks])
        check_range("diagnosis.expert_prediction_steps", self.expert_prediction_steps, lo=1, hi=5)
        for kind in self.expert_rescue:
            check_range("diagnosis.expert_rescue", kind, choices=RESOLVES)
        check_unique("diagnosis.expert_rescue", self.expert_rescue)
        for name in ("max_failures_per_run", "max_terrains_per_family"):
            v = getattr(self, name)
            if v == 0 or v < -1:
                raise ConfigError(f"diagnosis.{name}: got {v}; allowed: a positive count or -1 (all)")
        if self.anatomy and not self.anatomy_methods:
            raise ConfigError("diagnosis.anatomy_methods: empty; give some of [baseline, lg, lg-fallback] "
                              "or set diagnosis.anatomy=false")
        if self.ceiling and not (self.ceiling_families and dict(self.ceiling_oracles) and self.ceiling_slacks):
            raise ConfigError("diagnosis.ceiling_families / ceiling_oracles / ceiling_slacks: each needs at least "
                              "one entry (families of [moderate, large], {train|test: replay|expert}, slacks "
                              "'family' | a number | 'off') or set diagnosis.ceiling=false")
        if not (self.anatomy or self.ceiling):
            raise ConfigError("diagnosis: anatomy and ceiling are both false; nothing to run")


STAGE = Stage(
    name="rhp-diagnosis",
    inputs=("terrains", "kinematics", "ground-truth", "rollouts", "lg-rollouts"),
    config={"diagnosis": DiagnosisConfig, "rhp": RHPConfig, "formulation": FormulationConfig, "solver": SolverConfig},
    outputs=("anatomy.parquet", "cycles.parquet", "episodes.parquet", "report.md", "anatomy.csv", "ceiling.csv"),
    description="failure anatomy (solver vs not found) and the perfect-oracle ceiling of LG-RHP",
    in_all=False,  # a diagnosis of the finished store: `make rhp-diagnosis` (~5-10 min on the demo)
)


def _slack_value(s):
    return None if s == "family" else (SLACK_OFF if s == "off" else float(s))


def _anatomy_tasks(ctx, cfg, shared, by_terrain) -> list:
    tasks = []
    for source in ("ground-truth", "rollouts", "lg-rollouts"):
        cy = ctx.inputs[source].read_table("cycles")
        failed = cy[~cy.success.astype(bool) & cy.method.isin(cfg.anatomy_methods)]
        if source == "rollouts":
            failed = failed[failed.prediction_steps.isin([1, 2])]
        for _, g in failed.groupby(["method", "prediction_steps", "family"], sort=True):
            g = g.sort_values(["terrain_id", "cycle"])
            if cfg.max_failures_per_run > 0:
                g = g.head(cfg.max_failures_per_run)
            for row in g.to_dict("records"):
                row = {k: (v.tolist() if hasattr(v, "tolist") else v) for k, v in row.items()}
                tid = f"{source}-{row['method']}-ps{row['prediction_steps']}-{row['terrain_id']}-c{row['cycle']}"
                tasks.append(Task(tid, dict(shared, row=row, patches=by_terrain[row["terrain_id"]], source=source)))
    return tasks


def _ceiling_tasks(ctx, cfg, shared, by_terrain) -> list:
    gt = ctx.inputs["ground-truth"].read_table("cycles")[GT_COLUMNS]
    gt_rows = {tid: [{k: (v.tolist() if hasattr(v, "tolist") else v) for k, v in r.items()}
                     for r in g.to_dict("records")] for tid, g in gt.groupby("terrain_id")}
    tasks = []
    for fam in cfg.ceiling_families:
        for split, kind in sorted(dict(cfg.ceiling_oracles).items()):
            ids = sorted(t for t, rows in by_terrain.items() if rows[0]["family"] == fam and rows[0]["split"] == split)
            if kind == "replay":
                ids = [t for t in ids if t in gt_rows]
            if cfg.max_terrains_per_family > 0:
                ids = ids[:cfg.max_terrains_per_family]
            for s in cfg.ceiling_slacks:
                spec = {"kind": kind, "prediction_steps": cfg.expert_prediction_steps,
                        "rescue": list(cfg.expert_rescue), "duration_slack": _slack_value(s)}
                for tid in ids:
                    tasks.append(Task(f"ceiling-{kind}-{s}-{tid}", dict(
                        shared, patches=by_terrain[tid], method="lg", prediction_steps=0, variant=f"{kind}/{s}",
                        perfect_oracle=dict(spec, ground_truth_rows=gt_rows.get(tid, []) if kind == "replay" else [])),
                        affinity=f"ceiling-{kind}"))
            if split != "train" or not cfg.ceiling_noise:
                continue
            for label, groups, scale in cfg.noise_variants():  # at the family's slack
                noise = {"sd": {g: (float(v) if isinstance(v, (int, float)) else [float(x) for x in v])
                                for g, v in cfg.noise_sd.items()},
                         "groups": groups, "scale": scale, "seed": cfg.noise_seed}
                spec = {"kind": kind, "prediction_steps": cfg.expert_prediction_steps,
                        "rescue": list(cfg.expert_rescue), "duration_slack": None, "target_noise": noise}
                for tid in ids:
                    tasks.append(Task(f"ceiling-{kind}-noise-{label}-{tid}", dict(
                        shared, patches=by_terrain[tid], method="lg", prediction_steps=0,
                        variant=f"{kind} + noise {label}/family",
                        perfect_oracle=dict(spec, ground_truth_rows=gt_rows.get(tid, []) if kind == "replay" else [])),
                        affinity=f"ceiling-{kind}"))
    return tasks


def compute(ctx: StageContext) -> dict:
    cfg: DiagnosisConfig = ctx.config["diagnosis"]
    patches = ctx.inputs["terrains"].read_table("patches")
    by_terrain = {tid: g.to_dict("records") for tid, g in patches.groupby("terrain_id", sort=True)}
    shared = shared_task_params(ctx)
    metrics = {}
    anatomy = pd.DataFrame(columns=ANATOMY_SCHEMA.names)
    if cfg.anatomy:
        tasks = _anatomy_tasks(ctx, cfg, shared, by_terrain)
        if tasks:
            anatomy = ctx.map_tasks(anatomy_task, tasks, {"anatomy": ANATOMY_SCHEMA}, name="anatomy")["anatomy"].to_pandas()
        else:
            ctx.write_table("anatomy", anatomy)
    ana_tab = anatomy_table(anatomy)
    ana_tab.to_csv(ctx.out_dir / "anatomy.csv", index=False)
    metrics["anatomy"] = ana_tab.to_dict("records")

    schemas = {k: s.append(pa.field("variant", pa.string())) for k, s in SCHEMAS.items()}
    rows = []
    if cfg.ceiling:
        tasks = _ceiling_tasks(ctx, cfg, shared, by_terrain)
        if not tasks:
            raise ConfigError("diagnosis.ceiling: no terrain of diagnosis.ceiling_families in the splits of "
                              "diagnosis.ceiling_oracles (replay needs ground-truth episodes on the terrain)")
        tabs = ctx.map_tasks(rollout_with_variant, tasks, schemas, name="ceiling")
        ep, cy = tabs["episodes"].to_pandas(), tabs["cycles"].to_pandas()
        ctx.write_table("episodes", ep)
        ctx.write_table("cycles", cy)
        ce = episode_rates(ep, cy, ["family", "split", "variant"])
        ce["driven_by"] = ce.variant.str.split("/").str[0]
        ce["slack"] = ce.variant.str.split("/").str[1]
        rows.append(ce)
        # the trained oracle and the ground truth on the same terrains
        lg_ep, lg_cy = (ctx.inputs["lg-rollouts"].read_table(t) for t in ("episodes", "cycles"))
        for m in ("lg", "lg-fallback"):
            e, c = lg_ep[lg_ep.method == m].assign(variant=m), lg_cy[lg_cy.method == m].assign(variant=m)
            e = e[e.terrain_id.isin(ep.terrain_id)]
            if len(e):
                r = episode_rates(e, c, ["family", "split", "variant"])
                rows.append(r.assign(driven_by=f"trained ({m})", slack="family"))
        gt_ep, gt_cy = (ctx.inputs["ground-truth"].read_table(t) for t in ("episodes", "cycles"))
        e = gt_ep[gt_ep.terrain_id.isin(ep.terrain_id)].assign(variant="ground truth")
        if len(e):
            r = episode_rates(e, gt_cy.assign(variant="ground truth"), ["family", "split", "variant"])
            rows.append(r.assign(driven_by="ground truth (baseline, 3 PH)", slack="-"))
    ceiling = pd.concat(rows, ignore_index=True) if rows else pd.DataFrame(
        columns=["family", "split", "driven_by", "slack", "episodes", "success", "succeeded", "cycles",
                 "cycle_success", "online_f1", "solve_time_median", "solve_time_p90"])
    ceiling.to_csv(ctx.out_dir / "ceiling.csv", index=False)
    metrics["ceiling"] = ceiling.drop(columns=["variant"], errors="ignore").to_dict("records")
    slopes = ""
    if cfg.ceiling:  # the ceiling's runs beside the trained oracle and the ground truth, by slope orientation
        keep = lambda e, v: e[e.terrain_id.isin(ep.terrain_id)].assign(variant=v)  # noqa: E731
        by_run = [ep] + [keep(lg_ep[lg_ep.method == m], f"trained ({m})") for m in ("lg", "lg-fallback")]
        slopes = large_slope_section(pd.concat(by_run + [keep(gt_ep, "ground truth")], ignore_index=True), patches,
                                     dataclasses.asdict(ctx.config["formulation"]))
    (ctx.out_dir / "report.md").write_text(to_markdown(ana_tab, ceiling) + ("\n" + slopes if slopes else ""))
    return metrics


def run(cfg):
    return execute(STAGE, compute, cfg)
