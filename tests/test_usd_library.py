"""Library stage round trip: synthetic and real (Bandai) clips, UsdSkel evaluation vs the project's FK."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from pxr import Sdf, Usd, UsdGeom, UsdSkel
from scipy.spatial.transform import Rotation

from usdinteract import ActionUnit, MotionClip, MotionLibrary, Skeleton, StandardPose
from usdinteract.actions.unit import LaunchParams
from usdinteract.errors import SchemaError
from usdinteract.usd import library_io
from usdinteract.usd.library_io import layer_path, read_library, replace_sublayer, write_library


# --- a small synthetic library (also used by test_schema / test_check) ------
def make_skeleton() -> Skeleton:
    names = ["Hips", "Spine", "Head", "UpperArm_L", "Hand_L", "UpperArm_R", "Hand_R",
             "UpperLeg_L", "Foot_L", "UpperLeg_R", "Foot_R"]
    parents = [-1, 0, 1, 1, 3, 1, 5, 0, 7, 0, 9]
    offsets = [[0, 0.9, 0], [0, 0.3, 0], [0, 0.3, 0], [0.2, 0.2, 0], [0.5, 0, 0], [-0.2, 0.2, 0],
               [-0.5, 0, 0], [0.1, 0, 0], [0, -0.85, 0], [-0.1, 0, 0], [0, -0.85, 0]]
    rng = np.random.default_rng(1)
    rest = Rotation.from_rotvec(rng.normal(0, 0.2, (11, 3))).as_quat()
    rest[3] *= -1  # a w < 0 rest quaternion must keep its sign through USD
    return Skeleton(names, np.array(parents), np.array(offsets, float), rest_rotations=rest,
                    end_sites={2: np.array([0, 0.1, 0]), 4: np.array([0.1, 0, 0])}, name="synth")


def make_clip(skel: Skeleton, name: str, nf: int, seed: int) -> MotionClip:
    rng = np.random.default_rng(seed)
    t = np.arange(nf)[:, None, None]
    rv = rng.normal(0, 0.5, (1, skel.num_joints, 3)) * np.sin(t / 7.0 + rng.uniform(0, 6, (1, skel.num_joints, 1)))
    rots = Rotation.from_rotvec(rv.reshape(-1, 3)).as_quat().reshape(nf, -1, 4)
    trans = np.tile(skel.offsets, (nf, 1, 1))
    trans[:, 0] += np.stack([np.linspace(0, 1, nf), 0.05 * np.sin(np.arange(nf)), np.linspace(0, 2, nf)], -1)
    return MotionClip(name, skel, rots, trans, fps=30.0, source=f"/nowhere/{name}.bvh", meta={"scale": 0.01})


def make_library() -> MotionLibrary:
    skel = make_skeleton()
    clips = {"take-1:a": make_clip(skel, "take-1:a", 40, 2), "take 2": make_clip(skel, "take 2", 25, 3)}
    poses = {"stand": StandardPose("stand", np.arange(6, dtype=float) / 8, [("take-1:a", 0), ("take 2", 24)]),
             "guard": StandardPose("guard", np.ones(6), [("take-1:a", 39)])}
    units = [
        ActionUnit("jab-1", "jab", "take-1:a", 0, 20, key_frame=10, effector="Hand_L", start_pose="stand",
                   end_pose="guard", launch=LaunchParams("Hand_L", 10, 0.75, 0.125, 1.25, np.array([0.5, 1.25, 0.5]))),
        ActionUnit("walk", "walk", "take-1:a", 20, 39, start_pose="guard", end_pose="stand"),
        ActionUnit("back", "walk", "take 2", 0, 24, start_pose="stand", end_pose="stand"),
        ActionUnit("stand", "other", "take 2", 3, 9, start_pose="stand", end_pose="stand"),  # name = a pose's
    ]
    return MotionLibrary(clips, units, poses, fps=30.0, name="synthlib")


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


def usdskel_world_positions(stage: Usd.Stage, skel_path: str, num_frames: int) -> np.ndarray:
    """(F, J, 3) joint positions as pxr's own UsdSkel evaluates them (skeleton + prim transforms)."""
    cache = UsdSkel.Cache()
    prim = stage.GetPrimAtPath(skel_path)
    cache.Populate(UsdSkel.Root(prim.GetParent()), Usd.PrimDefaultPredicate)
    query = cache.GetSkelQuery(UsdSkel.Skeleton(prim))
    assert query and query.GetAnimQuery()
    xf = UsdGeom.XformCache()
    out = np.empty((num_frames, len(query.GetJointOrder()), 3))
    for f in range(num_frames):
        xf.SetTime(Usd.TimeCode(f))
        out[f] = np.array(query.ComputeJointWorldTransforms(xf))[:, 3, :3]
    return out


# --- tests --------------------------------------------------------------------
def test_synthetic_round_trip(tmp_path: Path) -> None:
    lib = make_library()
    root = write_library(lib, tmp_path / "LIB.usda")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["LIB.usda", "LIB_actions.usda", "LIB_motion.usdc"]
    back = read_library(root)
    assert_libraries_equal(lib, back)
    # Byte-for-byte deterministic layers.
    again = write_library(lib, tmp_path / "b" / "LIB.usda")
    for kind in ("actions", "motion"):
        assert layer_path(root, kind).read_bytes() == layer_path(again, kind).read_bytes()


def test_layer_formats_and_relative_sublayers(tmp_path: Path) -> None:
    root = write_library(make_library(), tmp_path / "LIB.usda")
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
    lib = make_library()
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
    lib = make_library()
    root = write_library(lib, tmp_path / "LIB.usda")
    stage = Usd.Stage.Open(str(root))
    clip = lib.clips["take-1:a"]
    got = usdskel_world_positions(stage, "/Library/Motion/take_1_a/Skel", clip.num_frames)
    assert np.abs(got - clip.positions).max() < 1e-3


def test_failed_write_leaves_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    lib = make_library()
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
    root = write_library(make_library(), tmp_path / "LIB.usda")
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
def _read_bvh():
    """usdinteract.motion.bvh is written concurrently; give it a moment to land."""
    for _ in range(60):
        try:
            from usdinteract.motion.bvh import read_bvh

            return read_bvh
        except ImportError:
            time.sleep(1.0)
    pytest.skip("usdinteract.motion.bvh not available")


def test_bandai_round_trip_and_usdskel_fk(bandai_dir: Path, tmp_path: Path) -> None:
    read_bvh = _read_bvh()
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
        got = usdskel_world_positions(stage, str(child.GetPath()) + "/Skel", clip.num_frames)
        worst = max(worst, float(np.abs(got - clip.positions).max()))
    assert worst < 1e-3, f"UsdSkel vs FK differ by {worst * 1000:.3f} mm"
