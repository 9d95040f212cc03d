"""Rest-pose alignment: the target's rest pose turned and swung so its bones point as the source's do.

Rigs disagree on the rest pose (T-pose, A-pose, arms down) and on joint
frames (DCC rigs orient each joint along its bone, mocap skeletons keep the
world axes). Both are absorbed here, once per pair of skeletons: the target's
rest is turned to face where the source's faces, then each mapped joint is
swung (shortest arc, twist kept) so that its bone - to the next mapped joint
down the chain - points along the source's bone. The constant world offset
``inv(source rest) * aligned target rest`` per mapped joint is what the
transfer applies to every frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..motion.fk import forward_kinematics
from ..motion.quat import qmul
from ..motion.skeleton import Skeleton
from .mapping import JointMap
from .reach import qinv, swing_quaternions

# role -> the roles its bone aims at, first present wins (the next joint down the chain)
_AIM = {
    "spine": ("chest", "neck", "head"), "chest": ("neck", "head"), "neck": ("head",),
    "l_shoulder": ("l_elbow",), "l_elbow": ("l_hand",), "r_shoulder": ("r_elbow",), "r_elbow": ("r_hand",),
    "l_clavicle": ("l_shoulder",), "r_clavicle": ("r_shoulder",),
    "l_hip": ("l_knee",), "l_knee": ("l_foot",), "l_foot": ("l_toe",),
    "r_hip": ("r_knee",), "r_knee": ("r_foot",), "r_foot": ("r_toe",),
}


@dataclass
class RestAlignment:
    """The target's aligned rest and the per-role world offsets the transfer applies.

    ``rest_rotations`` (J, 4) are the target's local rotations in the aligned
    rest (unmapped joints keep their own rest rotation relative to the parent),
    ``offsets`` role -> quaternion ``inv(source rest world) * target aligned
    world``, ``leg_scale`` the target's hips height over its feet divided by
    the source's (in the aligned rests, legs straight down), ``body_scale``
    the same for the head (the body's size: torso capsule, reach),
    ``torso_scale`` the hips-to-neck length over the source's.
    """

    rest_rotations: np.ndarray
    offsets: dict[str, np.ndarray]
    leg_scale: float
    facing: np.ndarray  # (4,) the turn that made the target's rest face as the source's
    body_scale: float = 1.0  # standing height (head over feet) of the target over the source's
    torso_scale: float = 1.0  # hips-to-neck length of the target over the source's


def _frame(sk: Skeleton, pos: np.ndarray) -> np.ndarray:
    """(3, 3) columns (left, up, forward) of a rest pose: up hips -> head, left from hips and shoulders."""
    r = sk.roles
    up = pos[r["head"]] - pos[r["hips"]]
    across = (pos[r["l_hip"]] - pos[r["r_hip"]]) + (pos[r["l_shoulder"]] - pos[r["r_shoulder"]])
    y = up / max(np.linalg.norm(up), 1e-12)
    x = across - np.dot(across, y) * y
    x = x / max(np.linalg.norm(x), 1e-12)
    return np.stack([x, y, np.cross(x, y)], axis=-1)


def _is_below(sk: Skeleton, a: int, b: int) -> bool:
    j = int(sk.parents[b])
    while j >= 0:
        if j == a:
            return True
        j = int(sk.parents[j])
    return False


def _hips_height(sk: Skeleton, pos: np.ndarray) -> float:
    r = sk.roles
    return float(pos[r["hips"], 1] - min(pos[r["l_foot"], 1], pos[r["r_foot"], 1]))


def _standing_height(sk: Skeleton, pos: np.ndarray) -> float:
    r = sk.roles
    return float(pos[r["head"], 1] - min(pos[r["l_foot"], 1], pos[r["r_foot"], 1]))


def _torso_length(sk: Skeleton, pos: np.ndarray) -> float:
    r = sk.roles
    return float(np.linalg.norm(pos[r["neck" if "neck" in r else "head"]] - pos[r["hips"]]))


def align_rest(jm: JointMap) -> RestAlignment:
    """Align ``jm.target``'s rest pose to ``jm.source``'s (see the module notes)."""
    src, tgt = jm.source, jm.target
    sq, sp = forward_kinematics(src, src.rest_rotations[None], src.rest_translations[None])
    sq, sp = sq[0], sp[0]
    rot = np.array(tgt.rest_rotations, dtype=np.float64)
    trans = np.array(tgt.rest_translations, dtype=np.float64)
    _, tp = forward_kinematics(tgt, rot[None], trans[None])
    turn = Rotation.from_matrix(_frame(src, sp) @ _frame(tgt, tp[0]).T)
    roots = np.nonzero(tgt.parents < 0)[0]
    rot[roots] = (turn * Rotation.from_quat(rot[roots])).as_quat()
    trans[roots] = turn.apply(trans[roots])
    for role, (s, t) in jm.roles.items():
        aim = next((a for a in _AIM.get(role, ()) if a in jm.roles and _is_below(tgt, t, jm.roles[a][1])), None)
        if aim is None:
            continue
        s2, t2 = jm.roles[aim]
        wq, wp = forward_kinematics(tgt, rot[None], trans[None])
        swing = swing_quaternions(wp[0, t2] - wp[0, t], sp[s2] - sp[s])
        world = qmul(swing, wq[0, t])
        p = int(tgt.parents[t])
        rot[t] = world if p < 0 else qmul(qinv(wq[0, p]), world)
    wq, wp = forward_kinematics(tgt, rot[None], trans[None])
    offsets = {role: qmul(qinv(sq[s]), wq[0, t]) for role, (s, t) in jm.roles.items()}
    leg = _hips_height(tgt, wp[0]) / max(_hips_height(src, sp), 1e-9)
    body = _standing_height(tgt, wp[0]) / max(_standing_height(src, sp), 1e-9)
    torso = _torso_length(tgt, wp[0]) / max(_torso_length(src, sp), 1e-9)
    return RestAlignment(rot, offsets, float(leg), turn.as_quat(), float(body), float(torso))


__all__ = ["RestAlignment", "align_rest"]
