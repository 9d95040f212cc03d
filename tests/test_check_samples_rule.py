"""The check's AnimationSamples rule (validate.scene) and the project's rules run on the calling thread.

The rule's verdict on a value-clip asset is cached with the asset (usd.validate.scene._sample_sites), so a
broken clip must still be reported for every character it plays; a broken layer of one character's own for
that character only.
"""

from __future__ import annotations

from pxr import Sdf, Usd, UsdSkel, Vt

from usdinteract.usd.names import CHARACTERS
from usdinteract.usd.scene_layers import scene_layer_path
from usdinteract.usd.validate import SCENE, check_stage


def _clip_users(stage: Usd.Stage) -> dict[str, list[str]]:
    """Clip prim path -> the characters' animations that play it."""
    out: dict[str, list[str]] = {}
    for prim in stage.GetPrimAtPath(CHARACTERS).GetChildren():
        anim = stage.GetPrimAtPath(UsdSkel.BindingAPI(prim).GetAnimationSourceRel().GetTargets()[0])
        api = Usd.ClipsAPI(anim)
        out.setdefault(api.GetClipPrimPath("default"), []).append(str(anim.GetPath()))
    return out


def _samples_errors(root) -> list:
    return [i for i in check_stage(root) if i.validator == SCENE and "same time samples" in i.message]


def test_a_clip_with_a_missing_rotation_is_reported_for_every_character_playing_it(small_scene, builtin_connected,
                                                                                   stage_copy):
    stage_copy(builtin_connected)            # beside it, as the events layer's relative reference wants
    root = stage_copy(small_scene)
    assert not _samples_errors(root)
    users = _clip_users(Usd.Stage.Open(str(root)))
    clip_path, anims = max(users.items(), key=lambda kv: len(kv[1]))
    units = Sdf.Layer.FindOrOpen(str(scene_layer_path(root, "units")))
    rot = Sdf.Path(clip_path).AppendProperty("rotations")
    t = units.ListTimeSamplesForPath(rot)[5]
    units.EraseTimeSample(rot, t)
    units.Save()
    errs = _samples_errors(root)
    print(f"{clip_path}: played by {len(anims)}; {len(errs)} errors; {errs[0] if errs else None}")
    assert sorted(i.site for i in errs) == sorted(anims) and len(anims) >= 2
    assert all(clip_path in i.message for i in errs)


def test_one_characters_own_layer_out_of_step_is_reported_for_it_alone(small_scene, builtin_connected, stage_copy):
    stage_copy(builtin_connected)
    root = stage_copy(small_scene)
    stage = Usd.Stage.Open(str(root))
    first = next(iter(stage.GetPrimAtPath(CHARACTERS).GetChildren()))
    anim = UsdSkel.BindingAPI(first).GetAnimationSourceRel().GetTargets()[0]
    layer = Sdf.Layer.FindOrOpen(str(root))
    spec = Sdf.CreatePrimInLayer(layer, anim)
    spec.specifier = Sdf.SpecifierOver
    a = Sdf.AttributeSpec(spec, "translations", Sdf.ValueTypeNames.Float3Array)
    joints = len(stage.GetPrimAtPath(anim).GetAttribute("joints").Get())
    layer.SetTimeSample(a.path, 3.0, Vt.Vec3fArray(joints))     # translations at a time rotations are not
    layer.Save()
    errs = _samples_errors(root)
    assert [i.site for i in errs] == [str(anim)] and "SCENE.usda" in errs[0].message
