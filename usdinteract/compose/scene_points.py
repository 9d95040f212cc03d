"""A composed character's track points over the scene, placed as its segments play (tests and benches read
scenes back through it)."""

from __future__ import annotations

import numpy as np

from ..actions.library import MotionLibrary
from ..ground import place_points, rotate_xz
from ..patches.tracks import P, UnitTrack, library_tracks
from .scene import SceneCharacter
from .timelines import BLEND_FRAMES, junction_fade

__all__ = ["segment_points"]


def segment_points(library_or_tracks: MotionLibrary | dict[str, UnitTrack], character: SceneCharacter,
                   frames: int, blend_frames: int = BLEND_FRAMES, blend_tolerance: float = 0.01) -> np.ndarray:
    """Placed track points (frames, P, 3) of ``character`` over the scene; NaN before it enters.

    Each segment is placed rigidly (start root at (x, z) facing yaw, as
    patches.bake.place_clip; scaled by the character's ``stride``) and shows until the next one starts, holding its
    last pose. A unit change whose points jump more than ``blend_tolerance``
    (m) has the jump fade out over ``blend_frames`` frames, as the scene
    writer's junction blend does (0: no blend), so the points are what plays.
    """
    tracks = library_or_tracks if isinstance(library_or_tracks, dict) else library_tracks(library_or_tracks)
    out = np.full((frames, len(P), 3), np.nan)
    segs = sorted(character.segments, key=lambda s: s.start)   # stable, as the writer's playback
    first, prev = None, None
    for k, s in enumerate(segs):
        tr = tracks[s.unit]
        cnt = s.count if s.count is not None else tr.frames - s.first
        until = min(frames - 1, segs[k + 1].start - 1 if k + 1 < len(segs) else frames - 1)
        if until < s.start or s.start > frames - 1:
            continue
        pts = tr.points[s.first: s.first + cnt]
        if s.first:
            o = tr.points[s.first, P["root"]]
            x, z = rotate_xz(pts[..., 0] - o[0], pts[..., 2] - o[2], -tr.heading[s.first])
            pts = np.stack([x, pts[..., 1], z], axis=-1)
        if character.stride != 1.0:
            pts = pts * character.stride     # the library body scaled about the unit's start (see SceneCharacter)
        placed = place_points(np.array([s.x, s.z, s.yaw]), pts)
        n = min(cnt, until - s.start + 1)
        out[s.start:s.start + n] = placed[:n]
        out[s.start + n:until + 1] = placed[n - 1]
        if prev is not None and blend_frames > 0:
            jump = prev - placed[0]
            if float(np.linalg.norm(jump, axis=-1).max()) > blend_tolerance:
                fade = junction_fade(min(blend_frames, until - s.start + 1))
                out[s.start:s.start + fade.size] += fade[:, None, None] * jump
        prev = placed[n - 1]
        first = s.start if first is None else first
    if first is not None:
        out[max(0, character.enter):first] = out[first]   # before its first segment it stands where that starts
    return out
