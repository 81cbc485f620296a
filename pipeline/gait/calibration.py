"""Calibration of a gait map's class probabilities (ours; not in the thesis).

Temperature scaling (Guo et al. 2017): the map's logits are divided by one scalar t > 0 fitted by
maximum likelihood on a calibration split (tasks neither the map nor the test set uses); the
predicted class is unchanged, only the confidence. Reliability: the top probability binned
against the frequency with which the top class is right (expected calibration error = the
n-weighted mean gap).
"""
from __future__ import annotations

import numpy as np

BINS = (0.0, 0.5, 0.7, 0.9, 0.99, 1.0 + 1e-12)
T_RANGE = (0.05, 100.0)


def class_probabilities(nmap, X, temperature: float = 1.0) -> np.ndarray:
    """(n, n_classes) probabilities of the numpy map at a given temperature (merged per class)."""
    z = nmap.decision(X) / float(temperature)
    if z.shape[1] == 1:
        z = np.hstack([np.zeros_like(z), z])
    z = z - z.max(axis=1, keepdims=True)
    e = np.exp(z)
    return e / e.sum(axis=1, keepdims=True)


def negative_log_likelihood(nmap, X, y, temperature: float) -> float:
    """Mean -log p(true class); a true class the map does not know gets p = 1e-12."""
    P = class_probabilities(nmap, X, temperature)
    idx = {c: i for i, c in enumerate(nmap.classes)}
    p = np.array([P[j, idx[c]] if c in idx else 0.0 for j, c in enumerate(y)])
    return float(-np.mean(np.log(np.clip(p, 1e-12, 1.0))))


def fit_temperature(nmap, X, y) -> float:
    """argmin_t NLL on the calibration tasks (bounded scalar search in log t)."""
    from scipy.optimize import minimize_scalar
    X, y = np.asarray(X, float).reshape(-1, 2), list(y)
    if len(y) == 0 or len(nmap.classes) < 2:
        return 1.0
    lo, hi = np.log(T_RANGE[0]), np.log(T_RANGE[1])
    r = minimize_scalar(lambda s: negative_log_likelihood(nmap, X, y, np.exp(s)), bounds=(lo, hi),
                        method="bounded", options={"xatol": 1e-4})
    return float(np.exp(r.x))


def reliability(top_p, correct, bins=BINS) -> list:
    """Per probability bin: n, mean top probability, frequency the top class is right."""
    top_p, correct = np.asarray(top_p, float), np.asarray(correct, bool)
    out = []
    for lo, hi in zip(bins[:-1], bins[1:]):
        m = (top_p >= lo) & (top_p < hi)
        if m.any():
            out.append({"p_lo": float(lo), "p_hi": float(min(hi, 1.0)), "n": int(m.sum()),
                        "mean_p": float(top_p[m].mean()), "freq_correct": float(correct[m].mean())})
    return out


def expected_calibration_error(table, n: int) -> float:
    return float(sum(abs(b["mean_p"] - b["freq_correct"]) * b["n"] for b in table) / max(n, 1))


def reliability_report(nmap, X, y, temperature: float = 1.0) -> dict:
    """Reliability table and ECE of the map's top class on (X, y) at a temperature."""
    X = np.asarray(X, float).reshape(-1, 2)
    if len(X) == 0:
        return {"n": 0, "table": [], "ece": None, "nll": None}
    P = class_probabilities(nmap, X, temperature)
    top = P.max(axis=1)
    pred = [nmap.classes[i] for i in P.argmax(axis=1)]
    cor = np.array([p == t for p, t in zip(pred, y)])
    tab = reliability(top, cor)
    return {"n": int(len(X)), "temperature": float(temperature), "table": tab,
            "ece": expected_calibration_error(tab, len(X)),
            "nll": negative_log_likelihood(nmap, X, list(y), temperature)}


def plot_reliability(reports: dict, path, title: str = "") -> None:
    """Predicted top probability vs frequency correct, one line per report (e.g. raw, calibrated)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(4.2, 4.0))
    ax.plot([0, 1], [0, 1], "k:", lw=1, label="perfect")
    for name, rep in reports.items():
        tab = rep.get("table") or []
        if not tab:
            continue
        ax.plot([b["mean_p"] for b in tab], [b["freq_correct"] for b in tab], "o-",
                label=f"{name} (T={rep.get('temperature', 1):.2g}, ECE {rep['ece']:.3f})")
        for b in tab:
            ax.annotate(str(b["n"]), (b["mean_p"], b["freq_correct"]), fontsize=7,
                        textcoords="offset points", xytext=(3, -9))
    ax.set_xlabel("predicted probability of the top gait")
    ax.set_ylabel("frequency the top gait is right")
    ax.set_xlim(0, 1.02)
    ax.set_ylim(0, 1.02)
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
