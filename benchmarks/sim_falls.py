"""Per fall, what each controller saw beside the plan's own margins: reads a `bench-sim` JSON whose
groups walked the same published plans (e.g. placo and `--gains controller=ddp`), and for every
episode the plan's margins (pipeline.sim.plan_margins: eq. 16 CoM slack, eq. 18 friction use, eq. 14
patch slack) over the `--window` seconds before the fall (before the plan's end when it did not
fall), with the fall's cause, reason, the joint most often at its limit and the first leg-terrain
contact. Writes artifacts/bench/<--out stem>.json and prints a markdown table.

    python -m benchmarks.sim_falls --sim artifacts/bench/sim_ddp.json [--plans STORE] [--window 1.0]
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from benchmarks.common import write_bench


def _store_plans(rollouts_dir: Path, terrains_root: Path):
    import pandas as pd

    from pipeline.kinematics import KinematicPolytopes
    from pipeline.terrain import terrains_from_table

    man = json.loads((rollouts_dir / "manifest.json").read_text())
    inputs = man.get("inputs", {})
    tdir = terrains_root / "terrains" / inputs["terrains"] if "terrains" in inputs else None
    kdir = terrains_root / "kinematics" / inputs["kinematics"] if "kinematics" in inputs else None
    if tdir is None or not tdir.exists() or kdir is None or not kdir.exists():
        raise SystemExit(f"--plans: the terrains / kinematics of {rollouts_dir} are not in {terrains_root}")
    terrains = {t.terrain_id: t for t in terrains_from_table(pd.read_parquet(tdir / "patches.parquet"))}
    poly = KinematicPolytopes.from_rows(pd.read_parquet(kdir / "polytopes.parquet").to_dict("records"))
    fcfg = man["config"]["formulation"]
    trs = pd.read_parquet(rollouts_dir / "trajectories.parquet")
    return terrains, poly, fcfg, trs


def _no_nan(x):
    """NaN (an empty window) as null: JSON has no NaN."""
    if isinstance(x, dict):
        return {k: _no_nan(v) for k, v in x.items()}
    return None if isinstance(x, float) and np.isnan(x) else x


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sim", default="artifacts/bench/sim_ddp.json", help="a bench-sim JSON")
    ap.add_argument("--plans", default=None, help="the store holding its rollouts (default: the JSON's own path)")
    ap.add_argument("--window", type=float, default=1.0, help="s before the fall (or the plan's end)")
    ap.add_argument("--out", default="artifacts/bench/sim_falls.json")
    a = ap.parse_args(argv)
    if a.window <= 0:
        raise SystemExit(f"--window: got {a.window}; give a positive number of seconds")
    from pipeline.formulations.centroidal import FormulationConfig
    from pipeline.sim.plan_margins import plan_margins, window_summary

    sim = json.loads(Path(a.sim).read_text())
    res = sim["results"]
    ro = Path(res["plans"]["rollouts"])
    if a.plans is not None:
        ro = Path(a.plans) / "rollouts" / ro.name
    if not ro.exists():
        raise SystemExit(f"--plans: {ro} is not there (the JSON's plans were {res['plans']['rollouts']})")
    terrains, poly, fcfg, trs = _store_plans(ro, ro.parent.parent)
    rows, cache = [], {}
    for group, g in sorted(res["groups"].items()):
        method, family = group.split("/")[0].split("{")[0], group.split("/")[1]
        if method not in set(trs.method):
            continue
        controller = group.split("{")[1].split("}")[0] if "{" in group.split("/")[0] else "placo"
        mu = FormulationConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in fcfg.items()}) \
            .for_method(method).pyramid_mu
        for e in g["episodes_detail"]:
            tid = e["terrain_id"]
            key = (method, tid)
            if key not in cache:
                tr = trs[(trs.terrain_id == tid) & (trs.method == method)]
                tr = tr[tr.prediction_steps == tr.prediction_steps.min()]
                cache[key] = plan_margins(tr.to_dict("records"), terrains[tid], poly, mu)
            m = cache[key]
            t_end = float(e["fall_time"]) if e["fell"] else float(m["t"][-1])
            w = window_summary(m, t_end - a.window, t_end)
            whole = window_summary(m, -np.inf, np.inf)
            large = window_summary(m, -np.inf, t_end, on_large_patch_only=True)  # up to the fall
            rows.append({"group": group, "controller": controller, "method": method, "family": family,
                         "terrain_id": tid, "fell": bool(e["fell"]), "fall_time": e["fall_time"] if e["fell"] else None,
                         "fall_cause": e["fall_cause"], "fall_reason": e["fall_reason"],
                         "joint_limit_joint": e["joint_limit_joint"], "joint_limit_fraction": e["joint_limit_fraction"],
                         "body_contact_detail": e["body_contact_detail"], "steps_landed": e["steps_landed"],
                         "steps_planned": e["steps_planned"], "past_large_slope": e["past_large_slope"],
                         "window": _no_nan(w), "whole_plan": _no_nan(whole),
                         "on_large_patch_until_end": _no_nan(large)})
    if not rows:
        raise SystemExit(f"--sim {a.sim}: no group walked a published rollouts method of {ro}")
    def med(values):  # None where no episode has the quantity (JSON has no NaN)
        v = np.asarray([np.nan if x is None else x for x in values], float)
        return float(np.median(v[~np.isnan(v)])) if (~np.isnan(v)).any() else None

    summary = {}
    for (ctl, fam) in sorted({(r["controller"], r["family"]) for r in rows}):
        for fell in (True, False):
            rs = [r for r in rows if r["controller"] == ctl and r["family"] == fam and r["fell"] == fell]
            if rs:
                summary[f"{ctl}/{fam}/{'fell' if fell else 'walked'}"] = {
                    "episodes": len(rs),
                    **{f"median_{k}": med([r["window"][k] for r in rs])
                       for k in ("com_slack_min", "friction_use_max", "patch_slack_min", "single_support_fraction")},
                    "on_large_patch": int(sum(r["window"]["on_large_patch"] for r in rs)),
                    **{f"on_large_patch_median_{k}": med([r["on_large_patch_until_end"][k] for r in rs])
                       for k in ("com_slack_min", "friction_use_max")}}
    out = Path(a.out)
    path = write_bench(out.stem, {"sim": a.sim, "sim_git": sim.get("git"), "rollouts": str(ro), "window_s": a.window,
                                  "episodes": rows, "summary": summary}, root=out.parent)
    print("| controller | terrain | fell | cause | joint at limit (fraction) | first leg contact | "
          f"plan, last {a.window:g} s: CoM slack min [cm] | friction use max | patch slack min [cm] | single support | on large patch "
          "| plan on the large patch (until the fall): CoM slack min [cm] / friction use max |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in sorted(rows, key=lambda r: (r["family"], r["terrain_id"], r["controller"])):
        w, lg = r["window"], r["on_large_patch_until_end"]
        print(f"| {r['controller']} | {r['terrain_id']} | {'yes' if r['fell'] else 'no'} | {r['fall_cause']} | "
              f"{r['joint_limit_joint']} ({r['joint_limit_fraction']:.2f}) | {r['body_contact_detail'] or '-'} | "
              f"{100 * w['com_slack_min']:.1f} | {w['friction_use_max']:.2f} | {100 * w['patch_slack_min']:.1f} | "
              f"{w['single_support_fraction']:.2f} | {'yes' if w['on_large_patch'] else 'no'} | "
              + (f"{100 * lg['com_slack_min']:.1f} / {lg['friction_use_max']:.2f} |" if lg["intervals"] else "- |"))
    print("\n" + json.dumps(summary, indent=1))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
