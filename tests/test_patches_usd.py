"""Patches layer and patch export, checked through pxr's UsdSkel (not the project's evaluator)."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from helpers import (
    TORSO_RADIUS,
    assert_valid_stage,
    copy_stage,
    segment_distance,
    skel_joint_roles,
    skel_world_positions,
)
from pxr import Sdf, Usd, UsdGeom

from usdinteract import api
from usdinteract.usd.library_io import layer_path, read_library
from usdinteract.usd.patches_io import anim_layer_path, export_patch, read_patches
from usdinteract.usd.validate import check_stage, has_errors


def skel_world(stage: Usd.Stage, actor: Usd.Prim) -> tuple[np.ndarray, list[str], dict[str, int]]:
    """(F, J, 3) joint world positions of the actor's Skeleton via UsdSkel, joint names, roles."""
    names, roles = skel_joint_roles(actor)
    return skel_world_positions(stage, actor), names, roles


def played_units(stage: Usd.Stage, actor: Usd.Prim) -> list[tuple[Usd.Prim, float]]:
    """(ActionUnit prim, start time) per played unit, from the PatchActor's rel and unitStartTimes."""
    targets = actor.GetRelationship("units").GetTargets()
    order = actor.GetAttribute("usdinteract:unitOrder").Get()
    times = actor.GetAttribute("unitStartTimes").Get()
    return [(stage.GetPrimAtPath(targets[i]), float(t)) for i, t in zip(order, times, strict=True)]


@pytest.fixture(scope="module")
def built(build_once, builtin_patched, builtin_patches):
    """The built-in patches stage, its patches, and every patch exported (read-only, built once per run)."""
    def build(d: Path) -> None:
        for p in builtin_patches:
            export_patch(builtin_patched, p.name, d / f"{p.name}.usda")

    d = build_once("builtin-exports", build)
    return builtin_patched, builtin_patches, {p.name: d / f"{p.name}.usda" for p in builtin_patches}


def test_every_exported_patch_is_penetration_free_and_in_order(built):
    _, patches, exported = built
    assert len(patches) >= 25  # every builtin pattern yields at least one patch
    min_gap = np.inf
    for p in patches:
        stage = Usd.Stage.Open(str(exported[p.name]))
        assert UsdGeom.GetStageUpAxis(stage) == "Y" and UsdGeom.GetStageMetersPerUnit(stage) == 1.0
        assert stage.GetTimeCodesPerSecond() == 30 and stage.GetEndTimeCode() == round(p.duration * 30)
        patch = stage.GetDefaultPrim()
        assert patch.GetTypeName() == "UsdInteractInteractionPatch"
        actors = [patch.GetChild(f"Actor{c}") for c in (1, 2)]
        world = [skel_world(stage, a) for a in actors]
        (pa, _, ra), (pb, _, rb) = world
        assert pa.shape[0] == pb.shape[0] == round(p.duration * 30) + 1
        gap = segment_distance(pa[:, ra["hips"]], pa[:, ra["neck"]], pb[:, rb["hips"]], pb[:, rb["neck"]])
        min_gap = min(min_gap, float(gap.min()))
        assert gap.min() >= 2 * TORSO_RADIUS - 1e-3, (p.name, int(gap.argmin()), float(gap.min()))
        # the actions start in the pattern's order
        played = {c: played_units(stage, a) for c, a in zip((1, 2), actors, strict=True)}
        count = {1: 0, 2: 0}
        times = []
        for c, label in p.entries:
            unit, t = played[c][count[c]]
            count[c] += 1
            assert unit.GetAttribute("label").Get() == label
            times.append(t)
        assert times == sorted(times), (p.name, times)
        assert count == {c: len(played[c]) for c in (1, 2)}
    assert min_gap < 0.6  # the patches are close interactions, not two people far apart


def test_read_patches_round_trip(built):
    root, patches, exported = built
    back = read_patches(root)
    assert [b.name for b in back] == [p.name for p in patches]
    f32 = np.float32
    for p, b in zip(patches, back, strict=True):
        assert (b.pattern, b.entries, b.fps) == (p.pattern, list(p.entries), p.fps)
        for k in ("r", "theta1", "theta2", "delay", "score"):
            assert f32(getattr(b, k)) == f32(getattr(p, k)), k
        assert b.duration == p.duration
        np.testing.assert_array_equal(b.start_config.astype(f32), p.start_config.astype(f32))
        np.testing.assert_array_equal(b.end_config.astype(f32), p.end_config.astype(f32))
        assert {k: f32(v) for k, v in b.terms.items()} == {k: f32(v) for k, v in p.terms.items()}
        for a, ba in zip(p.actors, b.actors, strict=True):
            assert (ba.char, ba.units, ba.start_pose, ba.end_pose) == (a.char, a.units, a.start_pose, a.end_pose)
            assert ba.start_times == a.start_times
    # an exported stage reads back as the same patch
    one = read_patches(exported[patches[0].name])
    assert len(one) == 1 and one[0].actors[1].units == patches[0].actors[1].units


def test_check_library_and_exports_zero_errors(built):
    root, patches, exported = built
    assert_valid_stage(root, warnings=False)
    for p in patches[::5]:
        assert_valid_stage(exported[p.name], warnings=False)


def test_check_catches_broken_patch_order(built, tmp_path):
    root, patches, exported = built
    p = next(p for p in patches if p.actors[1].start_times[0] > 0)  # character 2 starts after character 1
    out = tmp_path / "broken.usda"
    shutil.copyfile(exported[p.name], out)
    layer = Sdf.Layer.FindOrOpen(str(out))
    spec = layer.GetPrimAtPath(f"/{p.name}/Actor2").attributes["unitStartTimes"]
    spec.default = [-1.0] + list(spec.default)[1:]
    layer.Save()
    issues = check_stage(out)
    assert has_errors(issues)
    assert any("starts at -1" in i.message for i in issues), issues


def test_rebuild_replaces_only_patch_layers(built, tmp_path):
    root, _, _ = built
    lib = copy_stage(root, tmp_path / "lib")
    d = lib.parent
    small = tmp_path / "small.toml"  # a different, smaller set: the rebuild must replace the patch layers
    small.write_text('[[pattern]]\nname = "a"\nsequence = ["1:jab", "2:hit_head"]\n'
                     '[[pattern]]\nname = "b"\nsequence = ["1:straight", "2:dodge"]\n')
    before = {f.name: f.read_bytes() for f in d.iterdir()}
    api.build_patches(lib, small, top_k=1, workers=1, progress=False)
    after = {f.name: f.read_bytes() for f in d.iterdir()}
    assert set(after) == set(before)
    for kind in ("motion", "actions"):
        assert after[layer_path(lib, kind).name] == before[layer_path(lib, kind).name]
    # the root already listed the patches layer: only its frame range follows the (shorter) patches
    old, new = Sdf.Layer.CreateAnonymous(".usda"), Sdf.Layer.OpenAsAnonymous(str(lib))
    old.ImportFromString(before[lib.name].decode())
    assert list(new.subLayerPaths) == list(old.subLayerPaths) and new.startTimeCode == old.startTimeCode
    clip_end = max(c.num_frames for c in read_library(lib).clips.values()) - 1
    assert new.endTimeCode == max(clip_end, Sdf.Layer.OpenAsAnonymous(str(anim_layer_path(lib))).endTimeCode)
    new.endTimeCode = old.endTimeCode
    assert new.ExportToString() == old.ExportToString()
    assert after[layer_path(lib, "patches").name] != before[layer_path(lib, "patches").name]
    assert after[anim_layer_path(lib).name] != before[anim_layer_path(lib).name]
    # same inputs: byte-identical layers
    api.build_patches(lib, small, top_k=1, workers=1, progress=False)
    again = {f.name: f.read_bytes() for f in d.iterdir()}
    assert again == after


def test_export_unknown_name_lists_patches(built, tmp_path):
    root, patches, _ = built
    with pytest.raises(Exception) as info:
        export_patch(root, "no_such_patch", tmp_path / "x.usda")
    msg = str(info.value)
    assert "no_such_patch" in msg and patches[0].name in msg and str(root) in msg and "\n" not in msg
    assert not (tmp_path / "x.usda").exists()


def test_library_layout_offsets_patches(built):
    root, patches, _ = built
    stage = Usd.Stage.Open(str(root))
    hips = []
    for p in patches[:4]:
        actor = stage.GetPrimAtPath(f"/Library/Patches/{p.name}/Actor1")
        pos, _, roles = skel_world(stage, actor)
        hips.append(pos[0, roles["hips"], [0, 2]])
    hips = np.array(hips)
    d = np.linalg.norm(hips[:, None] - hips[None], axis=-1)
    assert d[np.triu_indices(4, 1)].min() > 3.0  # laid out on the grid, not all at the origin
