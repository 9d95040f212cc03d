"""A patch's body-point trajectories in the patch frame, from the unit tracks (no FK needed)."""

from __future__ import annotations

import numpy as np

from ..ground import rotate_xz, wrap_angle
from .patch import InteractionPatch
from .schedule import frame_index
from .search import chain
from .tracks import UnitTrack


def patch_points(patch: InteractionPatch, tracks: dict[str, UnitTrack]) -> tuple[np.ndarray, np.ndarray]:
    """(points (T, 2, P, 3), headings (T, 2)) of both actors over the patch, in the patch frame.

    Same chaining and placement as the search scored, so connectivity and the
    composer test exactly what the patch was chosen for; before an actor's
    first unit starts and after its last ends it holds that pose.
    """
    fps = patch.fps
    total = int(round(patch.duration * fps)) + 1
    pts = []
    heads = []
    for actor in patch.actors:
        path = chain([tracks[n] for n in actor.units])
        starts = np.round(np.asarray(actor.start_times) * fps).astype(np.int64)
        idx = frame_index(starts, path.starts, np.array([u.frames for u in path.units]), total)
        p = path.points[idx]
        x0, z0, h0 = patch.placement(actor.char)
        x, z = rotate_xz(p[..., 0], p[..., 2], h0)
        pts.append(np.stack([x + x0, p[..., 1], z + z0], axis=-1))
        heads.append(wrap_angle(path.heading[idx] + h0))
    return np.stack(pts, axis=1), np.stack(heads, axis=1)
