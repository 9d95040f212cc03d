"""Per-frame body bounds (``skinned_bounds``) against every vertex moved one by one."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from usdinteract.compose.body import body_mesh, skinned_bounds
from usdinteract.motion.fk import forward_kinematics


def _brute_force(skeleton, points, joints, rotations, translations) -> np.ndarray:
    """(F, 2, 3): each vertex taken to its joint's bind frame, then to the joint's world pose at every frame."""
    rq, rp = forward_kinematics(skeleton, skeleton.rest_rotations[None], skeleton.rest_translations[None])
    wq, wp = forward_kinematics(skeleton, rotations, translations)
    bind = Rotation.from_quat(rq[0]).as_matrix()[joints]  # (V, 3, 3)
    world = Rotation.from_quat(wq.reshape(-1, 4)).as_matrix().reshape(wq.shape[:2] + (3, 3))[:, joints]
    local = np.einsum("vji,vj->vi", bind, points - rp[0, joints])  # R_bind^T (p - t_bind)
    moved = np.einsum("fvij,vj->fvi", world, local) + wp[:, joints]
    return np.stack([moved.min(axis=1), moved.max(axis=1)], axis=1)


def _random_pose(skeleton, frames: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Any local rotation (not only small bends: every sign of every matrix entry occurs) and a moved root."""
    rot = Rotation.random(frames * skeleton.num_joints, random_state=rng).as_quat().reshape(frames, -1, 4)
    tr = np.broadcast_to(skeleton.rest_translations, (frames, skeleton.num_joints, 3)).copy()
    tr[:, 0] += rng.uniform(-3.0, 3.0, (frames, 3))
    return rot, tr


@pytest.fixture(scope="module")
def skeletons(builtin_lib):
    """The built-in fighter, and the same skeleton bound in a turned rest pose (bind rotations not identity)."""
    sk = builtin_lib.unit_motion(builtin_lib.units[0]).skeleton
    rng = np.random.default_rng(3)
    turned = Rotation.random(sk.num_joints, random_state=rng).as_quat()
    return [sk, dataclasses.replace(sk, rest_rotations=turned, roles=dict(sk.roles))]


def test_box_bounds_match_every_vertex_moved(skeletons):
    rng = np.random.default_rng(0)
    for sk in skeletons:
        pts, _, _, joints = body_mesh(sk)
        rot, tr = _random_pose(sk, 400, rng)
        got = skinned_bounds(sk, pts, joints, rot, tr)
        want = _brute_force(sk, pts, joints, rot, tr)
        assert got.shape == (400, 2, 3)
        assert np.abs(got - want).max() < 1e-9
        # the poses are varied enough that the box is never the bind box moved
        assert np.ptp(want[:, 1] - want[:, 0], axis=0).min() > 0.1


def test_bind_pose_bounds_are_the_mesh_bounds(skeletons):
    for sk in skeletons:
        pts, _, _, joints = body_mesh(sk)
        got = skinned_bounds(sk, pts, joints, sk.rest_rotations[None], sk.rest_translations[None])[0]
        assert np.abs(got - [pts.min(axis=0), pts.max(axis=0)]).max() < 1e-12


def test_vertices_in_no_box_are_bounded_too(skeletons):
    """Stray points, a sheared box and a box split over two joints are not boxes: they are moved vertex by
    vertex, and the bounds still hold every vertex exactly."""
    rng = np.random.default_rng(1)
    for sk in skeletons:
        pts, _, _, joints = body_mesh(sk)
        sheared = pts[:8].copy()
        sheared[6] += [0.3, 0.0, 0.0]  # one corner pulled out: no longer a box
        split = pts[8:16].copy()
        split_joints = joints[8:16].copy()
        split_joints[5] = (split_joints[5] + 1) % sk.num_joints
        stray = rng.uniform(-0.5, 0.5, (5, 3)) + pts.mean(axis=0)  # 5: not a whole group of 8
        mixed = np.concatenate([pts, sheared, split, stray])
        mixed_joints = np.concatenate([joints, joints[:8], split_joints,
                                       rng.integers(0, sk.num_joints, 5)]).astype(np.int32)
        rot, tr = _random_pose(sk, 200, rng)
        got = skinned_bounds(sk, mixed, mixed_joints, rot, tr)
        assert np.abs(got - _brute_force(sk, mixed, mixed_joints, rot, tr)).max() < 1e-9
        # the extra vertices matter: without them the bounds are smaller at some frames
        assert np.abs(got - skinned_bounds(sk, pts, joints, rot, tr)).max() > 0.01
