"""Reading a foreign UsdSkel stage (cm, Z up, any rate) as source clips in metres, Y up, 30 fps."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pxr import Gf, Usd, UsdGeom, UsdSkel, Vt
from scipy.spatial.transform import Rotation

from usdinteract.errors import SchemaError
from usdinteract.motion.fk import forward_kinematics
from usdinteract.usd.skel_io import read_usdskel

JOINTS = ["Root", "Root/Spine", "Root/Spine/Neck", "Root/Spine/Arm", "Root/Leg"]
PARENTS = [-1, 0, 1, 1, 0]
# cm, Z up: spine up the z axis, arm sideways, leg down
OFFSETS_CM = np.array([[0, 0, 95], [0, 0, 20], [0, 0, 30], [15, 0, 25], [10, 0, -10]], float)
SKEL_OFFSET_CM = np.array([100.0, -50.0, 0.0])  # a translate op on the Skeleton prim


def _motion(nf: int, fps: float) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(nf)[:, None] / fps
    rv = np.zeros((nf, len(JOINTS), 3))
    rv[:, 0, 2] = 0.8 * t[:, 0]  # yaw about Z (up)
    rv[:, 1] = np.sin(2 * t) * np.array([0.3, 0.1, 0.0])
    rv[:, 3] = np.cos(3 * t) * np.array([0.0, 0.6, 0.2])
    rv[:, 4] = np.sin(t) * np.array([0.5, 0.0, 0.0])
    quats = Rotation.from_rotvec(rv.reshape(-1, 3)).as_quat().reshape(nf, -1, 4)
    trans = np.tile(OFFSETS_CM, (nf, 1, 1))
    trans[:, 0, 1] += 120.0 * t[:, 0]  # walks along +Y (a Z-up stage's ground is XY)
    return quats, trans


def _mat(q: np.ndarray, t: np.ndarray) -> Gf.Matrix4d:
    m = Gf.Matrix4d(1.0)
    m.SetTransform(Gf.Rotation(Gf.Quatd(float(q[3]), Gf.Vec3d(*map(float, q[:3])))), Gf.Vec3d(*map(float, t)))
    return m


def write_foreign_stage(path: Path, nf: int = 20, fps: float = 30.0, with_anim: bool = True) -> tuple:
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 0.01)
    stage.SetTimeCodesPerSecond(fps)
    stage.SetStartTimeCode(0)
    stage.SetEndTimeCode(nf - 1)
    root = UsdSkel.Root.Define(stage, "/Char")
    stage.SetDefaultPrim(root.GetPrim())
    skel = UsdSkel.Skeleton.Define(stage, "/Char/Rig")
    skel.AddTranslateOp().Set(Gf.Vec3d(*SKEL_OFFSET_CM))
    skel.CreateJointsAttr(JOINTS)
    ident = np.array([0, 0, 0, 1.0])
    rest = [_mat(ident, OFFSETS_CM[j]) for j in range(len(JOINTS))]
    skel.CreateRestTransformsAttr(rest)
    world = []
    for j, p in enumerate(PARENTS):
        world.append(rest[j] if p < 0 else rest[j] * world[p])
    skel.CreateBindTransformsAttr(world)
    quats, trans = _motion(nf, fps)
    if with_anim:
        anim = UsdSkel.Animation.Define(stage, "/Char/Rig/Walk")
        anim.CreateJointsAttr(JOINTS)
        ra, ta, sa = anim.CreateRotationsAttr(), anim.CreateTranslationsAttr(), anim.CreateScalesAttr()
        for f in range(nf):
            ra.Set(Vt.QuatfArray([Gf.Quatf(float(q[3]), float(q[0]), float(q[1]), float(q[2])) for q in quats[f]]), f)
            ta.Set(Vt.Vec3fArray([Gf.Vec3f(*map(float, v)) for v in trans[f]]), f)
            sa.Set(Vt.Vec3hArray([Gf.Vec3h(1, 1, 1)] * len(JOINTS)), f)
        binding = UsdSkel.BindingAPI.Apply(skel.GetPrim())
        binding.CreateAnimationSourceRel().SetTargets([anim.GetPath()])
    # a second, unanimated skeleton (e.g. a bind-pose-only asset) is skipped
    other = UsdSkel.Skeleton.Define(stage, "/Char/BindOnly")
    other.CreateJointsAttr(["A"])
    other.CreateRestTransformsAttr([Gf.Matrix4d(1.0)])
    other.CreateBindTransformsAttr([Gf.Matrix4d(1.0)])
    stage.GetRootLayer().Save()
    return quats, trans


def expected_positions_yup_m(quats: np.ndarray, trans: np.ndarray) -> np.ndarray:
    """World joint positions by hand: column-vector FK in cm Z up, then to metres Y up."""
    nf, nj = quats.shape[:2]
    rot = Rotation.from_quat(quats.reshape(-1, 4)).as_matrix().reshape(nf, nj, 3, 3)
    g_rot = np.empty_like(rot)
    g_pos = np.empty((nf, nj, 3))
    for j, p in enumerate(PARENTS):
        if p < 0:
            g_rot[:, j], g_pos[:, j] = rot[:, j], trans[:, j] + SKEL_OFFSET_CM
        else:
            g_rot[:, j] = g_rot[:, p] @ rot[:, j]
            g_pos[:, j] = g_pos[:, p] + np.einsum("fij,fj->fi", g_rot[:, p], trans[:, j])
    x, y, z = g_pos[..., 0], g_pos[..., 1], g_pos[..., 2]
    return np.stack([x, z, -y], axis=-1) * 0.01


def test_cm_zup_stage_reads_as_metres_yup(tmp_path: Path) -> None:
    path = tmp_path / "foreign.usda"
    quats, trans = write_foreign_stage(path)
    clips = read_usdskel(path)
    assert list(clips) == ["Rig"]
    clip = clips["Rig"]
    assert clip.fps == 30.0 and clip.num_frames == 20
    assert clip.skeleton.joint_names == ["Root", "Spine", "Neck", "Arm", "Leg"]
    np.testing.assert_array_equal(clip.skeleton.parents, PARENTS)
    expected = expected_positions_yup_m(quats, trans)
    assert np.abs(clip.positions - expected).max() < 1e-3
    # sanity of the conversion itself: the neck is ~1.45 m above the ground, the walk goes along -Z
    assert 1.4 < clip.positions[0, 2, 1] < 1.5
    assert clip.positions[-1, 0, 2] < clip.positions[0, 0, 2] - 0.7
    # rest pose converted too: in Y up metres the spine sits 20 cm above the root, prim offset included
    _, rest = forward_kinematics(clip.skeleton, clip.skeleton.rest_rotations[None],
                                 clip.skeleton.rest_translations[None])
    np.testing.assert_allclose(rest[0, :2], [[1.0, 0.95, 0.5], [1.0, 1.15, 0.5]], atol=1e-9)


def test_other_rate_is_resampled(tmp_path: Path) -> None:
    path = tmp_path / "fast.usda"
    quats, trans = write_foreign_stage(path, nf=41, fps=60.0)
    clip = read_usdskel(path, fps=30.0)["Rig"]
    assert clip.fps == 30.0 and clip.num_frames == 21
    expected = expected_positions_yup_m(quats, trans)[::2]  # 30 fps frames fall on every other 60 fps frame
    assert np.abs(clip.positions - expected).max() < 1e-3


def test_no_skeleton_names_file_and_prim(tmp_path: Path) -> None:
    path = tmp_path / "empty.usda"
    stage = Usd.Stage.CreateNew(str(path))
    stage.SetDefaultPrim(UsdGeom.Xform.Define(stage, "/World").GetPrim())
    stage.GetRootLayer().Save()
    with pytest.raises(SchemaError, match="no Skeleton") as e:
        read_usdskel(path)
    assert str(e.value).startswith(f"{path} </World>:")


def test_skeleton_without_animation_names_prim(tmp_path: Path) -> None:
    path = tmp_path / "static.usda"
    write_foreign_stage(path, with_anim=False)
    with pytest.raises(SchemaError, match="no animation") as e:
        read_usdskel(path)
    assert str(e.value).startswith(f"{path} </Char/Rig>:")
