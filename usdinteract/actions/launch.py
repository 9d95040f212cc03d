"""Launch parameters: where and when an action is effective, from FK trajectories.

Seed: "the appropriate distance, orientation and timing for the actions to be
launched are computed based on the trajectories of body segments". For a unit
with an effector (an attack's fist or foot, a reaction's hit body part):

- key frame: the annotated one, else the frame of peak extension, i.e. the
  largest displacement of the effector relative to the chest (in the start
  heading frame) from where it was at the unit's first frame. For a punch that
  is the fully extended arm; for a kick the extended leg (a foot's distance
  from the chest barely changes in a roundhouse kick, its displacement does).
- everything else in the actor's heading frame at the unit's first frame:
  origin at the root's ground projection, +Z forward, +X to the actor's left.
  ``reach`` is the ground distance to the effector at the key frame,
  ``direction`` its bearing (0 ahead, positive toward +X), ``height`` its
  height above the ground, ``effector_offset`` the 3-vector.
"""

from __future__ import annotations

import numpy as np

from ..motion.clip import MotionClip, yaw_rotation
from .unit import ActionUnit, LaunchParams


def _chest(clip: MotionClip) -> int:
    r = clip.skeleton.roles
    return r.get("chest", r.get("spine", r["hips"]))


def effector_displacement(clip: MotionClip, effector: str, start: int, end: int) -> np.ndarray:
    """(end-start+1,) displacement (m) of the effector relative to the chest from frame ``start``.

    Measured in the heading frame of ``start`` so the body turning into a
    strike does not count as the limb moving.
    """
    j = clip.skeleton.index(effector)
    pos = clip.positions[start : end + 1]
    rel = pos[:, j] - pos[:, _chest(clip)]
    rel = yaw_rotation(-clip.headings()[start]).apply(rel)
    return np.linalg.norm(rel - rel[0], axis=1)


def peak_frame(clip: MotionClip, effector: str, start: int, end: int) -> int:
    """Absolute frame of peak effector extension within [start, end]."""
    return start + int(np.argmax(effector_displacement(clip, effector, start, end)))


def launch_params(clip: MotionClip, unit: ActionUnit) -> LaunchParams | None:
    """LaunchParams of ``unit`` (None when it has no effector)."""
    if not unit.effector:
        return None
    j = clip.skeleton.index(unit.effector)
    key = unit.key_frame if unit.key_frame is not None else peak_frame(clip, unit.effector, unit.start, unit.end)
    root = clip.root_positions()[unit.start]
    off = yaw_rotation(-clip.headings()[unit.start]).apply(clip.positions[key, j] - root)[0]
    return LaunchParams(
        effector=unit.effector,
        key_frame=int(key),
        reach=float(np.hypot(off[0], off[2])),
        direction=float(np.arctan2(off[0], off[2])),
        height=float(off[1]),
        effector_offset=off,
    )


def compute_launch_params(clips: dict[str, MotionClip], units: list[ActionUnit]) -> None:
    """Fill ``unit.launch`` (and a missing ``key_frame``) for every unit with an effector, in place."""
    for u in units:
        lp = launch_params(clips[u.clip], u)
        u.launch = lp
        if lp is not None and u.key_frame is None:
            u.key_frame = lp.key_frame
