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
from ..motion.quat import qmul, qrotate, vdot, vnorm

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


def _arc(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The shortest arcs of unit quaternions ``q`` (n, 4): (half angles (n,), unit axes (n, 3))."""
    q = np.where(q[:, 3:] >= 0, q, -q)
    half = np.arccos(np.clip(q[:, 3], -1.0, 1.0))
    return half, q[:, :3] / np.maximum(np.sin(half), 1e-12)[:, None]


def _power(arc: tuple[np.ndarray, np.ndarray], w: np.ndarray) -> np.ndarray:
    """Unit quaternions of shortest arcs ``arc`` (:func:`_arc`, n) raised to weights ``w`` (n,): each rotation
    scaled along its arc."""
    half, axis = arc
    return np.concatenate([np.sin(w * half)[:, None] * axis, np.cos(w * half)[:, None]], axis=1)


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
    _chain_plants(planted, lifted, cont, n, (cp, cq, sp, sq), out_p, out_q)
    moved = vnorm(out_p - cp) > TOLERANCE
    dots = np.abs(vdot(out_q, cq))
    turned = 2.0 * np.arccos(np.clip(dots, -1.0, 1.0)) > TURN_TOLERANCE
    shape = (n, sides) if single else (rows, n, sides)
    return out_p.reshape(*shape, 3), out_q.reshape(*shape, 4), (moved | turned).reshape(shape)


def _chain_plants(planted: np.ndarray, lifted: np.ndarray, cont: np.ndarray, n: int,
                  arrays: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray], out_p: np.ndarray,
                  out_q: np.ndarray) -> None:
    """:func:`planted_targets`' plants, written into ``out_p`` / ``out_q`` (total, S, 3 / 4) (rows of ``n``
    frames, flat): every plant's segments (cut where the source jumps) chain, each going on from where the one
    before left the foot, and a plant from where the fade after the one before left it, so a row's segments
    are taken in order, one step per rank within the row, all rows and sides at once. What does not depend on
    the chain (frames, source moves, fade weights' counts) is gathered once before the steps."""
    cp, cq, sp, sq = (a.reshape(-1, a.shape[-1]) for a in arrays)      # flat (frame, side) entries
    total, sides = planted.shape
    fp, fq = out_p.reshape(-1, 3), out_q.reshape(-1, 4)
    first = np.arange(total) % n == 0
    last = np.roll(first, -1)
    seg_s, seg_e, seg_anchor, seg_rank, seg_side, fade_b, fade_stop, fade_side, fade_rank = ([] for _ in range(9))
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
        seg_s.append(s), seg_e.append(e), seg_anchor.append(np.where(s == a[plant], s, s - 1))
        seg_rank.append(rank), seg_side.append(np.full(len(s), k))
        # after its plant's last segment, the correction fades up to the next plant (which goes on from where
        # it leaves the foot) over the frames the foot is in the air
        done = plant[ends]
        fade_b.append(b[done]), fade_stop.append(stop[done]), fade_side.append(np.full(len(done), k))
        fade_rank.append(rank[ends])
    if not seg_s:
        return
    rank, side, s, e, anchor = (np.concatenate(v) for v in (seg_rank, seg_side, seg_s, seg_e, seg_anchor))
    order = np.argsort(rank, kind="stable")
    rank, side, s, e, anchor = rank[order], side[order], s[order], e[order], anchor[order]
    steps = int(rank.max()) + 1
    seg_at = np.searchsorted(rank, np.arange(steps + 1))
    fs, fa = s * sides + side, anchor * sides + side
    fr, which = _spans(s, e)
    ffr = fr * sides + side[which]
    span_at = np.searchsorted(which, seg_at)
    inv_s = _inv(_take(sq, fs))
    sq_fr, cp_fr = _take(sq, ffr), _take(cp, ffr)
    moves = _take(sp, ffr) - _take(sp, _take(fs, which))
    f_rank, f_side, bb, stop = (np.concatenate(v) for v in (fade_rank, fade_side, fade_b, fade_stop))
    order = np.argsort(f_rank, kind="stable")
    f_rank, f_side, bb, stop = f_rank[order], f_side[order], bb[order], stop[order]
    fade_at = np.searchsorted(f_rank, np.arange(steps + 1))
    fbb = bb * sides + f_side
    gr, g_which = _spans(bb + 1, stop)
    fgr = gr * sides + f_side[g_which]
    g_at = np.searchsorted(g_which, fade_at)
    run = np.cumsum(lifted.reshape(-1)[fgr])
    size = np.maximum(stop - bb - 1, 0)
    aloft = run - np.concatenate([[0], run])[np.cumsum(size) - size][g_which]   # lifted frames into each fade
    cp_b, inv_cq_b, cp_gr, cq_gr = _take(cp, fbb), _inv(_take(cq, fbb)), _take(cp, fgr), _take(cq, fgr)
    for r in range(steps):
        i0, i1 = seg_at[r], seg_at[r + 1]
        j0, j1 = span_at[r], span_at[r + 1]
        w = which[j0:j1] - i0
        turn = qmul(_take(fq, fa[i0:i1]), inv_s[i0:i1])
        p0 = _take(fp, fa[i0:i1])
        tw = _take(turn, w)
        _put(fq, ffr[j0:j1], qmul(tw, sq_fr[j0:j1]))
        # the source foot's move since the segment began, turned about +Y by the segment's heading change
        z = qrotate(turn, np.array([0.0, 0.0, 1.0]))
        yaw = np.arctan2(z[:, 0], z[:, 2])
        c, sn = np.take(np.cos(yaw), w), np.take(np.sin(yaw), w)
        v = moves[j0:j1]
        _put(fp, ffr[j0:j1], _within_reach(_take(p0, w) + np.stack([c * v[:, 0] + sn * v[:, 2], v[:, 1], -sn * v[:, 0] + c * v[:, 2]],
                                                                   axis=1), cp_fr[j0:j1]))
        k0, k1 = fade_at[r], fade_at[r + 1]
        if k0 == k1:
            continue
        dp = _take(fp, fbb[k0:k1]) - cp_b[k0:k1]
        dq = qmul(_take(fq, fbb[k0:k1]), inv_cq_b[k0:k1])
        angle = 2.0 * np.arccos(np.clip(np.abs(dq[:, 3]), 0.0, 1.0))
        m = np.clip(np.ceil(np.maximum(vnorm(dp) / FADE_STEP, angle / (3 * FADE_STEP))),
                    FADE_FRAMES, MAX_FADE_FRAMES).astype(np.int64)
        g0, g1 = g_at[r], g_at[r + 1]
        if g0 == g1:
            continue
        gw = g_which[g0:g1] - k0
        t = aloft[g0:g1] / (np.take(m, gw) + 1.0)
        wt = 1.0 - t * t * (3.0 - 2.0 * t)
        wt[t >= 1.0] = 0.0
        _put(fp, fgr[g0:g1], cp_gr[g0:g1] + wt[:, None] * _take(dp, gw))
        half, axis = _arc(dq)
        _put(fq, fgr[g0:g1], qmul(_power((np.take(half, gw), _take(axis, gw)), wt), cq_gr[g0:g1]))


def _take(a: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``a[idx]`` (rows of ``a``; np.take's copy, several times faster than fancy indexing's for short rows)."""
    return np.take(a, idx, axis=0)


def _put(a: np.ndarray, idx: np.ndarray, rows: np.ndarray) -> None:
    """``a[idx] = rows`` for a C-contiguous float64 ``a`` (n, k) and distinct ``idx``: each row moved as one
    k * 8-byte item (np.put on void views, a memory copy, several times faster than fancy assignment)."""
    item = np.dtype((np.void, 8 * a.shape[1]))
    np.put(a.view(item)[:, 0], idx, np.ascontiguousarray(rows, dtype=np.float64).view(item)[:, 0])


def _within_reach(target: np.ndarray, played: np.ndarray) -> np.ndarray:
    """``target`` (n, 3) moved toward ``played`` until at most MAX_CORRECTION from it."""
    d = target - played
    dist = vnorm(d)[..., None]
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
