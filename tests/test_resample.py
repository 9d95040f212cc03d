"""Resampling: same duration, slerp rotations and lerp translations at the sample times."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from usdinteract.motion import MotionClip, Skeleton, resample
from usdinteract.motion.resample import snap_fps


def make_clip(frames: int, fps: float, seed: int = 0) -> MotionClip:
    skel = Skeleton(["Hips", "Spine", "Head"], np.array([-1, 0, 1]), np.array([[0, 1, 0], [0, 0.3, 0], [0, 0.3, 0]]))
    rng = np.random.default_rng(seed)
    # a smooth-ish random walk of rotations, up to ~20 degrees per frame
    steps = rng.normal(scale=0.15, size=(frames, 3, 3))
    rots = np.empty((frames, 3, 4))
    for j in range(3):
        acc = Rotation.identity()
        for f in range(frames):
            acc = Rotation.from_rotvec(steps[f, j]) * acc
            rots[f, j] = acc.as_quat()
    trans = np.tile(skel.offsets, (frames, 1, 1)) + rng.normal(scale=0.05, size=(frames, 3, 3))
    return MotionClip("c", skel, rots, trans, fps=fps, source="x.bvh", meta={"units": "m"})


def rot_err(a: np.ndarray, b: np.ndarray) -> float:
    return float((Rotation.from_quat(a.reshape(-1, 4)).inv() * Rotation.from_quat(b.reshape(-1, 4))).magnitude().max())


def expected_at(clip: MotionClip, t: float) -> tuple[np.ndarray, np.ndarray]:
    """Slerp/lerp at time t written out directly: R_i * exp(w * log(R_i^-1 R_i+1))."""
    x = t * clip.fps
    i = min(int(np.floor(x)), clip.num_frames - 2)
    w = x - i
    r0, r1 = Rotation.from_quat(clip.rotations[i]), Rotation.from_quat(clip.rotations[i + 1])
    rot = (r0 * Rotation.from_rotvec(w * (r0.inv() * r1).as_rotvec())).as_quat()
    trans = (1 - w) * clip.translations[i] + w * clip.translations[i + 1]
    return rot, trans


def test_120_to_30_keeps_duration_and_hits_frames() -> None:
    src = make_clip(121, 120.0)
    out = resample(src, 30.0)
    assert out.fps == 30.0 and out.num_frames == 31
    assert out.duration == pytest.approx(src.duration) == pytest.approx(1.0)
    # every 30 fps sample lands on a source frame
    assert rot_err(out.rotations, src.rotations[::4]) < 1e-9
    assert np.allclose(out.translations, src.translations[::4])
    assert out.meta["resampled_from_fps"] == 120.0 and out.meta["units"] == "m"


def test_24_to_30_matches_slerp_between_frames() -> None:
    src = make_clip(25, 24.0, seed=1)
    out = resample(src, 30.0)
    assert out.num_frames == 31 and out.duration == pytest.approx(src.duration)
    for k in range(out.num_frames):
        rot, trans = expected_at(src, k / 30.0)
        assert rot_err(out.rotations[k], rot) < 1e-9, k
        assert out.translations[k] == pytest.approx(trans, abs=1e-12)
    # in-between samples really are in between: not a copy of the nearest frame
    assert rot_err(out.rotations[1], src.rotations[1]) > 1e-3


def test_non_integer_duration() -> None:
    src = make_clip(100, 24.0, seed=2)  # 99/24 = 4.125 s -> 124 samples up to 4.1 s
    out = resample(src, 30.0)
    assert out.num_frames == 124
    assert src.duration - 1 / 30 < out.duration <= src.duration


def test_same_rate_is_identity() -> None:
    src = make_clip(10, 30.0)
    out = resample(src, 30.0)
    assert out is not src and out.num_frames == 10
    assert np.array_equal(out.rotations, src.rotations) and np.array_equal(out.translations, src.translations)


def test_bad_rate() -> None:
    with pytest.raises(ValueError):
        resample(make_clip(5, 30.0), 0.0)


def test_snap_fps() -> None:
    assert snap_fps(1 / 0.0333333) == 30.0
    assert snap_fps(1 / 0.0416667) == 24.0
    assert snap_fps(1 / 0.00833333) == 120.0
    assert snap_fps(29.97) == pytest.approx(29.97)
