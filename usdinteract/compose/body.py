"""The generated character body: one box per bone around a skeleton in its bind (rest) pose.

Composed scenes, library clips and patch actors give every character this
mesh, rigidly skinned one joint per vertex, so any renderer shows bodies
without a character model. :func:`vertex_normals` shade it smoothly;
:func:`skinned_bounds` is the box it fills while a motion plays (what a
writer authors as ``extentsHint``).
"""

from __future__ import annotations

from collections.abc import Sequence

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
    prod = np.empty((9, *x.shape))   # the nine products in one buffer
    for o, (a, b) in zip(prod, ((x, x), (y, y), (z, z), (x, y), (x, z), (y, z), (x, w), (y, w), (z, w)), strict=True):
        np.multiply(a, b, out=o)
    xx, yy, zz, xy, xz, yz, xw, yw, zw = prod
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
        # the joints with boxes, each box's row among their rotation columns (made once per joint); None: all
        # of the skeleton's joints, in order (the columns are made from the world rotations as they are)
        box_set, self._box_row = np.unique(bj, return_inverse=True)
        self._column_joints = None if box_set.tolist() == list(range(skeleton.num_joints)) else box_set
        self.loose_joints = np.unique(joints[loose])
        # the other vertices' offsets in their joint's bind frame, R_bind^T (p - t_bind), as rows
        self.loose_offsets = [(points[loose & (joints == j)] - rest_p[0, j]) @ rest[j] for j in self.loose_joints]

    def _box_extremes(self, wq: np.ndarray, wp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The boxes' per-frame min and max, (3, F) each, at world rotations ``wq`` (4, J, F) / positions ``wp``
        (3, J, F).

        Box by box, in their order, so every temporary is a few rows of frames (one box's centre and half edges
        turned, one product each): the same operations in the same order as all boxes at once, and the running
        min / max over the boxes is the reduction over them in the same order.
        """
        nf = wq.shape[2]
        cols = _rotation_columns(wq if self._column_joints is None else wq[:, self._column_joints])  # (U, 3, 3 F)
        lo = np.full((3, nf), np.inf)
        hi = np.full((3, nf), -np.inf)
        moved = np.empty((4, 3 * nf))
        mid, r1, r2, r3 = moved.reshape(4, 3, nf)
        t = np.empty((3, nf))
        for b, (j, row) in enumerate(zip(self.box_joints.tolist(), self._box_row.tolist(), strict=True)):
            np.matmul(self.box_local[b], cols[row], out=moved)   # turned centre and half edges
            mid += wp[:, j]
            np.abs(r1, out=r1)   # the half edges' reach: |R e_1| + |R e_2| + |R e_3|
            r1 += np.abs(r2, out=r2)
            r1 += np.abs(r3, out=r3)
            np.minimum(lo, np.subtract(mid, r1, out=t), out=lo)
            np.maximum(hi, np.add(mid, r1, out=t), out=hi)
        return lo, hi

    def __call__(self, rotations: np.ndarray, translations: np.ndarray) -> np.ndarray:
        """(F, 2, 3) per-frame (min, max) of the body at local joint motion ``rotations`` (F, J, 4) /
        ``translations`` (F, J, 3), in skeleton space."""
        wq, wp = world_components(self.skeleton, rotations, translations)   # (4, J, F), (3, J, F)
        nf = wq.shape[2]
        lo = np.full((nf, 3), np.inf)
        hi = np.full((nf, 3), -np.inf)
        if len(self.box_joints):
            lo, hi = (m.T for m in self._box_extremes(wq, wp))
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
    moved), so the union holds the placed body: conservative, never smaller
    (:func:`segment_unions` of one segment, the yaws' rotation matrices).
    """
    bounds = np.asarray(bounds, dtype=np.float64)
    if yaw is None:
        return np.stack([bounds[:, 0].min(axis=0), bounds[:, 1].max(axis=0)])
    return segment_unions(bounds, [0], yaw_rotation(np.asarray(yaw, dtype=np.float64)).as_matrix(), translation)[0]


_PICK = np.array([[i >> k & 1 for k in range(3)] for i in range(8)], dtype=bool)  # corner i: max on axis k if bit k
# A placed corner's rounding error is under 1e-15 of its coordinates' size (three products summed, then the
# translation added), and so is the estimate's: frames estimated this close (relative, plus a floor under any
# subnormal's error) to a segment's extreme are placed exactly.
_PLACE_MARGIN = 1e-13
_PLACE_FLOOR = 1e-300


def _placed_extremes(bounds: np.ndarray, rotations: np.ndarray, translations: np.ndarray) -> np.ndarray:
    """(F, 2, 3): each frame's min and max over the eight corners of its box turned by its matrix and moved by
    its translation (the products :func:`union_bounds` has always placed the corners with)."""
    corners = np.where(_PICK[None], bounds[:, 1][:, None], bounds[:, 0][:, None])  # (F, 8, 3)
    placed = rotations[:, None] @ corners[..., None]
    placed = placed[..., 0] + translations[:, None]
    return np.stack([placed.min(axis=1), placed.max(axis=1)], axis=1)


def _extreme_frames(bounds: np.ndarray, rotations: np.ndarray, translations: np.ndarray, starts: np.ndarray,
                    sizes: np.ndarray) -> np.ndarray | None:
    """(F,) bool: the frames whose placed box may hold their segment's min or max on some axis (all that do,
    and maybe a few more); None when a value is not finite (every frame is then placed).

    On each axis a turned box spans sum_k min / max(R_ik lo_k, R_ik hi_k) (the extreme corner of a box is the
    extreme on each axis apart): estimated so, with a bound ``size`` on the estimate's and the placing's
    rounding, a frame can hold an extreme only if its estimate is within both bounds of the best frame's.
    """
    with np.errstate(invalid="ignore", over="ignore"):   # a value not finite: every frame is placed, as before
        a = rotations * bounds[:, 0, None]   # (F, 3, 3): R_ik lo_k
        b = rotations * bounds[:, 1, None]
        low = np.minimum(a, b)
        high = np.maximum(a, b, out=b)
        size = np.maximum(high, np.negative(low, out=a), out=a)   # max(|R_ik lo_k|, |R_ik hi_k|)
        size = size[..., 0] + size[..., 1] + size[..., 2] + np.abs(translations)
        size *= _PLACE_MARGIN
        size += _PLACE_FLOOR
        low = low[..., 0] + low[..., 1] + low[..., 2] + translations
        high = high[..., 0] + high[..., 1] + high[..., 2] + translations
        least = np.minimum.reduceat(low + size, starts, axis=0)   # (S, 3): the best frame's worst case
        most = np.maximum.reduceat(high - size, starts, axis=0)
        if not (np.isfinite(size).all() and np.isfinite(least).all() and np.isfinite(most).all()):
            return None
    low -= size
    high += size
    return (low <= np.repeat(least, sizes, axis=0)).any(axis=1) | (high >= np.repeat(most, sizes, axis=0)).any(axis=1)


def segment_unions(bounds: np.ndarray, starts: Sequence[int] | np.ndarray, rotations: np.ndarray | None = None,
                   translations: np.ndarray | None = None) -> np.ndarray:
    """(S, 2, 3): per segment of frames (``starts`` (S,) increasing from 0, each up to the next or the end), the
    box holding its per-frame boxes of ``bounds`` (F, 2, 3), each first placed (its eight corners turned by
    the frame's ``rotations`` (F, 3, 3), column vectors, and moved by ``translations`` (F, 3)) when given.

    The same values as :func:`union_bounds` of every segment on its own (the union of a segment's placed
    boxes bit for bit as placing every frame's corners: only the frames that can hold an extreme, estimated
    from each axis's extreme corner within a bound on the rounding, are placed).
    """
    bounds = np.asarray(bounds, dtype=np.float64)
    n = len(bounds)
    starts = np.asarray(starts, dtype=np.int64).reshape(-1)
    sizes = np.diff(starts, append=n)
    if not len(starts) or starts[0] != 0 or (sizes <= 0).any():
        raise ValueError("segments must start at frame 0, in order, and each hold a frame")
    if rotations is None:
        return np.stack([np.minimum.reduceat(bounds[:, 0], starts), np.maximum.reduceat(bounds[:, 1], starts)],
                        axis=1)
    rotations = np.broadcast_to(np.asarray(rotations, dtype=np.float64), (n, 3, 3))
    translations = np.broadcast_to(np.asarray(translations, dtype=np.float64), (n, 3))
    keep = _extreme_frames(bounds, rotations, translations, starts, sizes) if n > len(starts) else None
    if keep is not None:
        bounds, rotations, translations = bounds[keep], rotations[keep], translations[keep]
        kept = np.add.reduceat(keep, starts, dtype=np.int64)   # every segment keeps its best frame
        starts = np.cumsum(kept) - kept
    placed = _placed_extremes(bounds, rotations, translations)
    return np.stack([np.minimum.reduceat(placed[:, 0], starts), np.maximum.reduceat(placed[:, 1], starts)], axis=1)


__all__ = ["SkinnedBounds", "body_mesh", "half_width", "segment_unions", "skinned_bounds", "union_bounds",
           "vertex_normals"]
