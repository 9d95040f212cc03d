"""End effectors where the source had them: planted feet and striking hands, by two-bone IK.

A retargeted limb of other proportions misses what the source's limb
touched: a longer leg sinks its planted foot into the floor or slides it, a
longer arm punches through its target. Each limb (upper, middle, end joint)
is solved per frame with :func:`usdinteract.motion.ik.two_bone_ik` for a goal
weighted in from the pose the transfer gave (weight 0 leaves a frame alone),
the knee or elbow bending the way it already did; the end joint keeps its
world orientation, so a foot stays flat and a fist keeps its angle.
"""

from __future__ import annotations

import numpy as np

from ..actions.skating import CONTACT_HEIGHT
from ..motion.fk import forward_kinematics
from ..motion.ik import two_bone_ik
from ..motion.quat import qmul, qrotate, qunit
from ..motion.skeleton import Skeleton

PLANT_LIFT = 0.1  # m above the contact height where a foot's plant weight has faded out


def qinv(q: np.ndarray) -> np.ndarray:
    """Inverse of unit quaternions (..., 4), x y z w."""
    return np.asarray(q) * np.array([-1.0, -1.0, -1.0, 1.0])


def swing_quaternions(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Shortest-arc rotations (..., 4) taking directions ``a`` onto ``b`` (..., 3)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    a = a / np.maximum(np.linalg.norm(a, axis=-1, keepdims=True), 1e-12)
    b = b / np.maximum(np.linalg.norm(b, axis=-1, keepdims=True), 1e-12)
    axis = np.cross(a, b)
    w = 1.0 + np.sum(a * b, axis=-1, keepdims=True)
    q = np.concatenate([axis, w], axis=-1)
    opposite = w[..., 0] < 1e-9
    if np.any(opposite):
        # half turn about any axis perpendicular to a
        perp = np.cross(a[opposite], [1.0, 0.0, 0.0])
        weak = np.linalg.norm(perp, axis=-1) < 1e-6
        perp[weak] = np.cross(a[opposite][weak], [0.0, 0.0, 1.0])
        q[opposite] = np.concatenate([perp, np.zeros(perp.shape[:-1] + (1,))], axis=-1)
    return qunit(q)


def _chain_parent(sk: Skeleton, j: int) -> int:
    return int(sk.parents[j])


def solve_limb(sk: Skeleton, rotations: np.ndarray, translations: np.ndarray, chain: tuple[int, int, int],
               goals: np.ndarray, weights: np.ndarray,
               world: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Local rotations (F, J, 4) with the limb ``chain`` (upper, middle, end joint) reaching ``goals`` (F, 3).

    ``weights`` (F,) in [0, 1] blend each frame's goal from where the end
    joint already is (0: the frame is left as it is). Only the three joints'
    local rotations change; the end joint keeps its world orientation.
    ``world``: the motion's forward kinematics when the caller has it (limbs
    on separate chains can share one).
    """
    out = np.array(rotations, dtype=np.float64, copy=True)
    idx = np.nonzero(weights > 1e-6)[0]
    if len(idx) == 0:
        return out
    a, b, c = chain
    if world is None:
        wq, wp = forward_kinematics(sk, out[idx], translations[idx])
    else:
        wq, wp = world[0][idx], world[1][idx]
    w = weights[idx, None]
    goal = wp[:, c] + w * (goals[idx] - wp[:, c])
    pa, pb, pc = wp[:, a], wp[:, b], wp[:, c]
    upper = float(np.median(np.linalg.norm(pb - pa, axis=-1)))
    lower = float(np.median(np.linalg.norm(pc - pb, axis=-1)))
    _, _, mid, end = two_bone_ik(pa, goal, pb - pa, upper, lower)
    s1 = swing_quaternions(pb - pa, mid - pa)
    s2 = swing_quaternions(qrotate(s1, pc - pb), end - mid)
    pa_q = wq[:, _chain_parent(sk, a)] if sk.parents[a] >= 0 else np.tile([0.0, 0.0, 0.0, 1.0], (len(idx), 1))
    out[idx, a] = qmul(qinv(pa_q), qmul(s1, wq[:, a]))
    # joints between the upper and middle joint turn rigidly with the first swing, between middle and end
    # with both: the middle's and end's new parents follow from that
    new_pb = qmul(s1, wq[:, _chain_parent(sk, b)])
    out[idx, b] = qmul(qinv(new_pb), qmul(qmul(s2, s1), wq[:, b]))
    new_pc = qmul(qmul(s2, s1), wq[:, _chain_parent(sk, c)])
    out[idx, c] = qmul(qinv(new_pc), wq[:, c])
    return out


def plant_weights(positions: np.ndarray, joints: list[int], lift: float = PLANT_LIFT) -> np.ndarray:
    """(F,) weight in [0, 1] of a foot being on the ground: 1 while its lowest joint is within the skating
    metric's contact height, fading to 0 as it rises ``lift`` m higher (smooth in time as the foot is)."""
    low = positions[:, joints, 1].min(axis=1)
    return np.clip((CONTACT_HEIGHT + lift - low) / lift, 0.0, 1.0)


def _lowest(positions: np.ndarray, joints: list[int]) -> np.ndarray:
    """(F, 3) position of the lowest of ``joints`` at each frame."""
    p = positions[:, joints]
    return p[np.arange(len(p)), np.argmin(p[..., 1], axis=1)]


def plant_feet(target: Skeleton, rotations: np.ndarray, translations: np.ndarray, source_positions: np.ndarray,
               source_feet: dict[str, list[int]], height_scale: float) -> tuple[np.ndarray, dict]:
    """Local rotations with each target foot touching the ground where the source's does.

    ``source_positions`` (F, Js, 3) world; ``source_feet`` side ('l'/'r') ->
    source joints (foot, toe). While the source foot is on the ground (see
    :func:`plant_weights`) the target's lowest foot joint is moved onto the
    source's lowest one (its height scaled by ``height_scale``, the
    leg-length ratio), the ankle solved by IK and the foot keeping its
    orientation: the target's feet slide exactly when the source's do.
    Returns the rotations and side -> weights (F,).
    """
    out = rotations
    weights = {}
    r = target.roles
    world = forward_kinematics(target, rotations, translations)  # the legs are separate chains: one pass serves both
    for side, js in source_feet.items():
        chain = (r[f"{side}_hip"], r[f"{side}_knee"], r[f"{side}_foot"])
        tjs = [r[k] for k in (f"{side}_foot", f"{side}_toe") if k in r]
        w = plant_weights(source_positions, js)
        tp = world[1]
        contact = _lowest(source_positions, js) * np.array([1.0, height_scale, 1.0])
        goal = tp[:, chain[2]] + contact - _lowest(tp, tjs)
        out = solve_limb(target, out, translations, chain, goal, w, world)
        weights[side] = w
    return out, weights


def reach_targets(target: Skeleton, rotations: np.ndarray, translations: np.ndarray, side: str, limb: str,
                  goals: np.ndarray, weights: np.ndarray,
                  world: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Local rotations with ``side`` ('l'/'r') ``limb`` ('arm'/'leg') reaching ``goals`` (F, 3) by ``weights``
    (``world``: the motion's forward kinematics when the caller has it, as for :func:`solve_limb`)."""
    r = target.roles
    names = ("shoulder", "elbow", "hand") if limb == "arm" else ("hip", "knee", "foot")
    chain = tuple(r[f"{side}_{n}"] for n in names)
    return solve_limb(target, rotations, translations, chain, goals, weights, world)


__all__ = ["plant_feet", "plant_weights", "qinv", "reach_targets", "solve_limb", "swing_quaternions"]
