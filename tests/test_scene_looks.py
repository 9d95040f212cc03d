"""What other tools see of a stage beyond the motion: instancing, materials in the preview's colours, extentsHint,
kind, normals; on composed scenes (both forms), library clips and patch actors."""

from __future__ import annotations

import numpy as np
import pytest
from bpy_run import skinned_points
from click.testing import CliRunner
from conftest import SMALL_SCENE
from helpers import assert_valid_stage
from pxr import Usd, UsdGeom, UsdShade, UsdSkel

from usdinteract.cli import main
from usdinteract.palette import character_colors
from usdinteract.usd.scene_io import read_scene_characters, write_scene


def _chars(stage: Usd.Stage) -> list[Usd.Prim]:
    return list(stage.GetPrimAtPath("/Scene/Characters").GetChildren())


def _body(prim: Usd.Prim) -> Usd.Prim:
    pred = Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate)
    return next(p for p in Usd.PrimRange(prim, pred) if p.IsA(UsdGeom.Mesh))


def _diffuse(material: UsdShade.Material) -> np.ndarray:
    shader = material.ComputeSurfaceSource()[0]
    assert shader.GetIdAttr().Get() == "UsdPreviewSurface"
    return np.array(shader.GetInput("diffuseColor").Get())


def assert_extents_hold_the_body(stage: Usd.Stage, roots: list[Usd.Prim], step: float = 1.0) -> None:
    """Every SkelRoot's extentsHint (its local space) holds its skinned body at every ``step`` of its range."""
    t0, t1 = stage.GetStartTimeCode(), stage.GetEndTimeCode()
    times = list(np.arange(t0, t1 + 1e-9, step))
    xf = UsdGeom.XformCache()
    for root in roots:
        hint = np.array(UsdGeom.ModelAPI(root).GetExtentsHint(Usd.TimeCode.Default()))
        assert hint.shape == (2, 3), root.GetPath()
        world = skinned_points(stage, _body(root), times)
        for i, t in enumerate(times):  # back into the SkelRoot's local space
            xf.SetTime(Usd.TimeCode(t))
            inv = np.linalg.inv(np.asarray(xf.GetLocalToWorldTransform(root)))
            local = world[i] @ inv[:3, :3] + inv[3, :3]
            assert (local >= hint[0] - 1e-5).all() and (local <= hint[1] + 1e-5).all(), (root.GetPath(), t)


def test_preview_colours_each_character_as_its_material(small_scene):
    """The preview paints character i (in its reading order) with the colour the scene binds to that character."""
    from usdinteract.preview.scene import read_scene

    tracks = read_scene(small_scene)
    stage = Usd.Stage.Open(str(small_scene))
    bound = {}
    for prim in _chars(stage):
        mat = UsdShade.MaterialBindingAPI(_body(prim)).ComputeBoundMaterial()[0]
        bound[str(prim.GetPath())] = _diffuse(mat)
    colors = character_colors(len(tracks.characters), linear=True)  # what preview.shot paints with
    matched = 0
    for i, track in enumerate(tracks.characters):
        root = next(p for p in bound if track.path == p or track.path.startswith(p + "/"))
        np.testing.assert_allclose(bound[root], colors[i], rtol=1e-6)
        matched += 1
    assert matched == len(bound) > 1


def test_default_scene_characters_play_everywhere(small_scene):
    stage = Usd.Stage.Open(str(small_scene))
    assert Usd.ModelAPI(stage.GetPrimAtPath("/Scene")).GetKind() == "assembly"
    assert Usd.ModelAPI(stage.GetPrimAtPath("/Scene/Characters")).GetKind() == "group"
    chars = _chars(stage)
    colors = character_colors(len(chars), linear=True)
    for i, prim in enumerate(chars):
        assert not prim.IsInstanceable() and not prim.IsInstance(), prim.GetPath()
        assert Usd.ModelAPI(prim).GetKind() == "component" and Usd.ModelAPI(prim).IsModel()
        assert prim.HasAPI(UsdGeom.ModelAPI)
        body = _body(prim)
        assert body.HasAPI(UsdShade.MaterialBindingAPI) and body.HasAPI(UsdSkel.BindingAPI)
        mat = UsdShade.MaterialBindingAPI(body).ComputeBoundMaterial()[0]
        assert str(mat.GetPath()) == f"/Scene/Looks/Color_{i:02d}"
        np.testing.assert_allclose(_diffuse(mat), colors[i], rtol=1e-6)
        mesh = UsdGeom.Mesh(body)
        normals = mesh.GetNormalsAttr()
        assert mesh.GetNormalsInterpolation() == UsdGeom.Tokens.vertex
        assert len(normals.Get()) == len(mesh.GetPointsAttr().Get())
        assert np.allclose(np.linalg.norm(np.array(normals.Get()), axis=1), 1.0, atol=1e-5)
    assert_extents_hold_the_body(stage, chars, step=0.5)


def test_instanceable_form_is_an_option(small_scene, small_scene_object, builtin_lib, builtin_connected, tmp_path):
    out = tmp_path / "inst" / "SCENE.usda"
    rep = write_scene(small_scene_object, builtin_lib, out, library_path=builtin_connected, instanceable=True)
    assert rep.instanceable
    assert_valid_stage(out)
    stage = Usd.Stage.Open(str(out))
    chars = _chars(stage)
    assert all(p.IsInstance() for p in chars)
    assert len({p.GetPrototype() for p in chars}) == len(stage.GetPrototypes()) < len(chars)  # shared
    colors = character_colors(len(chars), linear=True)
    for i, prim in enumerate(chars):  # the binding sits on the instance root; the body inherits it
        mat = UsdShade.MaterialBindingAPI(_body(prim)).ComputeBoundMaterial()[0]
        np.testing.assert_allclose(_diffuse(mat), colors[i], rtol=1e-6)
    assert_extents_hold_the_body(stage, chars, step=2.0)
    # the same motion as the default form
    a, b = read_scene_characters(small_scene), read_scene_characters(out)
    assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


def test_compose_cli_instanceable_flag(builtin_connected, tmp_path):
    out = tmp_path / "SCENE.usda"
    arena = ",".join(str(v) for v in SMALL_SCENE["arena"])
    res = CliRunner().invoke(main, ["compose", str(builtin_connected), "-o", str(out), "--characters", "6",
                                    "--seconds", "2", "--arena", arena, "--instanceable"])
    assert res.exit_code == 0, res.output
    stage = Usd.Stage.Open(str(out))
    assert all(p.IsInstance() for p in _chars(stage))


@pytest.fixture(scope="module")
def library_stage(builtin_patched):
    return Usd.Stage.Open(str(builtin_patched))


def test_library_clips_and_actors_carry_bodies(library_stage, builtin_lib):
    stage = library_stage
    roots = [p for p in stage.Traverse() if p.IsA(UsdSkel.Root)]
    clips = [r for r in roots if r.GetParent().GetPath() == "/Library/Motion"]
    actors = [r for r in roots if r.GetName() == "Character"]
    assert len(clips) == len(builtin_lib.clips) and len(actors) == len(roots) - len(clips) > 0
    # one shared body per skeleton, abstract: the default traversal never meets it
    bodies = stage.GetPrimAtPath("/Library/Bodies")
    assert bodies.IsAbstract() and len(bodies.GetAllChildren()) == 1
    assert not any(p.GetPath().HasPrefix(bodies.GetPath()) for p in stage.Traverse())
    colors = character_colors(2, linear=True)
    for root in roots:
        body = root.GetChild("Body")
        assert body.IsA(UsdGeom.Mesh), root.GetPath()
        char = 1 if root in clips else int(root.GetParent().GetName()[-1])
        mat = UsdShade.MaterialBindingAPI(body).ComputeBoundMaterial()[0]
        np.testing.assert_allclose(_diffuse(mat), colors[char - 1], rtol=1e-6)
    assert_extents_hold_the_body(stage, clips + actors[::10], step=3.0)
