"""Library stage round trip: synthetic and real (Bandai) clips, UsdSkel evaluation vs the project's FK."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from helpers import skel_world_positions, synthetic_library
from pxr import Sdf, Usd, UsdSkel

from usdinteract import ActionUnit, MotionLibrary, StandardPose
from usdinteract.errors import SchemaError
from usdinteract.motion.bvh import read_bvh
from usdinteract.usd import library_io
from usdinteract.usd.library_io import layer_path, read_library, replace_sublayer, write_library


def _same_rotations(a: np.ndarray, b: np.ndarray, tol: float) -> bool:
    return bool(np.all(np.abs(np.abs(np.sum(a * b, axis=-1)) - 1.0) < tol))


def assert_libraries_equal(a: MotionLibrary, b: MotionLibrary) -> None:
    assert b.fps == a.fps and b.name == a.name
    assert list(b.clips) == list(a.clips)
    ga, gb = a.graph(), b.graph()
    assert set(ga.nodes) == set(gb.nodes)
    assert sorted(ga.edges(keys=True)) == sorted(gb.edges(keys=True))
    assert list(b.poses) == list(a.poses)
    for name, pa in a.poses.items():
        pb = b.poses[name]
        assert pb.members == pa.members
        np.testing.assert_allclose(pb.feature, pa.feature, atol=1e-6)
    assert [u.name for u in b.units] == [u.name for u in a.units]
    for ua, ub in zip(a.units, b.units, strict=True):
        for f in ("label", "clip", "start", "end", "key_frame", "effector", "start_pose", "end_pose", "kind"):
            assert getattr(ub, f) == getattr(ua, f), f
        assert (ua.launch is None) == (ub.launch is None)
        if ua.launch is not None:
            la, lb = ua.launch, ub.launch
            assert (lb.effector, lb.key_frame) == (la.effector, la.key_frame)
            np.testing.assert_allclose([lb.reach, lb.direction, lb.height], [la.reach, la.direction, la.height],
                                       rtol=1e-6)
            np.testing.assert_allclose(lb.effector_offset, la.effector_offset, rtol=1e-6)
    for name, ca in a.clips.items():
        cb = b.clips[name]
        sa, sb = ca.skeleton, cb.skeleton
        assert sb.joint_names == sa.joint_names and sb.name == sa.name
        np.testing.assert_array_equal(sb.parents, sa.parents)
        np.testing.assert_allclose(sb.offsets, sa.offsets, atol=1e-12)
        np.testing.assert_allclose(sb.rest_rotations, sa.rest_rotations, atol=1e-12)
        np.testing.assert_allclose(sb.rest_translations, sa.rest_translations, atol=1e-12)
        assert sb.roles == sa.roles
        assert sorted(sb.end_sites) == sorted(sa.end_sites)
        for j in sa.end_sites:
            np.testing.assert_allclose(sb.end_sites[j], sa.end_sites[j], atol=1e-12)
        assert cb.fps == ca.fps and cb.source == ca.source and cb.num_frames == ca.num_frames
        # float32 storage: rotations to ~1e-7, translations to float32 relative precision
        assert _same_rotations(cb.rotations, ca.rotations, 1e-6)
        np.testing.assert_allclose(cb.translations, ca.translations, rtol=2e-7, atol=1e-6)
        np.testing.assert_allclose(cb.positions, ca.positions, atol=1e-5)


# --- tests --------------------------------------------------------------------
def test_synthetic_round_trip(tmp_path: Path) -> None:
    lib = synthetic_library()
    root = write_library(lib, tmp_path / "LIB.usda")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["LIB.usda", "LIB_actions.usda", "LIB_motion.usdc"]
    back = read_library(root)
    assert_libraries_equal(lib, back)
    # Byte-for-byte deterministic layers.
    again = write_library(lib, tmp_path / "b" / "LIB.usda")
    for kind in ("actions", "motion"):
        assert layer_path(root, kind).read_bytes() == layer_path(again, kind).read_bytes()


def test_layer_formats_and_relative_sublayers(tmp_path: Path) -> None:
    root = write_library(synthetic_library(), tmp_path / "LIB.usda")
    layer = Sdf.Layer.FindOrOpen(str(root))
    assert list(layer.subLayerPaths) == ["./LIB_actions.usda", "./LIB_motion.usdc"]
    assert layer.defaultPrim == "Library"
    assert (tmp_path / "LIB_motion.usdc").read_bytes()[:8] == b"PXR-USDC"
    assert (tmp_path / "LIB_actions.usda").read_text().startswith("#usda 1.0")
    for p in (root, tmp_path / "LIB_actions.usda", tmp_path / "LIB_motion.usdc"):
        lay = Sdf.Layer.FindOrOpen(str(p))
        assert lay.pseudoRoot.GetInfo("upAxis") == "Y" and lay.pseudoRoot.GetInfo("metersPerUnit") == 1.0
        assert lay.timeCodesPerSecond == 30.0 and lay.framesPerSecond == 30.0
    # moving the whole folder keeps it readable: nothing absolute inside
    moved = tmp_path / "moved"
    moved.mkdir()
    for p in list(tmp_path.glob("LIB*")):
        p.rename(moved / p.name)
    assert len(read_library(moved / "LIB.usda").units) == 4


def test_units_link_animations_and_poses(tmp_path: Path) -> None:
    lib = synthetic_library()
    root = write_library(lib, tmp_path / "LIB.usda")
    stage = Usd.Stage.Open(str(root))
    graph = stage.GetPrimAtPath("/Library/Actions")
    units = graph.GetRelationship("actionUnits").GetTargets()
    assert len(units) == 4
    jab = stage.GetPrimAtPath(units[0])
    anim = stage.GetPrimAtPath(jab.GetRelationship("animation").GetTargets()[0])
    assert anim.IsA(UsdSkel.Animation)
    assert anim.GetAttribute("rotations").GetTimeSamples() == list(map(float, range(40)))
    assert anim.GetAttribute("scales").GetTimeSamples() == anim.GetAttribute("translations").GetTimeSamples()
    skel = stage.GetPrimAtPath(anim.GetPath().GetParentPath())
    assert skel.HasAPI(UsdSkel.BindingAPI)
    assert UsdSkel.BindingAPI(skel).GetAnimationSourceRel().GetTargets() == [anim.GetPath()]
    assert jab.GetRelationship("startPose").GetTargets() == [Sdf.Path("/Library/Actions/stand")]


def test_usdskel_matches_fk_synthetic(tmp_path: Path) -> None:
    lib = synthetic_library()
    root = write_library(lib, tmp_path / "LIB.usda")
    stage = Usd.Stage.Open(str(root))
    clip = lib.clips["take-1:a"]
    got = skel_world_positions(stage, stage.GetPrimAtPath("/Library/Motion/take_1_a/Skel"), range(clip.num_frames))
    assert np.abs(got - clip.positions).max() < 1e-3


def test_failed_write_leaves_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    lib = synthetic_library()
    calls = []

    def boom(layer, path):
        calls.append(path)
        if len(calls) == 2:
            raise OSError("disk full")
        assert layer.Export(str(path))

    monkeypatch.setattr(library_io, "save_layer_as", boom)
    with pytest.raises(OSError):
        write_library(lib, tmp_path / "LIB.usda")
    assert len(calls) == 2
    assert list(tmp_path.iterdir()) == []
    # a bad clip reference fails before anything is written, too
    lib.units.append(ActionUnit("x", "jab", "missing-clip", 0, 3))
    monkeypatch.undo()
    with pytest.raises(Exception, match="missing-clip"):
        write_library(lib, tmp_path / "LIB.usda")
    assert list(tmp_path.iterdir()) == []


def test_replace_sublayer_keeps_motion(tmp_path: Path) -> None:
    root = write_library(synthetic_library(), tmp_path / "LIB.usda")
    motion = layer_path(root, "motion")
    before = (motion.read_bytes(), motion.stat().st_mtime_ns)
    patches = Sdf.Layer.CreateAnonymous(".usda")
    spec = Sdf.CreatePrimInLayer(patches, "/Library/Patches")
    spec.specifier = Sdf.SpecifierDef
    spec.typeName = "Scope"
    out = replace_sublayer(root, "patches", patches)
    assert out == tmp_path / "LIB_patches.usda"
    assert list(Sdf.Layer.FindOrOpen(str(root)).subLayerPaths) == [
        "./LIB_patches.usda", "./LIB_actions.usda", "./LIB_motion.usdc"]
    assert (motion.read_bytes(), motion.stat().st_mtime_ns) == before
    stage = Usd.Stage.Open(str(root))
    assert stage.GetPrimAtPath("/Library/Patches") and stage.GetPrimAtPath("/Library/Actions")
    assert len(read_library(root).units) == 4


def test_stage_without_schema_raises(tmp_path: Path) -> None:
    p = tmp_path / "plain.usda"
    stage = Usd.Stage.CreateNew(str(p))
    stage.DefinePrim("/Library", "Scope")
    stage.GetRootLayer().Save()
    with pytest.raises(SchemaError) as e:
        read_library(p)
    assert str(p) in str(e.value) and "/Library/Actions" in str(e.value)
    stage.DefinePrim("/Library/Actions", "Scope")
    stage.GetRootLayer().Save()
    with pytest.raises(SchemaError, match="Scope, expected UsdInteractActionGraph") as e:
        read_library(p)
    assert "/Library/Actions" in str(e.value)


# --- real mocap ----------------------------------------------------------------
def test_bandai_round_trip_and_usdskel_fk(bandai_dir: Path, tmp_path: Path) -> None:
    clips = {}
    for f in sorted(bandai_dir.glob("*.bvh")):
        c = read_bvh(f)
        clips[c.name] = c
    assert len(clips) == 22
    first = next(iter(clips))
    units = [ActionUnit("u0", "walk", first, 0, 10, start_pose="p", end_pose="p")]
    lib = MotionLibrary(clips, units, {"p": StandardPose("p", np.zeros(3))}, fps=30.0)
    root = write_library(lib, tmp_path / "LIB.usda")
    back = read_library(root)
    assert_libraries_equal(lib, back)

    stage = Usd.Stage.Open(str(root))
    worst = 0.0
    for child in stage.GetPrimAtPath("/Library/Motion").GetChildren():
        name = child.GetChild("Skel").GetChild("Anim").GetAttribute("usdinteract:clipName").Get()
        clip = clips[name]
        got = skel_world_positions(stage, child.GetChild("Skel"), range(clip.num_frames))
        worst = max(worst, float(np.abs(got - clip.positions).max()))
    assert worst < 1e-3, f"UsdSkel vs FK differ by {worst * 1000:.3f} mm"
