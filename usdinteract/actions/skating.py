"""Foot skating: how often a foot on the ground slides.

A foot joint (the lower of foot and toe, per side) within ``CONTACT_HEIGHT``
of the ground is in contact; a contact frame skates when that joint moves
faster than ``SKATE_SPEED`` horizontally. The share of contact frames that
skate compares a composed scene with its library's own clips. The bounds are
:mod:`usdinteract.motion.plants`' (planted feet are detected the same way).
"""

from __future__ import annotations

import numpy as np

from ..motion.plants import CONTACT_HEIGHT, SKATE_SPEED
from ..motion.skeleton import Skeleton
from .library import MotionLibrary

__all__ = ["CONTACT_HEIGHT", "SKATE_SPEED", "foot_joints", "library_skating", "skating_counts"]


def foot_joints(skeleton: Skeleton) -> list[list[int]]:
    """Per side, the foot and toe joints the skeleton has (sides without any left out)."""
    out = []
    for side in ("l", "r"):
        js = [skeleton.roles[r] for r in (f"{side}_foot", f"{side}_toe") if r in skeleton.roles]
        if js:
            out.append(js)
    return out


def skating_counts(positions: np.ndarray, fps: float, feet: list[list[int]], steps: np.ndarray | None = None
                   ) -> tuple[int, int]:
    """(skating frames, contact frames) over feet of world positions (F, J, 3), Y up, ground at 0; ``steps``
    (F - 1,) bool: which rows and their next are a frame and the next frame, to be counted (default: all)."""
    if len(positions) < 2:
        return 0, 0
    skate = contact = 0
    for js in feet:
        p = positions[:, js]                        # (F, k, 3)
        low = np.argmin(p[..., 1], axis=1)          # the lower joint of the side, per frame
        q = p[np.arange(len(p)), low]
        # a frame and the next must both be on the ground, measured on the same joint
        same = p[1:, :, :] - p[:-1, :, :]
        step = same[np.arange(len(same)), low[:-1]]
        speed = np.hypot(step[:, 0], step[:, 2]) * fps
        on = (q[:-1, 1] < CONTACT_HEIGHT) & (q[1:, 1] < CONTACT_HEIGHT)
        if steps is not None:
            on &= steps
        contact += int(on.sum())
        skate += int((on & (speed > SKATE_SPEED)).sum())
    return skate, contact


def library_skating(library: MotionLibrary, synthesized: bool = False) -> float:
    """Share of contact frames that skate over the library's source clips (or its synthesised ones)."""
    skate = contact = 0
    for name, clip in library.clips.items():
        units = [u for u in library.units if u.clip == name]
        if not units or any(u.name in library.synthesized for u in units) != synthesized:
            continue
        s, c = skating_counts(clip.positions, clip.fps, foot_joints(clip.skeleton))
        skate, contact = skate + s, contact + c
    return skate / contact if contact else 0.0
