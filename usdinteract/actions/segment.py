"""Automatic segmenter: propose action units from one clip.

The convenient path next to annotation files (DESIGN: "proposes boundaries at
low-velocity frames close to a standard pose and labels units by the limb that
moves most"); write its proposal out with :func:`annotations_from_proposals`
and let a person correct it.

Boundaries: local minima of the whole-body joint speed in the heading-aligned
root frame (so walking forward is not "fast", a turning torso is), Gaussian
smoothed, kept only where the pose is within ``pose_threshold`` metres RMS of
a reference standard pose. The references are the clip's first and last
frames (takes start and end in a stand or guard) plus any ``standard_poses``
given; this rejects the speed minimum at the peak of a strike, where the fist
also stops. Candidates are then thinned greedily, slowest first, to at least
``min_frames`` apart; the first and last frames are always boundaries.

Durations are times, so a take segments alike at any frame rate: by default
boundaries are at least 2/3 s apart and the speed is smoothed with a sigma of
0.1 s (``MIN_UNIT_FRAMES`` and ``SMOOTH_FRAMES`` at ``REFERENCE_FPS``, scaled
by the clip's rate); ``min_frames`` and ``smooth`` given explicitly are frames.

Labels, first match wins, per segment [a, b]:

1. net root ground travel >= ``travel`` m: ``walk`` / ``step_back`` /
   ``sidestep`` by its direction in the start heading frame;
2. net yaw >= ``turn`` rad: ``turn_left`` (toward +X) / ``turn_right``;
3. no effector (hands, feet) moved ``limb`` m relative to the chest (start
   heading frame): ``idle``;
4. the effector that moved most, key frame at its peak displacement: both
   hands together (<= 25 cm apart) raised above the chest -> ``slash``; a hand whose distance from
   the chest grew by ``punch_extension`` m without rising overhead -> ``jab``
   (left, the lead hand of an orthodox guard) or ``straight`` (right); a foot
   that rose ``kick_rise`` m -> ``high_kick`` when it tops
   ``high_kick_height`` m, else ``low_kick``;
5. anything else (guard shifts, hand raises, stance changes): ``gesture``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.ndimage import gaussian_filter1d

from ..ground import wrap_angle
from ..motion.clip import MotionClip, yaw_rotation
from .annotations import Annotations, ClipSpec, UnitSpec
from .annotations import identifier as _ident
from .launch import effector_displacement
from .poses import DEFAULT_POSE_THRESHOLD, aligned_positions, pose_features, rms_distance
from .unit import ActionUnit, StandardPose

EFFECTORS = ("l_hand", "r_hand", "l_foot", "r_foot")
# Defaults in frames at REFERENCE_FPS, scaled by fps / REFERENCE_FPS: the shortest unit
# is 2/3 s and the speed's smoothing sigma 0.1 s at any rate (kept as frame counts so
# that 30 fps gives exactly 20 and 3.0).
REFERENCE_FPS = 30.0
MIN_UNIT_FRAMES = 20
SMOOTH_FRAMES = 3.0


def _min_frames(clip: MotionClip, min_frames: int | None) -> int:
    return int(min_frames) if min_frames is not None else max(1, round(MIN_UNIT_FRAMES * clip.fps / REFERENCE_FPS))


def _smooth(clip: MotionClip, smooth: float | None) -> float:
    return float(smooth) if smooth is not None else SMOOTH_FRAMES * clip.fps / REFERENCE_FPS


def body_speed(clip: MotionClip, smooth: float | None = None) -> np.ndarray:
    """(F,) mean joint speed (m/s) in the heading-aligned root frame, smoothed (sigma in frames; default 0.1 s)."""
    smooth = _smooth(clip, smooth)
    a = aligned_positions(clip)
    if clip.num_frames < 2:
        return np.zeros(clip.num_frames)
    sp = np.linalg.norm(np.diff(a, axis=0), axis=2).mean(axis=1) * clip.fps
    # speed between t and t+1 assigned to both ends
    sp = np.concatenate([sp[:1], 0.5 * (sp[1:] + sp[:-1]), sp[-1:]])
    return gaussian_filter1d(sp, smooth, mode="nearest") if smooth > 0 else sp


def propose_boundaries(
    clip: MotionClip,
    *,
    min_frames: int | None = None,
    smooth: float | None = None,
    pose_threshold: float = DEFAULT_POSE_THRESHOLD,
    standard_poses: dict[str, StandardPose] | None = None,
) -> list[int]:
    """Sorted boundary frames, always including 0 and the last frame."""
    min_frames = _min_frames(clip, min_frames)
    nf = clip.num_frames
    last = nf - 1
    if nf <= 2 * min_frames:
        return [0, last] if last > 0 else [0]
    sp = body_speed(clip, smooth)
    interior = np.arange(1, last)
    is_min = (sp[1:-1] <= sp[:-2]) & (sp[1:-1] <= sp[2:])
    cand = interior[is_min]
    if cand.size:
        feats = pose_features(clip, cand)
        ref = pose_features(clip, [0, last])
        if standard_poses:
            extra = np.stack([np.asarray(p.feature)[: ref.shape[1]] for p in standard_poses.values()])
            ref = np.concatenate([ref, extra])
        d = rms_distance(feats[:, None, :], ref[None, :, :]).min(axis=1)
        cand = cand[d <= pose_threshold]
    kept = [0, last]
    for f in cand[np.argsort(sp[cand], kind="stable")]:
        if all(abs(int(f) - k) >= min_frames for k in kept):
            kept.append(int(f))
    return sorted(kept)


def classify_segment(
    clip: MotionClip,
    start: int,
    end: int,
    *,
    travel: float = 0.4,
    turn: float = np.radians(60.0),
    limb: float = 0.25,
    high_kick_height: float = 0.9,
    punch_extension: float = 0.2,
    kick_rise: float = 0.25,
) -> tuple[str, str | None, int | None]:
    """(label, effector role or None, absolute key frame or None) of frames [start, end]."""
    root = clip.root_positions()
    head = clip.headings()
    d = yaw_rotation(-head[start]).apply(root[end] - root[start])[0]
    dist = float(np.hypot(d[0], d[2]))
    if dist >= travel:
        ang = float(np.arctan2(d[0], d[2]))
        if abs(ang) <= np.pi / 4:
            return "walk", None, None
        if abs(ang) >= 3 * np.pi / 4:
            return "step_back", None, None
        return "sidestep", None, None
    yaw = float(wrap_angle(head[end] - head[start]))
    if abs(yaw) >= turn:
        return ("turn_left" if yaw > 0 else "turn_right"), None, None
    roles = clip.skeleton.roles
    pos = clip.positions
    disp: dict[str, np.ndarray] = {
        e: effector_displacement(clip, e, start, end) for e in EFFECTORS if e in roles
    }
    if not disp or max(float(d.max()) for d in disp.values()) < limb:
        return "idle", None, None
    best = max(disp, key=lambda e: float(disp[e].max()))
    key = start + int(np.argmax(disp[best]))
    chest = roles.get("chest", roles["hips"])
    if best.endswith("hand"):
        hands = [e for e in ("l_hand", "r_hand") if e in disp]
        if len(hands) == 2 and min(float(disp[e].max()) for e in hands) >= 0.6 * float(disp[best].max()):
            # both hands travelling together, as on a hilt: a two-handed slash
            gap = np.linalg.norm(pos[key, roles["l_hand"]] - pos[key, roles["r_hand"]])
            raised = pos[key, roles[best], 1] - pos[key, chest, 1] >= 0.2
            if gap <= 0.25 and raised:
                return "slash", best, key
        ext = np.linalg.norm(pos[:, roles[best]] - pos[:, chest], axis=1)
        rise = pos[key, roles[best], 1] - pos[key, chest, 1]
        # a punch extends the arm away from the chest without raising the hand overhead
        if ext[key] - ext[start] >= punch_extension and rise <= 0.35:
            return ("jab" if best == "l_hand" else "straight"), best, key
        return "gesture", None, None
    foot_y = pos[start : end + 1, roles[best], 1]
    if foot_y.max() - foot_y[0] >= kick_rise:
        return ("high_kick" if foot_y.max() >= high_kick_height else "low_kick"), best, key
    return "gesture", None, None


def propose_units(
    clip: MotionClip,
    *,
    min_frames: int | None = None,
    smooth: float | None = None,
    pose_threshold: float = DEFAULT_POSE_THRESHOLD,
    standard_poses: dict[str, StandardPose] | None = None,
    travel: float = 0.4,
    turn: float = np.radians(60.0),
    limb: float = 0.25,
    high_kick_height: float = 0.9,
) -> list[ActionUnit]:
    """Segment ``clip`` into labelled action units (see the module docstring)."""
    bounds = propose_boundaries(
        clip, min_frames=min_frames, smooth=smooth, pose_threshold=pose_threshold, standard_poses=standard_poses
    )
    units: list[ActionUnit] = []
    counts: dict[str, int] = {}
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        label, eff, key = classify_segment(
            clip, a, b, travel=travel, turn=turn, limb=limb, high_kick_height=high_kick_height
        )
        counts[label] = counts.get(label, 0) + 1
        units.append(
            ActionUnit(
                name=f"{_ident(clip.name)}_{label}_{counts[label]:02d}",
                label=label, clip=clip.name, start=a, end=b, key_frame=key, effector=eff,
            )
        )
    return units


def annotations_from_proposals(
    files: dict[str, str | Path],
    units: list[ActionUnit],
    *,
    fps: float = 30.0,
    source_fps: dict[str, float] | None = None,
) -> Annotations:
    """An editable Annotations object from proposed units.

    ``files`` maps clip name to its BVH path; unit frames (library frames at
    ``fps``) are written back as source frames when ``source_fps`` says the
    source ran at another rate.
    """
    clips: list[ClipSpec] = []
    for name, path in files.items():
        scale = (source_fps or {}).get(name, fps) / fps
        specs = [
            UnitSpec(
                label=u.label,
                frames=(round(u.start * scale), round(u.end * scale)),
                effector=u.effector,
                key_frame=None if u.key_frame is None else round(u.key_frame * scale),
                name=u.name,
            )
            for u in units
            if u.clip == name
        ]
        clips.append(ClipSpec(file=Path(path).resolve(), name=name, unit_specs=specs))
    return Annotations(clips=clips, fps=fps)
