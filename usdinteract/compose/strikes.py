"""Blows land in playback too: a kicking foot plays its unit's own motion at the kick's key frame.

Playback keeps planted feet fixed through junction blends and placement
changes (:mod:`usdinteract.compose.footplants`); after a plant the foot's
correction fades out while the foot is in the air. For a kick that air time is
the kick itself, so the fading correction (up to the placement change, several
centimetres) would move the striking foot off the spot the patch search made
land (issue 11: hits within 0.15 m of the struck bone). :func:`release_strikes`
finishes that fade by the key frame instead, so the foot strikes where the
patch put it. Pure numpy; the loop runs over key frames (of all characters), never over frames.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from ..actions.blend import smoothstep
from ..actions.library import MotionLibrary
from ..patches.strikes import joint_role


def strike_key_frames(runs, skeleton, library: MotionLibrary, sides: list[str]) -> np.ndarray:
    """(L, S) bool over a units timeline's frames: the key frame of each attack whose effector is that side's foot.

    ``runs`` are the timeline's unit runs (name, offset, num_frames; planner
    runs, ``blend``, are skipped); ``sides`` the foot sides ("l", "r") in the
    caller's column order.
    """
    total = sum(r.num_frames for r in runs)
    out = np.zeros((total, len(sides)), dtype=bool)
    for r in runs:
        if r.blend:
            continue
        try:
            u = library.unit(r.name)
        except KeyError:
            continue
        eff = u.effector or (u.launch.effector if u.launch else None)
        if u.kind != "attack" or u.key_frame is None or not eff:
            continue
        role = joint_role(skeleton, eff) or ""
        side = role[:1] if role.endswith(("_foot", "_toe", "_knee")) else ""
        key = int(u.key_frame) - int(u.start)
        if side in sides and 0 <= key < r.num_frames:
            out[r.offset + key, sides.index(side)] = True
    return out


def release_strikes(targets: tuple[np.ndarray, np.ndarray], played: tuple[np.ndarray, np.ndarray],
                    corrected: np.ndarray, keys: np.ndarray, grounded: np.ndarray,
                    tolerance: float = 5e-4) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Foot targets whose correction is gone at every strike key frame of that foot.

    ``targets`` (positions (F, S, 3), rotations (F, S, 4)) are the feet's
    planted-foot targets, ``played`` the feet as composition plays them,
    ``corrected`` (F, S) where they differ, ``keys`` (F, S) the scene frames a
    foot strikes (:func:`strike_key_frames` through the frame map),
    ``grounded`` (F, S) where a foot is on the ground; every array may have a
    leading axis of N characters. Over the foot's air time
    before a key the correction fades (smoothstep) from its value at lift-off
    to nothing at the key, and stays off until the foot is down again.
    """
    single = corrected.ndim == 2
    tp, tq = targets[0].copy(), targets[1].copy()
    pp, pq = played
    if single:
        tp, tq, pp, pq, corrected, keys, grounded = (a[None] for a in (tp, tq, pp, pq, corrected, keys, grounded))
    n = tp.shape[1]
    for c, t, k in zip(*np.nonzero(keys & corrected & ~grounded), strict=True):
        down = np.nonzero(grounded[c, :t, k])[0]
        lift = int(down[-1]) + 1 if down.size else 0
        after = np.nonzero(grounded[c, t:, k])[0]
        land = t + int(after[0]) if after.size else n
        w = np.zeros(land - lift)
        w[: t - lift] = 1.0 - smoothstep((np.arange(lift, t) - lift + 1.0) / (t - lift + 1.0))
        fr = slice(lift, land)
        tp[c, fr, k] = pp[c, fr, k] + w[:, None] * (tp[c, fr, k] - pp[c, fr, k])
        rel = (Rotation.from_quat(tq[c, fr, k]) * Rotation.from_quat(pq[c, fr, k]).inv()).as_rotvec()
        tq[c, fr, k] = (Rotation.from_rotvec(w[:, None] * rel) * Rotation.from_quat(pq[c, fr, k])).as_quat()
    moved = np.linalg.norm(tp - pp, axis=-1) > tolerance
    dots = np.abs(np.sum(tq * pq, axis=-1))
    turned = 2.0 * np.arccos(np.clip(dots, -1.0, 1.0)) > 10 * tolerance
    out = corrected & (moved | turned)
    return (tp[0], tq[0], out[0]) if single else (tp, tq, out)


__all__ = ["release_strikes", "strike_key_frames"]
