"""Bake a patch's actors into playable clips in the patch frame (the same placement the search scored)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from ..actions.blend import concatenate
from ..actions.library import MotionLibrary
from ..motion.clip import MotionClip, yaw_rotation
from .patch import InteractionPatch
from .schedule import frame_index


def place_clip(clip: MotionClip, x: float, z: float, heading: float) -> MotionClip:
    """Move ``clip`` rigidly on the ground so its first frame's root is at (x, z) facing ``heading``."""
    g0 = clip.root_positions()[0]
    dh = heading - float(clip.headings()[0])
    ry = yaw_rotation(dh)
    rot = clip.rotations.copy()
    tr = clip.translations.copy()
    for j in np.nonzero(clip.skeleton.parents < 0)[0]:
        rot[:, j] = (ry * Rotation.from_quat(rot[:, j])).as_quat()
        tr[:, j] = ry.apply(tr[:, j] - g0) + np.array([x, 0.0, z])
    return MotionClip(clip.name, clip.skeleton, rot, tr, clip.fps, clip.source, dict(clip.meta))


def retime(clip: MotionClip, idx: np.ndarray) -> MotionClip:
    """The clip's frames ``idx`` (holding poses where an index repeats)."""
    return MotionClip(clip.name, clip.skeleton, clip.rotations[idx], clip.translations[idx], clip.fps,
                      clip.source, dict(clip.meta))


def bake_patch(library: MotionLibrary, patch: InteractionPatch, blend_frames: int = 6) -> tuple[MotionClip, ...]:
    """Every actor's motion over the whole patch (frames 0..duration*fps), in the patch frame."""
    fps = library.fps
    total = int(round(patch.duration * fps)) + 1
    out = []
    for actor in patch.actors:
        units = [library.unit(n) for n in actor.units]
        clip = concatenate(library, units, blend_frames, name=f"{patch.name}_actor{actor.char}")
        clip = place_clip(clip, *patch.placement(actor.char))
        starts = np.round(np.asarray(actor.start_times) * fps).astype(np.int64)
        frames = np.array([u.num_frames for u in units])
        seg = np.asarray(clip.meta["segment_starts"], dtype=np.int64)
        out.append(retime(clip, frame_index(starts, seg, frames, total)))
    return tuple(out)
