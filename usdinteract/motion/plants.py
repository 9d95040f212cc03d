"""Foot plants: the frames where a foot stands on the ground, as intervals per side.

A side's contact point is the lower of its foot and toe joints (per frame), as
the skating metric (:mod:`usdinteract.actions.skating`) reads it. A frame is
planted when that point is within ``CONTACT_HEIGHT`` of the ground (y = 0) and
moves slower than ``SKATE_SPEED`` horizontally. Hysteresis keeps plants whole:
a frame that only meets looser bounds (``EXIT_HEIGHT``, ``EXIT_SPEED``) stays
planted when it is joined to a strictly planted frame through such frames, and
plants shorter than ``MIN_PLANT`` frames are dropped, so a plant is an interval,
not flicker. Pure numpy, vectorised over frames.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from .skeleton import Skeleton

CONTACT_HEIGHT = 0.05   # m above the ground: a foot on the ground
SKATE_SPEED = 0.25      # m/s horizontally: a foot on the ground that moves faster slides
EXIT_HEIGHT = 0.07      # m: a plant lasts while the foot stays below this ...
EXIT_SPEED = 0.5        # m/s: ... and slower than this
MIN_PLANT = 3           # frames: shorter plants are flicker


def foot_sides(skeleton: Skeleton) -> dict[str, list[int]]:
    """Side ("l", "r") -> the foot and toe joints the skeleton has (sides without either left out)."""
    return feet_of_roles(skeleton.roles)


def feet_of_roles(roles: Mapping[str, int]) -> dict[str, list[int]]:
    """:func:`foot_sides` from a role -> joint index map (as a stage stores it)."""
    out = {}
    for side in ("l", "r"):
        js = [int(roles[r]) for r in (f"{side}_foot", f"{side}_toe") if r in roles]
        if js:
            out[side] = js
    return out


def contact_points(positions: np.ndarray, joints: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """Per frame, the lower of ``joints`` (F,) and its horizontal speed in m/frame (F,).

    The speed of frame ``t`` is the move of frame ``t``'s lower joint from
    ``t - 1`` (the first frame repeats the second's), on the same joint.
    """
    positions = np.ascontiguousarray(positions)
    n, m = positions.shape[:2]
    joints = np.asarray(joints, dtype=np.int64)
    low = np.argmin(positions[:, joints, 1], axis=1)
    # the lower joint's own coordinates gathered from the flat positions (not every joint's, nor every joint's
    # step): the same values, the same differences
    flat = positions.reshape(-1)
    at = (np.arange(n) * m + np.take(joints, low)) * 3
    height = np.take(flat, at + 1)
    if n < 2:
        return height, np.zeros(n)
    now, before = at[1:], at[1:] - 3 * m
    speed = np.hypot(np.take(flat, now) - np.take(flat, before), np.take(flat, now + 2) - np.take(flat, before + 2))
    return height, np.concatenate([speed[:1], speed])


def _hysteresis(strict: np.ndarray, loose: np.ndarray) -> np.ndarray:
    """Frames of ``loose`` runs (F,) that hold at least one ``strict`` frame."""
    loose = loose | strict
    starts = loose & ~np.concatenate([[False], loose[:-1]])
    run = np.cumsum(starts) * loose                          # run id per frame, 0 outside
    has = np.bincount(run, weights=strict.astype(float), minlength=int(run.max()) + 1) > 0
    has[0] = False
    return has[run]


def _drop_short(mask: np.ndarray, min_frames: int) -> np.ndarray:
    starts = mask & ~np.concatenate([[False], mask[:-1]])
    run = np.cumsum(starts) * mask
    length = np.bincount(run, minlength=int(run.max()) + 1)
    keep = length >= min_frames
    keep[0] = False
    return keep[run]


def plant_mask(positions: np.ndarray, fps: float, sides: dict[str, list[int]] | list[list[int]]) -> np.ndarray:
    """Planted frames (F, S) bool of world joint positions (F, J, 3), Y up, ground at 0, per side of ``sides``.

    ``sides`` is :func:`foot_sides`' dict (its order is the columns') or a list
    of joint lists, as :func:`usdinteract.actions.skating.foot_joints` gives.
    """
    groups = list(sides.values()) if isinstance(sides, dict) else list(sides)
    positions = np.asarray(positions, dtype=np.float64)
    out = np.zeros((len(positions), len(groups)), dtype=bool)
    if len(positions) == 0:
        return out
    for k, js in enumerate(groups):
        h, v = contact_points(positions, js)
        v = v * fps
        strict = (h < CONTACT_HEIGHT) & (v < SKATE_SPEED)
        loose = (h < EXIT_HEIGHT) & (v < EXIT_SPEED)
        out[:, k] = _drop_short(_hysteresis(strict, loose), MIN_PLANT)
    return out


def plant_intervals(mask: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) frame of every run of True in ``mask`` (F,)."""
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]])
    d = np.diff(m.astype(np.int8))
    starts = np.nonzero(d == 1)[0]
    ends = np.nonzero(d == -1)[0] - 1
    return list(zip(starts.tolist(), ends.tolist(), strict=True))


__all__ = ["CONTACT_HEIGHT", "EXIT_HEIGHT", "EXIT_SPEED", "MIN_PLANT", "SKATE_SPEED", "contact_points",
           "feet_of_roles", "foot_sides", "plant_intervals", "plant_mask"]
