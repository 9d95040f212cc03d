"""Analytic two-bone IK (hip-knee-ankle, shoulder-elbow-wrist), vectorized over frames; feet on targets."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from scipy.spatial.transform import Rotation

from .fk import chain_components, qmul_components, qrotate_components
from .quat import cross3, qrotate, vdot, vnorm
from .skeleton import Skeleton


def _unit(v: np.ndarray) -> np.ndarray:
    n = vnorm(v)[..., None]
    return v / np.maximum(n, 1e-12)


def _basis(direction: np.ndarray, hinge: np.ndarray) -> np.ndarray:
    """Orthonormal frames (..., 3, 3) with columns [direction, hinge x direction, hinge]."""
    return np.stack([direction, np.cross(hinge, direction), hinge], axis=-1)


def two_bone_ik(
    start: np.ndarray,
    target: np.ndarray,
    pole: np.ndarray,
    upper_len: float | np.ndarray,
    lower_len: float | np.ndarray,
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
    it. Bone lengths are floats or per frame (F,). Returns (upper world
    rotation, lower world rotation, middle joint position, end position).
    """
    start = np.atleast_2d(np.asarray(start, dtype=np.float64))
    mid, end, p = _two_bone_points(start, target, pole, upper_len, lower_len, max_stretch)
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


def _two_bone_points(start: np.ndarray, target: np.ndarray, pole: np.ndarray, upper_len: float | np.ndarray,
                     lower_len: float | np.ndarray, max_stretch: float = 0.9995
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`two_bone_ik`'s middle and end joint positions (F, 3), and the unit bend direction (F, 3)."""
    start = np.atleast_2d(np.asarray(start, dtype=np.float64))
    target = np.atleast_2d(np.asarray(target, dtype=np.float64))
    pole = np.atleast_2d(np.asarray(pole, dtype=np.float64))
    a, b = np.asarray(upper_len, dtype=np.float64), np.asarray(lower_len, dtype=np.float64)
    span = target - start
    dist = vnorm(span)
    u = _unit(span)
    d = np.clip(dist, np.abs(a - b) + 1e-6, (a + b) * max_stretch)
    along = (a * a - b * b + d * d) / (2.0 * d)
    height = np.sqrt(np.maximum(a * a - along * along, 0.0))
    # pole component perpendicular to the limb line; fall back to any perpendicular
    p = pole - vdot(pole, u)[:, None] * u
    bad = vnorm(p) < 1e-6
    if np.any(bad):
        alt = np.cross(u[bad], [1.0, 0.0, 0.0])
        alt[vnorm(alt) < 1e-6] = [0.0, 0.0, 1.0]
        p[bad] = alt
    p = _unit(p)
    mid = start + u * along[:, None] + p * height[:, None]
    end = start + u * d[:, None]
    return mid, end, p


MAX_HIPS_DROP = 0.15  # m the hips may be lowered so that a leg reaches its target
REACH = 0.97          # of a leg's length: the hips go down rather than stretch a leg further than this ...
SOFT = 0.96           # ... and from this stretch on a leg nears straight softly (no knee snap), unless the
STRAIGHT = 0.9995     # pose itself has it straighter; never straighter than this


def shortest_arc(a: np.ndarray, b: np.ndarray) -> Rotation:
    """The least rotations (F,) taking directions ``a`` (F, 3) onto ``b`` (F, 3)."""
    a, b = _unit(a), _unit(b)
    axis = cross3(a, b)
    s = vnorm(axis)
    angle = np.arctan2(s, np.clip(vdot(a, b), -1.0, 1.0))
    return Rotation.from_rotvec(axis / np.maximum(s, 1e-12)[:, None] * angle[:, None])


def _conj(q: np.ndarray) -> np.ndarray:
    return q * np.array([-1.0, -1.0, -1.0, 1.0])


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


def limb_kinematics(skeleton: Skeleton, rotations: np.ndarray, translations: np.ndarray,
                    joints: Iterable[int]) -> tuple[np.ndarray, np.ndarray]:
    """World rotations (F, J, 4) and positions (F, J, 3) of ``joints`` and their ancestors, as
    :func:`usdinteract.motion.fk.forward_kinematics` gives them; every other joint's entries are zero.

    The legs' IK needs a few chains of a skeleton: the other joints are not
    computed (parents precede their children in a skeleton's joint order).
    """
    rotations = np.asarray(rotations, dtype=np.float64)
    parents = [int(p) for p in skeleton.parents]
    nf, nj = rotations.shape[:2]
    gq = np.zeros((nf, nj, 4))
    gp = np.zeros((nf, nj, 3))
    order = _with_ancestors(parents, joints)
    # components first over the chains' joints (the same values bit for bit, on contiguous rows of frames)
    cq, cp = chain_components(parents, rotations, translations, order)
    gq[:, order] = cq.transpose(2, 1, 0)
    gp[:, order] = cp.transpose(2, 1, 0)
    return gq, gp


def _with_ancestors(parents: list[int], joints: Iterable[int]) -> list[int]:
    """``joints`` and all their ancestors, sorted (parents before children)."""
    need: set[int] = set()
    for j in joints:
        while j >= 0 and j not in need:
            need.add(j)
            j = parents[j]
    return sorted(need)


def _leg_joints(chains: dict[str, tuple[int, int, int]]) -> list[int]:
    return [j for c in chains.values() for j in c]


def _hips_drop(h: np.ndarray, target: np.ndarray, length: np.ndarray, max_drop: float) -> np.ndarray:
    """How far (F,) <= 0 the hip joint ``h`` must go down so that ``target`` is within ``length``."""
    d = target - h
    horizontal = np.hypot(d[..., 0], d[..., 2])
    vertical = np.sqrt(np.maximum(length * length - horizontal * horizontal, 0.0))
    return np.clip(target[..., 1] + vertical - h[..., 1], -max_drop, 0.0)


def _soft_reach(h: np.ndarray, target: np.ndarray, soft: np.ndarray, straight: np.ndarray) -> np.ndarray:
    """``target`` (F, 3) pulled toward ``h`` where it lies beyond ``soft`` (F,): the distance eases toward
    ``straight`` instead of reaching it, so the knee never snaps as a leg straightens."""
    d = target - h
    dist = vnorm(d)
    room = np.maximum(straight - soft, 1e-9)
    beyond = np.maximum(dist - soft, 0.0)
    # beyond / room overflows for a target far out of reach of a leg with no room left: the ease is then 1
    eased = np.where(dist > soft, soft + room * -np.expm1(-np.minimum(beyond / room, 700.0)),
                     dist)
    return h + d * (eased / np.maximum(dist, 1e-12))[:, None]


def leg_reach(skeleton: Skeleton, positions: np.ndarray, translations: np.ndarray
              ) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Side -> (hip world positions (F, 3), leg length (F,), the pose's own reach (F,)) of each leg chain.

    ``positions`` are world joint positions (F, J, 3) (only the legs' are
    read), ``translations`` local (F, J, 3); the reach is the hip-foot
    distance, never more than ``STRAIGHT`` of the leg's length: what
    :func:`place_feet` never softens or lowers the hips for.
    """
    return _leg_reach(leg_chains(skeleton), lambda j: positions[:, j], translations)


def _leg_reach(chains: dict[str, tuple[int, int, int]], position, translations: np.ndarray
               ) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """:func:`leg_reach` of ``chains``, joint j's world positions (F, 3) given by ``position(j)``."""
    out = {}
    for side, (h, k, f) in chains.items():
        length = vnorm(translations[:, k]) + vnorm(translations[:, f])
        out[side] = (position(h), length,
                     np.minimum(vnorm(position(f) - position(h)), STRAIGHT * length))
    return out


def drop_for_targets(legs: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]], targets: dict[str, np.ndarray],
                     max_drop: float = MAX_HIPS_DROP) -> np.ndarray:
    """How far (F,) <= 0 the hips go down for foot ``targets[side]`` (F, 3), from :func:`leg_reach`'s ``legs``."""
    drop = None
    for side, pos in targets.items():
        if side not in legs:
            continue
        hip, length, reach = legs[side]
        d = _hips_drop(hip, pos, np.maximum(REACH * length, reach), max_drop)
        drop = d if drop is None else np.minimum(drop, d)
    if drop is None:
        return np.zeros(len(next(iter(legs.values()))[0]) if legs else 0)
    return np.minimum(drop, 0.0)


def hips_drop_needed(skeleton: Skeleton, positions: np.ndarray, translations: np.ndarray,
                     targets: dict[str, np.ndarray], max_drop: float = MAX_HIPS_DROP) -> np.ndarray:
    """How far (F,) <= 0 :func:`place_feet` lowers the hips for foot ``targets[side]`` (F, 3), from the
    pose's world joint positions (F, J, 3) and local translations (F, J, 3)."""
    return drop_for_targets(leg_reach(skeleton, positions, translations), targets, max_drop)


def smooth_drop(drop: np.ndarray, rate: float) -> np.ndarray:
    """The least lowering (F,) at least ``drop`` (F,) <= 0 deep that changes by at most ``rate`` per frame
    (along the last axis: rows (N, F) are smoothed independently)."""
    t = np.arange(drop.shape[-1]) * rate
    ahead = t + np.minimum.accumulate(drop - t, axis=-1)
    behind = (-t + np.minimum.accumulate((drop + t)[..., ::-1], axis=-1)[..., ::-1])
    return np.minimum(np.minimum(ahead, behind), 0.0)


_CONJ = np.array([-1.0, -1.0, -1.0, 1.0])[:, None]   # conjugates of quaternions (4, F) (as _conj)


def _dot_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """:func:`usdinteract.motion.quat.vdot` of vectors components first (C, F): the products summed in order."""
    s = a[0] * b[0]
    for c in range(1, len(a)):
        s = s + a[c] * b[c]
    return s


def _unit_rows(v: np.ndarray) -> np.ndarray:
    """:func:`_unit` of vectors (3, F) components first (bit for bit)."""
    return v / np.maximum(np.sqrt(_dot_rows(v, v)), 1e-12)


def _soft_reach_rows(h: np.ndarray, target: np.ndarray, soft: np.ndarray, straight: np.ndarray) -> np.ndarray:
    """:func:`_soft_reach` of points (3, F) components first (bit for bit)."""
    d = target - h
    dist = np.sqrt(_dot_rows(d, d))
    room = np.maximum(straight - soft, 1e-9)
    beyond = np.maximum(dist - soft, 0.0)
    eased = np.where(dist > soft, soft + room * -np.expm1(-np.minimum(beyond / room, 700.0)),
                     dist)
    return h + d * (eased / np.maximum(dist, 1e-12))


def _two_bone_rows(start: np.ndarray, target: np.ndarray, pole: np.ndarray, upper_len: float | np.ndarray,
                   lower_len: float | np.ndarray, max_stretch: float = 0.9995) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_two_bone_points`' middle and end joint positions of points (3, F) components first (bit for
    bit)."""
    a, b = np.asarray(upper_len, dtype=np.float64), np.asarray(lower_len, dtype=np.float64)
    span = target - start
    dist = np.sqrt(_dot_rows(span, span))
    u = span / np.maximum(dist, 1e-12)
    d = np.clip(dist, np.abs(a - b) + 1e-6, (a + b) * max_stretch)
    along = (a * a - b * b + d * d) / (2.0 * d)
    height = np.sqrt(np.maximum(a * a - along * along, 0.0))
    p = pole - _dot_rows(pole, u) * u
    bad = np.sqrt(_dot_rows(p, p)) < 1e-6
    if np.any(bad):
        alt = np.cross(u[:, bad].T, [1.0, 0.0, 0.0])
        alt[vnorm(alt) < 1e-6] = [0.0, 0.0, 1.0]
        p[:, bad] = alt.T
    p = _unit_rows(p)
    return start + u * along + p * height, start + u * d


def _arc_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """:func:`shortest_arc`'s quaternions (4, F) of directions (3, F) components first (bit for bit)."""
    a, b = _unit_rows(a), _unit_rows(b)
    axis = np.empty_like(a)
    axis[0] = a[1] * b[2] - a[2] * b[1]
    axis[1] = a[2] * b[0] - a[0] * b[2]
    axis[2] = a[0] * b[1] - a[1] * b[0]
    s = np.sqrt(_dot_rows(axis, axis))
    angle = np.arctan2(s, np.clip(_dot_rows(a, b), -1.0, 1.0))
    return _quat_rows(axis / np.maximum(s, 1e-12) * angle)


def _quat_rows(rotvec: np.ndarray) -> np.ndarray:
    """Unit quaternions (4, F) of rotation vectors (3, F) components first: scipy's ``Rotation.from_rotvec``
    (its norm, series below 1e-3 rad, sine and cosine of the half angle) to the bit, without its per-call
    object costs (:func:`usdinteract.motion.quat.quat_of`'s formula)."""
    angle = np.sqrt(_dot_rows(rotvec, rotvec))
    small = angle <= 1e-3
    a2 = angle * angle
    scale = np.where(small, 0.5 - a2 / 48.0 + a2 * a2 / 3840.0, np.sin(0.5 * angle) / np.where(small, 1.0, angle))
    out = np.empty((4, *angle.shape))
    np.multiply(rotvec, scale, out=out[:3])
    np.cos(0.5 * angle, out=out[3])
    return out


def place_feet(skeleton: Skeleton, rotations: np.ndarray, translations: np.ndarray,
               targets: dict[str, tuple[np.ndarray, np.ndarray]], *, max_drop: float = MAX_HIPS_DROP,
               drop: np.ndarray | None = None, bones: dict[str, tuple[np.ndarray, np.ndarray]] | None = None,
               in_place: bool = False) -> tuple[np.ndarray, np.ndarray]:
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
    are in sequence). ``bones[side]`` gives the (thigh, shin) lengths (F,)
    the IK solves with (default: their mean over the frames given), so
    frames of many stretches are solved in one call as each alone would be.
    Every frame is solved on its own. ``in_place`` solves into the given float64 arrays (a caller's own
    copies) instead of copies of them.
    """
    rot = np.asarray(rotations, dtype=np.float64) if in_place else np.array(rotations, dtype=np.float64)
    tr = np.asarray(translations, dtype=np.float64) if in_place else np.array(translations, dtype=np.float64)
    chains = leg_chains(skeleton)
    targets = {s: t for s, t in targets.items() if s in chains}
    if not targets or len(rot) == 0:
        return rot, tr
    pelvis = skeleton.roles.get("hips", int(np.nonzero(np.asarray(skeleton.parents) < 0)[0][0]))
    parents = [int(p) for p in skeleton.parents]
    order = _with_ancestors(parents, [*_leg_joints(chains), pelvis])
    # the legs' world pose components first (limb_kinematics' values): joint j's rows are views, (F, 4) / (F, 3)
    cq, cp = chain_components(parents, rot, tr, order)
    col = {j: i for i, j in enumerate(order)}

    def gq(j: int) -> np.ndarray:
        return cq[:, col[j]].T

    def gp(j: int) -> np.ndarray:
        return cp[:, col[j]].T

    goals = dict(targets)
    reach = _leg_reach(chains, gp, tr)
    if drop is None:
        drop = drop_for_targets(reach, {s: t[0] for s, t in targets.items()}, max_drop)
    drop = np.clip(np.asarray(drop, dtype=np.float64), -max_drop, 0.0)
    low = drop < 0
    if np.any(low):
        for side, (_, _, foot) in chains.items():
            goals.setdefault(side, (gp(foot).copy(), gq(foot).copy()))
        parent = skeleton.parents[pelvis]
        down = np.zeros((len(rot), 3))
        down[:, 1] = drop
        if parent >= 0:
            down = qrotate(_conj(gq(parent)), down)
        tr[:, pelvis] += down
        # only the lowered frames move: their chains' joints gathered alone (not whole frames), solved as the
        # chains of a skeleton of those joints (the same products)
        at, sub = np.nonzero(low)[0][:, None], [order.index(parents[j]) if parents[j] >= 0 else -1 for j in order]
        cq[:, :, low], cp[:, :, low] = chain_components(sub, rot[at, order], tr[at, order])
    # each leg solved components first (rows of frames, the world pose's own layout): the same products and
    # sums as on (F, 3) / (F, 4) rows, each a pass over one contiguous row instead of a strided column
    for side, (pos, foot_rot) in goals.items():
        hip, knee, foot = chains[side]
        h, k, f = cp[:, col[hip]], cp[:, col[knee]], cp[:, col[foot]]
        _, length, own = reach[side]
        pos = _soft_reach_rows(h, np.asarray(pos, dtype=np.float64).T, np.maximum(SOFT * length, own),
                               STRAIGHT * length)
        if bones is not None and side in bones:
            upper, lower = bones[side]
        else:
            upper, lower = vnorm(tr[:, knee]).mean(), vnorm(tr[:, foot]).mean()
        new_k, new_f = _two_bone_rows(h, pos, k - 0.5 * (h + f), upper, lower)
        # raw quaternion products (motion.fk's components-first motion.quat): a scipy Rotation product costs
        # more than its arithmetic
        r1 = _arc_rows(k - h, new_k - h)
        r2 = _arc_rows(qrotate_components(r1, f - k), new_f - new_k)
        thigh = qmul_components(r1, cq[:, col[hip]])
        shin = qmul_components(qmul_components(r2, r1), cq[:, col[knee]])
        parent = skeleton.parents[hip]
        rot[:, hip] = (qmul_components(cq[:, col[parent]] * _CONJ, thigh) if parent >= 0 else thigh).T
        rot[:, knee] = qmul_components(thigh * _CONJ, shin).T
        foot_rot = np.asarray(foot_rot, dtype=np.float64).T
        rot[:, foot] = qmul_components(shin * _CONJ, foot_rot / np.sqrt(_dot_rows(foot_rot, foot_rot))).T
    return rot, tr
