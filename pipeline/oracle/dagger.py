"""Data augmentation for the oracle (thesis ch. 6.2.2, Fig. 20-21).

Iteration i trains O_i on D_i, rolls out LG-RHP with O_i on the training terrains, and adds
recovery demonstrations: the traditional RHP of the ground truth (baseline, 3 prediction steps)
started from states the LG-RHP visited, run until it REJOINS the ground truth or the episode ends.
Strategies (`augment.strategy`):

  targeted (the thesis's, Fig. 21-d): from the states 1, 2 and 3 cycles before each failure of a
           failed LG episode only;
  dagger   (Fig. 21-c): from every state an LG episode visited (failed or not), at most
           `dagger_max_starts` per episode;
  noise    (Fig. 21-b): no solves; D_0's inputs with uniform noise on the CoM state, outputs kept.

Rejoin (pipeline.oracle.rejoin, our numerical reading of "until the cycle converges back to the
ground-truth trajectory"): a recovery cycle rejoins when its executed terminal CoM state and
footstep are close to the ground truth's same cycle. The recovery's cycles up to and including
that one are added.

`run_augmentation` is the loop itself (the stage `augment` reads its inputs and writes what it
returns). Its task maps are named lg_iter_<i> / recovery_iter_<i> and its oracle fits
oracle_iter_<i>, one shard folder each in the stage's staging area: a killed run resumes at the
iteration and shard where it stopped.
"""
from __future__ import annotations

import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from pipeline.checks import ConfigError, check_range
from pipeline.oracle.dataset import OracleDatasetConfig, dataset_from_cycles, drop_outliers
from pipeline.oracle.rejoin import rejoined
from pipeline.oracle.training import OracleConfig, fit_families
from pipeline.parallel import Task
from pipeline.rhp.report import scored_episodes
from pipeline.rhp.rescue import RESOLVES
from pipeline.rhp.rollout import SCHEMAS, rollout_episode_task, shared_task_params
from pipeline.solvers.nlp import with_settings

STRATEGIES = ("targeted", "dagger", "noise")


@dataclass
class AugmentConfig:
    """Config section `augment`."""

    iterations: int = 5  # thesis Table 6: 5 (the last one is only evaluated)
    strategy: str = "targeted"
    cycles_before: list = field(default_factory=lambda: [1, 2, 3])  # targeted: starts this many cycles before a failure
    max_recovery_cycles: int = 8  # a recovery that has not rejoined by then stops
    rejoin_position: float = 0.03  # m, CoM position and footstep
    rejoin_velocity: float = 0.1  # m/s, CoM velocity
    dagger_max_starts: int = 10  # dagger: recovery starts per LG episode
    noise_position: float = 0.02  # noise: half-width of the uniform noise on the CoM position [m]
    noise_velocity: float = 0.05  # ... on the CoM velocity [m/s]
    noise_momentum: float = 0.1  # ... on the angular momentum [kg m^2/s]
    patience: int = 0  # stop when the LG success has not improved for this many iterations (0: off)
    # ours: on a large-slope terrain a recovery may stop at a rejoin only once it has planned the
    # cycle that leaves the large slope (its labels then cover the whole window); false: the
    # first rejoin stops it (the thesis's targeted augmentation)
    recover_through_window: bool = False
    # ours: the re-solves (rhp.rescue's values) a recovery's failed cycle gets; None: the ground
    # truth's own (`ground_truth.rescue`, as its labels were made). A recovery from an LG state the
    # expert cannot leave runs every re-solve before it stops, most of a medium iteration's time
    recovery_rescue: list | None = None
    split: str = "train"  # terrains rolled out each iteration (thesis: the training terrains)
    max_terrains_per_family: int = -1
    seed: int = 0

    def __post_init__(self):
        check_range("augment.iterations", self.iterations, lo=1, hi=50)
        check_range("augment.strategy", self.strategy, choices=STRATEGIES)
        cb = list(self.cycles_before)
        if not cb or any(int(c) != c or c < 1 for c in cb) or len(set(cb)) != len(cb):
            raise ConfigError(f"augment.cycles_before: got {cb}; allowed: distinct positive integers, e.g. [1, 2, 3]")
        check_range("augment.max_recovery_cycles", self.max_recovery_cycles, lo=1)
        check_range("augment.rejoin_position", self.rejoin_position, lo=1e-6)
        check_range("augment.rejoin_velocity", self.rejoin_velocity, lo=1e-6)
        check_range("augment.dagger_max_starts", self.dagger_max_starts, lo=1)
        for k in ("noise_position", "noise_velocity", "noise_momentum"):
            check_range(f"augment.{k}", getattr(self, k), lo=0.0)
        check_range("augment.patience", self.patience, lo=0)
        check_range("augment.split", self.split, choices=("train", "test", "all"))
        if self.recovery_rescue is not None:
            for kind in self.recovery_rescue:
                check_range("augment.recovery_rescue", kind, choices=RESOLVES)
            if len(set(self.recovery_rescue)) != len(self.recovery_rescue):
                raise ConfigError(f"augment.recovery_rescue: duplicates in {list(self.recovery_rescue)}")
        if self.max_terrains_per_family == 0 or self.max_terrains_per_family < -1:
            raise ConfigError(f"augment.max_terrains_per_family: got {self.max_terrains_per_family}; "
                              "allowed: a positive count or -1 (all)")


def rejoin_reference(gt_cycles: pd.DataFrame, cfg: AugmentConfig) -> dict:
    """Per terrain: cycle -> (x_terminal, footstep) of the ground truth's successful cycles."""
    ref = {}
    for r in gt_cycles[gt_cycles.success.astype(bool)].itertuples():
        ref.setdefault(r.terrain_id, {})[int(r.cycle)] = (list(r.x_terminal), list(r.footstep))
    return {"cycles": ref, "position": cfg.rejoin_position, "velocity": cfg.rejoin_velocity}


def recovery_starts(episodes: pd.DataFrame, cycles: pd.DataFrame, cfg: AugmentConfig) -> list[dict]:
    """Where the recoveries start: one dict per start (terrain_id, family, cycle, the LG state
    there: x, feet, patches under the feet). `targeted`: failed episodes only, `cycles_before`
    cycles before the failing cycle (a start before cycle 0 is skipped); `dagger`: every visited
    cycle of every episode (at most dagger_max_starts, evenly spread); `noise`: none."""
    if cfg.strategy == "noise":
        return []
    out = []
    for ep in episodes.itertuples():
        cy = cycles[(cycles.terrain_id == ep.terrain_id)].sort_values("cycle")
        by_cycle = {int(r["cycle"]): r for r in cy.to_dict("records")}
        if cfg.strategy == "targeted":
            if ep.success:
                continue
            f = int(ep.failure_cycle)
            picks = sorted({f - k for k in cfg.cycles_before if f - k >= 0 and (f - k) in by_cycle})
        else:  # dagger: all visited states
            visited = sorted(by_cycle)
            if len(visited) > cfg.dagger_max_starts:
                visited = [visited[int(j)] for j in np.linspace(0, len(visited) - 1, cfg.dagger_max_starts)]
            picks = visited
        for c in picks:
            r = by_cycle[c]
            out.append({"terrain_id": ep.terrain_id, "family": ep.family, "cycle": c,
                        "x": list(r["x_init"]),
                        "foot_pos": {"L": list(r["swing_foot"] if r["swing_side"] == "L" else r["stance_foot"]),
                                     "R": list(r["swing_foot"] if r["swing_side"] == "R" else r["stance_foot"])},
                        "foot_patch_index": {"L": int(r["left_patch_index"]), "R": int(r["right_patch_index"])}})
    return out


def noisy_copies(dataset: pd.DataFrame, cfg: AugmentConfig, iteration: int) -> pd.DataFrame:
    """Fig. 21-b: D_0's rows with uniform noise on the inputs' CoM state (contact frame), outputs
    unchanged, origin augment-<iteration>."""
    from pipeline.oracle.features import IN_X0
    base = dataset[dataset.origin == "ground_truth"].copy()
    rng = np.random.default_rng([cfg.seed, iteration])
    half = np.r_[[cfg.noise_position] * 3, [cfg.noise_velocity] * 3, [cfg.noise_momentum] * 3]
    X = np.stack([np.asarray(v, float) for v in base["inputs"]]) if len(base) else np.zeros((0, 85))
    X[:, IN_X0] += rng.uniform(-1, 1, (len(X), 9)) * half
    base["inputs"] = [x.tolist() for x in X]
    base["origin"] = f"augment-{iteration}"
    return base.reset_index(drop=True)


def window_end(patch_rows: list) -> int:
    """The cycle that takes the foot off the terrain's large slope (thesis ch. 7.4); -1 without one."""
    from pipeline.terrain import terrain_from_rows

    step = terrain_from_rows(patch_rows).large_step
    return -1 if step is None else int(step) + 2


# --- the loop ---------------------------------------------------------------------------------
@dataclass
class AugmentRun:
    """What the iterations produced; the stage writes it out."""

    families: list  # the dataset's families, sorted
    rows: list  # one per iteration (Table 6): success per family, dataset size, recoveries
    lg_episodes: list  # per iteration: the LG episodes (an `iteration` column)
    lg_cycles: list
    lg_trajectories: dict  # iteration -> its LG trajectories
    recoveries: list  # one dict per recovery run
    best: dict  # family -> (success, iteration) of its best oracle (later iterations win ties)
    dataset: pd.DataFrame  # D of the last iteration


def augment_terrains(patches: pd.DataFrame, families: list, cfg: AugmentConfig) -> dict:
    """terrain_id -> its patch rows: the `augment.split` terrains of the dataset's families, at
    most `max_terrains_per_family` each (the first by terrain id)."""
    if cfg.split != "all":
        patches = patches[patches.split == cfg.split]
    by_terrain = {tid: g.to_dict("records") for tid, g in patches.groupby("terrain_id", sort=True)
                  if g.family.iloc[0] in families}
    if cfg.max_terrains_per_family > 0:
        keep = []
        for fam in families:
            keep += [t for t, rows in by_terrain.items() if rows[0]["family"] == fam][:cfg.max_terrains_per_family]
        by_terrain = {t: by_terrain[t] for t in keep}
    if not by_terrain:
        raise RuntimeError(f"augment: no {cfg.split} terrain of the dataset's families {families}")
    return by_terrain


def train_oracles(ctx, dataset: pd.DataFrame, it: int, cfg: OracleConfig) -> dict:
    """O_it per family, fitted in parallel and kept in the shards (a resumed run reloads instead
    of retraining): family -> path of its .safetensors."""
    fits = fit_families(ctx, dataset, cfg, ctx.shard_root / f"oracle_iter_{it}" / "oracles", f"oracle_iter_{it}",
                        f"augment O_{it}", lambda fam, g: {"iteration": it, "rows": int(len(g)),
                                                          "origins": sorted(g.origin.unique().tolist())})
    return {fam: f["path"] for fam, f in fits.items()}


def lg_rollouts(ctx, by_terrain: dict, shared: dict, oracles: dict, it: int):
    """LG-RHP with O_it on every terrain: (episodes, cycles, trajectories), each with `iteration`."""
    tasks = [Task(f"lg-{tid}", dict(shared, patches=p, method="lg", prediction_steps=0,
                                    oracle=oracles[p[0]["family"]]), affinity="lg")
             for tid, p in by_terrain.items()]
    t = ctx.map_tasks(rollout_episode_task, tasks, SCHEMAS, name=f"lg_iter_{it}", write=False)
    return tuple(t[n].to_pandas().assign(iteration=it) for n in ("episodes", "cycles", "trajectories"))


def score_iteration(ep: pd.DataFrame, families: list, it: int, cfg: AugmentConfig, dataset_rows: int,
                    best: dict) -> dict:
    """Iteration `it`'s row of Table 6 (LG success per family; large slopes over their window,
    ch. 7.4) and its mean; `best` (family -> (success, iteration)) updated in place."""
    row = {"iteration": it, "strategy": cfg.strategy, "dataset_rows": int(dataset_rows)}
    for fam in families:
        whole = ep[ep.family == fam]
        e, n_approach = scored_episodes(whole, fam)  # large: over the large-slope window (ch. 7.4)
        row[f"success_{fam}"] = float(e.success.mean()) if len(e) else float("nan")
        row[f"episodes_{fam}"] = int(len(e))
        row[f"approach_failed_{fam}"] = n_approach
        row[f"whole_episode_success_{fam}"] = float(whole.success.mean()) if len(whole) else float("nan")
        if len(e) and (fam not in best or row[f"success_{fam}"] >= best[fam][0]):
            best[fam] = (row[f"success_{fam}"], it)
    row["mean_success"] = float(np.nanmean([row[f"success_{fam}"] for fam in families]))
    return row


def recovery_tasks(starts: list, by_terrain: dict, shared: dict, gt_cfg: dict, ref: dict,
                   cfg: AugmentConfig) -> list:
    """One task per recovery start: the ground truth's own solve (its re-solves included: its
    labels; `recovery_rescue` replaces them) from the LG state, until it rejoins (or
    `max_recovery_cycles`, or with recover_through_window not before the large slope's window ends)."""
    # the ground truth's own solver settings (`ground_truth.solver`; a manifest without them: none)
    tasks, solver = [], with_settings(shared["solver"], gt_cfg.get("solver") or {}, "ground_truth.solver")
    rescue = list(gt_cfg.get("rescue", []) if cfg.recovery_rescue is None else cfg.recovery_rescue)
    for s in starts:
        p = by_terrain[s["terrain_id"]]
        not_before = window_end(p) if cfg.recover_through_window else -1
        n_rec = max(cfg.max_recovery_cycles, not_before + 1 - s["cycle"])
        tasks.append(Task(
            f"rec-{s['terrain_id']}-c{s['cycle']}",
            dict(shared, patches=p, method=gt_cfg["method"], prediction_steps=gt_cfg["prediction_steps"],
                 rhp=dict(shared["rhp"], max_cycles=s["cycle"] + n_rec, rescue=rescue),
                 solver=solver,
                 initial_state={k: s[k] for k in ("cycle", "x", "foot_pos", "foot_patch_index")},
                 rejoin={**ref, "cycles": ref["cycles"].get(s["terrain_id"], {}), "not_before": not_before}),
            affinity="recovery"))
    return tasks


def recovery_rows(rcy: pd.DataFrame, ref: dict, it: int) -> list:
    """One row per recovery of iteration `it` (its cycles `rcy`): start, length, rejoined."""
    out = []
    for tid, g in rcy.groupby("task_id"):
        g = g.sort_values("cycle")
        last_row = g.iloc[-1].to_dict()
        terr = str(g.terrain_id.iloc[0])
        out.append({"iteration": it, "task_id": tid, "terrain_id": terr, "family": g.family.iloc[0],
                    "start_cycle": int(g.cycle.min()), "cycles": int(len(g)), "succeeded": int(g.success.sum()),
                    "rejoined": rejoined(last_row, {**ref, "cycles": ref["cycles"].get(terr, {})})})
    return out


def demonstrations(ctx, it: int, ep: pd.DataFrame, cy: pd.DataFrame, dataset: pd.DataFrame, by_terrain: dict,
                   shared: dict, gt_cfg: dict, ref: dict, cfg: AugmentConfig) -> tuple[pd.DataFrame, list]:
    """The rows iteration `it` adds to D (before the outlier filter) and the recoveries run for
    them: noisy copies of D_0 (`noise`), else the recoveries' cycles from recovery_starts."""
    if cfg.strategy == "noise":
        return noisy_copies(dataset, cfg, it), []
    rtasks = recovery_tasks(recovery_starts(ep, cy, cfg), by_terrain, shared, gt_cfg, ref, cfg)
    r = ctx.map_tasks(rollout_episode_task, rtasks, SCHEMAS, name=f"recovery_iter_{it}", write=False)
    rcy = r["cycles"].to_pandas()
    new = dataset_from_cycles(rcy, origin=f"augment-{it}") if len(rcy) else pd.DataFrame()
    return new, recovery_rows(rcy, ref, it)


def recovery_summary(recs: list) -> dict:
    """Table 6's recovery columns of one iteration."""
    return {"recoveries": len(recs), "recoveries_rejoined": int(sum(r["rejoined"] for r in recs)),
            "recovery_cycles_median": float(pd.Series([r["cycles"] for r in recs]).median()) if recs else float("nan")}


def keep_oracles(folder: Path, oracles: dict) -> None:
    """Copy each family's oracle (.safetensors and its .json) into `folder` as oracle_<family>.*."""
    folder.mkdir(exist_ok=True)
    for fam, pth in oracles.items():
        for ext in ("safetensors", "json"):
            shutil.copy2(pth.replace(".safetensors", f".{ext}"), folder / f"oracle_{fam}.{ext}")


def run_augmentation(ctx, cfg: AugmentConfig, ocfg: OracleConfig, dcfg: OracleDatasetConfig, patches: pd.DataFrame,
                     dataset: pd.DataFrame, gt_cycles: pd.DataFrame, gt_cfg: dict) -> AugmentRun:
    """Iterations 1..cfg.iterations (or until `patience` iterations without a better mean
    success): train O_i on D_i, roll out LG-RHP with it, then, except after the last, add the
    iteration's demonstrations: D_{i+1} = D_i + new. Each O_i lands in ctx.out_dir/iter_<i>/.
    `ctx`: the stage context (map_tasks, shard_root, out_dir, config of the rollouts)."""
    families = sorted(dataset.family.unique())
    by_terrain = augment_terrains(patches, families, cfg)
    shared = shared_task_params(ctx)
    ref = rejoin_reference(gt_cycles, cfg)
    run = AugmentRun(families, [], [], [], {}, [], {}, dataset)
    stale = 0
    for it in range(1, cfg.iterations + 1):
        oracles = train_oracles(ctx, run.dataset, it, ocfg)
        ep, cy, tr = lg_rollouts(ctx, by_terrain, shared, oracles, it)
        run.lg_episodes.append(ep), run.lg_cycles.append(cy)
        run.lg_trajectories[it] = tr
        row = score_iteration(ep, families, it, cfg, len(run.dataset), run.best)
        improved = not run.rows or row["mean_success"] > max(r["mean_success"] for r in run.rows)
        stale = 0 if improved else stale + 1
        last = it == cfg.iterations or (cfg.patience and stale >= cfg.patience)
        new, recs = pd.DataFrame(), []
        if not last:
            new, recs = demonstrations(ctx, it, ep, cy, run.dataset, by_terrain, shared, gt_cfg, ref, cfg)
            if len(new) and dcfg.drop_outliers:
                new, _ = drop_outliers(new, dcfg.outlier_limits)
            run.dataset = pd.concat([run.dataset, new], ignore_index=True) if len(new) else run.dataset
        run.recoveries += recs
        row["points_added"] = int(len(new))
        row.update(recovery_summary(recs))
        run.rows.append(row)
        keep_oracles(ctx.out_dir / f"iter_{it}", oracles)
        if last:
            break
    return run
