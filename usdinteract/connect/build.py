"""Build the connectivity table: prune by pose and action keys, then test the survivors vectorized.

Pipeline (no Python loop over pairs):

1. temporal candidates: equi-joins of A's end pose of character i with B's
   start pose of character j (four joins, numpy sort + searchsorted);
2. the seed's six disjuncts on those pairs; configuration checks are
   arithmetic on (pairs, 3) arrays; collisions only where a disjunct still
   depends on one;
3. spatial candidates: joins on hashed unit runs (with their timing) -
   A's suffix runs against B's prefixes (END ACTION = START ACTION) and A's
   runs against B's whole sequence (SUBSET);
4. collisions: a conservative ground-circle test first, then torso capsule
   distances over the exact ragged frames of each surviving candidate,
   chunked to bound memory.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from tqdm import tqdm

from ..actions.library import MotionLibrary
from ..ground import segment_distance
from ..patches.patch import InteractionPatch
from ..patches.tracks import UnitTrack, library_tracks
from . import logic as L
from .geometry import (
    COLLISION_MARGIN,
    PatchGeometry,
    align,
    collision_threshold,
    patch_geometry,
    transform_xz,
)
from .table import NEWCOMER, NO_CHARACTER, SPATIAL, TEMPORAL, ConnectivityTable

FRAME_BUDGET = 1_000_000  # capsule-distance rows per chunk (~100 MB of temporaries)


# --- joins ------------------------------------------------------------------
def equi_join(ka: np.ndarray, kb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """All (i, j) with ka[i] == kb[j], i-major then j ascending."""
    ka, kb = np.asarray(ka), np.asarray(kb)
    order = np.argsort(kb, kind="stable")
    sk = kb[order]
    lo = np.searchsorted(sk, ka, "left")
    hi = np.searchsorted(sk, ka, "right")
    cnt = hi - lo
    ia = np.repeat(np.arange(len(ka)), cnt)
    start = np.repeat(lo - np.concatenate([[0], np.cumsum(cnt)[:-1]]), cnt)
    ib = order[start + np.arange(len(ia))]
    return ia, ib


# --- collisions -------------------------------------------------------------
def collides(g: PatchGeometry, fa: np.ndarray, a_step: int, ca: np.ndarray, fb: np.ndarray, cb: np.ndarray,
             length: np.ndarray, placement: np.ndarray, circle_a: np.ndarray, circle_b: np.ndarray,
             threshold: float, budget: int = FRAME_BUDGET) -> np.ndarray:
    """Per row: do A's character ``ca`` and B's ``cb`` (placed in A's frame) ever come within ``threshold``?

    Row r compares A frames ``fa[r] + a_step * t`` with B frames ``fb[r] + t``
    (global frame indices into ``g.torso``) for t < ``length[r]``. Rows whose
    ground circles (``circle_a``, ``circle_b``: (n, 3)) are further apart than
    ``threshold`` are skipped: they cannot touch.
    """
    n = len(fa)
    out = np.zeros(n, bool)
    if n == 0:
        return out
    bx, bz = transform_xz(circle_b[:, 0], circle_b[:, 1], placement)
    gap = np.hypot(circle_a[:, 0] - bx, circle_a[:, 1] - bz) - circle_a[:, 2] - circle_b[:, 2]
    rows = np.nonzero(gap < threshold + 1e-3)[0]
    if rows.size == 0:
        return out
    cum = np.cumsum(length[rows])
    first = 0
    while first < rows.size:
        done = cum[first - 1] if first else 0
        last = max(int(np.searchsorted(cum, done + budget, "right")), first + 1)
        sel = rows[first:last]
        first = last
        lens = length[sel]
        rep = np.repeat(np.arange(sel.size), lens)
        t = np.arange(rep.size) - np.repeat(np.cumsum(lens) - lens, lens)
        qa = g.torso[fa[sel][rep] + a_step * t, ca[sel][rep]]              # (M, 2, 3)
        qb = g.torso[fb[sel][rep] + t, cb[sel][rep]]
        pl = placement[sel][rep][:, None, :].astype(np.float32)
        x, z = transform_xz(qb[..., 0], qb[..., 2], pl)
        qb = np.stack([x, qb[..., 1], z], axis=-1)
        # ground-plane bound per frame: only frames whose capsules may touch get the exact distance
        ma, mb = (qa[:, 0] + qa[:, 1]) / 2, (qb[:, 0] + qb[:, 1]) / 2
        ha = np.hypot(qa[:, 1, 0] - qa[:, 0, 0], qa[:, 1, 2] - qa[:, 0, 2]) / 2
        hb = np.hypot(qb[:, 1, 0] - qb[:, 0, 0], qb[:, 1, 2] - qb[:, 0, 2]) / 2
        near = np.nonzero(np.hypot(ma[:, 0] - mb[:, 0], ma[:, 2] - mb[:, 2]) - ha - hb < threshold + 1e-3)[0]
        d = segment_distance(qa[near, 0], qa[near, 1], qb[near, 0], qb[near, 1])
        out[sel] = np.bincount(rep[near], weights=d < threshold, minlength=sel.size) > 0
    return out


# --- temporal ---------------------------------------------------------------
def _temporal(g: PatchGeometry, r_tol: float, a_tol: float, thr: float) -> list[tuple]:
    n = len(g)
    keys = []
    for i in (0, 1):
        for j in (0, 1):
            ia, ib = equi_join(g.end_pose[:, i], g.start_pose[:, j])
            keys.append(ia.astype(np.int64) * n + ib)
    pair = np.unique(np.concatenate(keys)) if keys else np.zeros(0, np.int64)
    a, b = pair // n, pair % n
    two = (g.n_chars[a] == 2) & (g.n_chars[b] == 2)   # the seed's two-character logic (else _group_temporal)
    a, b = a[two], b[two]
    m = {(i, j): g.end_pose[a, i - 1] == g.start_pose[b, j - 1] for i in (1, 2) for j in (1, 2)}
    straight = L.config_agrees(g.end_config[a], g.start_config[b], False, r_tol, a_tol)
    crossed = L.config_agrees(g.end_config[a], g.start_config[b], True, r_tol, a_tol)
    both_s = m[1, 1] & m[2, 2] & straight
    both_c = m[1, 2] & m[2, 1] & crossed
    last_a = g.offset[a] + g.n_frames[a] - 1
    first_b = g.offset[b]
    placements = {}
    nc = {}
    for case in range(2, 6):
        ci, cj = L.TEMPORAL_CONTINUE[case]
        li, nj = L.TEMPORAL_COLLIDE[case]
        pl = align(g.root[last_a, ci - 1], g.root[first_b, cj - 1])
        placements[case] = pl
        need = m[ci, cj] & ~(both_s if ci == cj else both_c)
        rows = np.nonzero(need)[0]
        hit = collides(g, last_a[rows], 0, np.full(rows.size, li - 1), first_b[rows], np.full(rows.size, nj - 1),
                       g.n_frames[b[rows]], pl[rows], g.end_circle[a[rows], li - 1], g.circle[b[rows], nj - 1],
                       thr)
        ok = np.zeros(len(a), bool)
        ok[rows] = ~hit
        nc[li, nj] = ok
    for case in (0, 1):
        ci, cj = L.TEMPORAL_CONTINUE[case]
        placements[case] = align(g.root[last_a, ci - 1], g.root[first_b, cj - 1])
    holds = L.temporal_concatenation(m[1, 1], m[1, 2], m[2, 1], m[2, 2], straight, crossed,
                                     nc[2, 2], nc[2, 1], nc[1, 2], nc[1, 1])
    dur = (g.n_frames - 1) / g.fps
    out = []
    for case in range(L.N_TEMPORAL):
        rows = np.nonzero(holds[:, case])[0]
        cmap = _widen(np.broadcast_to(np.array(L.TEMPORAL_MAP[case]), (rows.size, 2)), g.width)
        out.append((TEMPORAL, a[rows], b[rows], case, cmap, dur[a[rows]], placements[case][rows]))
    return out


# --- spatial ----------------------------------------------------------------
def _runs(g: PatchGeometry):
    """Hashed unit runs: A side every contiguous run, B side every prefix; each with its absolute start frame."""
    ids: dict[tuple, int] = {}
    a_rows, b_rows = [], []
    for p in range(len(g)):
        for c in range(1, int(g.n_chars[p]) + 1):
            units = g.actors[p][c - 1].units
            fr = g.unit_start_frames(p, c)
            m = len(units)
            for p0 in range(m):
                for k in range(1, m - p0 + 1):
                    kid = ids.setdefault(L.run_key(units[p0:p0 + k], fr[p0:p0 + k]), len(ids))
                    a_rows.append((p, c, k, int(p0 + k == m), int(fr[p0]), kid))
                    if p0 == 0:
                        b_rows.append((p, c, k, int(k == m), int(fr[0]), kid))
    a_arr = np.array(a_rows, np.int64).reshape(-1, 6)
    b_arr = np.array(b_rows, np.int64).reshape(-1, 6)
    return a_arr, b_arr


def _spatial_candidates(g: PatchGeometry):
    """Rows (a, ca, b, cb, a_frame, b_frame, is_subset) of candidate alignments of a shared character."""
    A, B = _runs(g)
    # END ACTION[A(i)] = START ACTION[B(j)]: A's suffix runs against B's prefixes; keep the longest overlap
    sa = A[A[:, 3] == 1]
    ia, ib = equi_join(sa[:, 5], B[:, 5])
    es = np.stack([sa[ia, 0], sa[ia, 1], B[ib, 0], B[ib, 1], sa[ia, 4], B[ib, 4], sa[ia, 2]], axis=1)
    order = np.lexsort((-es[:, 6], es[:, 3], es[:, 2], es[:, 1], es[:, 0]))
    es = es[order]
    first = np.ones(len(es), bool)
    first[1:] = np.any(es[1:, :4] != es[:-1, :4], axis=1)
    es = es[first]
    es[:, 6] = 0
    # SUBSET[B, A]: B(j)'s whole sequence as any run of A(i), with B within A's span
    full = B[B[:, 3] == 1]
    ia, ib = equi_join(A[:, 5], full[:, 5])
    sub = np.stack([A[ia, 0], A[ia, 1], full[ib, 0], full[ib, 1], A[ia, 4], full[ib, 4],
                    np.ones(len(ia), np.int64)], axis=1)
    off = sub[:, 4] - sub[:, 5]
    inside = (off >= 0) & (off + g.n_frames[sub[:, 2]] <= g.n_frames[sub[:, 0]])
    return np.concatenate([es, sub[inside]])


def _spatial(g: PatchGeometry, thr: float) -> list[tuple]:
    cand = _spatial_candidates(g)
    cand = cand[(g.n_chars[cand[:, 0]] == 2) & (g.n_chars[cand[:, 2]] == 2)]   # else _group_spatial
    a, ca, b, cb, fa0, fb0, is_sub = cand.T
    pl = align(g.root[g.offset[a] + fa0, ca - 1], g.root[g.offset[b] + fb0, cb - 1])
    off = fa0 - fb0
    lo = np.maximum(0, off)
    hi = np.minimum(g.n_frames[a] - 1, off + g.n_frames[b] - 1)
    la, nb = 2 - ca, 2 - cb   # 0-based index of the unshared characters
    hit = collides(g, g.offset[a] + lo, 1, la, g.offset[b] + lo - off, nb, hi - lo + 1, pl,
                   g.circle[a, la], g.circle[b, nb], thr)
    nc = ~hit
    es = {(i, j): (is_sub == 0) & (ca == i) & (cb == j) for i in (1, 2) for j in (1, 2)}
    holds = L.spatial_combination(es[1, 1], es[2, 1], es[1, 2], es[2, 2], is_sub == 1, nc, nc, nc, nc, nc)
    maps = np.where(cb[:, None] == 1, np.stack([ca, np.zeros_like(ca)], 1), np.stack([np.zeros_like(ca), ca], 1))
    out = []
    for case in range(L.N_SPATIAL):
        rows = np.nonzero(holds[:, case])[0]
        out.append((SPATIAL, a[rows], b[rows], case, _widen(maps[rows], g.width), off[rows] / g.fps, pl[rows]))
    return out


# --- patches of three or four characters ------------------------------------
# The seed's disjuncts relate two characters each side. With a patch of three or four characters on either
# side, an entry carries one character on (the single-continue disjuncts, generalised): A(i) continues as B(j)
# -- temporal: A(i) ends in B(j)'s start pose; spatial: END ACTION[A(i)] = START ACTION[B(j)] -- and no other
# character of A collides with any other character of B (all pairs, where they overlap in time). B's other
# characters are newcomers. Cases: temporal 6, spatial 5 (logic.GROUP_TEMPORAL_CASE / GROUP_SPATIAL_CASE).
def _widen(cmap: np.ndarray, width: int) -> np.ndarray:
    """Character maps (R, 2) padded to ``width`` columns with NO_CHARACTER."""
    cmap = np.asarray(cmap).reshape(-1, 2)
    if width == 2:
        return cmap
    return np.concatenate([cmap, np.full((len(cmap), width - 2), NO_CHARACTER, cmap.dtype)], axis=1)


def _group_map(g: PatchGeometry, b: np.ndarray, ca: np.ndarray, cb: np.ndarray) -> np.ndarray:
    """(R, W): B's character cb is A's ca, B's others newcomers, -1 past B's characters."""
    cols = np.arange(1, g.width + 1)[None, :]
    m = np.where(cols <= g.n_chars[b][:, None], NEWCOMER, NO_CHARACTER)
    m[np.arange(len(b)), cb - 1] = ca
    return m


def _others_collide(g: PatchGeometry, a: np.ndarray, ca: np.ndarray, b: np.ndarray, cb: np.ndarray,
                    fa: np.ndarray, a_step: int, fb: np.ndarray, length: np.ndarray, placement: np.ndarray,
                    a_circles: np.ndarray, thr: float) -> np.ndarray:
    """Per row: does any character of A but ``ca`` collide with any of B but ``cb`` (B placed in A's frame)?"""
    rows, la, lb = [], [], []
    for i in range(1, g.width + 1):
        for j in range(1, g.width + 1):
            r = np.nonzero((i != ca) & (j != cb) & (i <= g.n_chars[a]) & (j <= g.n_chars[b]))[0]
            rows.append(r)
            la.append(np.full(r.size, i - 1))
            lb.append(np.full(r.size, j - 1))
    r, la, lb = np.concatenate(rows), np.concatenate(la), np.concatenate(lb)
    hit = collides(g, fa[r], a_step, la, fb[r], lb, length[r], placement[r], a_circles[a[r], la],
                   g.circle[b[r], lb], thr)
    return np.bincount(r[hit], minlength=len(a)) > 0


def _group_temporal(g: PatchGeometry, thr: float) -> list[tuple]:
    """Temporal entries with a patch of three or four characters on either side: one character carries on."""
    if not np.any(g.n_chars > 2):
        return []
    parts = []
    for i in range(1, g.width + 1):
        for j in range(1, g.width + 1):
            ea, sb = g.end_pose[:, i - 1], g.start_pose[:, j - 1]
            ia, ib = equi_join(np.where(ea >= 0, ea, -2), np.where(sb >= 0, sb, -3))
            keep = (g.n_chars[ia] > 2) | (g.n_chars[ib] > 2)
            parts.append(np.stack([ia[keep], ib[keep], np.full(keep.sum(), i), np.full(keep.sum(), j)], axis=1))
    c = np.concatenate(parts)
    if not len(c):
        return []
    a, b, ca, cb = c.T
    last_a = g.offset[a] + g.n_frames[a] - 1
    first_b = g.offset[b]
    pl = align(g.root[last_a, ca - 1], g.root[first_b, cb - 1])
    hit = _others_collide(g, a, ca, b, cb, last_a, 0, first_b, g.n_frames[b], pl, g.end_circle, thr)
    ok = ~hit
    dur = (g.n_frames - 1) / g.fps
    return [(TEMPORAL, a[ok], b[ok], L.GROUP_TEMPORAL_CASE, _group_map(g, b[ok], ca[ok], cb[ok]), dur[a[ok]],
             pl[ok])]


def _group_spatial(g: PatchGeometry, thr: float) -> list[tuple]:
    """Spatial entries (END ACTION = START ACTION) with a patch of three or four characters on either side."""
    if not np.any(g.n_chars > 2):
        return []
    cand = _spatial_candidates(g)
    cand = cand[((g.n_chars[cand[:, 0]] > 2) | (g.n_chars[cand[:, 2]] > 2)) & (cand[:, 6] == 0)]
    if not len(cand):
        return []
    a, ca, b, cb, fa0, fb0, _ = cand.T
    pl = align(g.root[g.offset[a] + fa0, ca - 1], g.root[g.offset[b] + fb0, cb - 1])
    off = fa0 - fb0
    lo = np.maximum(0, off)
    hi = np.minimum(g.n_frames[a] - 1, off + g.n_frames[b] - 1)
    hit = _others_collide(g, a, ca, b, cb, g.offset[a] + lo, 1, g.offset[b] + lo - off, hi - lo + 1, pl, g.circle,
                          thr)
    ok = ~hit
    return [(SPATIAL, a[ok], b[ok], L.GROUP_SPATIAL_CASE, _group_map(g, b[ok], ca[ok], cb[ok]), off[ok] / g.fps,
             pl[ok])]


# --- assembly ---------------------------------------------------------------
def _table(g: PatchGeometry, parts: list[tuple], r_tol: float, a_tol: float) -> ConnectivityTable:
    kind = np.concatenate([np.full(len(p[1]), p[0], np.uint8) for p in parts])
    source = np.concatenate([p[1] for p in parts]).astype(np.int32)
    target = np.concatenate([p[2] for p in parts]).astype(np.int32)
    case = np.concatenate([np.full(len(p[1]), p[3], np.uint8) for p in parts])
    cmap = np.concatenate([np.asarray(p[4]).reshape(-1, g.width) for p in parts]).astype(np.int32)
    toff = np.concatenate([p[5] for p in parts]).astype(np.float32)
    place = np.concatenate([np.asarray(p[6]).reshape(-1, 3) for p in parts]).astype(np.float32)
    order = np.lexsort((toff, *(cmap[:, k] for k in range(cmap.shape[1] - 1, -1, -1)), case, kind, target, source))
    return ConnectivityTable(
        patches=list(g.names), kind=kind[order], source=source[order], target=target[order], case=case[order],
        character_map=cmap[order], time_offset=toff[order], placement=place[order],
        r_tolerance=float(r_tol), angle_tolerance=float(a_tol),
    )


def build_from_geometry(g: PatchGeometry, *, r_tolerance: float = 0.15, angle_tolerance_deg: float = 15.0,
                        margin: float = COLLISION_MARGIN, progress: bool = False) -> ConnectivityTable:
    """The connectivity table of the patches in ``g`` (see the module doc for the method)."""
    a_tol = float(np.radians(angle_tolerance_deg))
    thr = collision_threshold(margin)
    with tqdm(total=2, desc="connectivity", unit="stage", disable=not progress) as bar:
        parts = _temporal(g, r_tolerance, a_tol, thr) + _group_temporal(g, thr)
        bar.update()
        parts += _spatial(g, thr) + _group_spatial(g, thr)
        bar.update()
    return _table(g, parts, r_tolerance, a_tol)


def build_connectivity(library: MotionLibrary, patches: Sequence[InteractionPatch], *, r_tolerance: float = 0.15,
                       angle_tolerance_deg: float = 15.0, margin: float = COLLISION_MARGIN,
                       progress: bool = True, tracks: dict[str, UnitTrack] | None = None) -> ConnectivityTable:
    """Temporal and spatial connectivity of ``patches`` over ``library``'s unit tracks.

    ``r_tolerance`` (m) and ``angle_tolerance_deg`` bound MATCH's
    configuration check; ``margin`` (m) is added to the two torso radii for
    COLLISION.
    """
    tracks = tracks if tracks is not None else library_tracks(library)
    g = patch_geometry(patches, tracks, library.fps)
    return build_from_geometry(g, r_tolerance=r_tolerance, angle_tolerance_deg=angle_tolerance_deg,
                               margin=margin, progress=progress)


# --- reference --------------------------------------------------------------
def _pair_collides(g: PatchGeometry, a: int, ca: int, a_frames: np.ndarray, b: int, cb: int, b_frames: np.ndarray,
                   placement: np.ndarray, thr: float) -> bool:
    qa = g.torso[g.offset[a] + a_frames, ca - 1]
    qb = g.torso[g.offset[b] + b_frames, cb - 1]
    x, z = transform_xz(qb[..., 0], qb[..., 2], placement.astype(np.float32))
    qb = np.stack([x, qb[..., 1], z], axis=-1)
    return bool(np.any(segment_distance(qa[:, 0], qa[:, 1], qb[:, 0], qb[:, 1]) < thr))


def build_naive(g: PatchGeometry, *, r_tolerance: float = 0.15, angle_tolerance_deg: float = 15.0,
                margin: float = COLLISION_MARGIN, sources: Sequence[int] | None = None) -> ConnectivityTable:
    """The same table by a plain double loop over pairs (benchmark baseline and cross-check).

    ``sources`` restricts the outer loop to those A patches (a sample, for timing). It holds the seed's
    two-character disjuncts only: entries with a patch of three or four characters (temporal case 6, spatial
    case 5) come from :func:`build_from_geometry` alone.
    """
    a_tol = float(np.radians(angle_tolerance_deg))
    thr = collision_threshold(margin)
    rows: list[tuple] = []
    n = len(g)
    for a in (range(n) if sources is None else [int(s) for s in sources]):
        ta = int(g.n_frames[a])
        last = g.offset[a] + ta - 1
        for b in range(n):
            tb = int(g.n_frames[b])
            m = {(i, j): g.end_pose[a, i - 1] == g.start_pose[b, j - 1] for i in (1, 2) for j in (1, 2)}
            s_ok = bool(L.config_agrees(g.end_config[a], g.start_config[b], False, r_tolerance, a_tol))
            c_ok = bool(L.config_agrees(g.end_config[a], g.start_config[b], True, r_tolerance, a_tol))
            nc = {}
            for case in range(2, 6):
                ci, cj = L.TEMPORAL_CONTINUE[case]
                li, nj = L.TEMPORAL_COLLIDE[case]
                pl = align(g.root[last, ci - 1], g.root[g.offset[b], cj - 1])
                nc[li, nj] = m[ci, cj] and not _pair_collides(g, a, li, np.full(tb, ta - 1), b, nj, np.arange(tb),
                                                              pl, thr)
            holds = L.temporal_concatenation(m[1, 1], m[1, 2], m[2, 1], m[2, 2], s_ok, c_ok,
                                             nc[2, 2], nc[2, 1], nc[1, 2], nc[1, 1])
            for case in np.nonzero(holds)[0]:
                ci, cj = L.TEMPORAL_CONTINUE[case]
                pl = align(g.root[last, ci - 1], g.root[g.offset[b], cj - 1])
                rows.append((TEMPORAL, a, b, int(case), L.TEMPORAL_MAP[case], (ta - 1) / g.fps, pl))
            for ca in (1, 2):
                ua, fa = g.actors[a][ca - 1].units, g.unit_start_frames(a, ca)
                for cb in (1, 2):
                    ub, fb = g.actors[b][cb - 1].units, g.unit_start_frames(b, cb)
                    found = []
                    for k in range(min(len(ua), len(ub)), 0, -1):   # longest END = START overlap
                        if L.run_key(ua[-k:], fa[-k:]) == L.run_key(ub[:k], fb[:k]):
                            found.append((0, int(fa[-k])))
                            break
                    for p0 in range(len(ua) - len(ub) + 1):
                        off = int(fa[p0] - fb[0])
                        if (L.run_key(ua[p0:p0 + len(ub)], fa[p0:p0 + len(ub)]) == L.run_key(ub, fb)
                                and off >= 0 and off + tb <= ta):
                            found.append((1, int(fa[p0])))
                    for is_sub, f0 in found:
                        off = f0 - int(fb[0])
                        pl = align(g.root[g.offset[a] + f0, ca - 1], g.root[g.offset[b] + fb[0], cb - 1])
                        lo, hi = max(0, off), min(ta - 1, off + tb - 1)
                        t = np.arange(lo, hi + 1)
                        if not _pair_collides(g, a, 3 - ca, t, b, 3 - cb, t - off, pl, thr):
                            case = 4 if is_sub else L.spatial_case(ca, cb)
                            rows.append((SPATIAL, a, b, case, L.spatial_map(ca, cb), off / g.fps, pl))
    parts = [(r[0], np.array([r[1]]), np.array([r[2]]), r[3], np.array([r[4]]), np.array([r[5]]),
              np.asarray(r[6]).reshape(1, 3)) for r in rows]
    if not parts:
        return ConnectivityTable(patches=list(g.names), r_tolerance=r_tolerance, angle_tolerance=a_tol)
    return _table(g, parts, r_tolerance, a_tol)
