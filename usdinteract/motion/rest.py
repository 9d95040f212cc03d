"""Choosing a standing rest (bind) pose for skeletons whose zero pose is not one."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from .clip import heading_angles, yaw_rotation
from .fk import forward_kinematics
from .skeleton import Skeleton

_IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])
_MAX_CANDIDATES = 96


def _limbs(skeleton: Skeleton) -> tuple[int, int | None, list[int], list[int]]:
    r = skeleton.roles
    feet = [r[k] for k in ("l_foot", "r_foot") if k in r]
    hands = [r[k] for k in ("l_hand", "r_hand") if k in r]
    return r.get("hips", 0), r.get("head"), feet, hands


def is_standing(skeleton: Skeleton, positions: np.ndarray) -> np.ndarray:
    """Whether each pose (..., J, 3) stands: head well above the hips along +Y, feet well below."""
    hips, head, feet, _ = _limbs(skeleton)
    if head is None or not feet:
        return np.zeros(positions.shape[:-2], dtype=bool)
    up = skeleton.chain_length(hips, head)
    ok = positions[..., head, 1] - positions[..., hips, 1] > 0.6 * up
    for f in feet:
        down = skeleton.chain_length(hips, f)
        ok &= positions[..., hips, 1] - positions[..., f, 1] > 0.6 * down
    return ok


def neutral_scores(skeleton: Skeleton, positions: np.ndarray) -> np.ndarray:
    """Per-frame distance from a neutral stand (lower is better), unitless.

    Terms: torso tilt from +Y, legs not straight under the hips, feet away from
    under the hips, hands raised above the hips or held away from the body.
    """
    hips, head, feet, hands = _limbs(skeleton)
    height = max(skeleton.standing_height(), 1e-9)
    p = positions - positions[..., hips : hips + 1, :]  # hips-relative
    score = np.zeros(positions.shape[:-2])
    if head is not None:
        torso = p[..., head, :]
        score += 2.0 * (1.0 - torso[..., 1] / np.maximum(np.linalg.norm(torso, axis=-1), 1e-9))
    for f in feet:
        leg = skeleton.chain_length(hips, f)
        score += np.abs(1.0 + p[..., f, 1] / leg)  # hips a full leg above the foot
        score += np.hypot(p[..., f, 0], p[..., f, 2]) / height
    for h in hands:
        score += np.maximum(p[..., h, 1], 0.0) / height
        score += 0.5 * np.hypot(p[..., h, 0], p[..., h, 2]) / height
    return score


def choose_rest_pose(
    skeleton: Skeleton, rotations: np.ndarray, translations: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Local rest rotations (J, 4) and translations (J, 3) of a standing pose.

    Keeps identity rotations (the skeleton offsets) when they already stand
    upright. Otherwise (e.g. the Bandai set, which lies along +X at zero
    rotation) takes the clip's most neutral standing frame, turned to face +Z
    with the hips above the origin, and swings spine and legs upright and the
    arms down (twists kept), so the bind pose is a real neutral stand.
    """
    nj = skeleton.num_joints
    ident = np.tile(_IDENTITY, (nj, 1))
    offsets = skeleton.offsets.copy()
    # zero rotations: positions are just accumulated offsets
    zero_pos = np.zeros((1, nj, 3))
    for j in range(nj):
        p = skeleton.parents[j]
        zero_pos[0, j] = offsets[j] + (zero_pos[0, p] if p >= 0 else 0.0)
    hips, head, feet, _ = _limbs(skeleton)
    if head is None or not feet or bool(is_standing(skeleton, zero_pos)[0]) or len(rotations) == 0:
        return ident, offsets
    # score a bounded set of candidate frames (always the first and last, where takes
    # usually stand neutral): the import cost stays flat for long takes
    nf = len(rotations)
    cand = np.unique(np.concatenate((np.arange(0, nf, max(1, -(-nf // _MAX_CANDIDATES))), [nf - 1])))
    _, pos = forward_kinematics(skeleton, rotations[cand], translations[cand])
    score = neutral_scores(skeleton, pos)
    score = np.where(is_standing(skeleton, pos), score, score + 1e3)
    k = int(np.argmin(score))
    f = int(cand[k])
    rest_trans = np.array(translations[f], dtype=np.float64)
    # face +Z, then straighten spine, legs and arms: a running or hunched best frame
    # still gives an upright bind pose, and clips of one skeleton get near-equal rests
    turn = yaw_rotation(-heading_angles(skeleton, pos[k : k + 1])[0])[0]
    rest_rot = _straightened(skeleton, np.asarray(rotations[f], dtype=np.float64), rest_trans, turn)
    roots = np.nonzero(skeleton.parents < 0)[0]
    rest_trans[roots] = turn.apply(rest_trans[roots])
    hp = int(skeleton.parents[hips])
    if hp >= 0:
        # a ground-level root above the hips (Bandai's joint_Root) goes to the origin
        rest_trans[roots, 0] = 0.0
        rest_trans[roots, 2] = 0.0
    # hips above the origin, the lowest foot joint at the clip's typical contact height
    wq, new = forward_kinematics(skeleton, rest_rot[None], rest_trans[None])
    low = _foot_joints(skeleton)
    shift = -new[0, hips]
    shift[1] = np.median(pos[:, low, 1].min(axis=1)) - new[0, low, 1].min()
    rest_trans[hips] += Rotation.from_quat(wq[0, hp]).inv().apply(shift) if hp >= 0 else shift
    return rest_rot, rest_trans


def _foot_joints(skeleton: Skeleton) -> list[int]:
    return [skeleton.roles[k] for k in ("l_foot", "r_foot", "l_toe", "r_toe") if k in skeleton.roles]


def _bone_targets(skeleton: Skeleton) -> dict[int, tuple[int, np.ndarray]]:
    """joint -> (chain child, world direction its bone should take in the rest pose)."""
    r = skeleton.roles
    out: dict[int, tuple[int, np.ndarray]] = {}
    hips, head = r.get("hips", 0), r.get("head")
    if head is not None:
        path = [head]
        while path[-1] != hips and path[-1] >= 0:
            path.append(int(skeleton.parents[path[-1]]))
        if path[-1] == hips:
            for child, j in zip(path[:-1], path[1:], strict=True):
                out[j] = (child, np.array([0.0, 1.0, 0.0]))
    down = np.array([0.0, -1.0, 0.0])
    for side, sign in (("l", 1.0), ("r", -1.0)):
        # arms hang 10 degrees out from the body (left is +X when facing +Z)
        arm = np.array([sign * np.sin(np.radians(10.0)), -np.cos(np.radians(10.0)), 0.0])
        for a, b, d in (("hip", "knee", down), ("knee", "foot", down), ("shoulder", "elbow", arm), ("elbow", "hand", arm)):
            ja, jb = r.get(f"{side}_{a}"), r.get(f"{side}_{b}")
            if ja is not None and jb is not None and skeleton.parents[jb] == ja:
                out[ja] = (jb, d)
    return out


def _swing(b: np.ndarray, d: np.ndarray) -> Rotation:
    """The smallest rotation taking direction ``b`` onto direction ``d``."""
    b = b / max(np.linalg.norm(b), 1e-12)
    axis = np.cross(b, d)
    sin, cos = np.linalg.norm(axis), float(np.dot(b, d))
    if sin < 1e-9:
        if cos > 0:
            return Rotation.identity()
        perp = np.cross(b, [1.0, 0.0, 0.0])
        if np.linalg.norm(perp) < 1e-6:
            perp = np.cross(b, [0.0, 0.0, 1.0])
        return Rotation.from_rotvec(perp / np.linalg.norm(perp) * np.pi)
    return Rotation.from_rotvec(axis / sin * np.arctan2(sin, cos))


def _straightened(skeleton: Skeleton, rot: np.ndarray, trans: np.ndarray, turn: Rotation) -> np.ndarray:
    """Local rotations of pose (rot, trans) turned by ``turn`` with target bones swung onto their directions."""
    targets = _bone_targets(skeleton)
    world: list[Rotation] = []
    out = np.empty_like(rot)
    for j in range(skeleton.num_joints):
        p = int(skeleton.parents[j])
        g = (turn if p < 0 else world[p]) * Rotation.from_quat(rot[j])
        if j in targets:
            child, d = targets[j]
            g = _swing(g.apply(trans[child]), d) * g
        world.append(g)
        out[j] = (g if p < 0 else world[p].inv() * g).as_quat()
    return out
