"""The writer's fast kinematics paths give the reference functions' values bit for bit (the scene's layers stay
byte-identical): components-first forward kinematics, the prepared body bounds."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from usdinteract.compose.body import SkinnedBounds, body_mesh, skinned_bounds
from usdinteract.motion.fk import forward_kinematics, world_components
from usdinteract.motion.ik import leg_chains, limb_kinematics, place_feet


@pytest.fixture(scope="module")
def skeleton(builtin_lib):
    return builtin_lib.unit_motion(builtin_lib.units[0]).skeleton


@pytest.mark.parametrize("frames", [1, 2, 7, 300])
def test_world_components_is_forward_kinematics(skeleton, frames):
    rng = np.random.default_rng(frames)
    nj = skeleton.num_joints
    # unnormalized rotations of every scale: the normalization is part of what must match
    rot = Rotation.random(frames * nj, random_state=rng).as_quat().reshape(frames, nj, 4)
    rot *= rng.uniform(1e-3, 1e3, (frames, nj, 1))
    tr = rng.normal(0.0, 0.5, (frames, nj, 3))
    gq, gp = forward_kinematics(skeleton, rot, tr)
    cq, cp = world_components(skeleton, rot, tr)
    assert cq.shape == (4, nj, frames) and cp.shape == (3, nj, frames)
    assert np.array_equal(cq.transpose(2, 1, 0), gq)
    assert np.array_equal(cp.transpose(2, 1, 0), gp)


def test_prepared_bounds_in_chunks_are_skinned_bounds(skeleton, builtin_lib):
    clip = builtin_lib.unit_motion(builtin_lib.units[1])
    pts, _, _, joints = body_mesh(skeleton)
    whole = skinned_bounds(skeleton, pts, joints, clip.rotations, clip.translations)
    prepared = SkinnedBounds(skeleton, pts, joints)
    parts = np.concatenate([prepared(clip.rotations[i:i + 5], clip.translations[i:i + 5])
                            for i in range(0, len(clip.rotations), 5)])
    assert np.array_equal(parts, whole)


def test_limb_kinematics_is_forward_kinematics_bit_for_bit(skeleton):
    rng = np.random.default_rng(5)
    nj = skeleton.num_joints
    rot = Rotation.random(64 * nj, random_state=rng).as_quat().reshape(64, nj, 4) * rng.uniform(0.5, 2.0, (64, nj, 1))
    tr = rng.normal(0.0, 0.5, (64, nj, 3))
    legs = [j for c in leg_chains(skeleton).values() for j in c]
    gq, gp = limb_kinematics(skeleton, rot, tr, legs)
    fq, fp = forward_kinematics(skeleton, rot, tr)
    assert np.array_equal(gq[:, legs], fq[:, legs]) and np.array_equal(gp[:, legs], fp[:, legs])


def test_place_feet_in_place_is_place_feet(builtin_lib):
    clip = builtin_lib.unit_motion(builtin_lib.unit("builtin_walk"))
    sk, rot, tr = clip.skeleton, clip.rotations, clip.translations
    gq, gp = forward_kinematics(sk, rot, tr)
    targets = {side: (gp[:, c[2]] + [0.03, -0.02, 0.05], gq[:, c[2]]) for side, c in leg_chains(sk).items()}
    want = place_feet(sk, rot, tr, targets)
    r, t = rot.astype(np.float64), tr.astype(np.float64)
    got = place_feet(sk, r, t, targets, in_place=True)
    assert got[0] is r and got[1] is t
    assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
