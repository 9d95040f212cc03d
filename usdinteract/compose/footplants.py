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
Pure numpy, for many characters at once; loops run over the sides and the
segments' rank within a character (each plant goes on from the one before),
never over characters or frames.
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
# A foot held farther than this from where the body plays it: junction jumps add up while the feet never lift
# (fighters in guard, a hold after a knockdown), until the legs fold by 50 deg and the hips sink by the IK's
# 15 cm. Beyond it the foot goes with the body (a slide) rather than dragging the legs.
MAX_CORRECTION = 0.25  # m


def _inv(q: np.ndarray) -> np.ndarray:
    return q * np.array([-1.0, -1.0, -1.0, 1.0])


def _power(q: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Unit quaternions ``q`` (n, 4) raised to weights ``w`` (n,): each rotation scaled along its shortest arc."""
    q = np.where(q[:, 3:] >= 0, q, -q)
    half = np.arccos(np.clip(q[:, 3], -1.0, 1.0))
    axis = q[:, :3] / np.maximum(np.sin(half), 1e-12)[:, None]
    return np.concatenate([np.sin(w * half)[:, None] * axis, np.cos(w * half)[:, None]], axis=1)


def _turn_xz(v: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Vectors ``v`` (n, 3) turned about +Y by the headings of rotations ``q`` (n, 4) (where each turns +Z)."""
    z = qrotate(q, np.array([0.0, 0.0, 1.0]))
    yaw = np.arctan2(z[:, 0], z[:, 2])
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([c * v[:, 0] + s * v[:, 2], v[:, 1], -s * v[:, 0] + c * v[:, 2]], axis=1)


def _spans(starts: np.ndarray, stops: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Frames of ranges ``starts[i]..stops[i]-1`` concatenated: (frames, the range of each)."""
    n = np.maximum(stops - starts, 0)
    which = np.repeat(np.arange(len(n)), n)
    return starts[which] + np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n), which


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
    Every array may have a leading axis of N characters (rows solved
    independently, all at once). Returns (positions (F, S, 3), rotations
    (F, S, 4), corrected (F, S) bool): targets equal ``played`` where
    ``corrected`` is False.
    """
    single = planted.ndim == 2
    cp, cq, sp, sq = (np.asarray(a, dtype=np.float64) for a in (*played, *source))
    planted = np.asarray(planted, dtype=bool)
    cont = np.array(continuous, dtype=bool)
    if single:
        cp, cq, sp, sq, planted, cont = (a[None] for a in (cp, cq, sp, sq, planted, cont))
        lifted = None if lifted is None else np.asarray(lifted, dtype=bool)[None]
    rows, n, sides = planted.shape
    total = rows * n
    cont[:, 0] = False
    lifted = ~planted if lifted is None else lifted & ~planted
    cp, cq, sp, sq = (a.reshape(total, sides, -1) for a in (cp, cq, sp, sq))
    planted, lifted, cont = planted.reshape(total, sides), lifted.reshape(total, sides), cont.reshape(total)
    out_p, out_q = cp.copy(), cq.copy()
    first = np.arange(total) % n == 0
    last = np.roll(first, -1)
    # every plant's segments (cut where the source jumps) chain, each going on from where the one before left
    # the foot, and a plant from where the fade after the one before left it: one step per segment rank,
    # all characters at once
    for k in range(sides):
        on = planted[:, k]
        before = np.roll(on, 1) & ~first
        a = np.nonzero(on & ~before)[0]
        b = np.nonzero(on & ~(np.roll(on, -1) & ~last))[0]
        if not len(a):
            continue
        row = a // n
        nxt = np.append(a[1:], total)
        stop = np.where(np.append(row[1:] == row[:-1], False), nxt + 1, (row + 1) * n)
        s = np.nonzero(on & (~before | ~cont))[0]
        plant = np.searchsorted(a, s, side="right") - 1
        e = np.where(np.append(plant[1:] == plant[:-1], False), np.append(s[1:], 0), b[plant] + 1)
        ends = e == b[plant] + 1
        seg_row = s // n
        rank = np.arange(len(s)) - np.searchsorted(seg_row, seg_row)
        for r in range(int(rank.max()) + 1):
            sel = np.nonzero(rank == r)[0]
            ss, ee = s[sel], e[sel]
            anchor = np.where(ss == a[plant[sel]], ss, ss - 1)
            p0, q0 = out_p[anchor, k].copy(), out_q[anchor, k].copy()
            turn = qmul(q0, _inv(sq[ss, k]))
            fr, which = _spans(ss, ee)
            out_q[fr, k] = qmul(turn[which], sq[fr, k])
            out_p[fr, k] = _within_reach(p0[which] + _turn_xz(sp[fr, k] - sp[ss[which], k], turn[which]), cp[fr, k])
            # up to the next plant (which goes on from where it leaves the foot), the correction fades over
            # the frames the foot is in the air
            done = plant[sel[ends[sel]]]
            if not len(done):
                continue
            bb = b[done]
            dp = out_p[bb, k] - cp[bb, k]
            dq = qmul(out_q[bb, k], _inv(cq[bb, k]))
            angle = 2.0 * np.arccos(np.clip(np.abs(dq[:, 3]), 0.0, 1.0))
            m = np.clip(np.ceil(np.maximum(np.linalg.norm(dp, axis=-1) / FADE_STEP, angle / (3 * FADE_STEP))),
                        FADE_FRAMES, MAX_FADE_FRAMES).astype(np.int64)
            fr, which = _spans(bb + 1, stop[done])
            if not len(fr):
                continue
            run = np.cumsum(lifted[fr, k])
            size = np.maximum(stop[done] - bb - 1, 0)
            before_run = np.concatenate([[0], run])[np.cumsum(size) - size]   # lifted frames before each range
            t = (run - before_run[which]) / (m[which] + 1.0)
            w = 1.0 - t * t * (3.0 - 2.0 * t)
            w[t >= 1.0] = 0.0
            out_p[fr, k] = cp[fr, k] + w[:, None] * dp[which]
            out_q[fr, k] = qmul(_power(dq[which], w), cq[fr, k])
    moved = np.linalg.norm(out_p - cp, axis=-1) > TOLERANCE
    dots = np.abs(np.sum(out_q * cq, axis=-1))
    turned = 2.0 * np.arccos(np.clip(dots, -1.0, 1.0)) > TURN_TOLERANCE
    shape = (n, sides) if single else (rows, n, sides)
    return out_p.reshape(*shape, 3), out_q.reshape(*shape, 4), (moved | turned).reshape(shape)


def _within_reach(target: np.ndarray, played: np.ndarray) -> np.ndarray:
    """``target`` (n, 3) moved toward ``played`` until at most MAX_CORRECTION from it."""
    d = target - played
    dist = np.linalg.norm(d, axis=-1, keepdims=True)
    return played + d * np.minimum(1.0, MAX_CORRECTION / np.maximum(dist, 1e-12))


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
