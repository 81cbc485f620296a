"""Assemble a planner release from published stage artifacts (offline side of pipeline.planner).

`build_release(ctx, cfg)` copies / converts what the online planner needs into a staging folder
(only JSON, Markdown, pickle-free npz and safetensors), writes the model card and the release
manifest (pipeline.planner.release.write_release) and returns its metrics. Parquet inputs are
read here, with pandas, so the planner never needs them.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import shutil
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from pipeline.checks import ConfigError, check_range
from pipeline.formulations.centroidal import METHODS
from pipeline.planner.release import SCHEMA_VERSION, write_release
from pipeline.rhp.loop import RELEASED_KEYS

RELEASE_DIR = "release"


@dataclass
class PublishConfig:
    """Config section `publish`: the release's tag and the online planner's settings."""

    name: str = "dev"  # human tag of the release
    method: str = "baseline"  # the planner's baseline RHP (no oracle / mode="baseline")
    prediction_steps: int = 1

    def __post_init__(self):
        if (not isinstance(self.name, str) or not self.name.strip() or self.name != self.name.strip()
                or any(c in self.name for c in "/\\\n")):
            raise ConfigError(f"publish.name: got {self.name!r}; allowed: a non-blank tag without / or newlines "
                              f"and without leading or trailing spaces")
        check_range("publish.method", self.method, choices=METHODS)
        check_range("publish.prediction_steps", self.prediction_steps, lo=0, hi=5)


def _json(path: Path, obj) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(obj, indent=2, sort_keys=True, default=_default))


def _default(o):
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if dataclasses.is_dataclass(o):
        return dataclasses.asdict(o)
    raise TypeError(f"not JSON-serialisable: {type(o).__name__}")


def lineage(inputs: dict, store=None) -> dict:
    """Every stage upstream of the release (inputs, their inputs, ...): version, manifest sha256,
    config, created_at, git, and its own inputs' versions."""
    out, todo = {}, sorted(inputs.items())
    while todo:
        name, art = todo.pop(0)
        if name in out:
            continue
        m = art.manifest
        out[name] = {"version": art.version,
                     "manifest_sha256": hashlib.sha256((art.path / "manifest.json").read_bytes()).hexdigest(),
                     "created_at": m.get("created_at"), "config": m.get("config"), "git": m.get("git"),
                     "inputs": m.get("inputs", {}), "direct_input": name in inputs}
        if store is not None:
            for dep, ver in sorted((m.get("inputs") or {}).items()):
                if dep not in out and store.exists(dep, ver):
                    todo.append((dep, store.load(dep, ver)))
    return dict(sorted(out.items()))


def _gait_part(ctx, out: Path) -> tuple[list, dict]:
    """gait/<group>/ (map, weights, warm starts), gait/models/<model>.json, gait/index.json."""
    from pipeline.gait.search import gait_model
    from pipeline.planner.gait import model_to_json

    gm = ctx.inputs["gait-map"]
    tasks = ctx.inputs["gait-tasks"].read_table("tasks")
    best = ctx.inputs["gait-search"].read_table("best")
    gs_cfg = (ctx.inputs["gait-search"].manifest.get("config") or {}).get("gait_search", {})
    held = gm.read_json("groups.json")
    groups = []
    for name, m in sorted(held.items()):
        src = gm.path / name
        if not (src / "gait_map.json").is_file():
            continue  # a group without any solved task has no map
        meta = json.loads((src / "gait_map.json").read_text())
        model, obj, slope = meta["model"], meta["objective"], float(meta["slope_deg"])
        sel = tasks[(tasks["model"] == model) & (tasks["objective"] == obj) & (np.isclose(tasks["slope_deg"], slope))]
        rows = best[(best["model"] == model) & (best["objective"] == obj) & np.isclose(best["slope_deg"], slope)
                    & best["found"]]
        dst = out / "gait" / name
        dst.mkdir(parents=True, exist_ok=True)
        for f in ("gait_map.json", "gait_map_weights.npz", "mean_trajectories.npz"):
            shutil.copy2(src / f, dst / f)
        groups.append({"name": name, "model": model, "objective": obj, "slope_deg": slope,
                       "v_range": [float(sel["v"].min()), float(sel["v"].max())],
                       "T_range": [float(sel["T"].min()), float(sel["T"].max())],
                       # as stage gait-map built the warm starts (n_phases / knots of the search)
                       "formulation": {"n_phases": int(rows["n_phases"].iloc[0]),
                                       "knots_per_phase": int(rows["knots_per_phase"].iloc[0])},
                       "verify_tol": float(gs_cfg.get("verify_tol", 1e-4)),
                       "held_out": {k: m.get(k) for k in ("test_accuracy", "n_test", "n_train",
                                                          "test_accuracy_within_0.01", "temperature",
                                                          "published_map_fit_on", "gaits")}})
    models = sorted({g["model"] for g in groups})
    for mname in models:
        _json(out / "gait" / "models" / f"{mname}.json", model_to_json(gait_model(mname)))
    _json(out / "gait" / "index.json", {"groups": groups, "units": {"v": "m/s", "T": "s (gait cycle)",
                                                                     "slope_deg": "deg"}})
    return groups, {g["name"]: g["held_out"] for g in groups}


def _oracle_part(ctx, out: Path) -> tuple[list, dict]:
    """The oracles of `augment`'s final/ folder: per family the iteration with the best LG-RHP
    episodic success (thesis ch. 6.2.2, Table 6)."""
    if "augment" not in ctx.inputs:
        return [], {}
    art = ctx.inputs["augment"]
    fams = []
    for name in sorted(art.manifest["files"]):
        if name.startswith("final/oracle_") and name.endswith(".safetensors"):
            fam = name[len("final/oracle_"):-len(".safetensors")]
            (out / "oracle").mkdir(parents=True, exist_ok=True)
            shutil.copy2(art.path / name, out / "oracle" / f"oracle_{fam}.safetensors")
            shutil.copy2(art.path / f"final/oracle_{fam}.json", out / "oracle" / f"oracle_{fam}.json")
            fams.append(fam)
    m = dict(art.metrics)
    return fams, {"final_oracle_iteration": m.get("final_oracle_iteration"), "iterations": m.get("iterations")}


def build_release(ctx, cfg: PublishConfig) -> dict:
    from pipeline.kinematics.polytopes import KinematicPolytopes
    from pipeline.stage import package_versions

    stage_dir = ctx.out_dir / ".release-staging"
    stage_dir.mkdir(parents=True)
    kin = ctx.inputs["kinematics"]
    polys = KinematicPolytopes.from_rows(kin.read_table("polytopes").to_dict("records"))
    np.savez(stage_dir / "polytopes.npz", **polys.to_arrays())
    robot = kin.read_json("robot.json")
    _json(stage_dir / "robot.json", robot)
    rhp = dataclasses.asdict(ctx.config["rhp"])
    _json(stage_dir / "planner.json", {
        "formulation": dataclasses.asdict(ctx.config["formulation"]),
        "solver": dataclasses.asdict(ctx.config["solver"]),
        "rhp": {"method": cfg.method, "prediction_steps": cfg.prediction_steps,
                **{k: rhp[k] for k in RELEASED_KEYS}}})
    groups, gait_metrics = _gait_part(ctx, stage_dir)
    fams, oracle_metrics = _oracle_part(ctx, stage_dir)
    held = {"gait_maps": gait_metrics, "oracle": oracle_metrics or None,
            "kinematics": {k: kin.metrics.get(k) for k in ("fraction_samples_inside", "facets", "n_samples")}}
    man = {"name": cfg.name, "created_at": datetime.now(timezone.utc).isoformat(),
           "lineage": lineage(ctx.inputs, ctx.store), "packages": package_versions(), "heldout_metrics": held,
           "oracle_families": fams, "gait_groups": [g["name"] for g in groups],
           "contents": CONTENTS}
    (stage_dir / "README.md").write_text(model_card(man, robot, groups, fams, ctx))
    write_release(stage_dir, ctx.out_dir / RELEASE_DIR, man)
    return {"name": cfg.name, "schema_version": SCHEMA_VERSION, "oracle_families": fams,
            "gait_groups": [g["name"] for g in groups], "heldout_metrics": held,
            "n_files": len(json.loads((ctx.out_dir / RELEASE_DIR / "manifest.json").read_text())["files"])}


CONTENTS = {
    "robot.json": "Talos constants: mass [kg], foot_length / foot_width [m] (sole rectangle), gravity [m/s^2]",
    "polytopes.npz": "kinematic polytopes A x <= b (eq. 15-16): com_in_left/right (CoM in the sole frame), "
                     "right_in_left / left_in_right (one sole in the other's frame), arrays <name>_A (m, 3), <name>_b (m,), m",
    "planner.json": "formulation (pipeline.formulations.centroidal.FormulationConfig), solver (SolverConfig), "
                    "rhp (baseline / fallback horizon, eq. 26 slack per terrain family, initial state)",
    "gait/index.json": "gait-map groups: model, objective, slope [deg], v range [m/s], T range [s], "
                       "fixed-gait formulation, held-out accuracy",
    "gait/models/<model>.json": "single-rigid-body model (mass kg, inertia kg m^2 body frame, nominal feet m, box m)",
    "gait/<group>/gait_map.json + gait_map_weights.npz": "gait-map MLP (format gait-map-mlp/1; inputs v, T)",
    "gait/<group>/mean_trajectories.npz": "per-gait warm starts (pipeline.gait.warmstart: region mean and k-NN "
                                          "primal-dual data, terrain-frame normalised trajectories; X = (v m/s, T s); "
                                          "is_training 0 marks k-NN rows added by gait_map.knn_densify)",
    "oracle/oracle_<family>.safetensors + .json": "oracle network per terrain family (pipeline.oracle)",
}


def model_card(man: dict, robot: dict, groups: list, fams: list, ctx) -> str:
    lin = man["lineage"]
    lines = [f"# mclearn planner release `{man['name']}`", "",
             f"Schema `{SCHEMA_VERSION}`, created {man['created_at']}. Every file's sha256 is in "
             "`manifest.json`; `Planner.load` refuses a changed, missing or foreign file.", "",
             "## Load and plan", "", "```python", "from pipeline.planner import Planner",
             "planner = Planner.load(\"<this folder>\")",
             "cycles = list(planner.plan_episode(\"pipeline/planner/sample_terrain.json\", n_cycles=4))", "```", "",
             "or `python -m pipeline.planner plan --release <this folder> --terrain terrain.json`.", "",
             "## What it was built from", ""]
    for st, d in lin.items():  # every upstream stage (direct inputs and theirs)
        lines.append(f"- `{st}` {d['version']} (created {d['created_at']}, git {((d.get('git') or {}).get('commit') or '')[:10]})")
    lines += ["", f"Robot: {robot.get('name')} {robot.get('mass'):.3f} kg, foot {robot.get('foot_length')} x "
              f"{robot.get('foot_width')} m ({robot.get('source')}).", "",
              "## Held-out results", ""]
    if fams:
        lines.append(f"Oracle families: {', '.join(fams)}; metrics: `{json.dumps(man['heldout_metrics']['oracle'])[:600]}`")
    else:
        lines.append("No oracle in this release (stage `augment` was not an input): `plan_cycle` runs the "
                     "baseline RHP (mode `baseline`), not the locally-guided one.")
    lines += ["", "| gait map | v range [m/s] | T range [s] | held-out accuracy (n) | gaits |", "|---|---|---|---|---|"]
    for g in groups:
        h = g["held_out"]
        acc = "-" if h.get("test_accuracy") is None else f"{h['test_accuracy']:.2f} ({h.get('n_test')})"
        lines.append(f"| {g['name']} | {g['v_range'][0]:g}-{g['v_range'][1]:g} | {g['T_range'][0]:g}-"
                     f"{g['T_range'][1]:g} | {acc} | {', '.join(sorted((h.get('gaits') or {})))} |")
    lines += ["", "## Limits", "",
              "- Terrains: rectangular planar patches, tilted at most 45 deg, each within the relative-foot "
              "polytopes' reach of the previous one; the planner refuses anything else (PlannerInputError).",
              "- Gait selection: only the published (robot, objective, slope) maps, v and T inside the map's "
              "training range (no extrapolation, no interpolation between slopes).",
              "- The formulation and solver settings are those in `planner.json`; plans are verified with the "
              "numpy verifier, and an unverified cycle is reported as failed, never returned as a plan.", ""]
    return "\n".join(lines)
