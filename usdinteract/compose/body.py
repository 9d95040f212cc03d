"""The generated character body: one box per bone around a skeleton in its bind (rest) pose.

Composed scenes give every character this mesh, rigidly skinned one joint
per vertex, so any renderer shows bodies without a character model.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import UsdInteractError
from ..motion.fk import forward_kinematics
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


__all__ = ["body_mesh", "half_width"]
