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

Rejoin (our numerical reading of "until the cycle converges back to the ground-truth trajectory"):
a recovery cycle c rejoins when its executed terminal CoM position, velocity and footstep are
within `rejoin_position` [m], `rejoin_velocity` [m/s] and `rejoin_position` [m] of the ground
truth's cycle c on the same terrain. The recovery's cycles up to and including that one are added.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from pipeline.checks import ConfigError, check_range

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
        if self.max_terrains_per_family == 0 or self.max_terrains_per_family < -1:
            raise ConfigError(f"augment.max_terrains_per_family: got {self.max_terrains_per_family}; "
                              "allowed: a positive count or -1 (all)")


def rejoin_reference(gt_cycles: pd.DataFrame, cfg: AugmentConfig) -> dict:
    """Per terrain: cycle -> (x_terminal, footstep) of the ground truth's successful cycles."""
    ref = {}
    for r in gt_cycles[gt_cycles.success.astype(bool)].itertuples():
        ref.setdefault(r.terrain_id, {})[int(r.cycle)] = (list(r.x_terminal), list(r.footstep))
    return {"cycles": ref, "position": cfg.rejoin_position, "velocity": cfg.rejoin_velocity}


def rejoined(row: dict, ref: dict) -> bool:
    """Has recovery cycle `row` (a cycles row) come back to the ground truth (module docstring)?
    `ref`: {"cycles": {cycle: (x_terminal, footstep)} for the row's terrain, "position", "velocity",
    optionally "not_before": no rejoin before this cycle (augment.recover_through_window)}."""
    gt = ref["cycles"].get(int(row["cycle"]), ref["cycles"].get(str(int(row["cycle"]))))
    if gt is None or not row["success"] or int(row["cycle"]) < int(ref.get("not_before", -1)):
        return False
    x, p = np.asarray(row["x_terminal"]), np.asarray(row["footstep"])
    gx, gp = np.asarray(gt[0]), np.asarray(gt[1])
    return bool(np.linalg.norm(x[:3] - gx[:3]) <= ref["position"] and np.linalg.norm(x[3:6] - gx[3:6]) <= ref["velocity"]
                and np.linalg.norm(p - gp) <= ref["position"])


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
