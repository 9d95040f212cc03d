"""Planted feet through what composition adds, as runs of a units timeline.

For the characters playing one units timeline, where junction blends and
placement changes move a foot the source has planted
(:mod:`usdinteract.compose.footplants` gives where it must be instead), the
legs are re-solved (:func:`usdinteract.motion.ik.place_feet`) and the frames
stored as runs of the timeline (``feet``), the pieces that show them split
in. Many characters at once: a group's characters x frames in one pass, the
legs of every stored frame re-solved together; no per-character or
per-frame loop in the hot path.
"""

from __future__ import annotations

import numpy as np

from ..motion.fk import qmul_components, qrotate_components
from ..motion.ik import drop_for_targets, leg_chains, leg_reach, limb_kinematics, place_feet, smooth_drop
from ..motion.plants import CONTACT_HEIGHT, SKATE_SPEED, contact_points, foot_sides
from ..motion.quat import vnorm
from .footplants import MERGE_GAP, TOLERANCE, planted_targets
from .playback_data import (
    CharacterPlayback,
    PlaybackPiece,
    UnitRun,
    UnitsTimeline,
    _yaw_quats,
    root_joints,
    split_pieces_many,
)
from .strikes import release_strikes

HIPS_RATE = 0.01  # m a frame the hips may go down or up to let a leg reach a planted foot
PLANT_CHUNK = 8_192  # frames whose legs are re-solved at once: the IK's temporaries stay tens of MB
PLACE_CHUNK = 16_384  # scene frames placed at once: temporaries of a few hundred kB, reused rather than mapped anew
PLANT_GROUP = 131_072  # scene frames (characters x frames) planned at once: about 1 kB each while they are
STORE_BYTES = 2**31   # at most this much room reserved for the stored frames' rotations (untouched room is free)


def _row_ranges(mask: np.ndarray, gap: int = MERGE_GAP) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(row, first, last) of the runs of True in each row of ``mask`` (N, F), runs of a row this close merged."""
    n, f = mask.shape
    flat = np.concatenate([mask, np.zeros((n, 1), dtype=bool)], axis=1).ravel()
    d = np.diff(np.concatenate([[False], flat]).astype(np.int8))
    a, b = np.nonzero(d == 1)[0], np.nonzero(d == -1)[0] - 1
    row = a // (f + 1)
    new = np.concatenate([[True], (row[1:] != row[:-1]) | (a[1:] - b[:-1] > gap)])[:len(a)]
    ends = np.append(np.nonzero(new)[0][1:] - 1, len(b) - 1)[:int(new.sum())]
    row = row[new]
    return row, a[new] - row * (f + 1), b[ends] - row * (f + 1)


def plant_characters(chars: list[CharacterPlayback], tl: UnitsTimeline, frames: int, fps: float,
                      arrays: tuple[np.ndarray, np.ndarray], source: np.ndarray, flags: np.ndarray,
                      strikes: np.ndarray | None = None) -> tuple[tuple[np.ndarray, np.ndarray], int] | None:
    """Re-solve the legs of ``chars`` (all playing ``tl``) where junction blends and placement changes move a
    planted foot, many characters at once (``PLANT_GROUP`` scene frames of them; their legs re-solved
    ``PLANT_CHUNK`` frames at a time).

    The new runs are stored one after the other in rows of one pair of arrays, after room for the timeline's
    runs before them: (those arrays, the row after the last run stored), for
    :meth:`~usdinteract.compose.playback_data.UnitsTimeline.store_runs` to lay the runs before them out in
    front once the planner has dropped the ones no longer shown (the timeline's arrays are then views, not a
    copy of every frame); None when nothing was planted.
    """
    sk = tl.skeleton
    chains = leg_chains(sk)
    todo = [c for c in chars if len(c.pieces) >= 2]
    if not chains or not todo:
        return None
    toes = [j for side, js in foot_sides(sk).items() if side in chains for j in js]
    # the feet as played and as the source units place them, and the legs' reach: the timeline's own frames'
    # kinematics once, each scene frame's the rigid placement of its timeline frame's
    kin = limb_kinematics(sk, *arrays, [*(j for c in chains.values() for j in c), *toes])
    # the feet's world rotations and the contact joints' positions, components first and frames last, once for
    # every group (what each group places; the toes' rotations are never read)
    at = [toes.index(chains[side][2]) for side in foot_sides(sk) if side in chains]
    contact = (np.ascontiguousarray(kin[0][:, [toes[k] for k in at]].transpose(2, 1, 0)),
               np.ascontiguousarray(kin[1][:, toes].transpose(2, 1, 0)))
    contact += (np.ascontiguousarray(contact[1][:, at]),)
    # the legs' reach and their bones' lengths at every timeline frame, once for every group (what each gathers)
    reach = leg_reach(sk, kin[1], arrays[1])
    # the hips' positions components first (rows of frames: what each group places, turned as _placed turns)
    reach = {side: (np.ascontiguousarray(hip.T), length, stretch) for side, (hip, length, stretch) in reach.items()}
    bones = {j: vnorm(arrays[1][:, j]) for c in chains.values() for j in c[1:]}
    rows = max(1, PLANT_GROUP // max(int(frames), 1))
    # room for every frame the groups may store (their characters x frames; only the rows written are ever
    # touched) after the timeline's own frames, up to STORE_BYTES (the frames past it get arrays of their own)
    end = begin = tl.length
    cap = min(end + len(todo) * int(frames), max(STORE_BYTES // max(arrays[0][0].nbytes, 1), end))
    store = (np.empty((cap, *arrays[0].shape[1:])), np.empty((cap, *arrays[1].shape[1:])))
    for g in range(0, len(todo), rows):
        end = _plant_group(todo[g:g + rows], tl, int(frames), fps, arrays, source, flags, strikes, (reach, bones),
                           contact, (store, end))
    return (store, end) if begin < end <= cap else None


def _placed(turn: np.ndarray, offset: np.ndarray, frames: np.ndarray, kq: np.ndarray, kp: np.ndarray,
            rows: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """World rotations (N, K, 4) and positions (N, M, 3) of timeline ``frames`` (N,) placed by scene frames
    ``rows`` (N,; default 0..N-1): turns ``turn`` (4, 1, R) then ``offset`` (3, 1, R) applied to the timeline's
    world components ``kq`` (4, K, L) (K joints' rotations), ``kp`` (3, M, L) (M joints' positions).

    Components first, frames last (the same products as quat.qmul / qrotate on (frames, joints, 4), bit for
    bit), in chunks of frames whose temporaries the allocator reuses, into the (frames, joints) results.
    """
    q, p = np.empty((len(frames), kq.shape[1], 4)), np.empty((len(frames), kp.shape[1], 3))
    for c in range(0, len(frames), PLACE_CHUNK):
        fc, at = frames[c:c + PLACE_CHUNK], slice(c, c + PLACE_CHUNK)
        w = at if rows is None else rows[at]
        q[at] = qmul_components(turn[..., w], np.take(kq, fc, axis=2)).transpose(2, 1, 0)
        p[at] = (qrotate_components(turn[..., w], np.take(kp, fc, axis=2)) + offset[..., w]).transpose(2, 1, 0)
    return q, p


def _turn_roots(sk, frames: tuple[np.ndarray, np.ndarray], turn: np.ndarray, offset: np.ndarray,
                back: bool = False) -> None:
    """The root joints of ``frames`` (rotations (F, J, 4), translations (F, J, 3)) turned by ``turn`` (F, 4),
    then moved by ``offset`` (F, 3) (``back``: moved by minus it before the turn), in place.

    Components first (quat.qmul / qrotate's products as motion.fk's components, bit for bit): each root's
    strided columns gathered once into rows of frames rather than read a dozen times.
    """
    turn = np.ascontiguousarray(turn.T)
    for r in root_joints(sk):
        frames[0][:, r] = qmul_components(turn, np.ascontiguousarray(frames[0][:, r].T)).T
        if back:
            frames[1][:, r] = qrotate_components(turn, np.ascontiguousarray((frames[1][:, r] - offset).T)).T
        else:
            frames[1][:, r] = (qrotate_components(turn, np.ascontiguousarray(frames[1][:, r].T)) + offset.T).T


def _range_pieces(kt: np.ndarray, rng: np.ndarray, last: np.ndarray, yaw_all: np.ndarray, off_all: np.ndarray,
                  home: np.ndarray, base: int) -> tuple[list[PlaybackPiece], list[int]]:
    """The pieces that show stored frames ``kt`` (K,; scene frames, increasing within a range) of ranges ``rng``
    (K,, non-decreasing) ending at scene frames ``last`` (R,), placed as the pieces ``home`` (R,) of
    ``yaw_all`` / ``off_all``, the ranges' runs stored one after the other from timeline frame ``base``: the
    pieces in order, and where each range's begin (R + 1,).

    A piece plays stored frames then holds its last one: one starts at each range's first stored frame and at
    each stored frame after a hold. All ranges' pieces at once (a stored frame's timeline frame is ``base``
    plus its place among the stored frames).
    """
    begin = np.ones(len(kt), dtype=bool)
    begin[1:] = (np.diff(kt) > 1) | (rng[1:] != rng[:-1])
    at = np.nonzero(begin)[0]
    of = rng[at]
    last_piece = np.append(of[1:] != of[:-1], True)
    stops = np.where(last_piece, np.take(last, of), np.append(np.take(kt, at[1:]) - 1, 0))
    counts = np.diff(np.append(at, len(kt)))
    yaw_r, off_r = np.take(yaw_all, home).tolist(), [off_all[h] for h in home.tolist()]
    new = [PlaybackPiece(f, base + k, c, e, yaw_r[g], off_r[g])
           for f, k, c, e, g in zip(np.take(kt, at).tolist(), at.tolist(), counts.tolist(), stops.tolist(),
                                    of.tolist(), strict=True)]
    return new, np.searchsorted(of, np.arange(len(last) + 1)).tolist()


def _plant_group(todo: list[CharacterPlayback], tl: UnitsTimeline, nf: int, fps: float,
                 arrays: tuple[np.ndarray, np.ndarray], source: np.ndarray, flags: np.ndarray,
                 strikes: np.ndarray | None, legs_at: tuple[dict, dict[int, np.ndarray]],
                 contact: tuple[np.ndarray, np.ndarray, np.ndarray],
                 out: tuple[tuple[np.ndarray, np.ndarray], int]) -> int:
    """:func:`plant_characters` for the characters ``todo``, all at once; ``legs_at`` is the timeline's
    :func:`leg_reach` of the legs (the hips' positions components first, (3, L)) and its knee and foot joints'
    bone lengths per frame, ``contact`` its feet's rotations, its foot and toe joints' positions (in
    :func:`foot_sides` order) and its feet's, components first and frames last ((4, S, L), (3, T, L),
    (3, S, L)); the frames stored go to rows ``out[1]`` on of the arrays ``out[0]`` (the row after them
    returned; when they do not fit, to arrays of their own, and a row past the arrays)."""
    (store_q, store_t), row0 = out
    sk = tl.skeleton
    chains = leg_chains(sk)
    cols = [k for k, side in enumerate(foot_sides(sk)) if side in chains]
    sides = [side for side in foot_sides(sk) if side in chains]
    n, ns = len(todo), len(sides)
    feet = [chains[side][2] for side in sides]
    toes = [j for side, js in foot_sides(sk).items() if side in chains for j in js]
    maps = [c.frame_map(nf) for c in todo]
    idx, which = np.stack([m[0] for m in maps]), np.stack([m[1] for m in maps])
    counts = np.array([len(c.pieces) for c in todo])
    own = which + (np.cumsum(counts) - counts)[:, None]          # each frame's piece among all characters'
    yaw_all = np.array([p.yaw for c in todo for p in c.pieces])
    off_all = np.array([p.translation for c in todo for p in c.pieces], dtype=np.float64)
    # np.take rather than fancy indexing (the same copies, several times faster for rows of a few values)
    yaws, offs = np.take(yaw_all, own), np.take(off_all, own, axis=0)
    src = np.take(source, idx)
    step = np.diff(src, axis=1)
    continuous = np.concatenate([np.zeros((n, 1), dtype=bool), (step >= 0) & (step <= 1)
                                 & (np.diff(yaws, axis=1) == 0) & np.all(np.diff(offs, axis=1) == 0, axis=2)],
                                axis=1)
    reach, bone_len = legs_at
    o = offs.reshape(-1, 3)
    turn = _yaw_quats(yaws.ravel())
    turn_c, o_c = np.ascontiguousarray(turn.T)[:, None], np.ascontiguousarray(o.T)[:, None]
    # the source's contact joints placed once; the feet as played are the source's own where a frame plays its
    # source frame (the same products of the same values), placed anew only where it does not
    at = [toes.index(j) for j in feet]
    src_q, spos = _placed(turn_c, o_c, src.ravel(), *contact[:2])
    src_p = spos[:, at]
    foot_q, foot_p = src_q.copy(), src_p.copy()
    other = np.nonzero(idx.ravel() != src.ravel())[0]
    if len(other):
        foot_q[other], foot_p[other] = _placed(turn_c, o_c, idx.ravel()[other], contact[0], contact[2], other)
    ir = idx.ravel()
    legs = {side: ((qrotate_components(turn_c[:, 0], np.take(hip, ir, axis=1)) + o_c[:, 0]).T,
                   np.take(length, ir, axis=0), np.take(stretch, ir, axis=0))
            for side, (hip, length, stretch) in reach.items()}
    low, slow = zip(*(contact_points(spos, [toes.index(j) for j in foot_sides(sk)[side]]) for side in sides),
                    strict=True)
    # a row's first frame has no frame before it: its speed is its second frame's (contact_points' rule)
    low, slow = np.stack(low, axis=-1).reshape(n, nf, ns), np.stack(slow, axis=-1).reshape(n, nf, ns)
    slow[:, 0] = slow[:, 1] if nf > 1 else 0.0
    shape = (n, nf, ns)
    foot_p, foot_q, src_p, src_q = (a.reshape(*shape, -1) for a in (foot_p, foot_q, src_p, src_q))
    # a foot on the ground and slow (planted, or slow and low in the source) moves as the source moves it;
    # a correction fades only where the source foot is in the air or fast already, so it adds no skating
    grounded = np.take(flags, src, axis=0)[..., cols] | ((low < CONTACT_HEIGHT) & (slow * fps < SKATE_SPEED))
    grounded &= (np.arange(nf)[None] >= np.array([c.pieces[0].start for c in todo])[:, None])[..., None]
    tp, tq, corrected = planted_targets((foot_p, foot_q), (src_p, src_q), grounded, continuous)
    # the hips go down where a leg cannot reach, and come up again, at most HIPS_RATE a frame
    need = drop_for_targets(legs, {side: tp[:, :, k].reshape(-1, 3) for k, side in enumerate(sides)})
    drop = smooth_drop(np.where(corrected.any(axis=2), need.reshape(n, nf), 0.0), HIPS_RATE)
    corrected = corrected | (drop < -TOLERANCE)[..., None]
    if strikes is not None:
        keys = np.take(strikes, src, axis=0)[..., [sorted(chains).index(side) for side in sides]]
        tp, tq, corrected = release_strikes((tp, tq), (foot_p, foot_q), corrected, keys, grounded)
    # a held frame with the same targets solves the same: such frames are held, not stored
    same = np.concatenate([np.zeros((n, 1), dtype=bool),
                           (np.diff(idx, axis=1) == 0) & (np.diff(which, axis=1) == 0) & (np.diff(drop, axis=1) == 0)
                           & np.all(np.diff(tp, axis=1) == 0, axis=(2, 3))
                           & np.all(np.diff(tq, axis=1) == 0, axis=(2, 3))], axis=1)
    row, first, last = _row_ranges(corrected.any(axis=2))
    if not len(row):
        return row0
    cover = np.zeros((n, nf + 1), dtype=np.int64)
    np.add.at(cover, (row, first), 1)
    np.add.at(cover, (row, last + 1), -1)
    starts = np.zeros((n, nf), dtype=bool)
    starts[row, first] = True
    kept = np.nonzero(((np.cumsum(cover, axis=1)[:, :nf] > 0) & (~same | starts)).ravel())[0]
    rng = np.searchsorted(row * nf + first, kept, side="right") - 1      # the range of each stored frame
    kr, kt = kept // nf, kept % nf
    shown = idx[kr, kt]
    # frames of a range share its bones' mean lengths, as one solve of the range would take them
    bones = {}
    for side in sides:
        _, knee, foot = chains[side]
        bone = [np.bincount(rng, weights=np.take(bone_len[j], shown)) / np.bincount(rng) for j in (knee, foot)]
        bones[side] = (bone[0][rng], bone[1][rng])
    home = own[row, first]
    fits = row0 + len(kept) <= len(store_q)
    if fits:
        rot, tr = store_q[row0:row0 + len(kept)], store_t[row0:row0 + len(kept)]
    else:
        rot, tr = np.empty((len(kept), *arrays[0].shape[1:])), np.empty((len(kept), *arrays[1].shape[1:]))
    # the stored frames' rows of the (characters, frames) arrays gathered flat (np.take: the same copies)
    tp, tq, offs = tp.reshape(n * nf, ns, 3), tq.reshape(n * nf, ns, 4), offs.reshape(n * nf, 3)
    for c0 in range(0, len(kept), PLANT_CHUNK):
        ks = slice(c0, c0 + PLANT_CHUNK)
        at = kept[ks]
        # the frames as played (playback_data.placed_frames), gathered straight into the rows solved in place
        played = (rot[ks], tr[ks])
        np.take(arrays[0], shown[ks], axis=0, out=played[0], mode="clip")   # valid frames: clip skips the buffer
        np.take(arrays[1], shown[ks], axis=0, out=played[1], mode="clip")
        _turn_roots(sk, played, _yaw_quats(np.take(yaws, at)), np.take(offs, at, axis=0))
        tp_k, tq_k = np.take(tp, at, axis=0), np.take(tq, at, axis=0)
        place_feet(sk, *played, {side: (tp_k[:, k], tq_k[:, k]) for k, side in enumerate(sides)},
                   drop=np.take(drop, at), bones={s: (u[ks], w[ks]) for s, (u, w) in bones.items()}, in_place=True)
    # stored in the placement of the piece each range starts in
    _turn_roots(sk, (rot, tr), _yaw_quats(-yaw_all[home][rng]), off_all[home][rng], back=True)
    bounds = np.searchsorted(rng, np.arange(len(row) + 1)).tolist()
    number = (np.arange(len(row)) - np.searchsorted(row, row) + 1).tolist()
    new, piece_at = _range_pieces(kt, rng, last, yaw_all, off_all, home, tl.length)
    source_k = src[kr, kt]
    plants_k = np.take(flags, source_k, axis=0)
    splits: dict[int, list[tuple[int, int, list[PlaybackPiece]]]] = {}
    for g, (ci, a, b) in enumerate(zip(row.tolist(), first.tolist(), last.tolist(), strict=True)):
        lo, hi = bounds[g], bounds[g + 1]
        tl.add(UnitRun(f"feet_{todo[ci].key}_{number[g]}", rot[lo:hi], tr[lo:hi], blend=True,
                       plants=plants_k[lo:hi], source=source_k[lo:hi], feet=True))
        splits.setdefault(ci, []).append((a, b, new[piece_at[g]:piece_at[g + 1]]))
    # each character's ranges (in order, apart: _row_ranges) split in at once
    for ci, ranges in splits.items():
        todo[ci].pieces[:] = split_pieces_many(todo[ci].pieces, ranges)
    return row0 + len(kept) if fits else len(store_q) + 1


__all__ = ["HIPS_RATE", "plant_characters"]
