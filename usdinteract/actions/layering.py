"""Partial-body layering: the legs of one unit under the upper body of a held pose.

A boxer's guard has no steps in the data, but the library walks and steps
back in another stance: :func:`layered_clip` keeps the walking unit's root,
hips and legs and puts the held pose's spine, arms and head on top of them
(body parts by skeleton roles), entered from and left into the held frame by
short blends, so a fighter in guard can close in and back off.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from ..motion.clip import MotionClip, yaw_rotation
from ..motion.skeleton import Skeleton


def upper_body(skeleton: Skeleton) -> np.ndarray:
    """Joints (indices) of the spine's subtree: everything above the hips but the legs."""
    spine = skeleton.roles.get("spine")
    if spine is None:
        return np.zeros(0, np.int64)
    inside = np.zeros(skeleton.num_joints, bool)
    inside[spine] = True
    # parents come before children in joint order
    for j in range(skeleton.num_joints):
        p = skeleton.parents[j]
        if p >= 0 and inside[p]:
            inside[j] = True
    return np.flatnonzero(inside)


def legs(skeleton: Skeleton) -> np.ndarray:
    """Joints (indices) of both legs: the hip joints' subtrees."""
    inside = np.zeros(skeleton.num_joints, bool)
    for side in ("l_hip", "r_hip"):
        if side in skeleton.roles:
            inside[skeleton.roles[side]] = True
    for j in range(skeleton.num_joints):
        p = skeleton.parents[j]
        if p >= 0 and inside[p]:
            inside[j] = True
    return np.flatnonzero(inside)


def place(clip: MotionClip, frame: int, heading: float, ground: np.ndarray, name: str | None = None) -> MotionClip:
    """``clip`` moved rigidly on the ground so that ``frame`` faces ``heading`` with its hips over ``ground``."""
    yaw = yaw_rotation(heading - float(clip.headings()[frame]))[0]
    g = clip.root_positions()[frame]
    rot = clip.rotations.copy()
    trans = clip.translations.copy()
    rot[:, 0] = (yaw * Rotation.from_quat(rot[:, 0])).as_quat()
    trans[:, 0] = yaw.apply(trans[:, 0] - g) + ground
    return MotionClip(name=name or clip.name, skeleton=clip.skeleton, rotations=rot, translations=trans,
                      fps=clip.fps, source=clip.source)


def layered_clip(legs_clip: MotionClip, start: int, end: int, upper_clip: MotionClip, upper_frame: int,
                 name: str, source: str = "") -> MotionClip:
    """Frames ``start..end`` of ``legs_clip`` with the upper body of ``upper_clip``'s frame ``upper_frame``."""
    skel = legs_clip.skeleton
    up = upper_body(skel)
    rot = legs_clip.rotations[start:end + 1].copy()
    trans = legs_clip.translations[start:end + 1].copy()
    rot[:, up] = upper_clip.rotations[upper_frame, up]
    trans[:, up] = upper_clip.translations[upper_frame, up]
    return MotionClip(name=name, skeleton=skel, rotations=rot, translations=trans, fps=legs_clip.fps,
                      source=source or legs_clip.source)


def concatenate_placed(name: str, source: str, *parts: MotionClip) -> MotionClip:
    """Clips whose last frame equals the next one's first, joined (the shared frames once)."""
    rot = np.concatenate([parts[0].rotations] + [p.rotations[1:] for p in parts[1:]])
    trans = np.concatenate([parts[0].translations] + [p.translations[1:] for p in parts[1:]])
    return MotionClip(name=name, skeleton=parts[0].skeleton, rotations=rot, translations=trans,
                      fps=parts[0].fps, source=source)
