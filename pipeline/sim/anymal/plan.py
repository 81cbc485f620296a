"""Tracked reference for N gait cycles from one periodic single-rigid-body plan (thesis ch. 9, eq. 30-38).

Input: a periodic fixed-gait TO solution (`GaitSelection.trajectory` or `fixed_gait_to(...)
.trajectory`, pipeline.formulations.gait) and its gait pattern (legs LF, LH, RF, RH x
phases, 1 = contact).

Frames and units of the plan (checked in pipeline/formulations/gait/):
- World frame: x forward, z up; the slope of angle gamma is a rotation about y through the
  origin, tangent t = (cos g, 0, sin g), normal n = (-sin g, 0, cos g); the clearance of a point
  is n . p (0 on the ground).
- `c` (N+1, 3): the single rigid body's CoM = the whole robot's CoM (m, world); `c_dot` (m/s).
- `Theta` (N+1, 3): ZYX Euler angles (roll, pitch, yaw) of the base, R = Rz Ry Rx (base to
  world), aligned with the slope at pitch = -gamma; `Theta_dot` their rates (rad/s; not the
  angular velocity: omega_body = E(Theta) Theta_dot, `body_rate`).
- `p` (N+1, 4, 3): foot points on the ground (n . p = 0 in stance), m, world; `f` (N, 4, 3):
  contact forces on the robot, N, world, held constant over knot interval k (explicit Euler).
- `t` (N+1,): knot times (s), variable steps h_q = T s_q / N_k (eq. 30c); the cycle is periodic
  up to a shift of v T along t (eq. 31).
Sim conventions (ours): the URDF foot frame `*_FOOT` lies 7.75 mm above the contact point of its
collision sphere (r 0.031 m, centre 0.02325 m above the frame), so every foot target and the CoM
reference are raised by that much along n (the plan's foot point is the sphere's contact point). Cycle j of the reference is cycle 0 shifted by j v T along t.
Swing feet (thesis assumption: swing generated after planning) follow a cubic-smoothstep path
from the lift-off foothold to the next touchdown foothold plus a bump of `swing_height` along n.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from pipeline.formulations.gait import body_rate, rotation, terrain_frame
from pipeline.robots.quadruped import FOOT_RADIUS, LEGS


def _np(v):
    return np.asarray(v, dtype=float)


@dataclass
class Swing:
    leg: int
    t0: float  # lift-off (s)
    t1: float  # touchdown (s)
    p0: np.ndarray  # lift-off foothold (plan frame: on the ground)
    p1: np.ndarray  # touchdown foothold


@dataclass
class GaitPlan:
    """The reference over `n_cycles` cycles (all world frame, see the module docstring)."""

    v: float
    T: float
    slope_rad: float
    n_cycles: int
    gait_pattern: np.ndarray  # (4, N_ph)
    phase_durations: np.ndarray  # (N_ph,) s
    mass: float
    t: np.ndarray  # (K+1,) knot times of cycle 0
    c: np.ndarray  # (K+1, 3)
    c_dot: np.ndarray
    Theta: np.ndarray
    Theta_dot: np.ndarray
    p: np.ndarray  # (K+1, 4, 3)
    f: np.ndarray  # (K, 4, 3), after force_scale
    swing_height: float = 0.08
    force_scale: float = 1.0
    swings: list = field(default_factory=list)
    stances: list = field(default_factory=list)  # per leg: list of (t0, t1, foothold)

    @property
    def duration(self) -> float:
        return self.n_cycles * self.T

    @property
    def normal(self) -> np.ndarray:
        return terrain_frame(self.slope_rad, 3, np)[1]

    @property
    def tangent(self) -> np.ndarray:
        return terrain_frame(self.slope_rad, 3, np)[0][0]

    @property
    def lift(self) -> np.ndarray:
        return FOOT_RADIUS * self.normal

    @property
    def shift(self) -> np.ndarray:
        return self.v * self.T * self.tangent

    def _cycle(self, t: float) -> tuple[int, float, int]:
        """(cycle index, time in the cycle, knot interval k) of time t (clamped to the plan)."""
        t = min(max(t, 0.0), self.duration - 1e-12)
        j = int(t // self.T)
        tau = t - j * self.T
        k = int(np.clip(np.searchsorted(self.t, tau, side="right") - 1, 0, len(self.t) - 2))
        return j, tau, k

    def base_ref(self, t: float):
        """(CoM position, velocity, acceleration feed-forward) at t; acc = sum f / m + g (eq. 32a)."""
        j, tau, k = self._cycle(t)
        s = (tau - self.t[k]) / max(self.t[k + 1] - self.t[k], 1e-12)
        c = (1 - s) * self.c[k] + s * self.c[k + 1] + j * self.shift + self.lift
        v = (1 - s) * self.c_dot[k] + s * self.c_dot[k + 1]
        a = self.f[k].sum(axis=0) / self.mass + np.array([0.0, 0.0, -9.80665])
        return c, v, a

    def force_sum(self, t: float) -> np.ndarray:
        """sum_l f_l of the plan (world, N) on the knot interval of t."""
        _, _, k = self._cycle(t)
        return self.f[k].sum(axis=0)

    def orientation_ref(self, t: float):
        """(R base->world, omega world, omega_dot world) at t, from Theta (ZYX) and its rates."""
        j, tau, k = self._cycle(t)
        s = (tau - self.t[k]) / max(self.t[k + 1] - self.t[k], 1e-12)
        th = (1 - s) * self.Theta[k] + s * self.Theta[k + 1]
        thd = (1 - s) * self.Theta_dot[k] + s * self.Theta_dot[k + 1]
        R = rotation(th, 3, np)
        w = R @ body_rate(th, thd, 3, np)
        R1 = rotation(self.Theta[k + 1], 3, np)
        R0 = rotation(self.Theta[k], 3, np)
        w1 = R1 @ body_rate(self.Theta[k + 1], self.Theta_dot[k + 1], 3, np)
        w0 = R0 @ body_rate(self.Theta[k], self.Theta_dot[k], 3, np)
        wd = (w1 - w0) / max(self.t[k + 1] - self.t[k], 1e-12)
        return R, w, wd

    def in_contact(self, t: float) -> np.ndarray:
        _, tau, _ = self._cycle(t)
        q = phase_of(tau, self.phase_durations)
        return self.gait_pattern[:, q].astype(bool)

    def swing_of(self, leg: int, t: float):
        for w in self.swings:
            if w.leg == leg and w.t0 <= t < w.t1:
                return w
        return None

    def foothold(self, leg: int, t: float) -> np.ndarray | None:
        """The planned foothold of a stance leg at t (plan frame, on the ground)."""
        for t0, t1, p in self.stances[leg]:
            if t0 - 1e-9 <= t < t1 + 1e-9:
                return p
        return None

    def foot_ref(self, leg: int, t: float, acc: bool = False):
        """(position, velocity[, acceleration]) of the foot frame at t: foothold or swing spline."""
        w = self.swing_of(leg, t)
        if w is None:
            p = self.foothold(leg, t)
            if p is None:  # outside every listed period (never inside the plan)
                p = self.p[0, leg]
            return (p + self.lift, np.zeros(3)) + ((np.zeros(3),) if acc else ())
        return swing_point(w, t, self.normal, self.swing_height, self.lift, acc)

    def scaled(self, force_scale: float) -> "GaitPlan":
        """The same plan with its forces scaled (the validator's must-fail copy)."""
        from dataclasses import replace

        return replace(self, f=self.f * force_scale, force_scale=self.force_scale * force_scale)


def phase_of(tau: float, durations) -> int:
    ends = np.cumsum(durations)
    return int(min(np.searchsorted(ends, tau, side="right"), len(durations) - 1))


def swing_point(w: Swing, t: float, normal, height: float, lift, acc: bool = False):
    """Cubic smoothstep between the footholds, plus a bump height * 16 s^2 (1-s)^2 along n:
    (position, velocity[, acceleration])."""
    Tsw = max(w.t1 - w.t0, 1e-6)
    s = float(np.clip((t - w.t0) / Tsw, 0.0, 1.0))
    b, db, ddb = 3 * s ** 2 - 2 * s ** 3, (6 * s - 6 * s ** 2) / Tsw, (6 - 12 * s) / Tsw ** 2
    h = 16 * s ** 2 * (1 - s) ** 2
    dh = 16 * (2 * s - 6 * s ** 2 + 4 * s ** 3) / Tsw
    ddh = 16 * (2 - 12 * s + 12 * s ** 2) / Tsw ** 2
    d = w.p1 - w.p0
    p = w.p0 + b * d + height * h * normal + lift
    v = db * d + height * dh * normal
    if acc:
        return p, v, ddb * d + height * ddh * normal
    return p, v


def _contact_periods(G: np.ndarray, durations: np.ndarray, leg: int) -> list[tuple[float, float, int]]:
    """Contact periods of one leg in cycle 0 as (t0, t1, first phase), merged across phases,
    a period running over the cycle end is merged with the one at the start (t1 > T)."""
    T = float(np.sum(durations))
    starts = np.r_[0.0, np.cumsum(durations)[:-1]]
    out = []
    q = 0
    n = G.shape[1]
    while q < n:
        if G[leg, q]:
            q0 = q
            while q < n and G[leg, q]:
                q += 1
            out.append([starts[q0], starts[q0] + durations[q0:q].sum(), q0])
        else:
            q += 1
    if len(out) > 1 and out[0][0] == 0.0 and abs(out[-1][1] - T) < 1e-9:  # wraps around
        first = out.pop(0)
        out[-1][1] = T + first[1]
    return [tuple(o) for o in out]


def gait_plan(traj: dict, gait_pattern, v: float, T: float, slope_rad: float, mass: float,
              n_cycles: int = 2, swing_height: float = 0.08, force_scale: float = 1.0) -> GaitPlan:
    """Build the N-cycle reference (footholds of every contact period, swings between them)."""
    G = np.asarray(gait_pattern, int)
    durations = _np(traj["phase_durations"])
    tk = _np(traj["t"]) if "t" in traj else np.r_[0.0, np.cumsum(np.repeat(durations / (len(traj["f"]) // G.shape[1]),
                                                                          len(traj["f"]) // G.shape[1]))]
    plan = GaitPlan(v=float(v), T=float(T), slope_rad=float(slope_rad), n_cycles=int(n_cycles), gait_pattern=G,
                    phase_durations=durations, mass=float(mass), t=tk, c=_np(traj["c"]), c_dot=_np(traj["c_dot"]),
                    Theta=_np(traj["Theta"]), Theta_dot=_np(traj["Theta_dot"]), p=_np(traj["p"]),
                    f=_np(traj["f"]) * force_scale, swing_height=swing_height, force_scale=force_scale)
    if abs(float(durations.sum()) - T) > 1e-6:
        raise ValueError(f"plan phase durations sum to {durations.sum():.6f} s, the task's T is {T} s")
    shift = plan.shift
    stances, swings = [], []
    for leg in range(G.shape[0]):
        periods = _contact_periods(G, durations, leg)
        legs_st = []
        if not periods:
            raise ValueError(f"leg {LEGS[leg]} never touches the ground in the gait pattern")
        # one cycle before the plan (for a swing running over t = 0) to one after
        for j in range(-1, n_cycles + 1):
            for t0, t1, q0 in periods:
                k0 = int(np.searchsorted(tk, t0 - 1e-9))  # first knot of the period
                legs_st.append((t0 + j * T, t1 + j * T, plan.p[k0, leg] + j * shift))
        legs_st.sort(key=lambda x: x[0])
        for a, b in zip(legs_st[:-1], legs_st[1:]):
            if b[0] > a[1] + 1e-9:
                swings.append(Swing(leg=leg, t0=a[1], t1=b[0], p0=a[2].copy(), p1=b[2].copy()))
        stances.append(legs_st)
    plan.stances = stances
    plan.swings = [w for w in swings if w.t1 > 0.0 and w.t0 < plan.duration]
    return plan


def plan_from_selection(sel, mass: float, n_cycles: int = 2, swing_height: float = 0.08) -> GaitPlan:
    """The reference of a `GaitSelection` (pipeline.planner.gait)."""
    return gait_plan(sel.trajectory, sel.gait_pattern, sel.v, sel.T, math.radians(sel.slope_deg), mass,
                     n_cycles=n_cycles, swing_height=swing_height)


def nominal_trot(model, v: float, T: float, slope_rad: float = 0.0, swing_fraction: float = 0.25,
                 n_cycles: int = 2, swing_height: float = 0.05, knots_per_phase: int = 10) -> GaitPlan:
    """A synthetic walking trot (ours, NOT a plan: the controller check of validate-gait): CoM at
    the model's nominal height above the slope moving at v along it, each foothold the nominal
    foot position under the CoM at mid-stance (on a slope: shifted downhill by h tan(gamma)), phases (0.5 - s, s, 0.5 - s, s) T with the
    diagonal pairs swinging in turn, forces mg shared by the stance feet (no moments)."""
    G = np.array([[1, 1, 1, 0], [1, 0, 1, 1], [1, 0, 1, 1], [1, 1, 1, 0]])
    d = np.array([0.5 - swing_fraction, swing_fraction, 0.5 - swing_fraction, swing_fraction]) * T
    Nk = knots_per_phase
    N = 4 * Nk
    t = np.r_[0.0, np.cumsum(np.repeat(d / Nk, Nk))]
    tv, n = terrain_frame(slope_rad, 3, np)
    tan = tv[0]
    h = float(-np.mean(model.nominal_feet[:, 2]))
    R = rotation([0.0, -slope_rad, 0.0], 3, np)
    c = (v * t)[:, None] * tan + h * n
    # relative to the CoM; on a slope shifted downhill by h tan(gamma) so that the foot centroid is
    # under the CoM along gravity (else a diagonal support line does not carry the CoM)
    feet = np.array([R @ np.r_[model.nominal_feet[l, :2], -h] - h * np.tan(slope_rad) * tan for l in range(4)])
    p = np.zeros((N + 1, 4, 3))
    for l in range(4):
        for t0, t1, _ in _contact_periods(G, d, l):
            mid = 0.5 * (t0 + t1)
            hold = v * mid * tan + h * n + feet[l]
            for k in range(N + 1):
                if t0 - 1e-9 <= t[k] <= t1 + 1e-9:
                    p[k, l] = hold
                elif t0 - 1e-9 <= t[k] + T <= t1 + 1e-9:
                    p[k, l] = hold - v * T * tan
    f = np.zeros((N, 4, 3))
    for k in range(N):
        st = G[:, k // Nk] == 1
        f[k, st] = model.mass * model.g / st.sum() * np.array([0.0, 0.0, 1.0])
    traj = dict(c=c, c_dot=np.tile(v * tan, (N + 1, 1)), Theta=np.tile([0.0, -slope_rad, 0.0], (N + 1, 1)),
                Theta_dot=np.zeros((N + 1, 3)), p=p, f=f, phase_durations=d, t=t)
    return gait_plan(traj, G, v, T, slope_rad, model.mass, n_cycles=n_cycles, swing_height=swing_height)
