"""Gait patterns (eq. 28): canonical forms up to cyclic phase shift, naming, and pruning.

A gait pattern is an (n_legs x N_ph) 0/1 matrix (1 = contact). With periodic task constraints
(eq. 31, with periodic velocities) and free phase durations, a cyclic shift of the phases is the
same periodic motion started at another instant, so patterns are compared up to cyclic shift;
for the symmetric quadruped, also up to the left-right mirror.
"""
from __future__ import annotations

import itertools

import numpy as np

# 2-D half-cheetah (rows F, H), thesis Fig. 41
HALF_CHEETAH_GAITS = {
    "walk": [[0, 1, 1, 1], [1, 1, 0, 1]],
    "gallop": [[0, 1, 1, 0], [1, 1, 0, 0]],
    "bound": [[0, 0, 0, 1], [0, 1, 0, 0]],
    "pronk": [[0, 1], [0, 1]],
    "gallop-walk": [[0, 1, 1], [1, 1, 0]],
    "gallop-pronk": [[0, 1, 1, 0], [1, 1, 0, 0, ]],  # placeholder replaced below
    "gallop-bound": [[0, 1, 0], [1, 0, 0]],
}
# gallop-pronk (Fig. 41f): gallop with the front-support phase removed: H, F+H, flight
HALF_CHEETAH_GAITS["gallop-pronk"] = [[0, 1, 0], [1, 1, 0]]


# 3-D ANYmal, thesis Fig. 47 (rows LF, LH, RF, RH after re-ordering the figure's LH, LF, RF, RH)
ANYMAL_GAITS = {
    "gait1": [[1, 1, 0], [1, 0, 1], [1, 0, 1], [0, 1, 1]],
    "gait2": [[0, 1, 1], [1, 1, 0], [1, 1, 0], [0, 1, 1]],
    "gait3": [[1, 0, 0], [0, 1, 0], [0, 1, 0], [0, 0, 1]],
    "gait4": [[0, 1, 0], [1, 0, 0], [0, 0, 1], [0, 1, 0]],
    "gait5": [[0, 1, 0], [1, 0, 0], [0, 0, 1], [0, 0, 1]],
    "gait6": [[1, 0, 0], [0, 0, 1], [0, 0, 1], [1, 0, 0]],
    "gait7": [[0, 0, 1], [0, 0, 1], [1, 0, 0], [1, 0, 0]],
}


def as_matrix(pattern) -> np.ndarray:
    return np.asarray(pattern, dtype=int)


def collapse(pattern) -> np.ndarray:
    """Merge cyclically consecutive identical phases (a 4-phase pattern with a repeated column is
    a 3-phase gait)."""
    P = as_matrix(pattern)
    cols = [P[:, q] for q in range(P.shape[1])]
    out = []
    for c in cols:
        if not out or not np.array_equal(out[-1], c):
            out.append(c)
    while len(out) > 1 and np.array_equal(out[0], out[-1]):
        out.pop()
    return np.stack(out, axis=1)


def rotations(pattern):
    P = as_matrix(pattern)
    return [np.roll(P, -s, axis=1) for s in range(P.shape[1])]


def mirror_quadruped(P: np.ndarray) -> np.ndarray:
    """Swap left and right legs (row order LF, LH, RF, RH)."""
    return P[[2, 3, 0, 1], :]


def canonical(pattern, mirror: bool = False, merge: bool = False) -> np.ndarray:
    """The lexicographically smallest rotation (and mirror) of the pattern."""
    P = collapse(pattern) if merge else as_matrix(pattern)
    cands = rotations(P)
    if mirror:
        cands += rotations(mirror_quadruped(P))
    keys = [tuple(c.T.ravel()) for c in cands]
    return cands[int(np.argmin([k for k in keys]) if False else min(range(len(keys)), key=keys.__getitem__))]


def pattern_key(pattern, mirror: bool = False) -> str:
    """Stable string key of a gait class: the collapsed canonical pattern, rows separated by '|'."""
    C = canonical(pattern, mirror=mirror, merge=True)
    return "|".join("".join(str(int(v)) for v in row) for row in C)


def contact_fraction(key: str) -> float:
    """Share of contacts in a gait class's collapsed pattern (walk 0111|1101: 0.75, pronk 0.5):
    the tie-break of near-tied gaits (pipeline.gait.search.tie_broken). With J1 at low speed,
    walk, gallop-walk and pronk tie to 1e-5 here; which one is the argmin is solver noise."""
    C = key_to_matrix(key)
    return float(C.sum() / C.size)


def key_to_matrix(key: str) -> np.ndarray:
    return np.array([[int(ch) for ch in row] for row in key.split("|")], dtype=int)


def same_gait(a, b, mirror: bool = False) -> bool:
    return pattern_key(a, mirror) == pattern_key(b, mirror)


def gait_name(pattern, model_name: str = "half_cheetah") -> str:
    """Name a contact matrix up to cyclic phase shift (thesis Fig. 41 / 47 vocabulary)."""
    P = as_matrix(pattern)
    C = key_to_matrix(pattern_key(P, mirror=model_name != "half_cheetah"))
    n = C.shape[1]
    if n % 2 == 0 and n > 1 and np.array_equal(C[:, : n // 2], C[:, n // 2:]):
        return "double-" + gait_name(C[:, : n // 2], model_name)  # two strides per cycle
    if model_name == "half_cheetah":
        key = pattern_key(P)
        for name, ref in HALF_CHEETAH_GAITS.items():
            if pattern_key(ref) == key:
                return name
        C = key_to_matrix(key)
        if C.shape[1] == 1:
            return "stand" if C.sum() == C.size else ("hop-" + ("front" if C[0, 0] else "hind"))
        return _generic_name(C, ("F", "H"))
    return quadruped_gait_name(P)


def _generic_name(C, legs):
    cols = ["".join(l for l, v in zip(legs, C[:, q]) if v) or "fly" for q in range(C.shape[1])]
    return "-".join(cols)


def quadruped_gait_name(P) -> str:
    """Heuristic names for quadruped patterns (rows LF, LH, RF, RH)."""
    C = key_to_matrix(pattern_key(P, mirror=True))
    LF, LH, RF, RH = (C[i] for i in range(4))
    ncol = C.shape[1]
    fly = any(C[:, q].sum() == 0 for q in range(ncol))
    trot = np.array_equal(LF, RH) and np.array_equal(RF, LH) and not np.array_equal(LF, RF)
    pace = np.array_equal(LF, LH) and np.array_equal(RF, RH) and not np.array_equal(LF, RF)
    bound = np.array_equal(LF, RF) and np.array_equal(LH, RH) and not np.array_equal(LF, LH)
    if C.sum() == C.size:
        return "stand"
    if ncol == 1 or (np.array_equal(LF, LH) and np.array_equal(LF, RF) and np.array_equal(LF, RH)):
        return "pronk"
    if trot:
        return "running-trot" if fly else "walking-trot"
    if pace:
        return "running-pace" if fly else "pace"
    if bound:
        return "bound" if fly else "walking-bound"
    min_support = min(C[:, q].sum() for q in range(ncol))
    if min_support >= 3:
        return "walk"
    if min_support >= 2 and not fly:
        return "walk-" + str(ncol)
    if fly:
        return "gallop"
    return _generic_name(C, ("LF", "LH", "RF", "RH"))


# --------------------------------------------------------------------------------------------
# enumeration and pruning (thesis ch. 10.2.2: filter out patterns before branching)


def all_patterns(n_legs: int, n_phases: int):
    for bits in itertools.product((0, 1), repeat=n_legs * n_phases):
        yield np.array(bits, dtype=int).reshape(n_legs, n_phases)


def prune_reasons(P, v: float, T: float, box_length: float, mirror: bool = False) -> list:
    """Why a pattern can be skipped without solving (empty: keep it).

    - 'no-contact': no foot ever touches the ground: gravity cannot be balanced over a period.
    - 'stance-always': a foot in stance during the whole cycle cannot move, but the periodic
      task (eq. 31c, feet advance by v*T with the base) needs it to advance whenever v*T > 0.
    - 'duplicate': not the canonical representative of its cyclic-shift (/mirror) class.
    """
    P = as_matrix(P)
    out = []
    if P.sum() == 0:
        out.append("no-contact")
    if v * T > 1e-9 and np.any(P.sum(axis=1) == P.shape[1]):
        out.append("stance-always")
    if not np.array_equal(canonical(P, mirror=mirror), P):
        out.append("duplicate")
    return out


def candidate_patterns(n_legs: int, n_phases: int, v: float, T: float, box_length: float,
                       mirror: bool = False, dedupe: bool = True) -> list:
    keep = []
    for P in all_patterns(n_legs, n_phases):
        r = prune_reasons(P, v, T, box_length, mirror)
        if not dedupe:
            r = [x for x in r if x != "duplicate"]
        if not r:
            keep.append(P)
    return keep


def minlp_pattern_cuts(n_legs: int, n_phases: int, v: float | None = None, T: float | None = None,
                       box_length: float | None = None, mirror: bool = False) -> list:
    """Linear rows on Lambda for the MINLP that remove symmetric duplicates and infeasible patterns
    before branching: (coeffs (n_legs, N_ph), lb, ub).

    * at least one contact in the cycle (no-contact);
    * cyclic symmetry breaking: phase 1 has the most feet down (every cyclic class has such a
      rotation): sum_l Lambda_l^1 >= sum_l Lambda_l^q;
    * mirror symmetry breaking (quadruped): Lambda_LF^1 >= Lambda_RF^1... only valid together with
      the rotation cut when applied to the same phase; we use sum_q Lambda_LF^q >= sum_q Lambda_RF^q
      (the mirror swaps the two sums);
    * stance-always (task dependent, v*T > 0): every foot swings at least once,
      sum_q Lambda_l^q <= N_ph - 1.
    """
    cuts = []
    ones = np.ones((n_legs, n_phases))
    cuts.append((ones, 1.0, np.inf))
    for q in range(1, n_phases):
        c = np.zeros((n_legs, n_phases))
        c[:, 0] = 1.0
        c[:, q] = -1.0
        cuts.append((c, 0.0, np.inf))
    if mirror and n_legs == 4:
        c = np.zeros((n_legs, n_phases))
        c[0, :] = 1.0  # LF
        c[2, :] = -1.0  # RF
        cuts.append((c, 0.0, np.inf))
    if v is not None and T is not None and v * T > 1e-9:
        for l in range(n_legs):
            c = np.zeros((n_legs, n_phases))
            c[l, :] = 1.0
            cuts.append((c, -np.inf, n_phases - 1.0))
    return cuts


def _compositions(total: int, parts: int):
    """Tuples of `parts` positive integers summing to `total`."""
    if parts == 1:
        yield (total,)
        return
    for first in range(1, total - parts + 2):
        for rest in _compositions(total - first, parts - 1):
            yield (first,) + rest


def as_n_phases(pattern, n_phases: int, mirror: bool = False) -> list:
    """Every distinct canonical n_phases-phase pattern of the same gait: each phase repeated
    r_q >= 1 times (sum r_q = n_phases; a repeated phase is the same contact state held longer,
    the same gait with free durations), and the gait tiled when it divides n_phases (two strides
    per cycle, e.g. the double-pronk). Empty when the gait has more phases than n_phases."""
    P = as_matrix(pattern)
    m = P.shape[1]
    out, seen = [], set()
    cands = []
    if m <= n_phases:
        for reps in _compositions(n_phases, m):
            cands.append(np.repeat(P, reps, axis=1))
        if n_phases % m == 0:
            cands.append(np.tile(P, (1, n_phases // m)))
    for C in cands:
        C = canonical(C, mirror=mirror)
        k = tuple(C.ravel())
        if k not in seen:
            seen.add(k)
            out.append(C)
    return out


def thesis_gaits(model_name: str, n_phases: int, all_expansions: bool = True) -> list:
    """The thesis's discovered gaits (Fig. 41 half-cheetah, Fig. 47 ANYmal) as n_phases-phase
    patterns (as_n_phases): the seeds of the local gait search. all_expansions=False keeps one
    expansion per gait (the first phase held longer) plus its tiling (two strides per cycle)."""
    gaits = HALF_CHEETAH_GAITS if model_name == "half_cheetah" else ANYMAL_GAITS
    mirror = model_name != "half_cheetah"
    out, seen = [], set()
    for G in gaits.values():
        ex = as_n_phases(G, n_phases, mirror)
        if not all_expansions and ex:
            P = as_matrix(G)
            tiled = [canonical(np.tile(P, (1, n_phases // P.shape[1])), mirror=mirror)] \
                if n_phases % P.shape[1] == 0 and P.shape[1] < n_phases else []
            ex = [ex[0]] + tiled
        for C in ex:
            k = tuple(C.ravel())
            if k not in seen:
                seen.add(k)
                out.append(C)
    return out


def to_four_phases(G3):
    """A 3-phase gait as 4-phase patterns (one phase repeated), all distinct rotations."""
    G3 = np.asarray(G3, int)
    out, seen = [], set()
    for rep in range(G3.shape[1]):
        cols = []
        for q in range(G3.shape[1]):
            cols.append(G3[:, q])
            if q == rep:
                cols.append(G3[:, q])
        G4 = np.stack(cols, axis=1)
        C = canonical(G4, mirror=True)
        k = tuple(C.ravel())
        if k not in seen:
            seen.add(k)
            out.append(C)
    return out
