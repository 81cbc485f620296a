"""The oracle of the locally-guided RHP (thesis ch. 6): state + terrain -> local objective.

`ReleaseOracle` wraps the published network (`oracle_<family>.safetensors` + `.json`, read by
pipeline.oracle.network.OracleNetwork) and the numpy feature code (pipeline.oracle.features:
`oracle_inputs` -> (85,), `local_objective_from_outputs` -> x_terminal, footstep, switching
times, all in the world frame). Anything with a `local_objective(cycle)` method returning that
dict can stand in (the tests use a perfect oracle: the ground-truth solve of the same cycle).

`CycleInputs` carries the cycle's data under the names of the rollouts' `cycles` table (the
oracle dataset's columns), so the feature function is called with the arguments it asks for.
"""
from __future__ import annotations

import inspect
from dataclasses import dataclass
from pathlib import Path

import numpy as np

N_PREVIEW = 4  # preview patches of the oracle input (REFERENCE.md, Oracle)


@dataclass
class CycleInputs:
    """One cycle's oracle-relevant data (world frame), named like the rollouts' cycles table."""

    x_init: np.ndarray  # (9,)
    swing_side: str
    stance_foot: np.ndarray  # (3,)
    swing_foot: np.ndarray  # (3,)
    stance_patch_vertices: np.ndarray  # (4, 3)
    swing_patch_vertices: np.ndarray
    left_patch_vertices: np.ndarray
    right_patch_vertices: np.ndarray
    landing_patch_vertices: np.ndarray  # (4, 3)
    preview_patch_vertices: np.ndarray  # (N_PREVIEW, 4, 3), NaN past the terrain's end
    family: str = ""

    def as_kwargs(self) -> dict:
        d = dict(self.__dict__)
        d["swing_flag"] = 1.0 if self.swing_side == "L" else 0.0
        d["x"] = self.x_init
        return d


def cycle_inputs(x, feet, foot_patch, swing, terrain, step) -> CycleInputs:
    stance = "R" if swing == "L" else "L"
    prev = np.full((N_PREVIEW, 4, 3), np.nan)
    for k in range(N_PREVIEW):
        if 2 + step + k < len(terrain.patches):
            prev[k] = terrain.patches[2 + step + k].vertices
    return CycleInputs(x_init=np.asarray(x, float), swing_side=swing, stance_foot=feet[stance],
                       swing_foot=feet[swing], stance_patch_vertices=foot_patch[stance].vertices,
                       swing_patch_vertices=foot_patch[swing].vertices,
                       left_patch_vertices=foot_patch["L"].vertices,
                       right_patch_vertices=foot_patch["R"].vertices,
                       landing_patch_vertices=terrain.step_patch(step).vertices,
                       preview_patch_vertices=prev, family=terrain.family)


def _call_with_known(fn, values: dict):
    """fn(**the values it names); positional-only parameters in order."""
    sig = inspect.signature(fn)
    args, kwargs = [], {}
    for name, p in sig.parameters.items():
        if name not in values:
            if p.default is inspect.Parameter.empty and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
                raise TypeError(f"{fn.__name__} asks for {name!r}, which the planner does not know; "
                                f"known: {sorted(values)}")
            continue
        if p.kind == p.POSITIONAL_ONLY:
            args.append(values[name])
        else:
            kwargs[name] = values[name]
    return fn(*args, **kwargs)


class ReleaseOracle:
    """The published oracle networks of a release, one per terrain family."""

    def __init__(self, networks: dict, default_family: str):
        self.networks = networks  # family -> OracleNetwork
        self.default_family = default_family

    @classmethod
    def load(cls, folder: Path, families: list[str]) -> "ReleaseOracle":
        from pipeline.oracle.network import OracleNetwork  # numpy + safetensors only

        nets = {f: OracleNetwork.load(Path(folder) / f"oracle_{f}.safetensors") for f in families}
        return cls(nets, families[0])

    def family_for(self, family: str) -> str:
        return family if family in self.networks else self.default_family

    def local_objective(self, cycle: CycleInputs) -> dict:
        from pipeline.oracle import features

        net = self.networks[self.family_for(cycle.family)]
        X = np.asarray(_call_with_known(features.oracle_inputs, cycle.as_kwargs()), float)
        y = np.asarray(net.predict(X[None, :]), float).reshape(-1)
        return features.local_objective_from_outputs(y, cycle.stance_foot, cycle.stance_patch_vertices,
                                                     cycle.landing_patch_vertices)
