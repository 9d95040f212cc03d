"""The built-in keyframed fighter library: labels, boundary poses, reach, contacts, root motion."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from usdinteract.actions.builtin import BUILTIN_LABELS, builtin_clips, builtin_library, builtin_skeleton
from usdinteract.motion.clip import heading_angles
from usdinteract.motion.fk import forward_kinematics
from usdinteract.motion.ik import two_bone_ik
from usdinteract.motion.skeleton import ROLES

LABELS = {
    "idle", "walk", "step_back", "sidestep", "turn_left", "turn_right", "jab", "straight", "low_kick",
    "high_kick", "avoid", "dodge", "hit_head", "hit_body", "knockdown", "getup",
}


@pytest.fixture(scope="module")
def lib():
    return builtin_library()


def _clip(lib, label):
    return lib.clips[f"builtin_{label}"]


def _aligned(clip, f):
    """Joint positions of frame ``f`` in its own root-heading frame."""
    pos = clip.positions[f]
    root = clip.root_positions()[f]
    return Rotation.from_rotvec([0.0, -clip.headings()[f], 0.0]).apply(pos - root)


def test_skeleton_roles_and_size():
    sk = builtin_skeleton()
    assert set(ROLES) <= set(sk.roles)
    assert sk.roles["l_shoulder"] == sk.joint_names.index("UpperArm_L")
    # zero rotation is a standing pose: head top at ~1.75 m, toes on the ground
    pos = forward_kinematics(sk, np.tile([0.0, 0.0, 0.0, 1.0], (1, sk.num_joints, 1)), sk.offsets[None])[1][0]
    top = pos[sk.index("Head")] + sk.end_sites[sk.index("Head")]
    assert 1.7 < top[1] < 1.8 and 0.0 <= pos[:, 1].min() < 0.03
    assert np.all(sk.parents < np.arange(sk.num_joints))
    assert sk.index("Head") in sk.end_sites and sk.index("Toes_R") in sk.end_sites


def test_exact_labels_and_units(lib):
    assert [u.label for u in lib.units] == list(BUILTIN_LABELS)
    assert set(lib.labels()) == LABELS and len(lib.units) == 16
    for u in lib.units:
        clip = lib.clips[u.clip]
        assert (u.start, u.end) == (0, clip.num_frames - 1)
        assert clip.fps == 30.0
    eff = {u.label: u.effector for u in lib.units}
    assert eff["jab"] == "Hand_L" and eff["straight"] == "Hand_R"
    assert eff["low_kick"] == eff["high_kick"] == "Foot_R"
    assert eff["hit_head"] == "Head" and eff["hit_body"] == "Chest"
    for u in lib.units:
        if u.label in ("jab", "straight", "low_kick", "high_kick", "hit_head", "hit_body"):
            assert 0 < u.key_frame < u.end
        if u.label in ("hit_head", "hit_body", "knockdown"):
            assert u.key_frame <= 3  # blow received right at the start


def test_durations(lib):
    dur = {u.label: lib.clips[u.clip].duration for u in lib.units}
    assert 0.4 <= dur["jab"] <= 0.6 and 0.5 <= dur["straight"] <= 0.7
    assert 0.85 <= dur["low_kick"] <= 1.15 and 0.85 <= dur["high_kick"] <= 1.15
    assert 1.2 <= dur["knockdown"] <= 1.4 and 1.6 <= dur["getup"] <= 2.0
    assert 1.0 <= dur["idle"] <= 2.0 and 1.0 <= dur["walk"] <= 1.4


def test_boundary_poses(lib):
    guard = _aligned(_clip(lib, "idle"), 0)
    down = _aligned(_clip(lib, "knockdown"), -1)
    assert np.abs(guard - down).max() > 0.5  # the two standard poses really differ
    for u in lib.units:
        clip = lib.clips[u.clip]
        first = down if u.label == "getup" else guard
        last = down if u.label == "knockdown" else guard
        assert np.abs(_aligned(clip, 0) - first).max() < 1e-3, u.label
        assert np.abs(_aligned(clip, -1) - last).max() < 1e-3, u.label
        # starts at the origin facing +Z: hips over the origin
        assert np.linalg.norm(clip.root_positions()[0]) < 1e-9


def test_guard_stance(lib):
    clip = _clip(lib, "idle")
    sk = clip.skeleton
    p = clip.positions[0]
    fl, fr = p[sk.index("Foot_L")], p[sk.index("Foot_R")]
    assert 0.35 <= fl[2] - fr[2] <= 0.5  # lead (left) foot forward
    head = p[sk.index("Head")]
    for side in "LR":
        fist = p[sk.index(f"Hand_{side}")]
        assert 1.3 <= fist[1] <= 1.5
        assert 0.05 <= fist[2] - head[2] <= 0.35
    assert p[sk.index("Hand_L")][2] > p[sk.index("Hand_R")][2]
    knee = p[sk.index("LowerLeg_L")]
    assert knee[2] > (p[sk.index("UpperLeg_L")][2] + fl[2]) / 2  # knee bent forward
    # pelvis bladed to the right
    across = p[sk.index("UpperLeg_L")] - p[sk.index("UpperLeg_R")]
    yaw = np.degrees(np.arctan2(-across[2], across[0]))
    assert -32 <= yaw <= -18


def _key(lib, label):
    u = next(u for u in lib.units if u.label == label)
    return lib.clips[u.clip], u


@pytest.mark.parametrize("label,side,reach", [("jab", "L", 0.55), ("straight", "R", 0.6)])
def test_punch_reach(lib, label, side, reach):
    clip, u = _key(lib, label)
    sk = clip.skeleton
    p = clip.positions[u.key_frame]
    fist, chest = p[sk.index(f"Hand_{side}")], p[sk.index("Chest")]
    assert fist[2] - chest[2] >= reach
    assert 1.3 <= fist[1] <= 1.7
    # the punch peaks at the key frame
    z = clip.positions[:, sk.index(f"Hand_{side}"), 2]
    assert abs(int(np.argmax(z)) - u.key_frame) <= 1


def test_kicks(lib):
    clip, u = _key(lib, "high_kick")
    foot = clip.positions[:, clip.skeleton.index("Foot_R")]
    assert foot[u.key_frame, 1] > 1.3 and foot[u.key_frame, 2] > 0.4
    # roundhouse: the hips and shoulders turn through more than 90 degrees toward the lead side
    h = heading_angles(clip.skeleton, clip.positions)
    assert np.degrees(h[u.key_frame] - h[0]) > 90
    clip, u = _key(lib, "low_kick")
    foot = clip.positions[:, clip.skeleton.index("Foot_R")]
    assert 0.3 <= foot[u.key_frame, 1] <= 0.7 and foot[u.key_frame, 2] > 0.4


def test_hit_reactions_recoil(lib):
    clip, u = _key(lib, "hit_head")
    head = clip.positions[:, clip.skeleton.index("Head")]
    window = head[u.key_frame:u.key_frame + int(0.3 * clip.fps) + 1, 2]
    assert head[u.key_frame, 2] - window.min() >= 0.1
    clip, u = _key(lib, "hit_body")
    sk = clip.skeleton
    wq = clip.world[0][:, sk.index("Chest")]
    up = Rotation.from_quat(wq).apply([0.0, 1.0, 0.0])
    bend = np.degrees(np.arcsin(np.clip(up[:, 2], -1, 1)))  # forward tilt of the chest
    assert bend[u.key_frame: u.key_frame + 12].max() - bend[0] >= 25
    assert clip.root_positions()[-1, 2] < -0.1  # stepped back


def test_evasions(lib):
    clip, u = _key(lib, "avoid")
    head = clip.positions[:, clip.skeleton.index("Head")]
    assert head[0, 2] - head[:, 2].min() >= 0.15
    clip, u = _key(lib, "dodge")
    head = clip.positions[:, clip.skeleton.index("Head")]
    off = head - head[0]
    assert off[:, 1].min() <= -0.15  # ducks
    moved = np.linalg.norm(off[:, [0, 1]], axis=1).max()
    assert 0.2 <= moved <= 0.35


def test_knockdown_and_getup(lib):
    clip = _clip(lib, "knockdown")
    sk = clip.skeleton
    p = clip.positions[-1]
    assert p[sk.index("Hips"), 1] < 0.3 and p[sk.index("Head"), 1] < 0.4
    assert clip.root_positions()[-1, 2] < -0.4  # fell backward
    assert p[sk.index("Head"), 2] < p[sk.index("Hips"), 2]  # lying with the head behind
    up = _clip(lib, "getup")
    assert up.positions[-1, sk.index("Head"), 1] > 1.45


@pytest.mark.parametrize("label", ["idle", "jab", "avoid", "dodge"])
def test_feet_planted(lib, label):
    clip = _clip(lib, label)
    sk = clip.skeleton
    for name in ("Foot_L", "Foot_R", "Toes_L", "Toes_R"):
        tr = clip.positions[:, sk.index(name)]
        assert np.linalg.norm(tr - tr[0], axis=1).max() < 0.01, name


def test_ground_and_speed(lib):
    for u in lib.units:
        clip = lib.clips[u.clip]
        pos = clip.positions
        assert pos[..., 1].min() >= -0.01, u.label
        speed = np.linalg.norm(np.diff(pos, axis=0), axis=-1) * clip.fps
        assert speed.max() <= 8.0, (u.label, speed.max())
        assert max(clip.meta["ik_error"].values()) < 0.03, u.label


def test_stepping_feet_do_not_slide(lib):
    """In locomotion every foot is either planted (still) or clearly lifted."""
    for label in ("walk", "step_back", "sidestep", "turn_left", "turn_right"):
        clip = _clip(lib, label)
        sk = clip.skeleton
        for name in ("Foot_L", "Foot_R"):
            tr = clip.positions[:, sk.index(name)]
            grounded = tr[:, 1] < 0.08 + 0.002
            v = np.linalg.norm(np.diff(tr[:, [0, 2]], axis=0), axis=1)
            assert v[grounded[1:] & grounded[:-1]].max(initial=0.0) < 0.01, (label, name)
            assert tr[:, 1].max() > 0.1  # every foot takes a step


@pytest.mark.parametrize(
    "label,dx,dz,dyaw",
    [("walk", 0.0, 0.75, 0.0), ("step_back", 0.0, -0.4, 0.0), ("sidestep", 0.4, 0.0, 0.0),
     ("turn_left", 0.0, 0.0, 60.0), ("turn_right", 0.0, 0.0, -60.0)],
)
def test_root_motion(lib, label, dx, dz, dyaw):
    clip = _clip(lib, label)
    root = clip.root_positions()
    assert np.allclose(root[-1, [0, 2]], [dx, dz], atol=0.01)
    h = clip.headings()
    assert np.degrees(h[-1] - h[0]) == pytest.approx(dyaw, abs=0.5)


def test_fps_and_determinism():
    a = builtin_clips(30.0)
    b = builtin_clips(30.0)
    assert all(np.array_equal(a[k].rotations, b[k].rotations) for k in a)
    c = builtin_clips(60.0)
    for k in a:
        assert c[k].num_frames - 1 == pytest.approx(2 * (a[k].num_frames - 1), abs=1)
        assert np.abs(c[k].positions[-1] - a[k].positions[-1]).max() < 1e-6
    lib60 = builtin_library(60.0)
    jab = next(u for u in lib60.units if u.label == "jab")
    assert jab.key_frame == 12


def test_two_bone_ik_reaches():
    rng = np.random.default_rng(0)
    start = rng.normal(size=(50, 3))
    dirs = rng.normal(size=(50, 3))
    target = start + dirs / np.linalg.norm(dirs, axis=1, keepdims=True) * rng.uniform(0.1, 0.8, (50, 1))
    pole = rng.normal(size=(50, 3))
    up, lo, mid, end = two_bone_ik(start, target, pole, 0.43, 0.41)
    assert np.allclose(end, target, atol=1e-9)
    assert np.allclose(np.linalg.norm(mid - start, axis=1), 0.43)
    assert np.allclose(np.linalg.norm(end - mid, axis=1), 0.41)
    # bones follow the rotations: rest bone (0, -1, 0) maps onto each segment
    assert np.allclose(up.apply([0.0, -0.43, 0.0]), mid - start, atol=1e-9)
    assert np.allclose(lo.apply([0.0, -0.41, 0.0]), end - mid, atol=1e-9)
    # the middle joint bends toward the pole side
    u = (target - start) / np.linalg.norm(target - start, axis=1, keepdims=True)
    perp = pole - np.sum(pole * u, axis=1, keepdims=True) * u
    assert np.all(np.sum((mid - start) * perp, axis=1) > 0)
    # out of reach: fully extended toward the target
    far = start + u * 2.0
    _, _, _, end = two_bone_ik(start, far, pole, 0.43, 0.41)
    assert np.allclose(np.linalg.norm(end - start, axis=1), 0.84 * 0.9995)
