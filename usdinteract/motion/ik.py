"""Analytic two-bone IK (hip-knee-ankle, shoulder-elbow-wrist), vectorized over frames; feet on targets."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from .fk import forward_kinematics
from .skeleton import Skeleton


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, 1e-12)


def _basis(direction: np.ndarray, hinge: np.ndarray) -> np.ndarray:
    """Orthonormal frames (..., 3, 3) with columns [direction, hinge x direction, hinge]."""
    return np.stack([direction, np.cross(hinge, direction), hinge], axis=-1)


def two_bone_ik(
    start: np.ndarray,
    target: np.ndarray,
    pole: np.ndarray,
    upper_len: float,
    lower_len: float,
    rest_dir: np.ndarray | tuple[float, float, float] = (0.0, -1.0, 0.0),
    rest_pole: np.ndarray | tuple[float, float, float] = (0.0, 0.0, 1.0),
    max_stretch: float = 0.9995,
) -> tuple[Rotation, Rotation, np.ndarray, np.ndarray]:
    """World rotations of a two-bone chain reaching ``target`` from ``start``.

    ``start``/``target``/``pole`` are (F, 3) world points/directions: the middle
    joint bends toward ``pole`` (the knee's or elbow's pointing direction). Both
    bones lie along ``rest_dir`` at zero rotation with the middle joint pointing
    along ``rest_pole`` (a straight limb, as in a standing rest pose). Targets
    beyond ``max_stretch`` of the chain length are pulled in along the line, so
    the returned end position (F, 3) can differ from ``target``; callers check
    it. Returns (upper world rotation, lower world rotation, middle joint
    position, end position).
    """
    start = np.atleast_2d(np.asarray(start, dtype=np.float64))
    target = np.atleast_2d(np.asarray(target, dtype=np.float64))
    pole = np.atleast_2d(np.asarray(pole, dtype=np.float64))
    a, b = float(upper_len), float(lower_len)
    span = target - start
    dist = np.linalg.norm(span, axis=-1)
    u = _unit(span)
    d = np.clip(dist, abs(a - b) + 1e-6, (a + b) * max_stretch)
    along = (a * a - b * b + d * d) / (2.0 * d)
    height = np.sqrt(np.maximum(a * a - along * along, 0.0))
    # pole component perpendicular to the limb line; fall back to any perpendicular
    p = pole - np.sum(pole * u, axis=-1, keepdims=True) * u
    bad = np.linalg.norm(p, axis=-1) < 1e-6
    if np.any(bad):
        alt = np.cross(u[bad], [1.0, 0.0, 0.0])
        alt[np.linalg.norm(alt, axis=-1) < 1e-6] = [0.0, 0.0, 1.0]
        p[bad] = alt
    p = _unit(p)
    mid = start + u * along[:, None] + p * height[:, None]
    end = start + u * d[:, None]
    d1 = _unit(mid - start)
    d2 = _unit(end - mid)
    hinge = _unit(np.cross(d1, p))
    rd = _unit(np.asarray(rest_dir, dtype=np.float64))
    rp = np.asarray(rest_pole, dtype=np.float64)
    rp = _unit(rp - np.dot(rp, rd) * rd)
    rest = _basis(rd, _unit(np.cross(rd, rp)))
    upper = Rotation.from_matrix(_basis(d1, hinge) @ rest.T)
    lower = Rotation.from_matrix(_basis(d2, hinge) @ rest.T)
    return upper, lower, mid, end


MAX_HIPS_DROP = 0.15  # m the hips may be lowered so that a leg reaches its target
REACH = 0.97          # of a leg's length: the hips go down rather than stretch a leg further than this ...
SOFT = 0.96           # ... and from this stretch on a leg nears straight softly (no knee snap), unless the
STRAIGHT = 0.9995     # pose itself has it straighter; never straighter than this


def shortest_arc(a: np.ndarray, b: np.ndarray) -> Rotation:
    """The least rotations (F,) taking directions ``a`` (F, 3) onto ``b`` (F, 3)."""
    a, b = _unit(a), _unit(b)
    axis = np.cross(a, b)
    s = np.linalg.norm(axis, axis=-1)
    angle = np.arctan2(s, np.clip(np.sum(a * b, axis=-1), -1.0, 1.0))
    return Rotation.from_rotvec(axis / np.maximum(s, 1e-12)[:, None] * angle[:, None])


def leg_chains(skeleton: Skeleton) -> dict[str, tuple[int, int, int]]:
    """Side ("l", "r") -> (hip, knee, foot) joints, for sides whose roles form a plain parent chain."""
    out = {}
    r = skeleton.roles
    for side in ("l", "r"):
        try:
            hip, knee, foot = r[f"{side}_hip"], r[f"{side}_knee"], r[f"{side}_foot"]
        except KeyError:
            continue
        if skeleton.parents[knee] == hip and skeleton.parents[foot] == knee:
            out[side] = (hip, knee, foot)
    return out


def _hips_drop(h: np.ndarray, target: np.ndarray, length: np.ndarray, max_drop: float) -> np.ndarray:
    """How far (F,) <= 0 the hip joint ``h`` must go down so that ``target`` is within ``length``."""
    d = target - h
    horizontal = np.hypot(d[:, 0], d[:, 2])
    vertical = np.sqrt(np.maximum(length * length - horizontal * horizontal, 0.0))
    return np.clip(target[:, 1] + vertical - h[:, 1], -max_drop, 0.0)


def _soft_reach(h: np.ndarray, target: np.ndarray, soft: np.ndarray, straight: np.ndarray) -> np.ndarray:
    """``target`` (F, 3) pulled toward ``h`` where it lies beyond ``soft`` (F,): the distance eases toward
    ``straight`` instead of reaching it, so the knee never snaps as a leg straightens."""
    d = target - h
    dist = np.linalg.norm(d, axis=-1)
    room = np.maximum(straight - soft, 1e-9)
    eased = np.where(dist > soft, soft + room * (1.0 - np.exp(-np.maximum(dist - soft, 0.0) / room)), dist)
    return h + d * (eased / np.maximum(dist, 1e-12))[:, None]


def _needed_drop(gp, chains, lengths, reach, targets, max_drop: float) -> np.ndarray:
    drop = np.zeros(len(gp))
    for side, (pos, _) in targets.items():
        limit = np.maximum(REACH * lengths[side], reach[side])
        drop = np.minimum(drop, _hips_drop(gp[:, chains[side][0]], pos, limit, max_drop))
    return drop


def hips_drop_needed(skeleton: Skeleton, positions: np.ndarray, translations: np.ndarray,
                     targets: dict[str, np.ndarray], max_drop: float = MAX_HIPS_DROP) -> np.ndarray:
    """How far (F,) <= 0 :func:`place_feet` lowers the hips for foot ``targets[side]`` (F, 3), from the
    pose's world joint positions (F, J, 3) and local translations (F, J, 3)."""
    chains = {s: c for s, c in leg_chains(skeleton).items()}
    lengths = {s: np.linalg.norm(translations[:, k], axis=-1) + np.linalg.norm(translations[:, f], axis=-1)
               for s, (_, k, f) in chains.items()}
    reach = {s: np.minimum(np.linalg.norm(positions[:, f] - positions[:, h], axis=-1), STRAIGHT * lengths[s])
             for s, (h, _, f) in chains.items()}
    return _needed_drop(positions, chains, lengths, reach,
                        {s: (t, None) for s, t in targets.items() if s in chains}, max_drop)


def smooth_drop(drop: np.ndarray, rate: float) -> np.ndarray:
    """The least lowering (F,) at least ``drop`` (F,) <= 0 deep that changes by at most ``rate`` per frame."""
    t = np.arange(len(drop)) * rate
    ahead = t + np.minimum.accumulate(drop - t)
    behind = (-t + np.minimum.accumulate((drop + t)[::-1])[::-1])
    return np.minimum(np.minimum(ahead, behind), 0.0)


def place_feet(skeleton: Skeleton, rotations: np.ndarray, translations: np.ndarray,
               targets: dict[str, tuple[np.ndarray, np.ndarray]], *, max_drop: float = MAX_HIPS_DROP,
               drop: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Local (rotations (F, J, 4), translations (F, J, 3)) with feet on world targets, by two-bone leg IK.

    ``targets[side]`` is (foot joint world positions (F, 3), foot world
    rotations (F, 4)) for sides of :func:`leg_chains`. Each leg bends toward
    where its knee points in the given pose (the pole: the knee off the
    hip-foot line), thigh and shin turn by the least rotation onto the
    solution (their twist kept), the foot takes the target rotation (its
    children, the toes, follow). Only where a target is further than
    ``REACH`` of the leg's length (or the pose's own stretch, if straighter)
    are the hips lowered (by up to ``max_drop`` m); the legs without a target
    are then solved back onto where their feet were. Beyond ``SOFT`` of its
    length a leg straightens softly (the foot falls short by a few mm rather
    than the knee snapping); targets out of reach are approached along the
    hip-target line. ``drop`` (F,) <= 0 gives the hips' lowering instead
    (:func:`hips_drop_needed` smoothed over time by the caller, whose frames
    are in sequence).
    """
    rot = np.array(rotations, dtype=np.float64)
    tr = np.array(translations, dtype=np.float64)
    chains = leg_chains(skeleton)
    targets = {s: t for s, t in targets.items() if s in chains}
    if not targets or len(rot) == 0:
        return rot, tr
    gq, gp = forward_kinematics(skeleton, rot, tr)
    goals = dict(targets)
    pelvis = skeleton.roles.get("hips", int(np.nonzero(np.asarray(skeleton.parents) < 0)[0][0]))
    lengths = {s: np.linalg.norm(tr[:, k], axis=-1) + np.linalg.norm(tr[:, f], axis=-1)
               for s, (_, k, f) in chains.items()}
    # how straight each leg already is: the pose's own stretch is never softened or dropped for
    reach = {s: np.minimum(np.linalg.norm(gp[:, f] - gp[:, h], axis=-1), STRAIGHT * lengths[s])
             for s, (h, _, f) in chains.items()}
    if drop is None:
        drop = _needed_drop(gp, chains, lengths, reach, targets, max_drop)
    drop = np.clip(np.asarray(drop, dtype=np.float64), -max_drop, 0.0)
    if np.any(drop < 0):
        for side, (_, _, foot) in chains.items():
            goals.setdefault(side, (gp[:, foot].copy(), gq[:, foot].copy()))
        parent = skeleton.parents[pelvis]
        down = np.zeros((len(rot), 3))
        down[:, 1] = drop
        if parent >= 0:
            down = Rotation.from_quat(gq[:, parent]).inv().apply(down)
        tr[:, pelvis] += down
        gq, gp = forward_kinematics(skeleton, rot, tr)
    for side, (pos, foot_rot) in goals.items():
        hip, knee, foot = chains[side]
        h, k, f = gp[:, hip], gp[:, knee], gp[:, foot]
        pos = _soft_reach(h, pos, np.maximum(SOFT * lengths[side], reach[side]), STRAIGHT * lengths[side])
        _, _, new_k, new_f = two_bone_ik(h, pos, k - 0.5 * (h + f), np.linalg.norm(tr[:, knee], axis=-1).mean(),
                                         np.linalg.norm(tr[:, foot], axis=-1).mean())
        r1 = shortest_arc(k - h, new_k - h)
        r2 = shortest_arc(r1.apply(f - k), new_f - new_k)
        thigh = r1 * Rotation.from_quat(gq[:, hip])
        shin = r2 * r1 * Rotation.from_quat(gq[:, knee])
        parent = skeleton.parents[hip]
        parent_w = Rotation.from_quat(gq[:, parent]) if parent >= 0 else Rotation.identity(len(h))
        rot[:, hip] = (parent_w.inv() * thigh).as_quat()
        rot[:, knee] = (thigh.inv() * shin).as_quat()
        rot[:, foot] = (shin.inv() * Rotation.from_quat(foot_rot)).as_quat()
    return rot, tr
