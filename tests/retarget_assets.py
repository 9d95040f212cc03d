"""Small studio-style character assets for the retargeting tests, built from a library skeleton.

:func:`studio_skeleton` renames a skeleton to a DCC convention (Unreal or
Mixamo), adds joints no role drives (a floor-level root, a mid-spine joint,
twist and finger joints), scales it, can put it in a T-pose and orients every
joint along its bone (as DCC rigs do) instead of the world axes.
:func:`write_asset` writes it as a UsdSkel asset (SkelRoot > Skeleton + a box
Mesh skinned rigidly, a grey material), Y- or Z-up, in any metersPerUnit,
without any of usdinteract's own attributes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, UsdShade, UsdSkel, Vt
from scipy.spatial.transform import Rotation

from usdinteract.compose.body import body_mesh, vertex_normals
from usdinteract.motion.fk import forward_kinematics
from usdinteract.motion.skeleton import Skeleton
from usdinteract.usd.skel_io import rest_world_matrices

_UNREAL = {"hips": "pelvis", "spine": "spine_01", "chest": "spine_03", "neck": "neck_01", "head": "head",
           "clav": "clavicle_{s}", "l_shoulder": "upperarm_l", "l_elbow": "lowerarm_l", "l_hand": "hand_l",
           "r_shoulder": "upperarm_r", "r_elbow": "lowerarm_r", "r_hand": "hand_r", "l_hip": "thigh_l",
           "l_knee": "calf_l", "l_foot": "foot_l", "l_toe": "ball_l", "r_hip": "thigh_r", "r_knee": "calf_r",
           "r_foot": "foot_r", "r_toe": "ball_r", "mid": "spine_02", "twist": "upperarm_twist_01_{s}",
           "finger1": "index_01_{s}", "finger2": "index_02_{s}", "root": "root"}
_MIXAMO = {"hips": "Hips", "spine": "Spine", "chest": "Spine2", "neck": "Neck", "head": "Head",
           "clav": "{S}Shoulder", "l_shoulder": "LeftArm", "l_elbow": "LeftForeArm", "l_hand": "LeftHand",
           "r_shoulder": "RightArm", "r_elbow": "RightForeArm", "r_hand": "RightHand", "l_hip": "LeftUpLeg",
           "l_knee": "LeftLeg", "l_foot": "LeftFoot", "l_toe": "LeftToeBase", "r_hip": "RightUpLeg",
           "r_knee": "RightLeg", "r_foot": "RightFoot", "r_toe": "RightToeBase", "mid": "Spine1",
           "twist": None, "finger1": "{S}HandIndex1", "finger2": "{S}HandIndex2", "root": None}
CONVENTIONS = {"unreal": _UNREAL, "mixamo": _MIXAMO}


def _name(conv: dict, key: str, side: str = "") -> str:
    return conv[key].format(s=side, S="Left" if side == "l" else "Right")


def _frame_along(bone: np.ndarray) -> np.ndarray:
    """A rotation matrix whose X axis follows ``bone`` (Y from world +Z, or +Y when the bone is along Z)."""
    x = bone / np.linalg.norm(bone)
    ref = np.array([0.0, 0.0, 1.0]) if abs(x[2]) < 0.9 else np.array([0.0, 1.0, 0.0])
    y = ref - np.dot(ref, x) * x
    y /= np.linalg.norm(y)
    return np.stack([x, y, np.cross(x, y)], axis=-1)


def studio_skeleton(source: Skeleton, convention: str = "unreal", scale: float = 1.0, *, tpose: bool = True,
                    bone_aligned: bool = True, legs: float = 1.0) -> Skeleton:
    """``source`` (with roles, standing rest) as another studio's rig (see the module notes).

    ``legs`` lengthens the legs only (other proportions than the source).
    """
    conv = CONVENTIONS[convention]
    r = source.roles
    _, wp = forward_kinematics(source, source.rest_rotations[None], source.rest_translations[None])
    p = wp[0].copy()
    hip_y = p[r["hips"], 1]
    leg_joints = [r[f"{s}_{k}"] for s in "lr" for k in ("knee", "foot", "toe")]
    floor = min(p[j, 1] for j in leg_joints)
    for j in leg_joints:  # longer legs: the leg joints stretched down from the hips
        p[j, 1] = hip_y - (hip_y - p[j, 1]) * legs
    p[:, 1] += floor - min(p[j, 1] for j in leg_joints)  # feet back on the ground
    by_role = {j: role for role, j in r.items()}
    joints: list[tuple[str, str | None, np.ndarray]] = []  # (name, parent name, world position)
    name_of: dict[int, str] = {}
    if conv["root"]:
        joints.append((conv["root"], None, np.array([p[r["hips"], 0], 0.0, p[r["hips"], 2]])))
    for j in range(source.num_joints):
        role = by_role.get(j)
        parent = int(source.parents[j])
        side = "l" if "_L" in source.joint_names[j] or (role or "").startswith("l_") else "r"
        if role == "spine" and r.get("chest") == j:
            role = "chest"
        if role is None:
            if "Shoulder" in source.joint_names[j] or "clav" in source.joint_names[j].lower():
                name = _name(conv, "clav", side)
            else:
                name = f"extra_{source.joint_names[j]}"
        else:
            name = _name(conv, role, side)
        pname = name_of.get(parent) if parent >= 0 else (conv["root"] or None)
        if role == "chest" and "spine" in r and r["spine"] != j:
            mid = 0.5 * (p[r["spine"]] + p[j])
            joints.append((conv["mid"], pname, mid))
            pname = conv["mid"]
        name_of[j] = name
        joints.append((name, pname, p[j]))
        if role in ("l_shoulder", "r_shoulder") and conv["twist"]:
            e = r[f"{side}_elbow"]
            joints.append((_name(conv, "twist", side), name, 0.5 * (p[j] + p[e])))
        if role in ("l_hand", "r_hand"):
            e = r[f"{side}_elbow"]
            d = (p[j] - p[e]) / np.linalg.norm(p[j] - p[e])
            joints.append((_name(conv, "finger1", side), name, p[j] + 0.05 * d))
            joints.append((_name(conv, "finger2", side), _name(conv, "finger1", side), p[j] + 0.09 * d))
    names = [n for n, _, _ in joints]
    parents = np.array([-1 if pn is None else names.index(pn) for _, pn, _ in joints])
    pos = np.array([q for _, _, q in joints]) * scale
    if tpose:
        for side, sign in (("l", 1.0), ("r", -1.0)):
            for upper, lower in ((f"{side}_shoulder", f"{side}_elbow"), (f"{side}_elbow", f"{side}_hand")):
                a = names.index(_name(conv, upper, side))
                b = names.index(_name(conv, lower, side))
                turn = Rotation.align_vectors([[sign, 0.0, 0.0]], [pos[b] - pos[a]])[0]
                sub = [k for k in range(len(names)) if _below(parents, a, k)]
                pos[sub] = turn.apply(pos[sub] - pos[a]) + pos[a]
    frames = np.tile(np.eye(3), (len(names), 1, 1))
    if bone_aligned:
        for j in range(len(names)):
            kids = [k for k in range(len(names)) if parents[k] == j and "twist" not in names[k]]
            # a joint on its child (the Bandai floor root under the hips' start) has no bone to follow
            if kids and np.linalg.norm(pos[kids[0]] - pos[j]) > 1e-9:
                frames[j] = _frame_along(pos[kids[0]] - pos[j])
            elif parents[j] >= 0:
                frames[j] = frames[parents[j]]
    rot = np.empty((len(names), 4))
    off = np.empty((len(names), 3))
    for j in range(len(names)):
        pj = parents[j]
        if pj < 0:
            rot[j] = Rotation.from_matrix(frames[j]).as_quat()
            off[j] = pos[j]
        else:
            rot[j] = Rotation.from_matrix(frames[pj].T @ frames[j]).as_quat()
            off[j] = frames[pj].T @ (pos[j] - pos[pj])
    return Skeleton(names, parents, off, rest_rotations=rot, rest_translations=off.copy(), name=convention)


def _below(parents: np.ndarray, a: int, k: int) -> bool:
    while k >= 0:
        if k == a:
            return True
        k = int(parents[k])
    return False


_Y_TO_Z = Rotation.from_euler("x", 90, degrees=True)  # Y-up (x, y, z) -> Z-up (x, -z, y)


def write_asset(path: str | Path, skeleton: Skeleton, *, z_up: bool = False, meters_per_unit: float = 1.0,
                root: str = "/Hero", mesh: bool = True, skel_root: bool = True) -> Path:
    """``skeleton`` (metres, Y up) as a UsdSkel character asset at ``path`` (``root`` SkelRoot, defaultPrim)."""
    path = Path(path)
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z if z_up else UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, meters_per_unit)
    rq = np.array(skeleton.rest_rotations, dtype=float)
    rt = np.array(skeleton.rest_translations, dtype=float) / meters_per_unit
    roots = np.nonzero(skeleton.parents < 0)[0]
    if z_up:
        rq[roots] = (_Y_TO_Z * Rotation.from_quat(rq[roots])).as_quat()
        rt[roots] = _Y_TO_Z.apply(rt[roots])
    asset = Skeleton(list(skeleton.joint_names), skeleton.parents, rt, rest_rotations=rq, rest_translations=rt,
                     roles=dict(skeleton.roles), name=skeleton.name)
    top = UsdSkel.Root.Define(stage, root) if skel_root else UsdGeom.Xform.Define(stage, root)
    stage.SetDefaultPrim(top.GetPrim())
    skel = UsdSkel.Skeleton.Define(stage, f"{root}/Skeleton")
    tokens = []
    for j, n in enumerate(asset.joint_names):
        tokens.append(n if asset.parents[j] < 0 else f"{tokens[asset.parents[j]]}/{n}")
    skel.CreateJointsAttr(Vt.TokenArray(tokens))
    rest = np.zeros((asset.num_joints, 4, 4))
    rest[:, :3, :3] = np.swapaxes(Rotation.from_quat(rq).as_matrix(), 1, 2)
    rest[:, 3, :3] = rt
    rest[:, 3, 3] = 1.0
    skel.CreateRestTransformsAttr(Vt.Matrix4dArray.FromNumpy(rest))
    skel.CreateBindTransformsAttr(Vt.Matrix4dArray.FromNumpy(rest_world_matrices(asset)))
    if mesh:
        pts, counts, faces, joints = body_mesh(asset)
        UsdGeom.Xform.Define(stage, f"{root}/Geo")
        mat = UsdShade.Material.Define(stage, f"{root}/Materials/Skin")
        shader = UsdShade.Shader.Define(stage, f"{root}/Materials/Skin/Surface")
        shader.CreateIdAttr("UsdPreviewSurface")
        shader.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).Set(Gf.Vec3f(0.5, 0.5, 0.5))
        mat.CreateSurfaceOutput().ConnectToSource(shader.ConnectableAPI(), "surface")
        # two skinned meshes, as assets have: the head (boxes of the neck and head joints) and the body
        head = {j for j in range(asset.num_joints) if "neck" in asset.joint_names[j].lower()
                or "head" in asset.joint_names[j].lower() and "index" not in asset.joint_names[j].lower()}
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        face_joint = joints[faces[starts]]
        for part, keep in (("Body", ~np.isin(face_joint, list(head))), ("Head", np.isin(face_joint, list(head)))):
            if not keep.any():
                continue
            sel = np.concatenate([faces[s:s + c] for s, c, k in zip(starts, counts, keep, strict=True) if k])
            used, inverse = np.unique(sel, return_inverse=True)
            p = pts[used]
            m = UsdGeom.Mesh.Define(stage, f"{root}/Geo/{part}")
            m.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(p.astype(np.float32)))
            m.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(counts[keep]))
            m.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(inverse.astype(np.int32)))
            m.CreateExtentAttr(Vt.Vec3fArray.FromNumpy(np.array([p.min(0), p.max(0)], dtype=np.float32)))
            normals = vertex_normals(p, counts[keep], inverse.astype(np.int32)).astype(np.float32)
            m.CreateNormalsAttr(Vt.Vec3fArray.FromNumpy(normals))
            m.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
            binding = UsdSkel.BindingAPI.Apply(m.GetPrim())
            binding.CreateSkeletonRel().SetTargets([skel.GetPath()])
            binding.CreateJointIndicesPrimvar(False, 1).Set(Vt.IntArray.FromNumpy(joints[used]))
            binding.CreateJointWeightsPrimvar(False, 1).Set(Vt.FloatArray.FromNumpy(np.ones(len(used), np.float32)))
            binding.CreateGeomBindTransformAttr(Gf.Matrix4d(1.0))
            UsdShade.MaterialBindingAPI.Apply(m.GetPrim()).Bind(mat)
    stage.GetRootLayer().Save()
    return path
