"""Reading a studio's character asset: any UsdSkel SkelRoot with a Skeleton and skinned meshes.

``ASSET.usd[:/Prim][=WEIGHT]`` names the asset (the SkelRoot at ``/Prim``,
else the default prim's, else the stage's first SkelRoot) and its share of
the crowd. The asset's skeleton is read in any joint naming (roles from the
names, then topology and the rest pose, or a ``--roles`` map), any joint
count and orientation, Y or Z up, any ``metersPerUnit``: :class:`CharacterAsset`
holds it as a :class:`~usdinteract.motion.skeleton.Skeleton` in metres, Y up
(the scene's space), with the transform from the asset's skeleton space to
that space, so a writer can author animation back in the asset's own units
and axes. Nothing here copies the asset: scenes reference it.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pxr import Usd, UsdGeom, UsdSkel

from ..errors import UsdInteractError
from ..motion.fk import forward_kinematics
from ..motion.roles import RoleMap, apply_role_map, infer_roles, read_role_map
from ..motion.skeleton import Skeleton
from ..retarget.mapping import missing_roles
from .skel_io import _from_matrices, _to_matrices
from .stage import open_stage

_Z_TO_Y = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # row vectors: (x, y, z) -> (x, z, -y)
_SPEC = re.compile(r"^(?P<file>.+?\.(usd|usda|usdc|usdz))(:(?P<prim>/[^=]*))?(=(?P<weight>[^=]+))?$", re.I)


@dataclass
class CharacterAsset:
    """A character asset as the retargeter and the scene writer need it.

    ``skeleton``: the asset's joints in metres, Y up (rest pose, roles).
    ``to_scene`` (4, 4, row vectors) takes the asset's skeleton space to the
    scene's (metres, Y up; ``scale`` is its uniform scale); a character prim
    referencing the asset carries ``root_xform`` (the part of it above the
    SkelRoot: units and up axis). ``meshes`` are the skinned meshes' paths
    relative to the SkelRoot, ``joint_radius`` (J,) how far (m) the skinned
    points of each joint reach from it in the bind pose (extents), ``height``
    the rest pose's standing height (m).
    """

    file: Path
    prim: str
    weight: float
    skeleton: Skeleton
    joint_tokens: list[str]
    skel_path: str
    meshes: list[str]
    to_scene: np.ndarray
    root_xform: np.ndarray
    scale: float
    joint_radius: np.ndarray
    up_axis: str = "Y"
    meters_per_unit: float = 1.0
    materials: list[str] = field(default_factory=list)

    @property
    def label(self) -> str:
        return f"{self.file}<{self.prim}>"


def parse_character(spec: str) -> tuple[Path, str | None, float]:
    """``ASSET.usd[:/Prim][=WEIGHT]`` -> (file, prim or None, weight); errors name the option and value."""
    m = _SPEC.match(str(spec).strip())
    if not m:
        raise UsdInteractError(f"--character {spec!r}: expected ASSET.usd[:/Prim][=WEIGHT] (a .usd, .usda, .usdc or "
                               f".usdz file)")
    weight = 1.0
    if m.group("weight") is not None:
        try:
            weight = float(m.group("weight"))
        except ValueError:
            raise UsdInteractError(f"--character {spec!r}: weight {m.group('weight')!r} is not a number",
                                   where=m.group("file")) from None
    return Path(m.group("file")), (m.group("prim") or None), weight


def _skel_root(stage: Usd.Stage, prim: str | None, where: str) -> Usd.Prim:
    if prim is not None:
        p = stage.GetPrimAtPath(prim)
        if not p:
            raise UsdInteractError("no such prim in the asset", where=where, prim=prim)
        if p.IsA(UsdSkel.Root):
            return p
        inner = [q for q in Usd.PrimRange(p) if q.IsA(UsdSkel.Root)]
        if not inner:
            raise UsdInteractError(f"not a SkelRoot ({p.GetTypeName() or 'untyped'}) and holds none", where=where,
                                   prim=prim)
        return inner[0]
    dp = stage.GetDefaultPrim()
    for top in ([dp] if dp else []) + [stage.GetPseudoRoot()]:
        found = [q for q in Usd.PrimRange(top) if q.IsA(UsdSkel.Root)]
        if found:
            return found[0]
    raise UsdInteractError("no SkelRoot in the asset", where=where, prim=str(dp.GetPath()) if dp else "/")


def read_character_asset(path: str | Path, prim: str | None = None, weight: float = 1.0,
                         roles: RoleMap | str | Path | None = None) -> CharacterAsset:
    """The character asset at ``path`` (SkelRoot ``prim``), with one-line errors naming file and prim."""
    where = str(path)
    role_map = roles if isinstance(roles, RoleMap) or roles is None else read_role_map(roles)
    stage = open_stage(path)
    root = _skel_root(stage, prim, where)
    rpath = str(root.GetPath())
    if isinstance(weight, bool) or not isinstance(weight, int | float) or not math.isfinite(weight) or weight <= 0:
        raise UsdInteractError(f"--character weight must be a positive number, got {weight!r}", where=where,
                               prim=rpath)
    skels = [q for q in Usd.PrimRange(root) if q.IsA(UsdSkel.Skeleton)]
    if not skels:
        raise UsdInteractError("SkelRoot holds no Skeleton", where=where, prim=rpath)
    cache = UsdSkel.Cache()
    cache.Populate(UsdSkel.Root(root), Usd.PrimDefaultPredicate)
    skel_prim = skels[0]
    query = cache.GetSkelQuery(UsdSkel.Skeleton(skel_prim))
    if not query:
        raise UsdInteractError("Skeleton is not valid (check its joints)", where=where, prim=str(skel_prim.GetPath()))
    topo = query.GetTopology()
    ok, why = topo.Validate()
    parents = np.asarray(topo.GetParentIndices(), dtype=np.int64)
    if not ok or np.any(parents >= np.arange(len(parents))):
        raise UsdInteractError(f"bad joint topology: {why or 'joints must be listed parents first'}", where=where,
                               prim=str(skel_prim.GetPath()))
    meshes, radius = _skinned_meshes(root, cache, skel_prim, len(parents), where)
    tokens = [str(t) for t in query.GetJointOrder()]
    names = [t.rsplit("/", 1)[-1] for t in tokens]
    # the asset's skeleton space -> the scene's: the Skeleton prim's transform below the SkelRoot, then units/axes
    up = UsdGeom.GetStageUpAxis(stage)
    mpu = float(UsdGeom.GetStageMetersPerUnit(stage))
    conv = np.eye(4)
    conv[:3, :3] = (_Z_TO_Y if up == UsdGeom.Tokens.z else np.eye(3)) * mpu
    xf = UsdGeom.XformCache()
    below = np.asarray(xf.GetLocalToWorldTransform(skel_prim)) @ np.linalg.inv(
        np.asarray(xf.GetLocalToWorldTransform(root)))
    to_scene = below @ conv
    scale = float(np.cbrt(abs(np.linalg.det(to_scene[:3, :3]))))
    if query.HasRestPose():
        rest = np.array(query.ComputeJointLocalTransforms(Usd.TimeCode.Default(), True))
    else:
        bind = np.asarray(UsdSkel.Skeleton(skel_prim).GetBindTransformsAttr().Get())
        rest = bind.copy()
        has = parents >= 0
        rest[has] = bind[has] @ np.linalg.inv(bind[parents[has]])
    roots = parents < 0
    rest[roots] = rest[roots] @ to_scene
    rq, rt, _ = _from_matrices(rest)
    rt[~roots] *= scale
    skeleton = Skeleton(names, parents, rt, rest_rotations=rq, rest_translations=rt.copy(),
                        roles={"hips": 0}, name=Path(where).stem)
    _, pos = forward_kinematics(skeleton, rq[None], rt[None])
    skeleton.roles = infer_roles(names, parents, rt, positions=pos[0])
    skeleton.roles = apply_role_map(skeleton.roles, names, parents, role_map, f"{where} <{skel_prim.GetPath()}>")
    miss = missing_roles(skeleton)
    if miss:
        raise UsdInteractError(f"roles not found: {', '.join(miss)} (give them with --roles FILE)", where=where,
                               prim=str(skel_prim.GetPath()))
    return CharacterAsset(
        file=Path(path), prim=rpath, weight=float(weight), skeleton=skeleton, joint_tokens=tokens,
        skel_path=str(skel_prim.GetPath()), meshes=meshes, to_scene=to_scene, root_xform=conv, scale=scale,
        joint_radius=radius * scale, up_axis=str(up), meters_per_unit=mpu,
    )


def _skinned_meshes(root: Usd.Prim, cache: UsdSkel.Cache, skel_prim: Usd.Prim, nj: int, where: str
                    ) -> tuple[list[str], np.ndarray]:
    """Paths (relative to ``root``) of the meshes skinned to ``skel_prim``, and per joint the farthest its
    points reach from it in the bind pose (skeleton units)."""
    binding = cache.ComputeSkelBinding(UsdSkel.Root(root), UsdSkel.Skeleton(skel_prim), Usd.PrimDefaultPredicate)
    bind = np.asarray(UsdSkel.Skeleton(skel_prim).GetBindTransformsAttr().Get() or [], dtype=np.float64)
    joint_pos = bind[:, 3, :3] if len(bind) == nj else np.zeros((nj, 3))
    radius = np.zeros(nj)
    meshes: list[str] = []
    for sq in binding.GetSkinningTargets() if binding else []:
        prim = sq.GetPrim()
        if not prim.IsA(UsdGeom.Mesh):
            continue
        pts = UsdGeom.Mesh(prim).GetPointsAttr().Get()
        if not pts:
            continue
        pts = np.asarray(pts, dtype=np.float64)
        geom = np.asarray(sq.GetGeomBindTransform())
        pts = np.c_[pts, np.ones(len(pts))] @ geom
        idx, w = sq.ComputeJointInfluences()
        idx = np.asarray(idx).reshape(-1, sq.GetNumInfluencesPerComponent())
        w = np.asarray(w).reshape(idx.shape)
        if not sq.IsRigidlyDeformed() and len(idx) != len(pts):
            continue
        if len(idx) == 1:  # rigid: one set of influences for every point
            idx, w = np.repeat(idx, len(pts), 0), np.repeat(w, len(pts), 0)
        mapper = sq.GetJointMapper()
        if mapper and not mapper.IsNull() and not mapper.IsIdentity():
            order = np.asarray(sq.GetJointOrder() or [])
            full = {str(t): i for i, t in enumerate(UsdSkel.Skeleton(skel_prim).GetJointsAttr().Get())}
            remap = np.array([full.get(str(t), 0) for t in order], dtype=np.int64)
            idx = remap[idx]
        d = np.linalg.norm(pts[:, None, :3] - joint_pos[idx], axis=-1)
        d = np.where(w > 0, d, 0.0)
        np.maximum.at(radius, idx.ravel(), d.ravel())
        meshes.append(str(prim.GetPath().MakeRelativePath(root.GetPath())))
    if not meshes:
        raise UsdInteractError("SkelRoot has no skinned Mesh (a Mesh bound to its Skeleton with "
                               "primvars:skel:jointIndices)", where=where, prim=str(root.GetPath()))
    return meshes, radius


def read_characters(specs: list[str], roles: RoleMap | str | Path | None = None) -> list[CharacterAsset]:
    """Every ``--character`` spec read (files, prims, weights checked), in order."""
    out = []
    for spec in specs:
        file, prim, weight = parse_character(spec)
        if not file.is_file():
            raise UsdInteractError("no such character asset", where=file)
        out.append(read_character_asset(file, prim, weight, roles))
    return out


def asset_matrices(asset: CharacterAsset, rotations: np.ndarray, translations: np.ndarray,
                   root_scale: np.ndarray | float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Local joint motion in the scene's space -> (rotations, translations, scales) in the asset's skeleton space.

    Root joints are taken back through ``to_scene``; other joints' rotations
    are frame-independent and their translations scale by the asset's units.
    ``root_scale`` (a character's height factor, one or per frame) is authored
    as the root joints' scale, which UsdSkel (and every DCC) carries down the
    hierarchy: the whole asset, mesh included, grows uniformly.
    """
    rot = np.array(rotations, dtype=np.float64, copy=True)
    tr = np.array(translations, dtype=np.float64, copy=True)
    nf, nj = rot.shape[:2]
    parents = asset.skeleton.parents
    roots = np.nonzero(parents < 0)[0]
    s = np.broadcast_to(np.asarray(root_scale, dtype=np.float64), (nf,))
    inv = np.linalg.inv(asset.to_scene)
    m = _to_matrices(rot[:, roots], tr[:, roots]) @ inv
    q, t, _ = _from_matrices(m)
    rot[:, roots], tr[:, roots] = q, t
    child = parents >= 0
    # descendants of a scaled root are scaled by it: their translations are given unscaled
    tr[:, child] /= asset.scale * s[:, None, None]
    scales = np.ones((nf, nj, 3))
    scales[:, roots] = s[:, None, None]
    return rot, tr, scales


__all__ = ["CharacterAsset", "asset_matrices", "parse_character", "read_character_asset", "read_characters"]
