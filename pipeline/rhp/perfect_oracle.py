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
"""
from __future__ import annotations

import numpy as np

from pipeline.formulations.centroidal import HorizonShape, LocalObjective
from pipeline.rhp.cycle import NoLocalObjective, plan_cycle
from pipeline.rhp.rescue import CycleStart, rescue

ORACLE_KINDS = ("replay", "expert")


class PerfectOracle:
    """A local-objective oracle from the ground truth (module docstring). `duration_slack`: the
    eq. 26 epsilon to impose (None: the family's `rhp.lg_slack`)."""

    def __init__(self, kind: str, *, ground_truth_rows=(), rcfg=None, fcfg=None, scfg=None, robot=None,
                 polytopes=None, prediction_steps: int = 3, duration_slack: float | None = None):
        if kind not in ORACLE_KINDS:
            raise ValueError(f"perfect oracle kind: got {kind!r}; allowed: {list(ORACLE_KINDS)}")
        self.kind, self.duration_slack = kind, duration_slack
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
        return lo
