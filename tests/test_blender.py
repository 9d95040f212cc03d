"""Blender round trips: a composed scene, a patch export and a library imported by Blender's own USD importer
(``bpy`` from PyPI, run in a subprocess by ``bpy_run``) play as pxr's UsdSkel says they do.

For every stage: one armature per character (SkelRoot), each with its own action; every bone head where pxr's
UsdSkel puts the joint (within 1 cm) at three or more frames per character; every skinned body mesh deformed by
its armature, its evaluated vertices where pxr's skinning puts them and moving between frames; the material's
base colour the palette colour ``preview`` gives the character. Skipped, with the reason, where no Python with
``bpy`` is found (``make test`` installs one into ``.venv-blender``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from bpy_run import blender_python, default_frames, round_trip, skeletons
from pxr import Usd, UsdSkel

from usdinteract.palette import character_colors
from usdinteract.usd.patches_io import export_patch, read_patches

_PY, _WHY = blender_python()
pytestmark = pytest.mark.skipif(_PY is None, reason=_WHY)

TOLERANCE = 0.01  # m: joints and vertices, Blender against pxr
MOVES = 0.01      # m: a moving body has a vertex that travels at least this far between the frames compared


def skel_roots(path: Path) -> list[Usd.Prim]:
    stage = Usd.Stage.Open(str(path))
    return [p for p in stage.Traverse() if p.IsA(UsdSkel.Root)]


def assert_plays_in_blender(rt, roots: list[Usd.Prim], meshes: int = 1) -> None:
    """The RoundTrip assertions shared by every stage kind (see the module docstring)."""
    assert len(rt.report["armatures"]) == len(roots) == len(rt.pxr_joints), "one armature per character"
    assert all(len(f) >= 3 for f in rt.frames.values()), rt.frames
    unanimated = [k for k, a in rt.actions.items() if a is None]
    assert not unanimated, f"armatures without an action: {unanimated[:5]}"
    err = rt.joint_error()
    assert err < TOLERANCE, f"Blender bone heads {err * 100:.2f} cm from pxr's joints"
    assert len(rt.blender_points) == len(roots) * meshes, "every skinned mesh of every character"
    assert set(rt.mesh_skeleton.values()) == set(rt.pxr_joints), "every armature deforms its body"
    def travel(points: np.ndarray) -> float:  # the farthest any vertex gets from its place at the first frame
        return float(np.linalg.norm(points[1:] - points[:1], axis=-1).max())

    moving = {k for k, p in rt.pxr_points.items() if travel(p) > MOVES}
    assert len(moving) >= 0.9 * len(rt.pxr_points), f"only {len(moving)} bodies move at the frames compared"
    still = sorted(k for k in moving if travel(rt.blender_points[k]) <= MOVES)
    assert not still, f"bodies that move in pxr but not in Blender: {still[:5]}"
    err = rt.point_error()
    assert err < TOLERANCE, f"Blender's deformed vertices {err * 100:.2f} cm from pxr's skinned points"
    assert all(m["custom_normals"] for m in rt.report["meshes"].values()), "authored normals imported"


def test_composed_scene_plays_in_blender(small_scene, tmp_path):
    rt = round_trip(small_scene, tmp_path)
    roots = skel_roots(small_scene)
    assert_plays_in_blender(rt, roots)
    # the frames compared are the scene's first, middle and last
    stage = Usd.Stage.Open(str(small_scene))
    first, last = int(stage.GetStartTimeCode()), int(stage.GetEndTimeCode())
    assert {f[0] for f in rt.frames.values()} == {first} and {f[-1] for f in rt.frames.values()} == {last}
    # character i wears palette colour i (linear), as in the preview
    colors = character_colors(len(roots), linear=True)
    for i, root in enumerate(roots):
        got = rt.colors[f"{root.GetPath()}/Body"]
        np.testing.assert_allclose(got, colors[i], atol=1e-6)


def test_patch_export_plays_in_blender(builtin_patched, tmp_path):
    name = read_patches(builtin_patched)[3].name
    out = export_patch(builtin_patched, name, tmp_path / "export" / f"{name}.usda")
    rt = round_trip(out, tmp_path / "blender")
    assert_plays_in_blender(rt, skel_roots(out))
    colors = character_colors(2, linear=True)
    for char in (1, 2):
        np.testing.assert_allclose(rt.colors[f"/{name}/Actor{char}/Character/Body"], colors[char - 1], atol=1e-6)


def test_library_plays_in_blender(builtin_patched, tmp_path):
    # every clip and every patch actor; frames on a 6-frame grid keep the ones Blender evaluates few, five per
    # skeleton: an actor whose part is over early (a flank attacker's jab) holds still from the middle on
    stage = Usd.Stage.Open(str(builtin_patched))
    frames = {str(s.GetPath()): default_frames(stage, s, count=5, grid=6) for s in skeletons(stage)}
    rt = round_trip(builtin_patched, tmp_path, frames=frames, vertex_step=8)
    roots = skel_roots(builtin_patched)
    assert len([r for r in roots if "/Motion/" in str(r.GetPath())]) == 16
    assert_plays_in_blender(rt, roots)
    # Blender plays the stage's range: it covers the longest patch
    last = max(f[-1] for f in rt.frames.values())
    assert rt.report["frame_end"] >= last


def test_retargeted_scene_plays_in_blender(small_scene, tmp_path):
    """The small scene retargeted onto a Z-up, centimetre, Unreal-named asset with bone-aligned joints and a
    height range: every character plays and deforms its asset's mesh as pxr says, in its look's colour."""
    from retarget_assets import studio_skeleton, write_asset

    from usdinteract import api
    from usdinteract.actions.builtin_rig import builtin_skeleton

    asset = write_asset(tmp_path / "assets" / "brute.usda", studio_skeleton(builtin_skeleton(), "unreal", 1.1),
                        z_up=True, meters_per_unit=0.01, root="/Brute")
    out = tmp_path / "retargeted" / "SCENE.usda"
    api.retarget(small_scene, out, character=[str(asset)], height_range=(0.92, 1.08))
    rt = round_trip(out, tmp_path / "blender")
    roots = skel_roots(out)
    assert_plays_in_blender(rt, roots, meshes=2)
    colors = character_colors(12, linear=True)
    for i, root in enumerate(roots):
        for mesh in ("Body", "Head"):
            np.testing.assert_allclose(rt.colors[f"{root.GetPath()}/Geo/{mesh}"], colors[i % 12], atol=1e-6)


def test_composed_cast_plays_in_blender(builtin_connected, tmp_path):
    """Composed onto two assets (Z-up centimetres, Unreal names; Mixamo names with 1.2x legs) with a height range:
    each asset's units are one shared value clip, each character scaled by its stride on its root; Blender
    plays every character and deforms its mesh as pxr says."""
    from conftest import SMALL_SCENE
    from retarget_assets import studio_skeleton, write_asset

    from usdinteract import api
    from usdinteract.actions.builtin_rig import builtin_skeleton

    brute = write_asset(tmp_path / "assets" / "brute.usda", studio_skeleton(builtin_skeleton(), "unreal", 1.1),
                        z_up=True, meters_per_unit=0.01, root="/Brute")
    scout = write_asset(tmp_path / "assets" / "scout.usda",
                        studio_skeleton(builtin_skeleton(), "mixamo", 0.9, legs=1.2), root="/Scout")
    out = tmp_path / "cast" / "SCENE.usda"
    res = api.compose(builtin_connected, out, progress=False, character=[f"{brute}=2", str(scout)],
                      height_range=(0.92, 1.08), **SMALL_SCENE)
    assert res.retarget.report.reuse and (out.parent / "SCENE_units.usdc").is_file()
    rt = round_trip(out, tmp_path / "blender")
    assert_plays_in_blender(rt, skel_roots(out), meshes=2)


def test_long_legged_crowd_plays_in_blender(builtin_lib, builtin_patches, builtin_table, builtin_tracks, tmp_path):
    """A crowd composed for 1.2x legs, written on the library body: each character's root carries a uniform scale
    over its shared clips (translate, rotateY, scale); Blender plays the scaled bodies as pxr does."""
    from conftest import SMALL_SCENE

    from usdinteract.compose.composer import compose
    from usdinteract.compose.spatial import BodyScales
    from usdinteract.usd.scene_io import write_scene

    scene = compose(builtin_lib, builtin_patches, builtin_table, tracks=builtin_tracks, **SMALL_SCENE,
                    body_scale=BodyScales.uniform(1.2, 1.2, 1.2))
    out = write_scene(scene, builtin_lib, tmp_path / "scene" / "SCENE.usda").root
    rt = round_trip(out, tmp_path / "blender")
    assert_plays_in_blender(rt, skel_roots(out))
