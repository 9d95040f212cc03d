"""forward_kinematics depth by depth on a few frames (motion.fk.FEW_FRAMES): the bits of the joint-by-joint loop."""

from __future__ import annotations

import numpy as np
import pytest
from retarget_assets import studio_skeleton

from usdinteract.motion import fk
from usdinteract.motion.skeleton import Skeleton


def _joint_by_joint(skeleton, rotations, translations, monkeypatch):
    """forward_kinematics by its joint-by-joint loop (the path it takes on more than FEW_FRAMES frames)."""
    with monkeypatch.context() as m:
        m.setattr(fk, "FEW_FRAMES", -1)
        return fk.forward_kinematics(skeleton, rotations, translations)


def _two_roots() -> Skeleton:
    """Two hierarchies side by side, the second's joints interleaved with the first's (parents first still)."""
    parents = np.array([-1, 0, -1, 1, 2, 3, 4, 1])
    return Skeleton([f"j{i}" for i in range(8)], parents, np.random.default_rng(1).normal(size=(8, 3)))


@pytest.mark.parametrize("frames", [1, 2, 7, 60, fk.FEW_FRAMES, fk.FEW_FRAMES + 1])
def test_few_frames_give_the_loops_bits(builtin_lib, frames, monkeypatch):
    src = next(iter(builtin_lib.clips.values())).skeleton
    rng = np.random.default_rng(frames)
    for sk in (src, studio_skeleton(src, "unreal", 1.1), _two_roots()):
        nj = len(sk.parents)
        rot, tr = rng.normal(size=(frames, nj, 4)), rng.normal(size=(frames, nj, 3))
        got, want = fk.forward_kinematics(sk, rot, tr), _joint_by_joint(sk, rot, tr, monkeypatch)
        assert all(np.array_equal(g, w) for g, w in zip(got, want, strict=True))
    clip = next(iter(builtin_lib.clips.values()))          # a real clip's frames too
    part = slice(0, min(frames, clip.rotations.shape[0]))
    got = fk.forward_kinematics(clip.skeleton, clip.rotations[part], clip.translations[part])
    want = _joint_by_joint(clip.skeleton, clip.rotations[part], clip.translations[part], monkeypatch)
    assert all(np.array_equal(g, w) for g, w in zip(got, want, strict=True))
    roots, levels = fk._depth_levels(tuple(int(p) for p in _two_roots().parents))
    assert roots.tolist() == [0, 2] and [js.tolist() for js, _ in levels] == [[1, 4], [3, 6, 7], [5]]
