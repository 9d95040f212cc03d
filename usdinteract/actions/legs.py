"""Feet on given ground targets: two-bone leg IK on a clip's local rotations.

Used by synthesised units (graph completion) so that a foot planted in the
source frames stays where it was planted while the body blends between poses.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from ..motion.fk import forward_kinematics
from ..motion.ik import two_bone_ik
from ..motion.skeleton import Skeleton


def _arc(a: np.ndarray, b: np.ndarray) -> Rotation:
    """Shortest-arc rotations (F,) taking directions ``a`` onto ``b``."""
    a = a / np.maximum(np.linalg.norm(a, axis=-1, keepdims=True), 1e-12)
    b = b / np.maximum(np.linalg.norm(b, axis=-1, keepdims=True), 1e-12)
    axis = np.cross(a, b)
    s = np.linalg.norm(axis, axis=-1)
    c = np.clip(np.sum(a * b, axis=-1), -1.0, 1.0)
    angle = np.arctan2(s, c)
    axis = axis / np.maximum(s, 1e-12)[:, None]
    return Rotation.from_rotvec(axis * angle[:, None])


def leg_chain(skeleton: Skeleton, side: str) -> tuple[int, int, int] | None:
    """(hip, knee, foot) joint indices of one side ("l" or "r"), None when the roles are missing."""
    r = skeleton.roles
    try:
        hip, knee, foot = r[f"{side}_hip"], r[f"{side}_knee"], r[f"{side}_foot"]
    except KeyError:
        return None
    # the local rotations below assume a plain chain
    if skeleton.parents[knee] != hip or skeleton.parents[foot] != knee:
        return None
    return hip, knee, foot


def pin_feet(skeleton: Skeleton, rotations: np.ndarray, translations: np.ndarray,
             targets: dict[str, np.ndarray]) -> np.ndarray:
    """Local rotations (F, J, 4) with each side's foot joint moved onto ``targets[side]`` (F, 3).

    The thigh and shin turn by the least rotation that brings the knee to the
    two-bone solution (bending toward where the knee already points); the foot
    keeps its world orientation. Sides without leg roles are left as they are.
    """
    rot = np.array(rotations, dtype=np.float64)
    for side, target in targets.items():
        chain = leg_chain(skeleton, side)
        if chain is None:
            continue
        hip, knee, foot = chain
        gq, gp = forward_kinematics(skeleton, rot, translations)
        h, k, f = gp[:, hip], gp[:, knee], gp[:, foot]
        upper = float(np.linalg.norm(translations[0, knee]))
        lower = float(np.linalg.norm(translations[0, foot]))
        pole = k - 0.5 * (h + f)
        _, _, new_k, new_f = two_bone_ik(h, target, pole, upper, lower)
        thigh_w = Rotation.from_quat(gq[:, hip])
        shin_w = Rotation.from_quat(gq[:, knee])
        foot_w = Rotation.from_quat(gq[:, foot])
        r1 = _arc(k - h, new_k - h)
        shin_dir = r1.apply(f - k)
        r2 = _arc(shin_dir, new_f - new_k)
        thigh_new = r1 * thigh_w
        shin_new = r2 * r1 * shin_w
        parent = skeleton.parents[hip]
        parent_w = Rotation.from_quat(gq[:, parent]) if parent >= 0 else Rotation.identity(len(h))
        rot[:, hip] = (parent_w.inv() * thigh_new).as_quat()
        rot[:, knee] = (thigh_new.inv() * shin_new).as_quat()
        rot[:, foot] = (shin_new.inv() * foot_w).as_quat()
    return rot
