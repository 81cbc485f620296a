"""python -m pipeline.planner plan --release PATH --terrain terrain.json [--cycles N] [--plot out.png]
python -m pipeline.planner gait --release PATH --robot half_cheetah --objective J1 --slope 0 --v 1.0 --T 0.8

`plan` loads the release (hashes verified), runs the RHP loop on the terrain (format: see
pipeline.planner.inputs; a sample ships as pipeline/planner/sample_terrain.json), prints one line
per cycle and a summary, and writes a plot (CoM path and footsteps over the patches)."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

SAMPLE = Path(__file__).with_name("sample_terrain.json")


def plot_plan(terrain, cycles, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, (ax, az) = plt.subplots(1, 2, figsize=(12, 4.5), gridspec_kw={"width_ratios": [2, 1]})
    for p in terrain.patches:
        v = np.vstack([p.vertices, p.vertices[:1]])
        ax.fill(v[:, 0], v[:, 1], alpha=0.15, color="tab:blue" if p.side == "L" else "tab:orange")
        ax.plot(v[:, 0], v[:, 1], lw=0.6, color="grey")
    t0 = 0.0
    for c in cycles:
        if not c.success:
            continue
        ax.plot(c.com[:, 0], c.com[:, 1], color="k", lw=1.2)
        ax.plot(*c.footstep[:2], "o", color="tab:blue" if c.swing_side == "L" else "tab:orange",
                mec="k" if c.mode != "baseline" and not c.fallback_used else "r")
        az.plot(t0 + c.time, c.com[:, 2], color="k")
        t0 += float(np.sum(c.phase_durations))
    ax.set(xlabel="x [m]", ylabel="y [m]", title="CoM path and footsteps (red edge: fallback / baseline)")
    ax.set_aspect("equal")
    az.set(xlabel="t [s]", ylabel="CoM z [m]", title="CoM height")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pipeline.planner", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    pp = sub.add_parser("plan", help="plan RHP cycles on a terrain")
    pp.add_argument("--release", required=True, help="release folder, publish artifact or folder with LATEST")
    pp.add_argument("--terrain", default=str(SAMPLE), help="terrain.json (default: the shipped sample)")
    pp.add_argument("--cycles", type=int, default=None, help="number of cycles (default: all the terrain allows)")
    pp.add_argument("--mode", default=None, help="lg-lookahead | lg-fallback | lg | lg-gated | baseline (default: lg-lookahead with an oracle)")
    pp.add_argument("--plot", default="plan.png", help="plot file ('' for none)")
    pp.add_argument("--json", default="", help="also write the cycle summaries to this JSON file")
    gp = sub.add_parser("gait", help="select a gait and solve its periodic TO")
    gp.add_argument("--release", required=True)
    gp.add_argument("--robot", default="half_cheetah")
    gp.add_argument("--objective", default="J1")
    gp.add_argument("--slope", type=float, default=0.0, help="deg")
    gp.add_argument("--v", type=float, required=True, help="m/s")
    gp.add_argument("--T", type=float, required=True, help="gait cycle, s")
    gp.add_argument("--warm-start", default="knn")
    a = ap.parse_args(argv)
    from pipeline.planner import Planner, PlannerInputError, ReleaseError

    try:
        planner = Planner.load(a.release)
        if a.cmd == "gait":
            print(json.dumps(planner.select_gait(a.robot, a.objective, a.slope, a.v, a.T, a.warm_start).summary()))
            return 0
        terrain = planner.check_terrain(a.terrain)
        cycles = []
        for c in planner.plan_episode(terrain, a.cycles, mode=a.mode):
            cycles.append(c)
            print(json.dumps(c.summary()))
    except (PlannerInputError, ReleaseError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    ok = sum(c.success for c in cycles)
    print(f"release {planner.name!r}: {ok}/{len(cycles)} cycles planned and verified on {terrain.terrain_id} "
          f"(solve time total {sum(c.solve_time for c in cycles):.3f} s)")
    if a.plot:
        print(f"plot: {plot_plan(terrain, cycles, Path(a.plot))}")
    if a.json:
        Path(a.json).write_text(json.dumps([c.summary() for c in cycles], indent=1))
    return 0 if cycles and ok == len(cycles) else 1


if __name__ == "__main__":
    sys.exit(main())
