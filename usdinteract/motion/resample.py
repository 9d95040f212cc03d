"""Resampling clips to the library frame rate: slerp for rotations, lerp for translations."""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from .clip import MotionClip

# BVH prints the frame time with ~6 digits (0.0333333 -> 30.00003 fps); rates
# that close to an integer are that integer. 29.97 (NTSC) is 1e-3 away and stays.
_SNAP_REL = 1e-4


def snap_fps(fps: float) -> float:
    """Round a frame rate derived from a printed frame time to the integer it means."""
    r = round(fps)
    return float(r) if r > 0 and abs(fps - r) <= _SNAP_REL * fps else float(fps)


def sample_times(num_frames: int, src_fps: float, fps: float) -> np.ndarray:
    """Output times (s) at ``fps`` covering the source duration, starting at 0."""
    duration = (num_frames - 1) / src_fps
    # the epsilon keeps an exact end sample that float division put a hair short
    n = int(math.floor(duration * fps + 1e-6)) + 1
    return np.minimum(np.arange(n) / fps, duration)


def resample(clip: MotionClip, fps: float) -> MotionClip:
    """The clip sampled at ``fps`` over the same duration (first sample at t = 0).

    Rotations are slerped per joint (vectorized over frames), translations
    interpolated linearly. Returns a copy with equal data when the rate already
    matches.
    """
    if not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be positive, got {fps!r}")
    meta = dict(clip.meta)
    if abs(fps - clip.fps) <= 1e-9 * fps or clip.num_frames < 2:
        meta.setdefault("source_fps", clip.fps)
        return MotionClip(
            name=clip.name, skeleton=clip.skeleton, rotations=clip.rotations.copy(),
            translations=clip.translations.copy(), fps=float(fps) if clip.num_frames < 2 else clip.fps,
            source=clip.source, meta=meta,
        )
    nf, nj = clip.rotations.shape[:2]
    src_t = np.arange(nf) / clip.fps
    t = sample_times(nf, clip.fps, fps)
    rot = np.empty((t.size, nj, 4))
    for j in range(nj):
        rot[:, j] = Slerp(src_t, Rotation.from_quat(clip.rotations[:, j]))(t).as_quat()
    # linear translations, all joints at once
    pos = t * clip.fps
    i0 = np.minimum(np.floor(pos).astype(np.int64), nf - 2)
    w = (pos - i0)[:, None, None]
    trans = clip.translations[i0] * (1.0 - w) + clip.translations[i0 + 1] * w
    meta.setdefault("source_fps", clip.fps)
    meta["resampled_from_fps"] = clip.fps
    return MotionClip(
        name=clip.name, skeleton=clip.skeleton, rotations=rot, translations=trans, fps=float(fps),
        source=clip.source, meta=meta,
    )
