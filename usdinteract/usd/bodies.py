"""Character bodies as USD: the box-limb Mesh skinned to a Skeleton, and the extents a body fills.

Scene characters, library clips and patch actors all carry this body (built
by :mod:`usdinteract.compose.body`), so every renderer and DCC importer
shows and deforms a figure without a character model; ``extentsHint``
(UsdGeom.ModelAPI) on each SkelRoot is the box the body fills over its
whole animation, so bounds queries and culling never need to skin it.
"""

from __future__ import annotations

import numpy as np
from pxr import Gf, Sdf, Vt

from ..compose.body import body_mesh, skinned_bounds, union_bounds, vertex_normals
from ..motion.skeleton import Skeleton
from .looks import apply_api, bind_material
from .skel_io import joint_tokens
from .stage import attr, define_prim, rel

VT = Sdf.ValueTypeNames

BODY = "Body"  # the skinned Mesh under a character's SkelRoot
_EXTENT_PAD = 0.01  # m around the frames' boxes: poses between two frames may reach a little further


def author_extents_hint(spec: Sdf.PrimSpec, box: np.ndarray) -> None:
    """``extentsHint`` (UsdGeom.ModelAPI, default purpose) of a model prim: ``box`` (2, 3) in its local space."""
    apply_api(spec, "GeomModelAPI")
    attr(spec, "extentsHint", VT.Float3Array, Vt.Vec3fArray.FromNumpy(np.asarray(box, dtype=np.float32)),
         uniform=True)


def author_body(layer: Sdf.Layer, path: str, skeleton: Skeleton, skel_path: str | None) -> Sdf.PrimSpec:
    """The box-limb body Mesh of ``skeleton`` at ``path``: smooth vertex normals, skinned rigidly (one joint per
    vertex) to the Skeleton ``skel_path`` (None: the binding is authored where the body is used)."""
    pts, counts, faces, joints = body_mesh(skeleton)
    mesh = define_prim(layer, path, "Mesh", apis=["SkelBindingAPI"])
    attr(mesh, "points", VT.Point3fArray, Vt.Vec3fArray.FromNumpy(pts.astype(np.float32)))
    attr(mesh, "faceVertexCounts", VT.IntArray, Vt.IntArray.FromNumpy(counts))
    attr(mesh, "faceVertexIndices", VT.IntArray, Vt.IntArray.FromNumpy(faces))
    normals = attr(mesh, "normals", VT.Normal3fArray,
                   Vt.Vec3fArray.FromNumpy(vertex_normals(pts, counts, faces).astype(np.float32)))
    normals.SetInfo("interpolation", "vertex")
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    attr(mesh, "extent", VT.Float3Array, Vt.Vec3fArray.FromNumpy(np.array([lo, hi], dtype=np.float32)))
    attr(mesh, "subdivisionScheme", VT.Token, "none", uniform=True)
    attr(mesh, "doubleSided", VT.Bool, True, uniform=True)
    ji = attr(mesh, "primvars:skel:jointIndices", VT.IntArray, Vt.IntArray.FromNumpy(joints))
    jw = attr(mesh, "primvars:skel:jointWeights", VT.FloatArray,
              Vt.FloatArray.FromNumpy(np.ones(len(joints), dtype=np.float32)))
    for spec in (ji, jw):
        spec.SetInfo("interpolation", "vertex")
        spec.SetInfo("elementSize", 1)
    attr(mesh, "primvars:skel:geomBindTransform", VT.Matrix4d, Gf.Matrix4d(1.0))
    col = attr(mesh, "primvars:displayColor", VT.Color3fArray, Vt.Vec3fArray([Gf.Vec3f(0.72, 0.62, 0.5)]))
    col.SetInfo("interpolation", "constant")
    if skel_path is not None:
        rel(mesh, "skel:skeleton", [skel_path])
    return mesh


def body_key(skeleton: Skeleton) -> bytes:
    """Identifies the body :func:`author_body` makes for ``skeleton``: equal keys, interchangeable meshes."""
    pts, _, _, joints = body_mesh(skeleton)
    return "/".join(joint_tokens(skeleton)).encode() + pts.astype(np.float32).tobytes() + joints.tobytes()


def shared_body_paths(scope: str, skeletons: list[Skeleton]) -> dict[bytes, tuple[str, Skeleton]]:
    """Body key -> (prim path, first skeleton with it): ``<scope>/Body_0``, ``Body_1``, ... in order of first
    appearance among ``skeletons``."""
    out: dict[bytes, tuple[str, Skeleton]] = {}
    for sk in skeletons:
        key = body_key(sk)
        if key not in out:
            out[key] = (f"{scope}/{BODY}_{len(out)}", sk)
    return out


def author_shared_bodies(layer: Sdf.Layer, scope: str, skeletons: list[Skeleton]) -> dict[bytes, str]:
    """One body per distinct :func:`body_key` under the ``class`` Scope ``scope`` (abstract: never drawn
    itself), at :func:`shared_body_paths`; body key -> its prim path.

    Characters reference their body (:func:`author_body_reference`) instead of holding a copy, so a library
    of thousands of patch actors stores a handful of meshes.
    """
    spec = Sdf.CreatePrimInLayer(layer, scope)
    spec.specifier = Sdf.SpecifierClass
    spec.typeName = "Scope"
    paths = shared_body_paths(scope, skeletons)
    for path, sk in paths.values():
        author_body(layer, path, sk, None)
    return {k: path for k, (path, _) in paths.items()}


def author_body_reference(layer: Sdf.Layer, path: str, body: str, skel_path: str, material: str | None
                          ) -> Sdf.PrimSpec:
    """A Mesh at ``path`` (internal reference to the shared ``body``) skinned to ``skel_path``, bound to
    ``material``."""
    mesh = define_prim(layer, path, "Mesh")
    mesh.referenceList.prependedItems = [Sdf.Reference("", Sdf.Path(body))]
    rel(mesh, "skel:skeleton", [skel_path])
    if material is not None:
        bind_material(mesh, material)
    return mesh


def author_character_body(layer: Sdf.Layer, root_path: str, skeleton: Skeleton, rotations: np.ndarray,
                          translations: np.ndarray, bodies: dict[bytes, str], material: str | None) -> None:
    """Under the SkelRoot ``root_path`` (its Skeleton ``Skel`` playing ``rotations``/``translations``): the
    ``Body`` referencing the shared body of ``skeleton`` in ``bodies`` (a copy when it has none), bound to
    ``material``, and the SkelRoot's ``extentsHint`` over the whole motion."""
    skel_path, path = f"{root_path}/Skel", f"{root_path}/{BODY}"
    body = bodies.get(body_key(skeleton))
    if body is None:
        author_body(layer, path, skeleton, skel_path)
        if material is not None:
            bind_material(layer.GetPrimAtPath(path), material)
    else:
        author_body_reference(layer, path, body, skel_path, material)
    box = union_bounds(body_bounds(skeleton, rotations, translations))
    author_extents_hint(Sdf.CreatePrimInLayer(layer, root_path), padded(box))


def body_bounds(skeleton: Skeleton, rotations: np.ndarray, translations: np.ndarray) -> np.ndarray:
    """(F, 2, 3) box of :func:`author_body`'s mesh at each frame of the local joint motion, in skeleton space."""
    pts, _, _, joints = body_mesh(skeleton)
    return skinned_bounds(skeleton, pts, joints, rotations, translations)


def padded(box: np.ndarray) -> np.ndarray:
    """``box`` (2, 3) grown by the extent pad on every side."""
    return np.asarray(box) + np.array([[-_EXTENT_PAD], [_EXTENT_PAD]])


__all__ = ["BODY", "author_body", "author_body_reference", "author_character_body", "author_extents_hint",
           "author_shared_bodies", "body_bounds", "body_key", "padded", "shared_body_paths"]
