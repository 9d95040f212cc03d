"""A small UsdSkel crowd written with plain pxr calls, for tests and benchmarks of the preview.

Independent of the project's own writers on purpose: the preview must read
any UsdSkel stage, so it is exercised on one the project did not write.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from pxr import Gf, Usd, UsdGeom, UsdSkel, Vt

# name, parent, offset (m): a 19-joint humanoid standing on the ground, facing +Z
JOINTS: list[tuple[str, int, tuple[float, float, float]]] = [
    ("Hips", -1, (0, 0.95, 0)), ("Spine", 0, (0, 0.12, 0)), ("Chest", 1, (0, 0.22, 0)), ("Neck", 2, (0, 0.2, 0)),
    ("Head", 3, (0, 0.1, 0)),
    ("LeftArm", 2, (0.18, 0.15, 0)), ("LeftForeArm", 5, (0.28, 0, 0)), ("LeftHand", 6, (0.25, 0, 0)),
    ("RightArm", 2, (-0.18, 0.15, 0)), ("RightForeArm", 8, (-0.28, 0, 0)), ("RightHand", 9, (-0.25, 0, 0)),
    ("LeftUpLeg", 0, (0.1, -0.05, 0)), ("LeftLeg", 11, (0, -0.42, 0)), ("LeftFoot", 12, (0, -0.42, 0)),
    ("LeftToe", 13, (0, -0.05, 0.14)),
    ("RightUpLeg", 0, (-0.1, -0.05, 0)), ("RightLeg", 15, (0, -0.42, 0)), ("RightFoot", 16, (0, -0.42, 0)),
    ("RightToe", 17, (0, -0.05, 0.14)),
]


def joint_paths() -> list[str]:
    out: list[str] = []
    for name, parent, _ in JOINTS:
        out.append(name if parent < 0 else f"{out[parent]}/{name}")
    return out


def _quat_y(angle: np.ndarray) -> np.ndarray:
    """(F,) yaw angles -> (F, 4) x, y, z, w."""
    z = np.zeros_like(angle)
    return np.stack([z, np.sin(angle / 2), z, np.cos(angle / 2)], axis=-1)


def add_character(stage: Usd.Stage, root_path: str, place: Sequence[float], yaw: float, n_frames: int,
                  speed: float = 0.0, anim_on_root: bool = True, scale: float = 1.0,
                  anim_name: str = "Anim") -> UsdSkel.Skeleton:
    """A SkelRoot > Skeleton + SkelAnimation at ``place`` (stage units), facing ``yaw`` (rad from +Z).

    It walks forward at ``speed`` units per frame and swings its left arm, so
    consecutive frames differ. ``skel:animationSource`` is bound on the SkelRoot
    (inherited) or on the Skeleton; ``anim_name`` is the animation's path
    below the SkelRoot (``Skel/Anim`` for the library layout).
    """
    root = UsdSkel.Root.Define(stage, root_path)
    skel = UsdSkel.Skeleton.Define(stage, root_path + "/Skel")
    jp = joint_paths()
    J = len(jp)
    offs = np.array([o for _, _, o in JOINTS], dtype=np.float64) * scale
    world = offs.copy()
    for j, (_, p, _) in enumerate(JOINTS):
        if p >= 0:
            world[j] = world[p] + offs[j]
    skel.CreateJointsAttr(jp)
    skel.CreateRestTransformsAttr(Vt.Matrix4dArray([Gf.Matrix4d(1).SetTranslate(Gf.Vec3d(*o)) for o in offs]))
    skel.CreateBindTransformsAttr(Vt.Matrix4dArray([Gf.Matrix4d(1).SetTranslate(Gf.Vec3d(*w)) for w in world]))
    anim = UsdSkel.Animation.Define(stage, f"{root_path}/{anim_name}")
    anim.CreateJointsAttr(jp)
    ta, ra, sa = anim.CreateTranslationsAttr(), anim.CreateRotationsAttr(), anim.CreateScalesAttr()
    f = np.arange(n_frames, dtype=np.float64)
    fwd = np.array([np.sin(yaw), 0.0, np.cos(yaw)])
    tr = np.broadcast_to(offs, (n_frames, J, 3)).copy()
    tr[:, 0] = np.asarray(place, dtype=np.float64) + offs[0] + fwd * speed * f[:, None]
    rot = np.zeros((n_frames, J, 4))
    rot[..., 3] = 1.0
    rot[:, 0] = _quat_y(np.full(n_frames, yaw))
    swing = np.radians(60.0) * np.sin(0.3 * f)
    rot[:, 5] = np.stack([np.sin(swing / 2), 0 * swing, 0 * swing, np.cos(swing / 2)], axis=-1)
    ones = Vt.Vec3hArray.FromNumpy(np.ones((J, 3), dtype=np.float16))
    for i in range(n_frames):
        ta.Set(Vt.Vec3fArray.FromNumpy(tr[i].astype(np.float32)), float(i))
        ra.Set(Vt.QuatfArray.FromNumpy(rot[i].astype(np.float32)), float(i))
        sa.Set(ones, float(i))
    target = root if anim_on_root else skel
    UsdSkel.BindingAPI.Apply(target.GetPrim()).CreateAnimationSourceRel().SetTargets([anim.GetPath()])
    if not anim_on_root:
        UsdSkel.BindingAPI.Apply(root.GetPrim())
    return skel


def write_crowd(path: str | Path, placements: Sequence[tuple[Sequence[float], float, float]], n_frames: int = 10,
                up_axis: str = "Y", meters_per_unit: float = 1.0, parent_offset: Sequence[float] | None = None,
                fps: float = 30.0) -> Path:
    """A stage with one character per (place, yaw, speed) under /World.

    ``parent_offset`` puts the characters under an Xform ``/World/Group``
    translated by that amount (stage units), to exercise transforms above the
    SkelRoot. Places are in stage units and axes (for Z up: x, y on the ground).
    """
    path = Path(path)
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z if up_axis.upper() == "Z" else UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, meters_per_unit)
    stage.SetStartTimeCode(0)
    stage.SetEndTimeCode(n_frames - 1)
    stage.SetTimeCodesPerSecond(fps)
    world = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(world.GetPrim())
    base = "/World"
    if parent_offset is not None:
        grp = UsdGeom.Xform.Define(stage, "/World/Group")
        grp.AddTranslateOp().Set(Gf.Vec3d(*parent_offset))
        base = "/World/Group"
    if up_axis.upper() == "Z":
        # a Y-up rig under a Z-up stage: rotate each character +90 deg about X
        for i in range(len(placements)):
            UsdGeom.Xform.Define(stage, f"{base}/Up{i}").AddRotateXOp().Set(90.0)
    scale = 1.0 / meters_per_unit
    for i, (place, yaw, speed) in enumerate(placements):
        if up_axis.upper() == "Z":
            x, y = place[0], place[1]
            # under the +90 X rotation, local (x, y, z) maps to stage (x, -z, y)
            add_character(stage, f"{base}/Up{i}/Char{i}", (x, 0.0, -y), yaw, n_frames, speed, scale=scale)
        else:
            add_character(stage, f"{base}/Char{i}", place, yaw, n_frames, speed, scale=scale, anim_on_root=i % 2 == 0)
    stage.GetRootLayer().Save()
    return path
