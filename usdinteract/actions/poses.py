"""Pose features in the heading-aligned root frame and standard-pose clustering.

A pose feature is every joint position expressed with the root's ground
projection at the origin and the heading turned to +Z (heights kept), flattened
to ``P * 3`` values (P: every joint but a ground-level root above the hips); optionally followed by the same-frame joint velocities
scaled by ``velocity_weight`` (metres per m/s) so that a pose passed through
quickly does not match a held one. Distances between features are RMS over
joints, in metres, which is what ``threshold`` means everywhere here.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np
from scipy.cluster.hierarchy import fcluster, linkage
from scipy.spatial.distance import pdist

from ..motion.clip import MotionClip, yaw_rotation
from ..motion.skeleton import Skeleton
from .unit import ActionUnit, StandardPose

DEFAULT_POSE_THRESHOLD = 0.12  # metres RMS over joints


def pose_joints(skeleton: Skeleton) -> np.ndarray:
    """Joints that carry the pose: all but the ancestors of the hips.

    A ground-level root above the hips (``joint_Root`` in the Bandai rig)
    stays wherever the take put it, metres away from the body, and says
    nothing about the pose.
    """
    hips = skeleton.roles.get("hips", 0)
    anc: set[int] = set()
    p = int(skeleton.parents[hips])
    while p >= 0:
        anc.add(p)
        p = int(skeleton.parents[p])
    return np.array([j for j in range(skeleton.num_joints) if j not in anc], dtype=np.int64)


def aligned_positions(clip: MotionClip, frames: np.ndarray | None = None) -> np.ndarray:
    """Positions (N, P, 3) of the ``pose_joints`` in each frame's own heading-aligned root frame."""
    pos = clip.positions[:, pose_joints(clip.skeleton)]
    head = clip.headings()
    root = clip.root_positions()
    if frames is not None:
        frames = np.asarray(frames, dtype=np.int64)
        pos, head, root = pos[frames], head[frames], root[frames]
    rel = pos - root[:, None, :]
    n, nj = rel.shape[:2]
    rot = yaw_rotation(-head)
    # one rotation per frame applied to all its joints
    out = np.einsum("nab,njb->nja", rot.as_matrix(), rel)
    return out.reshape(n, nj, 3)


def pose_features(
    clip: MotionClip, frames: Sequence[int] | np.ndarray | None = None, *, velocity_weight: float = 0.0
) -> np.ndarray:
    """Pose features (N, P*3[*2]) of ``frames`` (all frames when None); P = len(pose_joints)."""
    idx = np.arange(clip.num_frames) if frames is None else np.asarray(frames, dtype=np.int64)
    if idx.size and (idx.min() < 0 or idx.max() >= clip.num_frames):
        raise IndexError(f"frames outside clip {clip.name!r} (0..{clip.num_frames - 1})")
    feat = aligned_positions(clip, idx).reshape(len(idx), -1)
    if velocity_weight > 0.0:
        # central differences in the same heading frame, clamped at the clip ends
        lo = np.clip(idx - 1, 0, clip.num_frames - 1)
        hi = np.clip(idx + 1, 0, clip.num_frames - 1)
        dt = np.maximum(hi - lo, 1)[:, None] / clip.fps
        vel = (aligned_positions(clip, hi) - aligned_positions(clip, lo)).reshape(len(idx), -1) / dt
        feat = np.concatenate([feat, velocity_weight * vel], axis=1)
    return feat


def rms_distance(a: np.ndarray, b: np.ndarray, num_joints: int | None = None) -> np.ndarray:
    """RMS-over-joints distance (metres) between features (broadcasting over leading axes)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    nj = num_joints or a.shape[-1] // 3
    return np.linalg.norm(a - b, axis=-1) / np.sqrt(nj)


def nearest_pose(feature: np.ndarray, poses: dict[str, StandardPose] | Iterable[StandardPose]) -> tuple[str, float]:
    """(name, RMS distance in metres) of the standard pose closest to ``feature``."""
    plist = list(poses.values()) if isinstance(poses, dict) else list(poses)
    if not plist:
        raise ValueError("no standard poses to compare with")
    feature = np.asarray(feature, dtype=np.float64).ravel()
    n = feature.size
    cent = np.stack([np.asarray(p.feature, dtype=np.float64).ravel()[:n] for p in plist])
    d = rms_distance(cent, feature[None, :], n // 3)
    k = int(np.argmin(d))
    return plist[k].name, float(d[k])


def cluster_standard_poses(
    clips: dict[str, MotionClip],
    units: list[ActionUnit],
    *,
    threshold: float = DEFAULT_POSE_THRESHOLD,
    velocity_weight: float = 0.0,
    method: str = "average",
) -> dict[str, StandardPose]:
    """Cluster all units' boundary frames into standard poses and set start/end_pose.

    Hierarchical clustering (``method`` linkage) cut at ``threshold`` metres
    RMS. Poses are named ``pose_0, pose_1, ...`` in the order their first
    boundary appears walking ``units`` in order (start before end), so the
    same inputs always give the same names. Returns the poses by name; the
    units are updated in place.
    """
    if not units:
        return {}
    # unique boundary frames, in first-appearance order
    keys: list[tuple[str, int]] = []
    index: dict[tuple[str, int], int] = {}
    for u in units:
        for f in (u.start, u.end):
            k = (u.clip, int(f))
            if k not in index:
                index[k] = len(keys)
                keys.append(k)
    by_clip: dict[str, list[int]] = {}
    for i, (c, _) in enumerate(keys):
        by_clip.setdefault(c, []).append(i)
    feats: np.ndarray | None = None
    for c, ids in by_clip.items():
        f = pose_features(clips[c], [keys[i][1] for i in ids], velocity_weight=velocity_weight)
        if feats is None:
            feats = np.empty((len(keys), f.shape[1]))
        feats[ids] = f
    nj = len(pose_joints(clips[keys[0][0]].skeleton))
    if len(keys) == 1:
        labels = np.array([1])
    else:
        d = pdist(feats) / np.sqrt(nj)
        labels = fcluster(linkage(d, method=method), t=threshold, criterion="distance")
    # rename clusters by first appearance
    order: dict[int, int] = {}
    for lab in labels:
        order.setdefault(int(lab), len(order))
    poses: dict[str, StandardPose] = {}
    for lab, k in order.items():
        members = np.nonzero(labels == lab)[0]
        poses[f"pose_{k}"] = StandardPose(
            name=f"pose_{k}",
            feature=feats[members].mean(axis=0),
            members=[keys[m] for m in members],
        )
    for u in units:
        u.start_pose = f"pose_{order[int(labels[index[(u.clip, u.start)]])]}"
        u.end_pose = f"pose_{order[int(labels[index[(u.clip, u.end)]])]}"
    return poses
