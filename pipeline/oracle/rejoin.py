"""When a recovery rejoins the ground truth (thesis ch. 6.2.2: "until the cycle converges back to
the ground-truth trajectory"; our numerical reading): a recovery cycle c rejoins when its executed
terminal CoM position, velocity and footstep are within `rejoin_position` [m], `rejoin_velocity`
[m/s] and `rejoin_position` [m] of the ground truth's cycle c on the same terrain.

numpy only: the rollout worker (pipeline.rhp.rollout) stops a recovery episode with it, and the
augmentation loop (pipeline.oracle.dagger) scores its recoveries with it.
"""
from __future__ import annotations

import numpy as np


def rejoined(row: dict, ref: dict) -> bool:
    """Has recovery cycle `row` (a cycles row) come back to the ground truth (module docstring)?
    `ref`: {"cycles": {cycle: (x_terminal, footstep)} for the row's terrain, "position", "velocity",
    optionally "not_before": no rejoin before this cycle (augment.recover_through_window)}."""
    gt = ref["cycles"].get(int(row["cycle"]), ref["cycles"].get(str(int(row["cycle"]))))
    if gt is None or not row["success"] or int(row["cycle"]) < int(ref.get("not_before", -1)):
        return False
    x, p = np.asarray(row["x_terminal"]), np.asarray(row["footstep"])
    gx, gp = np.asarray(gt[0]), np.asarray(gt[1])
    return bool(np.linalg.norm(x[:3] - gx[:3]) <= ref["position"] and np.linalg.norm(x[3:6] - gx[3:6]) <= ref["velocity"]
                and np.linalg.norm(p - gp) <= ref["position"])
