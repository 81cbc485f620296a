"""PyBullet <-> pinocchio state conversion for a floating-base robot.

PyBullet reports the base pose at the base link's centre of mass (its inertial frame), with the
linear velocity of that point and the angular velocity in the world frame; pinocchio (placo) wants
the base link *origin* pose and the free-flyer velocity in the base's local frame. Joints are
mapped by name.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from pipeline.sim.rotations import quat_conj


@dataclass
class JointMap:
    names: list[str]  # actuated joints, in placo's q order
    bullet: np.ndarray  # PyBullet joint index per name
    q_idx: np.ndarray  # index in placo's q
    v_idx: np.ndarray  # index in placo's qd / tau
    inertial_pos: np.ndarray  # base link CoM in the base link frame
    inertial_quat: np.ndarray  # x, y, z, w

    def __post_init__(self):
        self.bullet_list = [int(j) for j in self.bullet]
        self.inertial_conj = tuple(float(v) for v in quat_conj(self.inertial_quat))
        self.inertial_pos_tuple = tuple(float(v) for v in self.inertial_pos)
        n = len(self.names)  # every actuated joint, in placo's order after the free flyer
        self.contiguous = (np.array_equal(self.q_idx, np.arange(7, 7 + n))
                           and np.array_equal(self.v_idx, np.arange(6, 6 + n)))


def build_joint_map(pb, cid: int, rid: int, robot) -> JointMap:
    by_name = {}
    for j in range(pb.getNumJoints(rid, physicsClientId=cid)):
        info = pb.getJointInfo(rid, j, physicsClientId=cid)
        if info[2] == pb.JOINT_REVOLUTE or info[2] == pb.JOINT_PRISMATIC:
            by_name[info[1].decode()] = j
    names = [n for n in robot.joint_names() if n in by_name]
    missing = [n for n in robot.joint_names() if n not in by_name]
    if missing:
        raise ValueError(f"joints of the model missing in PyBullet: {missing}")
    dyn = pb.getDynamicsInfo(rid, -1, physicsClientId=cid)
    return JointMap(names=names, bullet=np.array([by_name[n] for n in names]),
                    q_idx=np.array([robot.get_joint_offset(n) for n in names]),
                    v_idx=np.array([robot.get_joint_v_offset(n) for n in names]),
                    inertial_pos=np.asarray(dyn[3], float), inertial_quat=np.asarray(dyn[4], float))


def read_state(pb, cid: int, rid: int, jm: JointMap, nq: int, nv: int) -> tuple[np.ndarray, np.ndarray]:
    """(q, qd) in pinocchio's convention from the simulator. Scalar arithmetic: it runs every
    control step, and numpy's per-call overhead on 3- and 4-vectors made it 0.12 ms."""
    (px, py, pz), (cx, cy, cz, cw) = pb.getBasePositionAndOrientation(rid, physicsClientId=cid)
    (vx, vy, vz), (wx, wy, wz) = pb.getBaseVelocity(rid, physicsClientId=cid)
    ix, iy, iz, iw = jm.inertial_conj  # base link frame = CoM frame * inertial^-1
    x = cw * ix + cx * iw + cy * iz - cz * iy
    y = cw * iy - cx * iz + cy * iw + cz * ix
    z = cw * iz + cx * iy - cy * ix + cz * iw
    w = cw * iw - cx * ix - cy * iy - cz * iz
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if w < 0:  # the same sign convention as scipy's as_quat (w >= 0)
        n = -n
    x, y, z, w = x / n, y / n, z / n, w / n
    r00, r01, r02 = 1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)
    r10, r11, r12 = 2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)
    r20, r21, r22 = 2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)
    ox, oy, oz = jm.inertial_pos_tuple
    rx, ry, rz = r00 * ox + r01 * oy + r02 * oz, r10 * ox + r11 * oy + r12 * oz, r20 * ox + r21 * oy + r22 * oz
    ux, uy, uz = vx - (wy * rz - wz * ry), vy - (wz * rx - wx * rz), vz - (wx * ry - wy * rx)  # v - w x r
    js = pb.getJointStates(rid, jm.bullet_list, physicsClientId=cid)
    q = np.empty(nq)
    qd = np.empty(nv)
    q[:7] = (px - rx, py - ry, pz - rz, x, y, z, w)  # link origin = CoM - R r
    qd[:6] = (r00 * ux + r10 * uy + r20 * uz, r01 * ux + r11 * uy + r21 * uz, r02 * ux + r12 * uy + r22 * uz,
              r00 * wx + r10 * wy + r20 * wz, r01 * wx + r11 * wy + r21 * wz, r02 * wx + r12 * wy + r22 * wz)  # R^T v, R^T w
    if jm.contiguous:
        q[7:] = [st[0] for st in js]
        qd[6:] = [st[1] for st in js]
    else:
        q[jm.q_idx] = [st[0] for st in js]
        qd[jm.v_idx] = [st[1] for st in js]
    return q, qd


def write_state(pb, cid: int, rid: int, jm: JointMap, q: np.ndarray, qd: np.ndarray | None = None) -> None:
    """Reset the simulator to (q, qd) (pinocchio convention)."""
    R_link = Rotation.from_quat(q[3:7])
    com_pos = q[:3] + R_link.apply(jm.inertial_pos)
    com_quat = (R_link * Rotation.from_quat(jm.inertial_quat)).as_quat()
    pb.resetBasePositionAndOrientation(rid, com_pos.tolist(), com_quat.tolist(), physicsClientId=cid)
    qd = np.zeros(6 + len(jm.names)) if qd is None else qd
    Rm = R_link.as_matrix()
    w = Rm @ qd[3:6]
    v_com = Rm @ qd[:3] + np.cross(w, R_link.apply(jm.inertial_pos))
    pb.resetBaseVelocity(rid, v_com.tolist(), w.tolist(), physicsClientId=cid)
    for k, j in enumerate(jm.bullet):
        pb.resetJointState(rid, int(j), float(q[jm.q_idx[k]]), float(qd[jm.v_idx[k]]), physicsClientId=cid)
