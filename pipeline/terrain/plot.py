"""Terrain figures: top view coloured by tilt angle, and a side profile."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402

from pipeline.terrain.geometry import Terrain  # noqa: E402


def plot_terrains(terrains: list[Terrain], max_deg: float = 26.0):
    """One column per terrain: top view (colour = tilt in degrees) over a side profile (x-z)."""
    n = max(len(terrains), 1)
    fig, axes = plt.subplots(2, n, figsize=(3.4 * n, 6.5), squeeze=False, layout="constrained",
                             gridspec_kw={"height_ratios": [3, 1]})
    cmap = plt.get_cmap("viridis")
    norm = matplotlib.colors.Normalize(0.0, max_deg)
    for j, t in enumerate(terrains):
        top, side = axes[0, j], axes[1, j]
        polys = [p.vertices[:, :2] for p in t.patches]
        tilt = [np.rad2deg(p.tilt_angle) for p in t.patches]
        top.add_collection(PolyCollection(polys, array=np.asarray(tilt), cmap=cmap, norm=norm,
                                          edgecolors="k", linewidths=0.5))
        for p in t.patches:
            c = p.center
            label = "init" if p.index < 2 else f"{p.index - 2}{p.side}\n{p.tilt_axis}"
            top.text(c[0], c[1], label, ha="center", va="center", fontsize=6, color="w")
        allv = np.vstack([p.vertices for p in t.patches])
        top.set_xlim(allv[:, 0].min() - 0.05, allv[:, 0].max() + 0.05)
        top.set_ylim(allv[:, 1].min() - 0.05, allv[:, 1].max() + 0.05)
        top.set_aspect("equal")
        top.set_title(f"{t.terrain_id} ({t.split})", fontsize=8)
        top.set_xlabel("x [m]")
        top.set_ylabel("y [m]")
        for p in t.patches:  # side profile: height along the patch's centre line
            v, c = p.vertices, p.center
            xs = np.array([v[:, 0].min(), v[:, 0].max()])
            color = "tab:blue" if p.side == "L" else "tab:red"
            side.plot(xs, [p.height_at(x, c[1]) for x in xs], "-", color=color, lw=1.5)
        side.set_xlabel("x [m]")
        side.set_ylabel("z [m]")
        side.set_title("centre-line profile (blue L, red R)", fontsize=7)
    fig.colorbar(matplotlib.cm.ScalarMappable(norm=norm, cmap=cmap), ax=axes[0, :].tolist(),
                 label="tilt [deg]", shrink=0.8)
    fig.suptitle("terrains: top view coloured by tilt (label: step, landing foot, tilt axis)")
    return fig
