"""``usdinteract package``: a scene and every layer it needs (the library's too) in one .usdz or one folder, that
opens and plays in pxr and in Blender after the original folders are gone; moved scene folders; bad input."""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from bpy_run import blender_python, round_trip
from click.testing import CliRunner
from helpers import assert_one_line_error, assert_valid_stage, skel_world_positions
from pxr import Usd, UsdSkel

from usdinteract import api
from usdinteract.cli import main


def _copy_scene_and_library(small_scene: Path, library: Path, dest: Path) -> Path:
    """Copies of the scene's folder and its library's folder side by side under ``dest`` (the relative path
    between them kept); the copied scene root."""
    for folder in (small_scene.parent, library.parent):
        shutil.copytree(folder, dest / folder.name, copy_function=shutil.copyfile)
    return dest / small_scene.parent.name / small_scene.name


def _motion(path: Path) -> dict[str, np.ndarray]:
    """Character prim name -> joint world positions (F, J, 3) of every frame, through pxr's UsdSkel."""
    stage = Usd.Stage.Open(str(path))
    assert stage, path
    chars = stage.GetPrimAtPath("/Scene/Characters").GetChildren()
    assert chars and all(c.IsA(UsdSkel.Root) for c in chars)
    return {c.GetName(): skel_world_positions(stage, c) for c in chars}


@pytest.fixture
def packaged(small_scene, builtin_connected, tmp_path):
    """(.usdz, folder package, the scene's motion before packaging), made from copies that are then deleted."""
    src = _copy_scene_and_library(small_scene, builtin_connected, tmp_path / "src")
    before = _motion(src)
    usdz, folder = tmp_path / "out" / "SCENE.usdz", tmp_path / "out" / "SCENE_pkg"
    res = CliRunner().invoke(main, ["package", str(src), "-o", str(usdz)])
    assert res.exit_code == 0, res.output
    assert f"wrote {usdz}" in res.output
    rep = api.package(src, folder, folder=True)
    assert rep.root == src.name and (folder / src.name).is_file()
    shutil.rmtree(tmp_path / "src")
    return usdz, folder, before


def test_package_holds_every_layer_and_opens_without_the_originals(packaged, small_scene, builtin_connected):
    usdz, folder, before = packaged
    names = zipfile.ZipFile(usdz).namelist()
    assert names[0] == small_scene.name  # the root layer first, as usdz requires
    scene_layers = {p.name for p in small_scene.parent.iterdir() if p.suffix in (".usda", ".usdc")}
    library_layers = {p.name for p in builtin_connected.parent.iterdir() if p.suffix in (".usda", ".usdc")}
    assert scene_layers <= set(names)
    assert {f"{builtin_connected.parent.name}/{n}" for n in library_layers} <= set(names)
    assert set(names) == {p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file()}
    for root in (usdz, folder / small_scene.name):
        assert_valid_stage(root)
        after = _motion(root)
        assert after.keys() == before.keys()
        for name in before:
            np.testing.assert_array_equal(after[name], before[name])
        info = api.info(root)
        assert info["kind"] == "scene" and info["events"] > 0  # the events still reach the library's patches


def test_package_folder_moved_elsewhere_still_opens(packaged, tmp_path):
    _, folder, before = packaged
    moved = shutil.move(str(folder), str(tmp_path / "elsewhere" / "pkg"))
    root = Path(moved) / "SCENE.usda"
    assert_valid_stage(root)
    assert _motion(root).keys() == before.keys()


@pytest.mark.skipif(blender_python()[0] is None, reason=blender_python()[1])
def test_package_plays_in_blender(packaged, tmp_path):
    usdz, _, _ = packaged
    rt = round_trip(usdz, tmp_path / "blender")
    assert len(rt.report["armatures"]) == len(rt.pxr_joints) and all(rt.actions.values())
    assert rt.joint_error() < 0.01 and rt.point_error() < 0.01


def test_moved_scene_folder_resolves_its_library_or_check_names_it(small_scene, builtin_connected, tmp_path):
    # moved together with its library (their relative layout kept): still resolves
    together = _copy_scene_and_library(small_scene, builtin_connected, tmp_path / "together")
    assert_valid_stage(together)
    # moved alone: check says which layer it cannot find, and which layer asks for it
    alone = tmp_path / "alone" / small_scene.parent.name
    shutil.copytree(small_scene.parent, alone, copy_function=shutil.copyfile)
    res = CliRunner().invoke(main, ["check", str(alone / small_scene.name)])
    assert res.exit_code == 1
    missing = tmp_path / "alone" / builtin_connected.parent.name / builtin_connected.name
    lines = [ln for ln in res.output.splitlines() if str(missing) in ln]
    assert any("SCENE_events.usda" in ln for ln in lines), res.output


def test_package_bad_input_one_line_and_nothing_left(small_scene, tmp_path):
    alone = tmp_path / "alone" / small_scene.parent.name
    shutil.copytree(small_scene.parent, alone, copy_function=shutil.copyfile)
    out = tmp_path / "out"
    out.mkdir()
    # a missing library layer: named with the layer that refers to it (a real process: USD's own warnings
    # go to the C++ stderr)
    proc = subprocess.run([sys.executable, "-m", "usdinteract.cli", "package", str(alone / small_scene.name), "-o",
                           str(out / "S.usdz")], capture_output=True, text=True)
    line = assert_one_line_error(proc, "cannot find layer", "LIB.usda", "SCENE_events.usda")
    assert str(alone / small_scene.name) in line
    assert list(out.iterdir()) == []
    # an unwritable output: under a regular file
    blocker = tmp_path / "file"
    blocker.write_text("x")
    res = CliRunner().invoke(main, ["package", str(small_scene), "-o", str(blocker / "S.usdz")])
    assert_one_line_error(res, str(blocker))
    # no such stage, a non-.usdz output, a folder that is not empty
    assert_one_line_error(CliRunner().invoke(main, ["package", str(tmp_path / "no.usda"), "-o", str(out / "x.usdz")]),
                          "no.usda")
    assert_one_line_error(CliRunner().invoke(main, ["package", str(small_scene), "-o", str(out / "x.zip")]), "x.zip")
    full = tmp_path / "full"
    full.mkdir()
    (full / "keep.txt").write_text("mine")
    assert_one_line_error(CliRunner().invoke(main, ["package", str(small_scene), "--folder", str(full)]),
                          str(full), "not empty")
    assert [p.name for p in full.iterdir()] == ["keep.txt"]
    assert list(out.iterdir()) == [] and not any(p.name.startswith(".") for p in tmp_path.iterdir())
