"""read_bvh against an independent parser + FK on the real mocap, and synthetic edge cases."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from helpers import DATA, bandai_files
from scipy.spatial.transform import Rotation

from usdinteract.motion import UNIT_SCALES, detect_scale, heading_angles, read_bvh
from usdinteract.motion.bvh import euler_to_quat
from usdinteract.motion.fk import forward_kinematics


# --- an independent reference: plain per-line parser, FK with rotation matrices ---------
def ref_parse(text: str):
    """(names, parents, offsets, channels per joint, motion (F, C)) the naive way."""
    names, parents, offsets, channels = [], [], [], []
    stack, in_end = [], 0
    lines = text.splitlines()
    i = 0
    while not lines[i].strip().startswith("MOTION"):
        w = lines[i].split()
        if w and w[0] in ("ROOT", "JOINT"):
            names.append(w[1])
            parents.append(stack[-1] if stack else -1)
            offsets.append(None)
            channels.append([])
            stack.append(len(names) - 1)
            i += 1  # the '{'
        elif w and w[0] == "End":
            in_end += 1
            i += 1
        elif w and w[0] == "OFFSET" and not in_end:
            offsets[stack[-1]] = [float(v) for v in w[1:4]]
        elif w and w[0] == "CHANNELS":
            channels[stack[-1]] = w[2:]
        elif w and w[0] == "}":
            if in_end:
                in_end -= 1
            else:
                stack.pop()
        i += 1
    nframes = int(lines[i + 1].split(":")[1])
    rows = [[float(v) for v in ln.split()] for ln in lines[i + 3 :] if ln.strip()]
    assert len(rows) == nframes
    return names, parents, np.array(offsets), channels, np.array(rows)


def ref_fk_metres(text: str, metres_per_unit: float) -> np.ndarray:
    """World joint positions (F, J, 3) in metres."""
    names, parents, offsets, channels, motion = ref_parse(text)
    nf = motion.shape[0]
    col = 0
    wrot, wpos = [], []
    for j in range(len(names)):
        t = np.tile(offsets[j], (nf, 1))
        order, angles = "", []
        for c in channels[j]:
            if c.endswith("position"):
                t[:, "XYZ".index(c[0])] = motion[:, col]
            else:
                order += c[0]
                angles.append(motion[:, col])
            col += 1
        m = (
            Rotation.from_euler(order, np.stack(angles, axis=1), degrees=True).as_matrix()
            if order else np.tile(np.eye(3), (nf, 1, 1))
        )
        t = t * metres_per_unit
        p = parents[j]
        if p < 0:
            wrot.append(m)
            wpos.append(t)
        else:
            wrot.append(wrot[p] @ m)
            wpos.append(wpos[p] + np.einsum("fij,fj->fi", wrot[p], t))
    return np.stack(wpos, axis=1)


@pytest.mark.parametrize("path", bandai_files(), ids=lambda p: p.stem.removeprefix("dataset-1_"))
def test_bandai_fk_matches_reference(path: Path, bandai_dir: Path) -> None:
    clip = read_bvh(path)  # default fps=30 = the native rate: no resampling
    assert clip.fps == 30.0 and clip.meta["source_fps"] == 30.0
    assert clip.meta["units"] == "cm" and clip.meta["scale"] == 0.01
    assert clip.name == path.stem and clip.source == str(path)
    ref = ref_fk_metres(path.read_text(), 0.01)  # Bandai is in centimetres
    assert clip.positions.shape == ref.shape
    err = np.abs(clip.positions - ref).max()
    assert err < 1e-3, f"max joint error {err * 1000:.3f} mm"
    # the hips really are about a metre up and the head higher (the data is upright)
    hips, head = clip.skeleton.index("hips"), clip.skeleton.index("head")
    assert 0.6 < np.median(ref[:, hips, 1]) < 1.0
    assert np.median(ref[:, head, 1]) > 1.2


@pytest.mark.parametrize("path", bandai_files(), ids=lambda p: p.stem.removeprefix("dataset-1_"))
def test_bandai_rest_pose_stands(path: Path, bandai_dir: Path) -> None:
    skel = read_bvh(path, fps=None).skeleton
    ident = np.tile([0.0, 0.0, 0.0, 1.0], (skel.num_joints, 1))
    assert not np.allclose(skel.rest_rotations, ident, atol=1e-3)
    _, rest = forward_kinematics(skel, skel.rest_rotations[None], skel.rest_translations[None])
    assert abs(np.degrees(heading_angles(skel, rest)[0])) < 5.0  # faces +Z
    rest = rest[0]
    feet = min(rest[skel.index(r), 1] for r in ("l_foot", "r_foot", "l_toe", "r_toe"))
    assert rest[skel.index("head"), 1] - feet > 1.3
    assert np.hypot(*rest[skel.index("hips"), [0, 2]]) < 1e-6
    # arms hang: both hands no higher than 10 cm above the hips
    for hand in ("l_hand", "r_hand"):
        assert rest[skel.index(hand), 1] < rest[skel.index("hips"), 1] + 0.1
    # identity really would lie sideways: the head is not above the hips there
    _, zero = forward_kinematics(skel, ident[None], skel.offsets[None])
    assert zero[0, skel.index("head"), 1] - zero[0, skel.index("hips"), 1] < 0.2


# --- small files (tests/data/bvh, described in tests/data/README.md) ---------------------
BVH = DATA / "bvh"


@pytest.mark.parametrize("unit", ["cm", "m", "cmu", "in", "mm"])
def test_unit_detection(unit: str) -> None:
    scale = UNIT_SCALES[unit]
    clip = read_bvh(BVH / f"humanoid_{unit}.bvh", fps=None)
    assert clip.meta["units"] == unit and clip.meta["scale"] == scale
    sk = clip.skeleton
    assert sk.standing_height() == pytest.approx(1.7, rel=1e-4)
    assert sk.end_sites[sk.index("head")] == pytest.approx([0, 0.12, 0], abs=1e-5)
    # frame 0: hips at 1 m, x advances 0.1 m per frame
    assert clip.translations[:, 0, 1] == pytest.approx([1.0] * 3, rel=1e-5)
    assert clip.translations[:, 0, 0] == pytest.approx([0.0, 0.1, 0.2], abs=1e-5)
    assert detect_scale(sk.scaled(1 / scale))[0] == unit


def test_units_override() -> None:
    p = BVH / "humanoid_cm.bvh"
    as_m = read_bvh(p, units="m", fps=None)
    assert as_m.meta["units"] == "m" and as_m.skeleton.standing_height() == pytest.approx(170.0, rel=1e-4)
    custom = read_bvh(p, units=0.02, fps=None)
    assert custom.meta["units"] == "custom" and custom.meta["scale"] == 0.02
    assert custom.skeleton.standing_height() == pytest.approx(3.4, rel=1e-4)
    with pytest.raises(ValueError, match="unknown units"):
        read_bvh(p, units="furlong")


def test_standing_zero_pose_keeps_identity_rest() -> None:
    sk = read_bvh(BVH / "humanoid_cm.bvh", fps=None).skeleton
    assert np.allclose(sk.rest_rotations, [0, 0, 0, 1])
    assert np.allclose(sk.rest_translations, sk.offsets)


def test_crlf_tabs_same_result() -> None:
    a = read_bvh(BVH / "humanoid_cm.bvh", fps=None)
    b = read_bvh(BVH / "humanoid_cm_tabs_crlf.bvh", fps=None)   # the same file with tabs and CRLF line ends
    assert b"\r\n" in (BVH / "humanoid_cm_tabs_crlf.bvh").read_bytes()
    assert b.fps == a.fps == 30.0
    assert np.array_equal(a.rotations, b.rotations) and np.array_equal(a.translations, b.translations)


def test_channel_orders_and_child_positions() -> None:
    # root 3 channels (ZXY) at OFFSET 1 2 3; A is ZYX, B is YXZ; C has 6 channels (positions replace OFFSET);
    # frame 0: root 10 20 30, A 40 -50 60, B 70 80 -30, C at 3 4 5; frame 1: C at 0 10 0 turned 90 about X
    clip = read_bvh(BVH / "chain_channel_orders.bvh", units="m", fps=None)
    r = clip.rotations
    for j, order, vals in ((0, "ZXY", [10, 20, 30]), (1, "ZYX", [40, -50, 60]), (2, "YXZ", [70, 80, -30])):
        want = Rotation.from_euler(order, vals, degrees=True)
        got = Rotation.from_quat(r[0, j])
        assert (want.inv() * got).magnitude() < 1e-9
        # a different order gives a different rotation: the order really is honoured
        other = Rotation.from_euler(order[::-1], vals, degrees=True)
        assert (other.inv() * got).magnitude() > 0.1
    assert clip.translations[:, 0] == pytest.approx(np.array([[1, 2, 3]] * 2))  # 3-channel root keeps OFFSET
    assert clip.translations[:, 3] == pytest.approx(np.array([[3, 4, 5], [0, 10, 0]]))
    assert clip.skeleton.end_sites == {3: pytest.approx([0, 4, 0])}
    # frame 1: only C rotates (90 about X): C sits at (1, 32, 3) from its position channels
    p = clip.positions
    assert p[1, 3] == pytest.approx([1, 32, 3])
    assert p[1, 2] == pytest.approx([1, 22, 3])


def test_euler_to_quat_matches_scipy() -> None:
    a = np.random.default_rng(3).uniform(-360, 360, (500, 3))
    for order in ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"):
        mine = Rotation.from_quat(euler_to_quat(order, a))
        assert (mine.inv() * Rotation.from_euler(order, a, degrees=True)).magnitude().max() < 1e-9
    one = Rotation.from_quat(euler_to_quat("Y", a[:, :1]))
    assert (one.inv() * Rotation.from_euler("Y", a[:, :1], degrees=True)).magnitude().max() < 1e-9


def test_relative_root_detected_and_overridden() -> None:
    # OFFSET holds the hip height (90), the Y channel is a small delta around 0 (1.5, -1): relative
    p = BVH / "chain_relative_root.bvh"
    rel = read_bvh(p, units="cm", fps=None)
    assert rel.meta["root_position"] == "relative"
    assert rel.translations[:, 0] == pytest.approx(np.array([[0.05, 0.915, -0.02], [0.06, 0.89, -0.02]]))
    ab = read_bvh(p, units="cm", fps=None, root_position="absolute")
    assert ab.meta["root_position"] == "absolute"
    assert ab.translations[:, 0] == pytest.approx(np.array([[0.05, 0.015, -0.02], [0.06, -0.01, -0.02]]))
    forced = read_bvh(p, units="cm", fps=None, root_position="relative")
    assert np.array_equal(forced.translations, rel.translations)


def test_absolute_root_detected() -> None:
    # Y channel (91, 89) near the OFFSET height (90): the standard absolute convention
    clip = read_bvh(BVH / "chain_absolute_root.bvh", units="cm", fps=None)
    assert clip.meta["root_position"] == "absolute"
    assert clip.translations[:, 0, 1] == pytest.approx([0.91, 0.89])


def test_resample_on_import() -> None:
    p = BVH / "humanoid_cm_120fps.bvh"
    native = read_bvh(p, fps=None)
    assert native.fps == 120.0 and native.num_frames == 121
    clip = read_bvh(p)
    assert clip.fps == 30.0 and clip.num_frames == 31 and clip.duration == pytest.approx(1.0)
    assert clip.meta["source_fps"] == 120.0
    # 30 fps samples fall on every 4th source frame
    assert np.allclose(clip.translations, native.translations[::4])
    d = Rotation.from_quat(clip.rotations.reshape(-1, 4)).inv() * Rotation.from_quat(
        native.rotations[::4].reshape(-1, 4)
    )
    assert d.magnitude().max() < 1e-9


def test_named_clip() -> None:
    clip = read_bvh(BVH / "humanoid_cm.bvh", name="hero_walk")
    assert clip.name == "hero_walk" and clip.source.endswith("humanoid_cm.bvh")
