"""Concatenate action units: ground-plane placement plus a short crossfade at each junction.

Each next clip is moved by a rigid 2D transform on the ground (yaw about +Y
and a translation in XZ) so its root ground position and heading at its first
frame equal the previous clip's at its last frame; the junction frame is
shared (the next clip's first frame is dropped). Joint pops are removed by
an offset that decays to zero over ``blend_frames``: the difference between
the previous last pose and the next first pose (local rotations, as a
rotation vector scaled by 1 - w; local translations, which carries the root
height) is added to the next clip and fades with a smoothstep weight w. The
next clip thus keeps its own velocity from the first frame (no held pose).

The joints above the hips (a ground-level ``joint_Root`` in the Bandai rig)
are frozen at the previous clip's last value and the hips are re-expressed
under them, so both clips share one root decomposition and the crossfade
never interpolates between two different splits of the world transform.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from ..ground import wrap_angle
from ..motion.clip import MotionClip, yaw_rotation
from .library import MotionLibrary
from .unit import ActionUnit


def _ancestors(clip: MotionClip, j: int) -> list[int]:
    out: list[int] = []
    p = int(clip.skeleton.parents[j])
    while p >= 0:
        out.append(p)
        p = int(clip.skeleton.parents[p])
    return out[::-1]


def align_to(prev: MotionClip, nxt: MotionClip) -> MotionClip:
    """``nxt`` moved on the ground to continue from ``prev``'s last frame, in ``prev``'s root decomposition."""
    skel = nxt.skeleton
    hips = skel.roles["hips"]
    dh = float(wrap_angle(prev.headings()[-1] - nxt.headings()[0]))
    g_prev = prev.root_positions()[-1]
    g_next = nxt.root_positions()[0]
    ry = yaw_rotation(dh)
    wq, wp = nxt.world
    q_hips = ry * Rotation.from_quat(wq[:, hips])
    p_hips = ry.apply(wp[:, hips] - g_next) + g_prev
    rot = nxt.rotations.copy()
    tr = nxt.translations.copy()
    chain = _ancestors(nxt, hips)
    if chain:
        rot[:, chain] = prev.rotations[-1, chain]
        tr[:, chain] = prev.translations[-1, chain]
        parent = chain[-1]
        pq = Rotation.from_quat(prev.world[0][-1, parent])
        pp = prev.world[1][-1, parent]
        rot[:, hips] = (pq.inv() * q_hips).as_quat()
        tr[:, hips] = pq.inv().apply(p_hips - pp)
    else:
        rot[:, hips] = q_hips.as_quat()
        tr[:, hips] = p_hips
    return MotionClip(name=nxt.name, skeleton=skel, rotations=rot, translations=tr, fps=nxt.fps, source=nxt.source)


def smoothstep(x: np.ndarray) -> np.ndarray:
    """3x^2 - 2x^3 of ``x`` clipped to [0, 1]: rises from 0 to 1 with zero slope at both ends."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def offset_crossfade(rotations: np.ndarray, translations: np.ndarray, to_rotations: np.ndarray,
                     to_translations: np.ndarray, fade: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Frames (rotations (m, J, 4), translations (m, J, 3)) plus the pose offset of their first frame to
    ``to_*`` ((J, 4), (J, 3)), scaled per frame by ``fade`` (m,); new arrays.

    Rotations take the offset as a rotation vector times the weight (applied
    on the left, in each joint's parent frame), translations add it times the
    weight: a weight of 1 on the first frame lands on ``to``, 0 leaves a frame
    as it is, so the frames keep their own motion while the offset fades.
    """
    delta = (Rotation.from_quat(to_rotations) * Rotation.from_quat(rotations[0]).inv()).as_rotvec()  # (J, 3)
    dt = to_translations - translations[0]
    off = Rotation.from_rotvec((fade[:, None, None] * delta[None]).reshape(-1, 3))
    rot = (off * Rotation.from_quat(rotations.reshape(-1, 4))).as_quat().reshape(rotations.shape)
    return rot, translations + fade[:, None, None] * dt[None]


def blend_clips(prev: MotionClip, nxt: MotionClip, blend_frames: int = 6, *, align: bool = True) -> MotionClip:
    """``prev`` followed by ``nxt`` (placed to continue it), sharing the junction frame.

    Result length: ``prev.num_frames + nxt.num_frames - 1``.
    """
    if prev.skeleton.num_joints != nxt.skeleton.num_joints:
        raise ValueError(f"cannot join {prev.name!r} and {nxt.name!r}: different skeletons")
    if abs(prev.fps - nxt.fps) > 1e-6:
        raise ValueError(f"cannot join {prev.name!r} ({prev.fps} fps) and {nxt.name!r} ({nxt.fps} fps)")
    b = align_to(prev, nxt) if align else nxt
    rot = b.rotations.copy()
    tr = b.translations.copy()
    n = min(int(blend_frames), b.num_frames - 1)
    if n > 0:
        # the offset at the junction, decayed over frames 0..n of the next clip
        m = n + 1
        fade = 1.0 - smoothstep(np.arange(m) / n)  # 1 at the junction, 0 at frame n
        rot[:m], tr[:m] = offset_crossfade(rot[:m], tr[:m], prev.rotations[-1], prev.translations[-1], fade)
    meta = dict(prev.meta)
    starts = list(meta.get("segment_starts", [0]))
    starts.append(prev.num_frames - 1)
    meta["segment_starts"] = starts
    return MotionClip(
        name=f"{prev.name}+{nxt.name}",
        skeleton=prev.skeleton,
        rotations=np.concatenate([prev.rotations, rot[1:]]),
        translations=np.concatenate([prev.translations, tr[1:]]),
        fps=prev.fps,
        source=prev.source,
        meta=meta,
    )


def concatenate(
    library: MotionLibrary, units: list[ActionUnit], blend_frames: int = 6, *, name: str | None = None
) -> MotionClip:
    """The units played one after another, each continuing from where the previous ended.

    The first unit keeps its recorded placement. ``meta["segment_starts"]``
    gives the frame where each unit begins in the result (junction frames).
    """
    if not units:
        raise ValueError("no units to concatenate")
    out = library.unit_motion(units[0])
    out.meta = {"segment_starts": [0]}
    for u in units[1:]:
        out = blend_clips(out, library.unit_motion(u), blend_frames)
    out.name = name or "_".join(u.name for u in units)
    out.meta["units"] = [u.name for u in units]
    return out
