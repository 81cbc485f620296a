"""A planned episode as a time-continuous reference for the whole-body controller.

Built from the rollouts stage's `trajectories.parquet` rows of one episode (pipeline/rhp/rollout.py
TRAJECTORY_SCHEMA): per executed cycle the execution-horizon knots `time`, `com`, `com_vel`, `L`
(K+1, 3), world frame, and per interval and contact slot (L0..L3, R0..R3) `forces_world` and
`contact_patch_index`. Cycles are concatenated in time (each cycle's knot times start at 0;
cycle i+1 starts where cycle i's execution horizon ends).

The CoM reference between knots follows the planner's explicit Euler integration (thesis eq. 7-9:
c_{k+1} = c_k + tau * c_dot_k, c_dot_{k+1} = c_dot_k + tau * c_ddot_k), so the feed-forward CoM
acceleration of interval k is the planner's (sum_i f_i)/m - g from the world-frame forces (with
`force_scale` != 1 the forces are scaled first: a deliberately infeasible plan).

Swing feet (thesis assumption: the swing trajectory is generated after planning) follow quintic
splines from the lift-off position to the planned footstep over an apex `swing_height` above the
higher end (`Swing.pose`), orientation blended from the lift-off patch frame to the landing one.
With `swing_outward` (ours, m; 0 = off) the sole also bows away from the other foot's column,
that far at mid-swing: the swinging shin then passes further from the seam between the left and
right patches, where a tilted neighbour's edge can stand above the swing foot.
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field

import numpy as np

from pipeline.sim.rotations import matrix_to_rotvec, skew
from pipeline.terrain.geometry import Terrain

SIDES = ("L", "R")
SLOTS = {"L": slice(0, 4), "R": slice(4, 8)}
LAG = 0.05  # fraction of the swing spent rising before moving (and after, landing)


@dataclass
class Swing:
    side: str
    t0: float  # lift-off
    t1: float  # touchdown
    p0: np.ndarray  # sole position at lift-off (world)
    p1: np.ndarray  # planned footstep (world)
    R0: np.ndarray  # lift-off patch frame
    R1: np.ndarray  # landing patch frame
    landing_patch: int
    height: float
    p1_target: np.ndarray | None = None  # where the sole is sent (p1 fitted into the patch); None: p1
    outward: float = 0.0  # m, ours: lateral bow away from the other foot's column at mid-swing (+y for L)

    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Sole position and orientation at t. Vertical: quintic up from the lift-off height to an
        apex `height` above the higher of both ends, then quintic down; horizontal: quintic over
        the swing less `LAG` at each end, so the sole rises before it moves and moves before it lands
        (it clears the raised edge of a tilted landing patch instead of stubbing its toe)."""
        p, _, R, _ = self.motion(t)
        return p, R

    def motion(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(position, linear velocity, orientation, angular velocity (world)) of the sole at t: pose(t)
        and its exact time derivative, in scalar arithmetic (the controller calls it every 1 ms; the
        earlier central differences of pose cost 0.2 ms a step)."""
        c = self._consts()
        T = self.t1 - self.t0
        s_raw = (t - self.t0) / T
        s = _unit(s_raw)
        ds = 1.0 / T if 0.0 < s_raw < 1.0 else 0.0
        u_raw = (s - LAG) / (1 - 2 * LAG)
        u = _unit(u_raw)
        du = ds / (1 - 2 * LAG) if 0.0 < u_raw < 1.0 else 0.0
        b, db = _blend(u), _dblend(u) * du
        (x0, y0, z0), (dx, dy), z1, apex = c["p0"], c["d"], c["z1"], c["apex"]
        if s < 0.5:
            z, vz = z0 + (apex - z0) * _blend(2 * s), (apex - z0) * _dblend(2 * s) * 2 * ds
        else:
            z, vz = apex + (z1 - apex) * _blend(2 * s - 1), (z1 - apex) * _dblend(2 * s - 1) * 2 * ds
        y, vy = y0 + dy * b, dy * db
        if self.outward:  # 16 s^2 (1 - s)^2: 0 with zero velocity at lift-off and touchdown, 1 at mid-swing
            w = self.outward * (1.0 if self.side == "L" else -1.0)
            y += w * 16.0 * s * s * (1 - s) * (1 - s)
            vy += w * 32.0 * s * (1 - s) * (1 - 2 * s) * ds
        p = np.array([x0 + dx * b, y, z])
        v = np.array([dx * db, vy, vz])
        if c["angle"] == 0.0:
            return p, v, self.R0.copy(), np.zeros(3)
        prog = 1.5 * b  # slerp fraction R0 -> R1: reached at 2/3 of the horizontal travel, before touchdown
        dprog = 1.5 * db if prog < 1.0 else 0.0
        a = c["angle"] * min(prog, 1.0)
        R = self.R0 + math.sin(a) * c["R0K"] + (1.0 - math.cos(a)) * c["R0K2"]  # R0 exp(a K), Rodrigues
        return p, v, R, c["omega_axis"] * dprog

    def _consts(self) -> dict:
        """Per-swing constants of motion(), computed once (a Swing is not changed after planning)."""
        c = getattr(self, "_c", None)
        if c is None:
            p1 = self.p1 if self.p1_target is None else self.p1_target
            p0 = [float(x) for x in self.p0]
            dR = matrix_to_rotvec(self.R0.T @ self.R1)  # slerp: R0 exp(s log(R0^T R1))
            angle = float(np.linalg.norm(dR))
            c = {"p0": p0, "d": (float(p1[0]) - p0[0], float(p1[1]) - p0[1]), "z1": float(p1[2]),
                 "apex": max(p0[2], float(p1[2])) + self.height, "angle": angle if angle > 1e-12 else 0.0}
            if c["angle"]:
                k = dR / angle
                K = skew(k)
                c.update(R0K=self.R0 @ K, R0K2=self.R0 @ K @ K, omega_axis=self.R0 @ dR)
            self._c = c
        return c


def _unit(x: float) -> float:
    return 0.0 if x < 0.0 else (1.0 if x > 1.0 else x)


def _blend(u: float) -> float:  # quintic 0 -> 1 with zero velocity and acceleration at both ends
    return u * u * u * (10 - 15 * u + 6 * u * u)


def _dblend(u: float) -> float:
    return 30.0 * u * u * (1 - u) * (1 - u)


@dataclass
class Plan:
    time: np.ndarray  # (N+1,) knot times, s
    com: np.ndarray  # (N+1, 3) m, world
    com_vel: np.ndarray  # (N+1, 3)
    com_acc: np.ndarray  # (N, 3) feed-forward per interval (eq. 8)
    L: np.ndarray  # (N+1, 3) centroidal angular momentum, world
    contact: np.ndarray  # (N, 2) bool: foot L, R in contact during interval k
    swings: list[Swing]
    initial_feet: dict  # side -> (position, rotation)
    footsteps: list[tuple[str, np.ndarray, int]] = field(default_factory=list)  # (side, planned pos, patch)
    forces: np.ndarray | None = None  # (N, 8, 3) world contact forces per interval and slot (x force_scale)

    @property
    def duration(self) -> float:
        return float(self.time[-1])

    def interval(self, t: float) -> int:
        """Index k of the interval [time[k], time[k+1]) holding t (clamped to the first / last)."""
        tl = getattr(self, "_tlist", None)
        if tl is None or len(tl) != len(self.time):
            tl = self._tlist = [float(x) for x in self.time]  # bisect on a list: ~20x np.searchsorted's call
        return min(max(bisect.bisect_right(tl, t) - 1, 0), len(tl) - 2)

    def com_ref(self, t: float):
        """(position, velocity, acceleration) of the CoM reference at t (eq. 7-9 between knots)."""
        if t >= self.duration:
            return self.com[-1].copy(), np.zeros(3), np.zeros(3)
        k = self.interval(t)
        dt = t - self._tlist[k]
        tau = self._tlist[k + 1] - self._tlist[k]
        a = self.com_acc[k]
        # position interpolated linearly between knots (explicit Euler moves c with c_dot_k)
        c = self.com[k] + (self.com[k + 1] - self.com[k]) * (dt / tau)
        v = self.com_vel[k] + a * dt
        return c, v, a

    def L_ref(self, t: float) -> np.ndarray:
        """Centroidal angular momentum at t, linear between knots (np.interp's, held at the ends)."""
        if t <= self.time[0]:
            return self.L[0].copy()
        if t >= self.duration:
            return self.L[-1].copy()
        k = self.interval(t)
        w = (t - self.time[k]) / (self.time[k + 1] - self.time[k])
        return self.L[k] + (self.L[k + 1] - self.L[k]) * w

    def swing_at(self, side: str, t: float) -> Swing | None:
        """The swing of foot `side` under way at t (t0 <= t < t1), or None (per-side lists cached)."""
        by = getattr(self, "_by_side", None)
        if by is None:
            by = self._by_side = {s: [w for w in self.swings if w.side == s] for s in SIDES}
        for w in by[side]:
            if w.t0 <= t < w.t1:
                return w
        return None

    def in_contact(self, t: float) -> tuple[bool, bool]:
        if t >= self.duration:
            return True, True
        c = self.contact[self.interval(t)]
        return bool(c[0]), bool(c[1])


def fit_footstep(p: np.ndarray, patch, half_sole=(0.105, 0.065), margin=0.0) -> np.ndarray:
    """The footstep moved (in the patch plane) just enough that the simulated sole, a box of
    half extents `half_sole` facing the patch's t_x, lies `margin` inside the patch's edges.

    Why: the planner's foot is 0.22 x 0.12 m (docs/thesis-reference.md) and may touch a patch edge; the
    URDF's box sole is 0.21 x 0.13 m, so such a sole overhangs the seam onto the neighbouring
    patch, which is often centimetres higher there, and lands on its edge (measured: the
    moderate falls of the first commit). `margin`: one value, or (along t_x, along t_y). Moving
    the foot moves the CoP the plan's forces need relative to the CoM, so margins are kept small:
    1 cm along the patch; 3 cm across it, at the seam between the left and right patches, where a
    tilt raises the neighbouring patch's edge up to 16 cm above the sole and the stance shin
    touches it (docs/history.md, 2026-12-24: real-time closed loop, 23 moderate demo terrains,
    lg-fallback: 22/23 without a fall against 16/23 with 1 cm; the published demo test plans walk
    the same with either). A negative margin disables the fit."""
    mx, my = (margin, margin) if np.isscalar(margin) else margin
    if min(mx, my) < 0:
        return np.asarray(p, float)
    R = patch.rotation
    loc = (patch.vertices - patch.center) @ R
    q = (np.asarray(p, float) - patch.center) @ R
    for i in range(2):
        m = (mx, my)[i]
        lo, hi = loc[:, i].min() + half_sole[i] + m, loc[:, i].max() - half_sole[i] - m
        q[i] = float(np.clip(q[i], lo, hi)) if lo <= hi else 0.5 * (lo + hi)
    q[2] = 0.0
    return patch.center + R @ q


def plan_from_rows(trajs: list[dict], terrain: Terrain, swing_height: float = 0.08, force_scale: float = 1.0,
                   com_offset=(0.0, 0.0, 0.0), landing_margin=-1.0, swing_outward: float = 0.0) -> Plan:
    """Concatenate an episode's executed cycles (`trajectories.parquet` rows) into one Plan.

    Uses the self-describing columns: `mass`, `gravity`, `forces_world` (K, 8, 3) for the
    feed-forward c_ddot = sum f / m - g (eq. 8), `contact_patch_index` (K, 8) for the schedule and
    the lift-off / landing patches, `swing_foot_start`, `stance_foot`, `footstep`.
    force_scale / com_offset perturb the plan (the validator's must-fail checks): the forces are
    scaled before the feed-forward is formed; `com_offset` shifts the CoM reference (world, m)."""
    trajs = sorted(trajs, key=lambda r: int(r["cycle"]))
    T, C, V, A, Ls, act, F = [], [], [], [], [], [], []
    swings, steps = [], []
    t_off = 0.0
    init = {}
    fitted = {}  # side -> the last swing's fitted landing position
    for tr in trajs:
        t = np.asarray(tr["time"], float)
        K = len(t) - 1
        c = np.asarray(tr["com"], float).reshape(K + 1, 3)
        v = np.asarray(tr["com_vel"], float).reshape(K + 1, 3)
        L = np.asarray(tr["L"], float).reshape(K + 1, 3)
        fw = np.asarray(tr["forces_world"], float).reshape(K, 8, 3)
        pidx = np.asarray(tr["contact_patch_index"], int).reshape(K, 8)
        g = np.array([0.0, 0.0, -float(tr["gravity"])])
        acc = force_scale * fw.sum(axis=1) / float(tr["mass"]) + g  # eq. 8
        feet = np.column_stack([(pidx[:, SLOTS[s]] >= 0).any(axis=1) for s in SIDES])
        side = tr["swing_side"]
        stance = "R" if side == "L" else "L"
        j = SIDES.index(side)

        def patch_of(k, s):
            idx = pidx[k, SLOTS[s]]
            return int(idx[idx >= 0][0])

        if not init:  # both feet are down at the first knot of the first cycle
            init = {side: (np.asarray(tr["swing_foot_start"], float), terrain.patches[patch_of(0, side)].rotation),
                    stance: (np.asarray(tr["stance_foot"], float), terrain.patches[patch_of(0, stance)].rotation)}
        start = 0 if not T else 1  # the first knot repeats the previous cycle's last one
        T.append(t[start:] + t_off)
        C.append(c[start:])
        V.append(v[start:])
        Ls.append(L[start:])
        A.append(acc)
        F.append(force_scale * fw)
        act.append(feet)
        off = ~feet[:, j]
        landing = patch_of(K - 1, side)
        if off.any():
            k0, k1 = int(np.argmax(off)), int(len(off) - np.argmax(off[::-1]))
            p0 = fitted.get(side, np.asarray(tr["swing_foot_start"], float))  # where the sole stands
            target = fit_footstep(tr["footstep"], terrain.patches[landing], margin=landing_margin)
            fitted[side] = target
            swings.append(Swing(side=side, t0=t_off + t[k0], t1=t_off + t[k1],
                                p0=p0, p1=np.asarray(tr["footstep"], float),
                                R0=terrain.patches[patch_of(0, side)].rotation,
                                R1=terrain.patches[landing].rotation, landing_patch=landing, height=swing_height,
                                p1_target=target, outward=swing_outward))
        steps.append((side, np.asarray(tr["footstep"], float), landing))
        t_off += t[-1]
    com = np.vstack(C) + np.asarray(com_offset, float)
    return Plan(time=np.concatenate(T), com=com, com_vel=np.vstack(V), com_acc=np.vstack(A),
                L=np.vstack(Ls), contact=np.vstack(act), swings=swings, initial_feet=init, footsteps=steps,
                forces=np.concatenate(F))
