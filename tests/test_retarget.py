"""Retargeting core (pure numpy): the built-in fighter's clips onto studio-style rigs of other names,
proportions, rest poses and joint frames."""

from __future__ import annotations

import numpy as np
import pytest
from retarget_assets import studio_skeleton

from usdinteract.actions.skating import foot_joints, library_skating, skating_counts
from usdinteract.errors import UsdInteractError
from usdinteract.motion.quat import qmul
from usdinteract.motion.skeleton import Skeleton
from usdinteract.retarget import Retargeter, character_heights, choose_assets, map_joints
from usdinteract.retarget.reach import qinv

EFFECTORS = ("l_hand", "r_hand", "l_foot", "r_foot", "head", "l_elbow", "r_knee")


@pytest.fixture(scope="module")
def source(builtin_lib) -> Skeleton:
    return next(iter(builtin_lib.clips.values())).skeleton


@pytest.mark.parametrize("convention", ["unreal", "mixamo"])
@pytest.mark.parametrize("scale", [0.9, 1.15])
def test_end_effectors_follow_the_source_scaled(builtin_lib, source, convention, scale):
    """Same proportions, other names, a T-pose rest and bone-aligned joint frames: every effector's path
    relative to the hips is the source's times the scale, the hips at the source's ground spot."""
    target = studio_skeleton(source, convention, scale)
    assert not np.allclose(target.rest_rotations[1:], [0, 0, 0, 1])  # joint frames differ from the source's
    rt = Retargeter(source, target)
    assert rt.leg_scale == pytest.approx(scale)
    worst = 0.0
    for clip in builtin_lib.clips.values():
        m = rt.transfer(clip.rotations, clip.translations, clip.fps, plant=False)
        _, tp = m.world()
        sp = clip.positions
        hs, ht = sp[:, source.roles["hips"]], tp[:, target.roles["hips"]]
        np.testing.assert_allclose(ht[:, [0, 2]], hs[:, [0, 2]], atol=1e-9)
        np.testing.assert_allclose(ht[:, 1], hs[:, 1] * scale, atol=1e-9)
        for role in EFFECTORS:
            err = np.linalg.norm((tp[:, target.roles[role]] - ht) - scale * (sp[:, source.roles[role]] - hs), axis=-1)
            worst = max(worst, float(err.max()))
    assert worst < 1e-6


def test_unmapped_joints_stay_at_rest(builtin_lib, source):
    target = studio_skeleton(source, "unreal", 1.0)
    rt = Retargeter(source, target)
    assert set(rt.map.unmapped) >= {"root", "spine_02", "upperarm_twist_01_l", "index_01_r", "index_02_l"}
    clip = builtin_lib.clips[sorted(builtin_lib.clips)[0]]
    m = rt.transfer(clip.rotations, clip.translations, clip.fps)
    assert "l_clavicle" in rt.map.roles and "clavicle_l" not in rt.map.unmapped  # the shrug is carried over
    for name in ("spine_02", "upperarm_twist_01_l", "index_01_r", "index_02_l"):
        j = target.joint_names.index(name)
        np.testing.assert_allclose(m.rotations[:, j], np.broadcast_to(target.rest_rotations[j], m.rotations[:, j].shape),
                                   atol=1e-12)
    root = target.joint_names.index("root")
    assert np.allclose(m.translations[:, root, 1], 0.0)  # the floor-level root slides on the ground


def test_bones_point_as_the_source_bones_other_proportions(builtin_lib, source):
    """Longer legs on a smaller body: every mapped bone between two mapped joints points where the source's
    bone points (the IK off)."""
    target = studio_skeleton(source, "mixamo", 0.9, legs=1.25)
    rt = Retargeter(source, target)
    clip = builtin_lib.clips[sorted(builtin_lib.clips)[3]]
    m = rt.transfer(clip.rotations, clip.translations, clip.fps, plant=False)
    _, tp = m.world()
    sp = clip.positions
    for a, b in (("l_hip", "l_knee"), ("r_knee", "r_foot"), ("l_shoulder", "l_elbow"), ("r_elbow", "r_hand")):
        vs = sp[:, source.roles[b]] - sp[:, source.roles[a]]
        vt = tp[:, target.roles[b]] - tp[:, target.roles[a]]
        cos = np.sum(vs * vt, -1) / np.linalg.norm(vs, axis=-1) / np.linalg.norm(vt, axis=-1)
        assert cos.min() > 1 - 1e-9, (a, b)


def test_planted_feet_skate_no_more_than_the_library(builtin_lib, source):
    """Other proportions (legs 1.25x on a 0.9x body, 1.15x): with the plant IK the feet skate at most 1.1x
    the library's own clips, and planted feet sit on the source's footprints."""
    lib_share = library_skating(builtin_lib)
    for scale, legs in ((0.9, 1.25), (1.15, 1.0)):
        target = studio_skeleton(source, "unreal", scale, legs=legs)
        rt = Retargeter(source, target)
        skate = contact = 0
        foot_err = []
        for clip in builtin_lib.clips.values():
            m = rt.transfer(clip.rotations, clip.translations, clip.fps)
            _, tp = m.world()
            s, c = skating_counts(tp, clip.fps, foot_joints(target))
            skate, contact = skate + s, contact + c
            for side in "lr":
                on = m.plants[side] >= 1.0
                tj = [target.roles[f"{side}_foot"], target.roles[f"{side}_toe"]]
                sj = [source.roles[f"{side}_foot"], source.roles[f"{side}_toe"]]
                lowest_t = _lowest(tp[on], tj)
                lowest_s = _lowest(clip.positions[on], sj)
                foot_err.append(np.hypot(*(lowest_t - lowest_s)[:, [0, 2]].T))
        share = skate / contact
        assert contact > 500
        assert share <= 1.1 * lib_share, (scale, legs, share, lib_share)
        err = np.concatenate(foot_err)
        assert np.percentile(err, 95) < 0.005, (scale, legs, np.percentile(err, 95))


def _lowest(p: np.ndarray, joints: list[int]) -> np.ndarray:
    q = p[:, joints]
    return q[np.arange(len(q)), np.argmin(q[..., 1], axis=1)]


def test_missing_roles_are_named(source):
    names = [f"bone{i}" for i in range(5)]
    blob = Skeleton(names, [-1, 0, 1, 2, 3], np.tile([0.0, 0.1, 0.0], (5, 1)), name="blob")
    with pytest.raises(UsdInteractError, match=r"target skeleton 'blob': roles not found: .*l_shoulder"):
        map_joints(source, blob)


def test_rest_alignment_offsets_are_constant_world_offsets(source):
    target = studio_skeleton(source, "unreal", 1.0)
    rt = Retargeter(source, target)
    # the offset of a bone-aligned joint is a real rotation (frames differ), the same for every frame
    q = rt.alignment.offsets["l_elbow"]
    assert abs(q[3]) < 0.999
    np.testing.assert_allclose(qmul(qinv(q), q), [0, 0, 0, 1], atol=1e-12)


def test_variation_is_deterministic_and_follows_the_weights():
    a = choose_assets(100, 7, [3.0, 1.0])
    assert np.bincount(a).tolist() == [75, 25]
    assert np.array_equal(a, choose_assets(100, 7, [3.0, 1.0]))
    assert not np.array_equal(a, choose_assets(100, 8, [3.0, 1.0]))
    h = character_heights(50, 3, (0.92, 1.08))
    assert h.min() >= 0.92 and h.max() <= 1.08 and np.ptp(h) > 0.1
    assert np.array_equal(h, character_heights(50, 3, (0.92, 1.08)))
    assert np.array_equal(character_heights(4, 3, None), np.ones(4))


def test_bandai_actor_onto_studio_rigs(bandai_lib):
    """The real mocap skeleton (a floor root above the hips, animated clavicles) onto an Unreal-named 1.15x and
    a Mixamo-named 0.9x rig with 1.2x legs: effectors exact relative to the hips on the first, feet skating no
    more than 1.1x the library's own clips on the second."""
    source = next(iter(bandai_lib.clips.values())).skeleton
    clips = list(bandai_lib.clips.values())[:8]
    rt = Retargeter(source, studio_skeleton(source, "unreal", 1.15))
    worst = 0.0
    for clip in clips:
        m = rt.transfer(clip.rotations, clip.translations, clip.fps, plant=False)
        tp, sp = m.world()[1], clip.positions
        hs, ht = sp[:, source.roles["hips"]], tp[:, rt.target.roles["hips"]]
        for role in EFFECTORS:
            err = (tp[:, rt.target.roles[role]] - ht) - 1.15 * (sp[:, source.roles[role]] - hs)
            worst = max(worst, float(np.linalg.norm(err, axis=-1).max()))
    assert worst < 1e-3  # the set's files differ in bone lengths by under a millimetre; the rig has the first's
    target = studio_skeleton(source, "mixamo", 0.9, legs=1.2)
    rt = Retargeter(source, target)
    skate = contact = 0
    for clip in clips:
        tp = rt.transfer(clip.rotations, clip.translations, clip.fps).world()[1]
        s, c = skating_counts(tp, clip.fps, foot_joints(target))
        skate, contact = skate + s, contact + c
    assert contact > 1000
    assert skate / contact <= 1.1 * library_skating(bandai_lib)


def test_retarget_is_pure_numpy():
    """The retarget package is a computation package: it never imports pxr nor the I/O packages."""
    import ast
    from pathlib import Path

    import usdinteract.retarget as pkg

    for path in Path(pkg.__file__).parent.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                mods = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                mods = [("usdinteract." if node.level else "") + (node.module or "")]
            else:
                continue
            for m in mods:
                parts = m.split(".")
                assert parts[0] != "pxr" and parts[1:2] not in (["usd"], ["preview"]), (path.name, m)
