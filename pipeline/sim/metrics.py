"""Per-episode validation metrics of a simulated plan.

Definitions (all from the simulator's state, world frame):
- fell (the issue's definition, a loss of balance): at any time (a) the pelvis (`base_link`
  origin) is less than `fall_base_height` above the lower sole, or (b) the trunk (`torso_2_link`)
  z axis tilts more than `fall_tilt_deg` from vertical. The episode stops there.
- body contact (recorded apart, the episode goes on): a link other than the two feet touches the
  terrain; the first such contact's time, link, patch and point, and for a leg link whether that
  leg's foot was planned in stance or in swing then ("..., swing leg"). A plan whose execution makes the
  shin graze a neighbouring patch is not executable as planned even when the robot keeps walking.
- CoM tracking: |c_sim(t) - c_plan(t)| over the simulated time (the plan's reference, eq. 7-9
  between knots): RMS and max, m.
- Angular momentum error: |L_sim - L_plan| RMS (kg m^2/s); not tracked by the controller.
- Footstep landing error: |sole position - planned footstep| at each planned touchdown (3-D), m.
- Foot slip: largest horizontal travel of a sole during one of its contact periods (from 50 ms
  after touchdown to lift-off), m.
- Torque: peak |tau_i| / limit_i over the joints (the QP's torques, before the simulator's clip).
- Friction: per foot and sample, the resultant contact force of the simulator's contact points,
  split into normal and tangential parts; the fraction of in-contact samples whose ratio
  |f_t| / f_n exceeds the planner's mu by more than 1 %, and the largest ratio.
- success: not fell, no body contact, CoM RMS <= `com_rms_max`, every step landed and every
  landing error <= `landing_error_max`.
- Footsteps moved by the validator (recorded, not hidden): `landing_margin` (plan.fit_footstep)
  sends a swing sole to the planned footstep moved just inside its landing patch; per episode the
  number of footsteps moved more than 0.1 mm (`footsteps_moved`) and the largest move
  (`footstep_move_max`, m). The landing error is measured against the planned footstep.
- Leg joints at their limits: a leg joint within 0.01 rad of its URDF limit (PyBullet stops it
  there; the QP does not know it). `joint_limit_fraction`: the share of log samples (100 Hz) with
  one, over the last `LIMIT_WINDOW` s before a fall (the whole episode without one);
  `joint_limit_joint`: the joint most often at its limit then.
- fall_cause (ours, an explanation, not a proof): "-" without a fall; "leg-terrain contact" when a
  non-foot link touched the terrain in the last `LIMIT_WINDOW` s before the fall; else "leg joint at
  its limit" when joint_limit_fraction >= `LIMIT_CAUSE_FRACTION`; else "other".
- past the large slope (large terrains): not fell, and the foot that stood on the large patch
  has landed beyond it (steps_landed >= large_step + 3: stepping patch `large_step` is landed by
  the (large_step + 1)-th step, and that foot's next step is the (large_step + 3)-th). A plan that
  ends before it does not count, whatever its falls: this is what a "large slope" label measures.
"""
from __future__ import annotations

from dataclasses import dataclass

import math

import numpy as np


LIMIT_WINDOW = 1.0  # s before a fall
LIMIT_CAUSE_FRACTION = 0.5
FOOTSTEP_MOVE_TOL = 1e-4  # m: a fitted footstep this far from the planned one counts as moved
FALL_CAUSES = ("leg-terrain contact", "leg joint at its limit", "other")  # fall_cause of a fall


def steps_past_large_slope(large_step):
    """Steps an episode must land to get past the large slope (module doc: large_step + 3); a
    number or a pandas column."""
    return large_step + 3


def limit_summary(log: dict) -> tuple[float, str]:
    """(joint_limit_fraction, joint_limit_joint) of a simulated episode's log (module doc)."""
    t, bits = np.asarray(log.get("t", []), float), np.asarray(log.get("at_limit", []), np.int64)
    names = list(log.get("leg_joints", []))
    if not len(bits) or not names:
        return 0.0, ""
    if log.get("fell"):
        keep = t >= float(log["fall_time"]) - LIMIT_WINDOW
        bits = bits[keep] if keep.any() else bits[-1:]
    per_joint = np.array([((bits >> j) & 1).sum() for j in range(len(names))])
    frac = float(np.mean(bits != 0))
    return frac, (names[int(per_joint.argmax())] if per_joint.max() > 0 else "")


def body_contact_detail(link: str, patch_index: int, point, in_contact: tuple[bool, bool]) -> str:
    """The module doc's body-contact record: 'leg_right_4_link on patch 6 at [x, y, z], swing leg'
    (a leg link's foot planned in stance or in swing, from the plan's (left, right) in_contact)."""
    out = f"{link} on patch {patch_index} at {np.round(np.asarray(point, float), 3).tolist()}"
    leg = 0 if link.startswith("leg_left") else 1 if link.startswith("leg_right") else None
    return out if leg is None else out + f", {'stance' if in_contact[leg] else 'swing'} leg"


def fall_cause(fell: bool, last_body_contact_time: float, fall_time: float, joint_limit_fraction: float) -> str:
    """The module doc's fall_cause (last_body_contact_time: NaN without a contact)."""
    if not fell:
        return "-"
    if fall_time - LIMIT_WINDOW <= last_body_contact_time <= fall_time:
        return "leg-terrain contact"
    if joint_limit_fraction >= LIMIT_CAUSE_FRACTION:
        return "leg joint at its limit"
    return "other"


@dataclass
class Thresholds:
    fall_base_height: float = 0.45  # m, pelvis above the lower sole (nominal ~0.75 at CoM 0.75)
    fall_tilt_deg: float = 45.0
    com_rms_max: float = 0.05  # m
    landing_error_max: float = 0.05  # m
    mu: float = 0.3

    def __post_init__(self):
        from pipeline.checks import check_range
        check_range("validate.thresholds.fall_base_height", self.fall_base_height, lo=0.0, hi=2.0)
        check_range("validate.thresholds.fall_tilt_deg", self.fall_tilt_deg, lo=1.0, hi=90.0)
        check_range("validate.thresholds.com_rms_max", self.com_rms_max, lo=1e-4, hi=1.0)
        check_range("validate.thresholds.landing_error_max", self.landing_error_max, lo=1e-4, hi=1.0)
        check_range("validate.thresholds.mu", self.mu, lo=0.01, hi=2.0)


def past_large_slope(fell: bool, steps_landed: int, large_step) -> bool | None:
    """Walked past the large slope (module doc); None on a terrain without one."""
    if large_step is None or (isinstance(large_step, float) and np.isnan(large_step)) or int(large_step) < 0:
        return None
    return bool(not fell and int(steps_landed) >= steps_past_large_slope(int(large_step)))


def fall_reason(base_height: float, tilt_deg: float, th: Thresholds) -> str:
    if base_height < th.fall_base_height:
        return f"pelvis {base_height:.2f} m above the lower sole (< {th.fall_base_height})"
    if tilt_deg > th.fall_tilt_deg:
        return f"trunk tilt {tilt_deg:.0f} deg (> {th.fall_tilt_deg})"
    return ""


def friction_ratio(points) -> tuple[float, float]:
    """(normal force, |tangential| / normal) of the resultant of PyBullet contact points
    (getContactPoints rows: normal on B at 7, normal force 9, lateral friction 10-13).
    Scalar arithmetic: numpy's per-call overhead made it ~0.1 ms for a foot's 4 points."""
    F = [0.0, 0.0, 0.0]
    n = [0.0, 0.0, 0.0]
    for c in points:
        nb, f, f1, d1, f2, d2 = c[7], c[9], c[10], c[11], c[12], c[13]
        for i in range(3):
            # the normal on B points from the terrain (B) to the robot (A): the force on the robot
            F[i] += f * nb[i] + f1 * d1[i] + f2 * d2[i]
            n[i] += f * nb[i]
    norm = math.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
    if norm < 1e-9:
        return 0.0, 0.0
    n = [x / norm for x in n]
    fn = F[0] * n[0] + F[1] * n[1] + F[2] * n[2]
    if fn <= 1e-6:
        return fn, 0.0
    tx, ty, tz = F[0] - fn * n[0], F[1] - fn * n[1], F[2] - fn * n[2]
    return fn, math.sqrt(tx * tx + ty * ty + tz * tz) / fn


def episode_metrics(log: dict, plan, th: Thresholds) -> dict:
    t = np.asarray(log["t"])
    err = np.linalg.norm(np.asarray(log["com"]) - np.asarray(log["com_ref"]), axis=1)
    Lerr = np.linalg.norm(np.asarray(log["L"]) - np.asarray(log["L_ref"]), axis=1)
    landing = np.asarray(log["landing_error"], float)
    ratios = np.asarray(log["friction_ratio"], float)  # in-contact samples only
    fell = bool(log["fell"])
    com_rms = float(np.sqrt(np.mean(err ** 2))) if len(err) else np.nan
    land_max = float(landing.max()) if len(landing) else np.nan
    body = str(log.get("body_contact", ""))
    limit_frac, limit_joint = limit_summary(log)
    fall_t = float(log["fall_time"]) if fell else np.nan
    body_t = float(log["body_contact_time"]) if body else np.nan
    moves = [float(np.linalg.norm(np.asarray(w.p1_target) - np.asarray(w.p1))) for w in plan.swings
             if getattr(w, "p1_target", None) is not None]
    success = bool(not fell and not body and com_rms <= th.com_rms_max
                   and (len(landing) == 0 or land_max <= th.landing_error_max)
                   and len(landing) == len(plan.swings))
    return {
        "success": success,
        "fell": fell,
        "fall_time": fall_t,
        "fall_reason": log["fall_reason"],
        "fall_cause": fall_cause(fell, float(log.get("last_body_contact_time", body_t)), fall_t, limit_frac),
        "joint_limit_fraction": limit_frac,
        "joint_limit_joint": limit_joint,
        "body_contact": bool(body),
        "body_contact_time": body_t,
        "body_contact_detail": body,
        "sim_time": float(t[-1]) if len(t) else 0.0,
        "plan_duration": float(plan.duration),
        "steps_planned": len(plan.swings),
        "steps_landed": int(len(landing)),
        "com_rms": com_rms,
        "com_max": float(err.max()) if len(err) else np.nan,
        "L_rms": float(np.sqrt(np.mean(Lerr ** 2))) if len(Lerr) else np.nan,
        "landing_error_mean": float(landing.mean()) if len(landing) else np.nan,
        "landing_error_max": land_max,
        "slip_max": float(log["slip_max"]),
        "torque_ratio_max": float(log["torque_ratio_max"]),
        "torque_ratio_joint": log["torque_ratio_joint"],
        "friction_violation_fraction": float(np.mean(ratios > th.mu * 1.01)) if len(ratios) else 0.0,
        "friction_ratio_max": float(ratios.max()) if len(ratios) else 0.0,
        "qp_failures": int(log["qp_failures"]),
        "footsteps_moved": int(sum(m > FOOTSTEP_MOVE_TOL for m in moves)),
        "footstep_move_max": float(max(moves)) if moves else 0.0,
    }
