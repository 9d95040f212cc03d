"""Concatenation: ground continuity and no joint pops at junctions."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from usdinteract.actions.blend import concatenate, offset_crossfade, smoothstep
from usdinteract.ground import wrap_angle
from usdinteract.motion.clip import MotionClip

pytest.importorskip("usdinteract.motion.bvh")


def _jumps(c: MotionClip) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame, per-joint local joint-angle change (rad) and world joint displacement (m), (F-1, J)."""
    a = Rotation.from_quat(c.rotations[:-1].reshape(-1, 4))
    b = Rotation.from_quat(c.rotations[1:].reshape(-1, 4))
    ang = (a.inv() * b).magnitude().reshape(c.num_frames - 1, -1)
    pos = np.linalg.norm(np.diff(c.positions, axis=0), axis=2)
    return ang, pos


def _junction_excess(lib, seq, blend_frames: int) -> tuple[float, float]:
    """Worst (junction jump - largest jump of the same joint inside the source units), angle and position."""
    out = concatenate(lib, seq, blend_frames=blend_frames)
    assert out.num_frames == sum(u.num_frames for u in seq) - (len(seq) - 1)
    ang, pos = _jumps(out)
    inner = [_jumps(lib.unit_motion(u)) for u in seq]
    max_ang = np.max([a.max(axis=0) for a, _ in inner], axis=0)  # per joint
    max_pos = np.max([p.max(axis=0) for _, p in inner], axis=0)
    ea = ep = -np.inf
    for s in out.meta["segment_starts"][1:]:
        window = slice(s - 1, s + blend_frames + 1)
        ea = max(ea, float((ang[window].max(axis=0) - max_ang).max()))
        ep = max(ep, float((pos[window].max(axis=0) - max_pos).max()))
    return ea, ep


def test_reordered_strikes_have_no_pops(bandai_lib) -> None:
    lib = bandai_lib
    by = {u.name: u for u in lib.units}
    seq = [by[f"punch_normal_001_jab_0{i}"] for i in (2, 4, 1)] + [by["punch_normal_002_straight_03"],
                                                                    by["punch_normal_001_jab_05"]]
    ea, ep = _junction_excess(lib, seq, 6)
    assert ea <= 0.02 and ep <= 0.01
    # the same joins without the crossfade do pop: the test can tell
    ea0, ep0 = _junction_excess(lib, seq, 0)
    assert ea0 > 0.05 or ep0 > 0.03


def test_ground_placement_continues(bandai_lib) -> None:
    lib = bandai_lib
    by = lib.units_by_label()
    walk = by["walk"][0]  # the loop cycle
    assert walk.clip == "walk_normal_002"
    seq = [walk, by["step_back"][0], walk, walk]
    out = concatenate(lib, seq)
    root, head = out.root_positions(), out.headings()
    pieces = [lib.unit_motion(u) for u in seq]
    for s, nxt in zip(out.meta["segment_starts"][1:], pieces[1:], strict=True):
        # the junction frame is the previous unit's last pose, and motion continues smoothly from there
        assert np.linalg.norm(root[s + 1] - root[s]) < 0.1
        # the next unit's own ground travel, rotated by the heading difference, is reproduced
        d_src = nxt.root_positions()[-1] - nxt.root_positions()[0]
        s_end = s + nxt.num_frames - 1
        assert np.isclose(np.linalg.norm(root[s_end] - root[s]), np.linalg.norm(d_src), atol=0.03)
        assert abs(wrap_angle(head[s_end] - head[s] - (nxt.headings()[-1] - nxt.headings()[0]))) < 0.05
    # walk forward, back, then two cycles forward: net = 3 walks - 1 back along the facing
    net = np.linalg.norm(root[-1] - root[0])
    assert 3 * 1.58 - 1.2 - 0.4 < net < 3 * 1.58 - 1.2 + 0.4


def test_smoothstep() -> None:
    x = np.array([-1.0, 0.0, 0.25, 0.5, 0.75, 1.0, 2.0])
    assert np.array_equal(smoothstep(x), [0.0, 0.0, 0.15625, 0.5, 0.84375, 1.0, 1.0])


def test_offset_crossfade_lands_on_the_target_and_fades_out() -> None:
    rng = np.random.default_rng(0)
    rot = Rotation.random(5 * 3, random_state=1).as_quat().reshape(5, 3, 4)
    tr = rng.normal(size=(5, 3, 3))
    to_rot = Rotation.random(3, random_state=2).as_quat()
    to_tr = rng.normal(size=(3, 3))
    fade = np.array([1.0, 0.7, 0.3, 0.1, 0.0])
    before = rot.copy(), tr.copy()
    r, t = offset_crossfade(rot, tr, to_rot, to_tr, fade)
    assert r.shape == rot.shape and t.shape == tr.shape
    assert np.array_equal(rot, before[0]) and np.array_equal(tr, before[1])  # new arrays, inputs kept
    # weight 1 on the first frame: the target pose; weight 0: the frame unchanged
    assert (Rotation.from_quat(r[0]).inv() * Rotation.from_quat(to_rot)).magnitude().max() < 1e-12
    assert np.abs(t[0] - to_tr).max() < 1e-12
    assert (Rotation.from_quat(r[-1]).inv() * Rotation.from_quat(rot[-1])).magnitude().max() < 1e-12
    assert np.array_equal(t[-1], tr[-1])
    # in between, the offset is the first frame's, scaled: the frames keep their own motion
    delta = Rotation.from_quat(to_rot) * Rotation.from_quat(rot[0]).inv()
    for f in (1, 2, 3):
        off = Rotation.from_quat(r[f]) * Rotation.from_quat(rot[f]).inv()
        assert np.abs(off.as_rotvec() - fade[f] * delta.as_rotvec()).max() < 1e-12
        assert np.abs(t[f] - tr[f] - fade[f] * (to_tr - tr[0])).max() < 1e-12
