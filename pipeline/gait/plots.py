"""Gait map figure (thesis Fig. 40/42/43/46): speed x cycle duration coloured by gait, with a
legend that draws each gait's contact matrix and names it."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.gait.patterns import gait_name, key_to_matrix

LEG_LABELS = {"half_cheetah": ("F", "H"), "anymal": ("LF", "LH", "RF", "RH")}


# One colour per gait NAME in every figure (side-by-side maps stay comparable); other names take
# the remaining palette colours in sorted order.
NAMED_COLOURS = ("walk", "gallop-walk", "gallop", "bound", "pronk", "double-pronk", "double-bound",
                 "double-gallop", "trot", "walking-trot", "pace", "walk-4", "double-H-F")


def gait_colours(keys, model_name: str) -> dict:
    import matplotlib.pyplot as plt

    # tab10 then Dark2 then Set1: distinct hues (tab20's light halves read as the dark ones)
    palette = [plt.get_cmap("tab10")(i) for i in range(10)] + [plt.get_cmap("Dark2")(i) for i in range(8)] \
        + [plt.get_cmap("Set1")(i) for i in range(9)]
    names = {k: gait_name(key_to_matrix(k), model_name) for k in keys}
    fixed = {n: palette[i] for i, n in enumerate(NAMED_COLOURS)}
    spare = iter(palette[len(NAMED_COLOURS):])
    out = {}
    for k in sorted(keys, key=lambda k: names[k]):
        out[k] = fixed.get(names[k]) or next(spare, (0.5, 0.5, 0.5, 1.0))
    return out


def plot_gait_map(points: list, path, model_name: str = "half_cheetah", title: str = "",
                  classifier=None, v_range=None, T_range=None, resolution: int = 120):
    """points: dicts with v, T, gait_key (None/'' = no solution). classifier: object with
    .predict([[v, T], ...]) -> keys, drawn as the background map."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    keys = sorted({p["gait_key"] for p in points if p.get("gait_key")})
    if classifier is not None:
        keys = sorted(set(keys) | set(getattr(classifier, "classes", []) or []))
    colour = gait_colours(keys, model_name)
    fig = plt.figure(figsize=(10, 5.5))
    ax = fig.add_axes([0.08, 0.11, 0.58, 0.8])
    vs = np.array([p["v"] for p in points], float)
    Ts = np.array([p["T"] for p in points], float)
    vr = v_range or (vs.min() - 0.05, vs.max() + 0.05)
    Tr = T_range or (Ts.min() - 0.05, Ts.max() + 0.05)
    if classifier is not None and keys:
        gv, gT = np.meshgrid(np.linspace(*vr, resolution), np.linspace(*Tr, resolution))
        pred = classifier.predict(np.c_[gv.ravel(), gT.ravel()])
        idx = np.array([keys.index(k) if k in keys else -1 for k in pred]).reshape(gv.shape)
        rgba = np.array([colour[keys[i]] if i >= 0 else (1, 1, 1, 1) for i in idx.ravel()])
        ax.imshow(rgba.reshape(*gv.shape, 4), origin="lower", aspect="auto", alpha=0.35,
                  extent=(vr[0], vr[1], Tr[0], Tr[1]))
    for k in keys:
        sel = [p for p in points if p.get("gait_key") == k]
        ax.scatter([p["v"] for p in sel], [p["T"] for p in sel], s=60, color=colour[k],
                   edgecolors="k", linewidths=0.4, marker="s")
    fail = [p for p in points if not p.get("gait_key")]
    if fail:
        ax.scatter([p["v"] for p in fail], [p["T"] for p in fail], s=30, marker="x", color="k",
                   label="no solution")
    ax.set_xlim(*vr)
    ax.set_ylim(*Tr)
    ax.set_xlabel("speed v (m/s)")
    ax.set_ylabel("cycle duration T (s)")
    ax.set_title(title)
    # legend: one contact-matrix drawing per gait
    legs = LEG_LABELS.get(model_name, tuple(str(i) for i in range(8)))
    lx = fig.add_axes([0.7, 0.05, 0.29, 0.9])
    lx.axis("off")
    n = max(len(keys), 1)
    row_h = 1.0 / n
    for i, k in enumerate(keys):
        M = key_to_matrix(k)
        y0 = 1.0 - (i + 1) * row_h
        name = gait_name(M, model_name)
        cw = 0.5 / max(M.shape[1], 1)
        ch = 0.7 * row_h / M.shape[0]
        lx.add_patch(Rectangle((0.0, y0 + 0.15 * row_h), 0.08, 0.7 * row_h, color=colour[k]))
        for r in range(M.shape[0]):
            lx.text(0.11, y0 + 0.15 * row_h + (M.shape[0] - r - 0.5) * ch, legs[r],
                    fontsize=7, va="center")
            for q in range(M.shape[1]):
                lx.add_patch(Rectangle((0.2 + q * cw, y0 + 0.15 * row_h + (M.shape[0] - r - 1) * ch),
                                       cw * 0.95, ch * 0.95,
                                       facecolor="k" if M[r, q] else "w", edgecolor="0.5", lw=0.5))
        lx.text(0.74, y0 + 0.5 * row_h, name, fontsize=8, va="center")
    lx.set_xlim(0, 1.1)
    lx.set_ylim(0, 1)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
