"""Planted feet through what composition adds: junction blends, placement changes, held poses.

A composed character plays its units' own motion, except where the scene
writer's junction blend spreads a pose jump (and a move of the root to where
the next patch places it) over the frames after a unit change. A foot that is
planted in the source there would slide with the blend. :func:`planted_targets`
gives, per side, where the foot must be instead: over each plant interval (the
source's plants, :mod:`usdinteract.motion.plants`, as the frames shown map to
source frames) the foot follows the source foot's own motion from where it
stood when the plant began, in the scene's world frame, so a plant crossing a
junction stays fixed; after the plant the correction fades out over
``FADE_FRAMES`` while the foot is in the air. Where the composed foot already is
the target (a plant inside one unit's frames) nothing changes, so only frames
around blended junctions are re-solved (:func:`usdinteract.motion.ik.place_feet`).
Pure numpy; loops run over plant intervals and junctions, never frames.
"""

from __future__ import annotations

import numpy as np

from ..motion.plants import plant_intervals
from ..motion.quat import qmul, qrotate

FADE_FRAMES = 8      # frames a foot's correction fades out over after its plant ends, at least ...
FADE_STEP = 0.01     # m per frame on average (and 0.03 rad): ... longer for a larger correction
MAX_FADE_FRAMES = 30
TOLERANCE = 5e-4     # m of foot move (and 0.005 rad of turn, a toe's mm): less leaves the frame as it plays
TURN_TOLERANCE = 5e-3
MERGE_GAP = 4        # corrected frame ranges this close are one range


def _inv(q: np.ndarray) -> np.ndarray:
    return q * np.array([-1.0, -1.0, -1.0, 1.0])


def _power(q: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Unit quaternion ``q`` (4,) raised to weights ``w`` (n,): the rotation scaled along its shortest arc."""
    q = q if q[3] >= 0 else -q
    half = np.arccos(np.clip(q[3], -1.0, 1.0))
    axis = q[:3] / max(np.sin(half), 1e-12)
    return np.concatenate([np.sin(w * half)[:, None] * axis, np.cos(w * half)[:, None]], axis=1)


def _turn_xz(v: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Vectors ``v`` (n, 3) turned about +Y by the heading of rotation ``q`` (4,) (where it turns +Z)."""
    z = qrotate(q, np.array([0.0, 0.0, 1.0]))
    yaw = np.arctan2(z[0], z[2])
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([c * v[:, 0] + s * v[:, 2], v[:, 1], -s * v[:, 0] + c * v[:, 2]], axis=1)


def planted_targets(played: tuple[np.ndarray, np.ndarray], source: tuple[np.ndarray, np.ndarray],
                    planted: np.ndarray, continuous: np.ndarray, lifted: np.ndarray | None = None
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Foot targets per side where composition moved a planted foot.

    ``played`` and ``source`` are (foot world positions (F, S, 3), foot world
    rotations (F, S, 4)) as the scene plays them and as the source units
    (placed, without blend offsets) would; ``planted`` (F, S) the source's
    plants at each frame; ``continuous`` (F,) whether frame t continues frame
    t-1 in the source (same unit and placement); ``lifted`` (F, S) the frames
    a foot is off the ground (default: all not planted), the only ones a
    correction fades over, so a foot still near the ground does not slide.
    Returns (positions (F, S, 3), rotations (F, S, 4), corrected (F, S)
    bool): targets equal ``played`` where ``corrected`` is False.
    """
    cp, cq = played
    sp, sq = source
    n, sides = planted.shape
    lifted = ~planted if lifted is None else lifted & ~planted
    out_p, out_q = cp.copy(), cq.copy()
    # raw quaternion arithmetic (motion.quat): the loops run per plant and junction, on a few frames each
    for k in range(sides):
        spans = plant_intervals(planted[:, k])
        for i, (a, b) in enumerate(spans):
            cuts = [a, *(a + 1 + np.nonzero(~continuous[a + 1:b + 1])[0]).tolist(), b + 1]
            p0, q0 = out_p[a, k].copy(), out_q[a, k].copy()
            for s, e in zip(cuts[:-1], cuts[1:], strict=True):
                turn = qmul(q0, _inv(sq[s, k]))
                out_q[s:e, k] = qmul(turn[None], sq[s:e, k])
                out_p[s:e, k] = p0 + _turn_xz(sp[s:e, k] - sp[s, k], turn)
                p0, q0 = out_p[e - 1, k].copy(), out_q[e - 1, k].copy()
            # up to the next plant (which goes on from where it leaves the foot), the correction fades over
            # the frames the foot is in the air
            stop = spans[i + 1][0] + 1 if i + 1 < len(spans) else n
            dp = out_p[b, k] - cp[b, k]
            dq = qmul(out_q[b, k], _inv(cq[b, k]))
            angle = 2.0 * np.arccos(np.clip(abs(dq[3]), 0.0, 1.0))
            m = int(np.clip(np.ceil(max(np.linalg.norm(dp) / FADE_STEP, angle / (3 * FADE_STEP))),
                            FADE_FRAMES, MAX_FADE_FRAMES))
            fr = slice(b + 1, stop)
            t = np.cumsum(lifted[fr, k]) / (m + 1.0)
            w = 1.0 - t * t * (3.0 - 2.0 * t)
            w[t >= 1.0] = 0.0
            out_p[fr, k] = cp[fr, k] + w[:, None] * dp
            out_q[fr, k] = qmul(_power(dq, w), cq[fr, k])
    moved = np.linalg.norm(out_p - cp, axis=-1) > TOLERANCE
    dots = np.abs(np.sum(out_q * cq, axis=-1))
    turned = 2.0 * np.arccos(np.clip(dots, -1.0, 1.0)) > TURN_TOLERANCE
    return out_p, out_q, moved | turned


def corrected_ranges(corrected: np.ndarray, gap: int = MERGE_GAP) -> list[tuple[int, int]]:
    """(first, last) frame ranges covering the frames of ``corrected`` (F,) or (F, S), near ranges merged."""
    mask = np.asarray(corrected, dtype=bool)
    if mask.ndim > 1:
        mask = mask.any(axis=1)
    out: list[list[int]] = []
    for a, b in plant_intervals(mask):
        if out and a - out[-1][1] <= gap:
            out[-1][1] = b
        else:
            out.append([a, b])
    return [(a, b) for a, b in out]


__all__ = ["FADE_FRAMES", "corrected_ranges", "planted_targets"]
