"""PyBullet <-> pinocchio state conversion for a floating-base robot.

PyBullet reports the base pose at the base link's centre of mass (its inertial frame), with the
linear velocity of that point and the angular velocity in the world frame; pinocchio (placo) wants
the base link *origin* pose and the free-flyer velocity in the base's local frame. Joints are
mapped by name.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from pipeline.sim.rotations import quat_conj, quat_mul, quat_to_matrix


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
    """(q, qd) in pinocchio's convention from the simulator."""
    com_pos, com_quat = pb.getBasePositionAndOrientation(rid, physicsClientId=cid)
    v_com, w = pb.getBaseVelocity(rid, physicsClientId=cid)
    q_link = quat_mul(com_quat, quat_conj(jm.inertial_quat))  # base link frame = CoM frame * inertial^-1
    q_link = q_link / np.linalg.norm(q_link)
    if q_link[3] < 0:  # the same sign convention as scipy's as_quat (w >= 0)
        q_link = -q_link
    Rm = quat_to_matrix(q_link)
    r = Rm @ jm.inertial_pos  # link origin -> CoM, world frame
    origin = np.asarray(com_pos) - r
    w = np.asarray(w)
    v_origin = np.asarray(v_com) - np.array([w[1] * r[2] - w[2] * r[1], w[2] * r[0] - w[0] * r[2],
                                             w[0] * r[1] - w[1] * r[0]])  # v - w x r (np.cross is slow on 3-vectors)
    q = np.zeros(nq)
    qd = np.zeros(nv)
    q[:3], q[3:7] = origin, q_link
    qd[:3], qd[3:6] = Rm.T @ v_origin, Rm.T @ w
    js = pb.getJointStates(rid, jm.bullet_list, physicsClientId=cid)
    q[jm.q_idx] = [s[0] for s in js]
    qd[jm.v_idx] = [s[1] for s in js]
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
