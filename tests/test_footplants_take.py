"""footplants' plant chaining with rows gathered and written as whole items (np.take, np.put on void views)
instead of fancy indexing: the same targets to the bit as the loop written before (kept here verbatim as the
reference, its fancy indexing included)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from usdinteract.compose.footplants import (
    FADE_FRAMES,
    FADE_STEP,
    MAX_CORRECTION,
    MAX_FADE_FRAMES,
    TOLERANCE,
    TURN_TOLERANCE,
    planted_targets,
)
from usdinteract.motion.quat import qmul, qrotate, vdot, vnorm


def _ref_inv(q: np.ndarray) -> np.ndarray:
    return q * np.array([-1.0, -1.0, -1.0, 1.0])


def _arc(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The shortest arcs of unit quaternions ``q`` (n, 4): (half angles (n,), unit axes (n, 3))."""
    q = np.where(q[:, 3:] >= 0, q, -q)
    half = np.arccos(np.clip(q[:, 3], -1.0, 1.0))
    return half, q[:, :3] / np.maximum(np.sin(half), 1e-12)[:, None]


def _power(arc: tuple[np.ndarray, np.ndarray], w: np.ndarray) -> np.ndarray:
    """Reference (as written before the fast path)."""
    half, axis = arc
    return np.concatenate([np.sin(w * half)[:, None] * axis, np.cos(w * half)[:, None]], axis=1)


def _spans(starts: np.ndarray, stops: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Frames of ranges ``starts[i]..stops[i]-1`` concatenated: (frames, the range of each)."""
    n = np.maximum(stops - starts, 0)
    which = np.repeat(np.arange(len(n)), n)
    return starts[which] + np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n), which


def _ref_planted_targets(played: tuple[np.ndarray, np.ndarray], source: tuple[np.ndarray, np.ndarray],
                    planted: np.ndarray, continuous: np.ndarray, lifted: np.ndarray | None = None
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Reference (as written before the fast path)."""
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
    _ref_chain_plants(planted, lifted, cont, n, (cp, cq, sp, sq), out_p, out_q)
    moved = vnorm(out_p - cp) > TOLERANCE
    dots = np.abs(vdot(out_q, cq))
    turned = 2.0 * np.arccos(np.clip(dots, -1.0, 1.0)) > TURN_TOLERANCE
    shape = (n, sides) if single else (rows, n, sides)
    return out_p.reshape(*shape, 3), out_q.reshape(*shape, 4), (moved | turned).reshape(shape)


def _ref_chain_plants(planted: np.ndarray, lifted: np.ndarray, cont: np.ndarray, n: int,
                  arrays: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray], out_p: np.ndarray,
                  out_q: np.ndarray) -> None:
    """Reference (as written before the fast path)."""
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
    inv_s = _ref_inv(sq[fs])
    sq_fr, cp_fr = sq[ffr], cp[ffr]
    moves = sp[ffr] - sp[fs[which]]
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
    cp_b, inv_cq_b, cp_gr, cq_gr = cp[fbb], _ref_inv(cq[fbb]), cp[fgr], cq[fgr]
    for r in range(steps):
        i0, i1 = seg_at[r], seg_at[r + 1]
        j0, j1 = span_at[r], span_at[r + 1]
        w = which[j0:j1] - i0
        turn = qmul(fq[fa[i0:i1]], inv_s[i0:i1])
        p0 = fp[fa[i0:i1]]
        tw = turn[w]
        fq[ffr[j0:j1]] = qmul(tw, sq_fr[j0:j1])
        # the source foot's move since the segment began, turned about +Y by the segment's heading change
        z = qrotate(turn, np.array([0.0, 0.0, 1.0]))
        yaw = np.arctan2(z[:, 0], z[:, 2])
        c, sn = np.cos(yaw)[w], np.sin(yaw)[w]
        v = moves[j0:j1]
        fp[ffr[j0:j1]] = _within_reach(p0[w] + np.stack([c * v[:, 0] + sn * v[:, 2], v[:, 1], -sn * v[:, 0] + c * v[:, 2]],
                                                        axis=1), cp_fr[j0:j1])
        k0, k1 = fade_at[r], fade_at[r + 1]
        if k0 == k1:
            continue
        dp = fp[fbb[k0:k1]] - cp_b[k0:k1]
        dq = qmul(fq[fbb[k0:k1]], inv_cq_b[k0:k1])
        angle = 2.0 * np.arccos(np.clip(np.abs(dq[:, 3]), 0.0, 1.0))
        m = np.clip(np.ceil(np.maximum(vnorm(dp) / FADE_STEP, angle / (3 * FADE_STEP))),
                    FADE_FRAMES, MAX_FADE_FRAMES).astype(np.int64)
        g0, g1 = g_at[r], g_at[r + 1]
        if g0 == g1:
            continue
        gw = g_which[g0:g1] - k0
        t = aloft[g0:g1] / (m[gw] + 1.0)
        wt = 1.0 - t * t * (3.0 - 2.0 * t)
        wt[t >= 1.0] = 0.0
        fp[fgr[g0:g1]] = cp_gr[g0:g1] + wt[:, None] * dp[gw]
        half, axis = _arc(dq)
        fq[fgr[g0:g1]] = qmul(_power((half[gw], axis[gw]), wt), cq_gr[g0:g1])


def _within_reach(target: np.ndarray, played: np.ndarray) -> np.ndarray:
    """``target`` (n, 3) moved toward ``played`` until at most MAX_CORRECTION from it."""
    d = target - played
    dist = vnorm(d)[..., None]
    return played + d * np.minimum(1.0, MAX_CORRECTION / np.maximum(dist, 1e-12))


def _runs(rng: np.random.Generator, n: int, p: float) -> np.ndarray:
    return (np.cumsum(rng.random(n) < p) % 2).astype(bool)


def _case(rows: int, n: int, seed: int, p: float, jumps: float):
    rng = np.random.default_rng(seed)
    sides = 2
    walk = np.cumsum(rng.normal(0.0, 0.01, (rows, n, sides, 3)), axis=1)
    played_p = walk + rng.normal(0.0, 0.002, walk.shape)
    source_p = walk + rng.normal(0.0, 0.08, (rows, 1, sides, 3))
    q = Rotation.random(rows * n * sides, random_state=rng).as_quat().reshape(rows, n, sides, 4)
    q2 = (Rotation.from_quat(q.reshape(-1, 4)) * Rotation.from_rotvec(rng.normal(0, 0.3, (rows * n * sides, 3)))
          ).as_quat().reshape(q.shape)
    planted = np.stack([np.stack([_runs(rng, n, p) for _ in range(sides)], axis=-1) for _ in range(rows)])
    continuous = rng.random((rows, n)) > jumps
    lifted = ~planted & (rng.random((rows, n, sides)) > 0.3)
    return (played_p, q), (source_p, q2), planted, continuous, lifted


def test_chain_matches_reference_to_the_bit():
    for seed, (rows, n, p, jumps) in enumerate([(9, 300, 0.08, 0.05), (5, 200, 0.3, 0.2), (1, 400, 0.02, 0.01),
                                                (12, 120, 0.5, 0.5), (3, 90, 0.9, 0.0)]):
        args = _case(rows, n, seed, p, jumps)
        for lifted in (args[4], None):
            new = planted_targets(*args[:4], lifted)
            ref = _ref_planted_targets(*args[:4], lifted)
            assert new[2].any()
            for a, b in zip(new, ref, strict=True):
                assert a.dtype == b.dtype and a.tobytes() == b.tobytes()
        alone = planted_targets((args[0][0][0], args[0][1][0]), (args[1][0][0], args[1][1][0]), args[2][0],
                                args[3][0], args[4][0])
        ref = _ref_planted_targets((args[0][0][0], args[0][1][0]), (args[1][0][0], args[1][1][0]), args[2][0],
                                   args[3][0], args[4][0])
        for a, b in zip(alone, ref, strict=True):
            assert a.tobytes() == b.tobytes()
