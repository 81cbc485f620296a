"""Perfect oracles: what locally-guided RHP (eq. 25-26) reaches when its local objective is the
ground truth's own, not a learned prediction. The gap from this ceiling to the trained oracle is
what learning must close; the ceiling's own failures are the formulation's limit.

    replay   the ground truth's verified targets of the same terrain and cycle (its execution
             horizon's terminal state, footstep and switching times: the oracle's training labels)
    expert   the ground-truth solve itself from the LG episode's current state: the baseline RHP
             with `prediction_steps` prediction steps (and the ground truth's re-solves), whose
             execution horizon gives the targets (as DAgger's expert would label the state)

Either is passed where a trained oracle goes (`run_episode(oracle=...)`);
pipeline.rhp.cycle.predict_local_objective calls its `local_objective`. A cycle with no target
(replay: the ground truth has no verified cycle i; expert: no verified solve) is counted in
`missing` and planned towards the expert's (or, failing that, the previous) target, so the cycle is
still attempted; the ceiling reports how many cycles had no target. With no earlier target either
(the expert fails on the episode's first cycle) it raises NoLocalObjective, and the guided cycle
fails unsolved (`lg-fallback` goes on down its chain).

`target_noise` (ours) adds zero-mean Gaussian noise to every target it hands out, per output group
(NOISE_GROUPS), with a seed per (terrain, cycle) so a resumed run draws the same noise: the ceiling
with noise of the size of a learned oracle's error says how much of the learned gap that error
alone explains, and which output's error costs the most.
"""
from __future__ import annotations

import zlib
from dataclasses import replace

import numpy as np

from pipeline.formulations.centroidal import HorizonShape, LocalObjective
from pipeline.rhp.cycle import NoLocalObjective, plan_cycle
from pipeline.rhp.rescue import CycleStart, rescue

ORACLE_KINDS = ("replay", "expert")
# output groups of the local objective (eq. 22) and their slices: x_terminal (9), footstep (3),
# switching times (3); a footstep's noise is horizontal (the NLP keeps the foot on its patch)
NOISE_GROUPS = ("com", "velocity", "momentum", "footstep", "switching_times")


def noisy_target(lo: LocalObjective, noise: dict, key: tuple) -> LocalObjective:
    """lo with Gaussian noise: noise = {"sd": {group: sd, a number or 3 (m, m/s, kg m^2/s, m, s)}, "groups": [...],
    "scale": float, "seed": int}; key (terrain_id, cycle) seeds the draw."""
    rng = np.random.default_rng([int(noise.get("seed", 0)), zlib.crc32(str(key[0]).encode()), int(key[1])])
    x, f, t = lo.x_terminal.copy(), lo.footstep.copy(), lo.switching_times.copy()
    for g in NOISE_GROUPS:  # a fixed order of draws, whatever the groups
        e = rng.standard_normal(3) * np.asarray(noise["sd"][g], float) * float(noise["scale"])
        if g not in noise["groups"]:
            continue
        if g == "footstep":
            f[:2] += e[:2]
        elif g == "switching_times":  # still increasing, none before 0.05 s (the shortest phase)
            t = np.maximum.accumulate(np.maximum(t + e, 0.05 * np.arange(1, 4)))
        else:
            k = {"com": 0, "velocity": 3, "momentum": 6}[g]
            x[k:k + 3] += e
    return replace(lo, x_terminal=x, footstep=f, switching_times=t)


class PerfectOracle:
    """A local-objective oracle from the ground truth (module docstring). `duration_slack`: the
    eq. 26 epsilon to impose (None: the family's `rhp.lg_slack`)."""

    def __init__(self, kind: str, *, ground_truth_rows=(), rcfg=None, fcfg=None, scfg=None, robot=None,
                 polytopes=None, prediction_steps: int = 3, duration_slack: float | None = None,
                 target_noise: dict | None = None):
        if kind not in ORACLE_KINDS:
            raise ValueError(f"perfect oracle kind: got {kind!r}; allowed: {list(ORACLE_KINDS)}")
        self.kind, self.duration_slack, self.target_noise = kind, duration_slack, target_noise
        self.rcfg, self.fcfg, self.scfg, self.robot, self.polytopes = rcfg, fcfg, scfg, robot, polytopes
        self.prediction_steps = int(prediction_steps)
        self.targets = {}
        for r in ground_truth_rows:
            if r["success"]:
                self.targets[(r["terrain_id"], int(r["cycle"]))] = LocalObjective(
                    np.asarray(r["x_terminal"], float), np.asarray(r["footstep"], float),
                    np.cumsum(np.asarray(r["phase_durations"], float)))
        self.missing: list[tuple] = []  # (terrain_id, cycle) without a target
        self._memory = {}  # expert warm starts per terrain: (same_side, previous, prev_built)
        self._last = None

    def _expert(self, terrain, i, x, swing, foot_pos, foot_patch) -> LocalObjective | None:
        if self.rcfg is None:
            return None
        same_side, previous, prev_built = self._memory.get(terrain.terrain_id, ({}, None, None))
        ps = min(self.prediction_steps, terrain.n_steps - i - 1)
        shape = HorizonShape("baseline", ps, self.fcfg.knots_per_phase, swing)
        att = plan_cycle(shape, terrain, i, x, foot_pos, foot_patch, self.rcfg, self.fcfg, self.scfg, self.robot,
                         self.polytopes, same_side, previous, prev_built)
        if not att.ok and self.rcfg.rescue:
            _, att2, _, _ = rescue(shape, CycleStart(terrain, i, x, foot_pos, foot_patch), self.rcfg, self.fcfg,
                                   self.scfg, self.robot, self.polytopes, self.rcfg.rescue)
            att = att2 if att2 is not None else att
        if not att.ok:
            return None
        sol, sh = att.sol, att.built.shape
        same_side[(swing, sh.method, sh.prediction_steps, sh.terminal)] = (sol, sol.initial_feet)
        self._memory[terrain.terrain_id] = (same_side, sol, att.built)
        return LocalObjective.from_solution(sol)

    def local_objective(self, terrain, i, x, swing, foot_pos, foot_patch) -> LocalObjective:
        lo = self.targets.get((terrain.terrain_id, int(i))) if self.kind == "replay" else None
        if lo is None:
            lo = self._expert(terrain, i, x, swing, foot_pos, foot_patch)
            if self.kind == "replay" or lo is None:
                self.missing.append((terrain.terrain_id, int(i)))
        if lo is None:
            if self._last is None:
                raise NoLocalObjective(f"perfect oracle: no target for {terrain.terrain_id} cycle {i} and none before")
            lo = self._last
        self._last = lo
        if self.target_noise:
            return noisy_target(lo, self.target_noise, (terrain.terrain_id, i))
        return lo
