"""The generated character body: one box per bone around a skeleton in its bind (rest) pose.

Composed scenes, library clips and patch actors give every character this
mesh, rigidly skinned one joint per vertex, so any renderer shows bodies
without a character model. :func:`vertex_normals` shade it smoothly;
:func:`skinned_bounds` is the box it fills while a motion plays (what a
writer authors as ``extentsHint``).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import UsdInteractError
from ..motion.clip import yaw_rotation
from ..motion.fk import forward_kinematics, world_components
from ..motion.skeleton import Skeleton

# Box half widths (m) by joint-name keyword, first match wins; 0.04 for the rest.
_HALF_WIDTHS = ((("head",), 0.09), (("neck",), 0.045), (("hip", "pelvis", "spine", "chest", "torso"), 0.1),
                (("upleg", "upperleg", "thigh"), 0.065), (("leg", "shin", "knee"), 0.05),
                (("foot", "toe", "ankle"), 0.04), (("hand", "wrist", "finger"), 0.035),
                (("arm", "elbow", "shoulder", "clav"), 0.04))


def half_width(joint_name: str) -> float:
    """Half width (m) of the box around the bone ending at a joint of this name."""
    n = joint_name.lower()
    for keys, w in _HALF_WIDTHS:
        if any(k in n for k in keys):
            return w
    return 0.04


def body_mesh(skeleton: Skeleton) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Box limbs in the bind pose: (points (V, 3), faceVertexCounts, faceVertexIndices, jointIndices (V,)).

    One box per bone (parent -> child, bound rigidly to the parent) and per
    end site (bound to its joint), so every renderer shows a body.
    """
    wq, wp = forward_kinematics(skeleton, skeleton.rest_rotations[None], skeleton.rest_translations[None])
    pos = wp[0]
    # World rotations as row-vector matrices (UsdSkel's bindTransforms form), contiguous: end sites are
    # turned by a row-vector product, the same arithmetic the body has always been built with.
    rows = np.ascontiguousarray(np.swapaxes(Rotation.from_quat(wq[0]).as_matrix(), 1, 2))
    segs: list[tuple[np.ndarray, np.ndarray, int, float]] = []
    for j, p in enumerate(skeleton.parents):
        if p >= 0 and np.linalg.norm(pos[j] - pos[p]) > 1e-4:
            segs.append((pos[p], pos[j], int(p), half_width(skeleton.joint_names[j])))
    for j, off in sorted(skeleton.end_sites.items()):
        tip = np.asarray(off, float) @ rows[j] + pos[j]
        if np.linalg.norm(tip - pos[j]) > 1e-4:
            segs.append((pos[j], tip, int(j), half_width(skeleton.joint_names[j])))
    if not segs:
        raise UsdInteractError(f"skeleton {skeleton.name!r} has no bones to build a body from")
    a = np.array([s[0] for s in segs])
    b = np.array([s[1] for s in segs])
    w = np.array([s[3] for s in segs])[:, None]
    u = b - a
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    ref = np.where(np.abs(u[:, 1:2]) < 0.9, [[0.0, 1.0, 0.0]], [[1.0, 0.0, 0.0]])
    v = np.cross(u, ref)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    x = np.cross(u, v)
    corners = np.array([(-1, -1), (1, -1), (1, 1), (-1, 1)], dtype=float)
    ring = (corners[None, :, 0:1] * v[:, None] + corners[None, :, 1:2] * x[:, None]) * w[:, None]
    pts = np.concatenate([a[:, None] + ring, b[:, None] + ring], axis=1).reshape(-1, 3)
    box = np.array([[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]])
    faces = (box[None] + 8 * np.arange(len(segs))[:, None, None]).reshape(-1)
    counts = np.full(6 * len(segs), 4, dtype=np.int32)
    joints = np.repeat(np.array([s[2] for s in segs], dtype=np.int32), 8)
    return pts, counts, faces.astype(np.int32), joints


def vertex_normals(points: np.ndarray, counts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(V, 3) unit vertex normals: the area-weighted mean of the adjacent faces' (right-handed) normals.

    One normal per vertex (``vertex`` interpolation) shades the limbs smoothly
    and is skinned with the points by UsdSkel.
    """
    pts = np.asarray(points, dtype=np.float64)
    counts = np.asarray(counts)
    faces = np.asarray(faces)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    face_of = np.repeat(np.arange(len(counts)), counts)
    nxt = np.arange(len(faces)) + 1
    nxt[starts + counts - 1] = starts  # each corner's next corner, wrapping per face
    # Newell's method: twice the face's vector area, exact for planar polygons of any size
    cross = np.cross(pts[faces], pts[faces[nxt]])
    area = np.zeros((len(counts), 3))
    np.add.at(area, face_of, cross)
    acc = np.zeros_like(pts)
    np.add.at(acc, faces, area[face_of])
    norm = np.linalg.norm(acc, axis=1, keepdims=True)
    return acc / np.where(norm > 0, norm, 1.0)


def _quat_matrices(q: np.ndarray) -> np.ndarray:
    """(..., 3, 3) column-vector rotation matrices of unit (x, y, z, w) quaternions (..., 4)."""
    x, y, z, w = np.moveaxis(q, -1, 0)
    return np.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
        2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
        2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
    ], axis=-1).reshape(q.shape[:-1] + (3, 3))


def _rotation_columns(q: np.ndarray) -> np.ndarray:
    """(B, 3, 3 F): the rotation matrices of unit quaternions ``q`` (4, B, F) (components first, frames last);
    ``[b, c, r F + f]`` is element (r, c) of box b's matrix at frame f (the entries of :func:`_quat_matrices`)."""
    x, y, z, w = q
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz, xw, yw, zw = x * y, x * z, y * z, x * w, y * w, z * w
    out = np.empty((q.shape[1], 9, q.shape[2]))
    # each entry as 1 - 2 (a + b) or 2 (a +- b), written in place
    for k, (a, b, op) in enumerate(((yy, zz, 1), (xy, zw, 2), (xz, yw, -2), (xy, zw, -2), (xx, zz, 1), (yz, xw, 2),
                                    (xz, yw, 2), (yz, xw, -2), (xx, yy, 1))):
        o = out[:, k]
        (np.subtract if op == -2 else np.add)(a, b, out=o)
        np.multiply(2, o, out=o)
        if op == 1:
            np.subtract(1, o, out=o)
    return out.reshape(q.shape[1], 3, 3 * q.shape[2])


# Corner k of a body box is centre + signs[k] . (its three half edges): body_mesh's order, the ring's four
# corners around the bone's start, then the same four around its end.
_CORNER_SIGNS = np.array([(-1, -1, -1), (1, -1, -1), (1, 1, -1), (-1, 1, -1),
                          (-1, -1, 1), (1, -1, 1), (1, 1, 1), (-1, 1, 1)], dtype=np.float64)
_BOX_TOLERANCE = 1e-9  # m: eight corners this close to an exact box are bounded as that box


def _split_boxes(points: np.ndarray, joints: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The boxes among rigidly skinned ``points``: (joint (B,), centre (B, 3), half edges (B, 3, 3), the
    vertices that are in no box (V,) bool).

    A box is eight consecutive vertices on one joint in :func:`body_mesh`'s corner order; anything else
    (another mesh's parts, a sheared or partial group) is left to the per-vertex path.
    """
    n = len(points) // 8
    g = points[:8 * n].reshape(n, 8, 3)
    jg = joints[:8 * n].reshape(n, 8)
    centre = (g[:, 0] + g[:, 6]) / 2
    half = np.stack([g[:, 1] - g[:, 0], g[:, 3] - g[:, 0], g[:, 4] - g[:, 0]], axis=1) / 2
    exact = np.abs(centre[:, None] + _CORNER_SIGNS @ half - g).max(axis=(1, 2), initial=0.0) <= _BOX_TOLERANCE
    ok = (jg == jg[:, :1]).all(axis=1) & exact
    loose = np.ones(len(points), dtype=bool)
    loose[:8 * n] = ~np.repeat(ok, 8)
    return jg[ok, 0], centre[ok], half[ok], loose


class SkinnedBounds:
    """The per-frame box of a body rigidly skinned to a skeleton, prepared once for many motions.

    ``points`` (V, 3) in the bind pose, each on joint ``joints[v]``. Boxes (all
    of :func:`body_mesh`) are bounded from their centre and half edges without
    moving their corners; any other vertices are moved one by one. Calling it
    on local motion gives :func:`skinned_bounds` (the same values bit for bit).
    """

    def __init__(self, skeleton: Skeleton, points: np.ndarray, joints: np.ndarray) -> None:
        self.skeleton = skeleton
        rest_q, rest_p = forward_kinematics(skeleton, skeleton.rest_rotations[None], skeleton.rest_translations[None])
        rest = _quat_matrices(rest_q[0])
        joints = np.asarray(joints)
        points = np.asarray(points, dtype=np.float64)
        self.box_joints, centre, half, loose = _split_boxes(points, joints)
        # A box c + sum_k s_k e_k turned by R spans R c +- sum_k |R e_k| on each axis: its centre and half edges
        # in the joint's bind frame (R_bind^T (c - t_bind), R_bind^T e_k, as rows), turned at every frame
        bj = self.box_joints
        local = np.concatenate([(centre - rest_p[0, bj])[:, None], half], axis=1)  # (B, 4, 3)
        self.box_local = np.einsum("bkj,bji->bki", local, rest[bj])
        self.loose_joints = np.unique(joints[loose])
        # the other vertices' offsets in their joint's bind frame, R_bind^T (p - t_bind), as rows
        self.loose_offsets = [(points[loose & (joints == j)] - rest_p[0, j]) @ rest[j] for j in self.loose_joints]

    def __call__(self, rotations: np.ndarray, translations: np.ndarray) -> np.ndarray:
        """(F, 2, 3) per-frame (min, max) of the body at local joint motion ``rotations`` (F, J, 4) /
        ``translations`` (F, J, 3), in skeleton space."""
        wq, wp = world_components(self.skeleton, rotations, translations)   # (4, J, F), (3, J, F)
        nf = wq.shape[2]
        lo = np.full((nf, 3), np.inf)
        hi = np.full((nf, 3), -np.inf)
        bj = self.box_joints
        if len(bj):
            # one product for every box and frame, frames last so every step runs over long contiguous rows
            moved = (self.box_local @ _rotation_columns(wq[:, bj])).reshape(len(bj), 4, 3, nf)  # (B, 4, 3, F)
            mid = moved[:, 0] + wp[:, bj].transpose(1, 0, 2)
            reach = np.abs(moved[:, 1])
            reach += np.abs(moved[:, 2])
            reach += np.abs(moved[:, 3])
            lo = np.minimum(lo, (mid - reach).min(axis=0).T)
            hi = np.maximum(hi, (mid + reach).max(axis=0).T)
        if len(self.loose_joints):
            # one pass per joint (not per frame): its vertices turned by its world rotation at every frame at once
            mats = _quat_matrices(wq[:, self.loose_joints].transpose(2, 1, 0))  # (F, J', 3, 3)
            for m, (j, offsets) in enumerate(zip(self.loose_joints, self.loose_offsets, strict=True)):
                moved_pts = mats[:, m] @ offsets.T  # (F, 3, n)
                lo = np.minimum(lo, moved_pts.min(axis=2) + wp[:, j].T)
                hi = np.maximum(hi, moved_pts.max(axis=2) + wp[:, j].T)
        return np.stack([lo, hi], axis=1)


def skinned_bounds(skeleton: Skeleton, points: np.ndarray, joints: np.ndarray, rotations: np.ndarray,
                   translations: np.ndarray) -> np.ndarray:
    """(F, 2, 3) per-frame (min, max) of the body ``points`` rigidly skinned to ``joints`` (one per vertex).

    ``rotations`` (F, J, 4) / ``translations`` (F, J, 3) are local joint
    motion; the box is in skeleton space (the SkelRoot's local space when
    the Skeleton has no transform of its own). Boxes (all of
    :func:`body_mesh`) are bounded without moving their corners; any other
    vertices are moved one by one (:class:`SkinnedBounds`, prepared once,
    serves many motions of one body).
    """
    return SkinnedBounds(skeleton, points, joints)(rotations, translations)


def union_bounds(bounds: np.ndarray, yaw: np.ndarray | None = None, translation: np.ndarray | None = None
                 ) -> np.ndarray:
    """(2, 3) box holding every per-frame box of ``bounds`` (F, 2, 3).

    With ``yaw`` (F,) radians about +Y and ``translation`` (F, 3), each
    frame's box is first placed on the ground (its eight corners turned and
    moved), so the union holds the placed body: conservative, never smaller.
    """
    bounds = np.asarray(bounds, dtype=np.float64)
    if yaw is None:
        return np.stack([bounds[:, 0].min(axis=0), bounds[:, 1].max(axis=0)])
    pick = np.array([[i >> k & 1 for k in range(3)] for i in range(8)])  # corner i takes max on axis k if bit k
    corners = np.where(pick[None], bounds[:, 1][:, None], bounds[:, 0][:, None])  # (F, 8, 3)
    placed = yaw_rotation(np.asarray(yaw, dtype=np.float64)).as_matrix()[:, None] @ corners[..., None]
    placed = placed[..., 0] + np.asarray(translation, dtype=np.float64)[:, None]
    return np.stack([placed.min(axis=(0, 1)), placed.max(axis=(0, 1))])


__all__ = ["SkinnedBounds", "body_mesh", "half_width", "skinned_bounds", "union_bounds", "vertex_normals"]
