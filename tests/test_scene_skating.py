"""Foot skating of written scenes, read back through UsdSkel (usd.scene_quality), and the check's SceneSkating rule."""

from __future__ import annotations

from pxr import Gf, Sdf, Usd, UsdGeom

from usdinteract.actions.skating import library_skating
from usdinteract.usd.names import CHARACTERS
from usdinteract.usd.scene_quality import SKATING_RATIO, scene_skating
from usdinteract.usd.validate import SKATING, check_stage


def test_composed_scene_skates_no_more_than_its_library(small_scene, builtin_lib):
    m = scene_skating(Usd.Stage.Open(str(small_scene)))
    print(f"small scene: {m.scene_share:.1%} of {m.scene[1]} contact frames skate, library {m.library_share:.1%}, "
          f"ratio {m.ratio:.2f}")
    assert m.characters == 12 and m.clips == len(builtin_lib.clips)
    assert abs(m.library_share - library_skating(builtin_lib)) < 1e-6  # the stage reads what the library holds
    assert m.scene[1] > 1000 and m.ratio <= SKATING_RATIO
    assert not [i for i in check_stage(small_scene) if i.validator == SKATING]


def test_check_warns_about_a_sliding_foot(small_scene, tmp_path):
    """A root layer over the scene (its library reference still resolves) that glides one character over the
    ground at 1.5 m/s while it plays: its feet slide, the check warns."""
    scene = Usd.Stage.Open(str(small_scene))
    first = next(p for p in scene.GetPrimAtPath(CHARACTERS).GetChildren())
    fps, end = scene.GetTimeCodesPerSecond(), int(scene.GetEndTimeCode())
    xf = UsdGeom.Xformable(first)
    start = [xf.ComputeLocalToWorldTransform(float(t)).ExtractTranslation() for t in range(end + 1)]
    root = tmp_path / "SLIDE.usda"
    layer = Sdf.Layer.CreateNew(str(root))
    layer.subLayerPaths.append(str(small_scene))
    for key in ("upAxis", "metersPerUnit", "timeCodesPerSecond", "defaultPrim", "startTimeCode", "endTimeCode"):
        layer.pseudoRoot.SetInfo(key, scene.GetRootLayer().pseudoRoot.GetInfo(key))
    spec = Sdf.CreatePrimInLayer(layer, first.GetPath())
    spec.specifier = Sdf.SpecifierOver
    a = Sdf.AttributeSpec(spec, "xformOp:translate", Sdf.ValueTypeNames.Double3)
    for t in range(end + 1):
        p = start[t]
        layer.SetTimeSample(a.path, float(t), Gf.Vec3d(p[0] + 1.5 * t / fps, p[1], p[2]))
    layer.Save()
    m = scene_skating(Usd.Stage.Open(str(root)))
    assert m.ratio > SKATING_RATIO
    warned = [i for i in check_stage(root) if i.validator == SKATING]
    assert len(warned) == 1 and warned[0].severity == "warning" and "times the library's own clips" in warned[0].message
    print(warned[0])
