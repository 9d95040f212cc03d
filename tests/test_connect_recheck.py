"""Independent re-check of the table on the builtin patches: 500 entries and 500 non-entries.

Written from the rules, not from the builder: trajectories come from
``patch_points``, the capsule distance and the alignment are recomputed here
per pair with plain loops.
"""

from __future__ import annotations

import numpy as np
import pytest

from usdinteract.actions.build import library_from_builtin
from usdinteract.connect.build import build_connectivity
from usdinteract.patches import generate_patches, read_patterns
from usdinteract.patches.tracks import P, library_tracks
from usdinteract.patches.trajectory import patch_points

THR = 0.11 * 2 + 0.02
RNG = np.random.default_rng(7)


def wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def seg_dist(p1, q1, p2, q2):
    """Closest distance of two 3D segments (Ericson, Real-Time Collision Detection 5.1.9), one pair."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e, f = d1 @ d1, d2 @ d2, d2 @ r
    c, b = d1 @ r, d1 @ d2
    den = a * e - b * b
    s = np.clip((b * f - c * e) / den, 0, 1) if den > 1e-12 else 0.0
    t = (b * s + f) / e
    if t < 0:
        t, s = 0.0, np.clip(-c / a, 0, 1)
    elif t > 1:
        t, s = 1.0, np.clip((b - c) / a, 0, 1)
    return float(np.linalg.norm(p1 + d1 * s - p2 - d2 * t))


@pytest.fixture(scope="module")
def world():
    lib = library_from_builtin()
    pats = read_patterns("examples/builtin/patterns.toml", set(lib.labels()))
    patches = generate_patches(lib, pats, workers=1, progress=False)
    tracks = library_tracks(lib)
    table = build_connectivity(lib, patches, progress=False, tracks=tracks)
    pts = {}
    for p in patches:
        q, h = patch_points(p, tracks)
        pts[p.name] = (q[:, :, [P["hips"], P["neck"]]].astype(np.float64), q[:, :, P["root"]], h)
    return patches, table, pts


def place(q, pl):
    """Points (..., 3) of B's frame into A's frame."""
    c, s = np.cos(pl[2]), np.sin(pl[2])
    x, z = q[..., 0], q[..., 2]
    return np.stack([c * x + s * z + pl[0], q[..., 1], -s * x + c * z + pl[1]], axis=-1)


def align(pa, ha, pb, hb):
    yaw = wrap(ha - hb)
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([pa[0] - (c * pb[0] + s * pb[2]), pa[2] - (-s * pb[0] + c * pb[2]), yaw])


def any_collision(caps_a, caps_b):
    return any(seg_dist(x[0], x[1], y[0], y[1]) < THR for x, y in zip(caps_a, caps_b, strict=True))


def config_ok(a, b, crossed, table):
    e, s = np.asarray(a.end_config), np.asarray(b.start_config)
    t1, t2 = (s[2], s[1]) if crossed else (s[1], s[2])
    at = table.angle_tolerance
    return abs(e[0] - s[0]) <= table.r_tolerance and abs(wrap(e[1] - t1)) <= at and abs(wrap(e[2] - t2)) <= at


CONT = {0: (1, 1), 1: (1, 2), 2: (1, 1), 3: (1, 2), 4: (2, 1), 5: (2, 2)}


def temporal(a, b, case, pts, table):
    """(holds, placement) of temporal disjunct ``case`` for A -> B."""
    i, j = CONT[case]
    qa, ra, ha = pts[a.name]
    qb, rb, hb = pts[b.name]
    pl = align(ra[-1, i - 1], ha[-1, i - 1], rb[0, j - 1], hb[0, j - 1])
    if a.actor(i).end_pose != b.actor(j).start_pose:
        return False, pl
    joint = a.actor(3 - i).end_pose == b.actor(3 - j).start_pose and config_ok(a, b, i != j, table)
    if case < 2:
        return joint, pl
    if joint:
        return False, pl
    leaver = [qa[-1, 2 - i]] * len(qb)
    newcomer = [place(q, pl) for q in qb[:, 2 - j]]
    return not any_collision(leaver, newcomer), pl


def key(actor, fps, lo, hi):
    f = [round(t * fps) for t in actor.start_times[lo:hi]]
    return [(u, x - f[0]) for u, x in zip(actor.units[lo:hi], f, strict=True)]


def spatial(a, b, pts):
    """Every holding spatial alignment: (case, map, offset frames, placement)."""
    out = []
    qa, ra, ha = pts[a.name]
    qb, rb, hb = pts[b.name]
    fps = a.fps
    for i in (1, 2):
        for j in (1, 2):
            ua, ub = a.actor(i), b.actor(j)
            la, lb = len(ua.units), len(ub.units)
            aligns = []
            for k in range(min(la, lb), 0, -1):
                if key(ua, fps, la - k, la) == key(ub, fps, 0, k):
                    aligns.append(({(1, 1): 0, (2, 1): 1, (1, 2): 2, (2, 2): 3}[i, j], la - k))
                    break
            for p0 in range(la - lb + 1):
                if key(ua, fps, p0, p0 + lb) == key(ub, fps, 0, lb):
                    off = round(ua.start_times[p0] * fps) - round(ub.start_times[0] * fps)
                    if off >= 0 and off + len(qb) <= len(qa):
                        aligns.append((4, p0))
            for case, p0 in aligns:
                fa, fb = round(ua.start_times[p0] * fps), round(ub.start_times[0] * fps)
                off = fa - fb
                pl = align(ra[fa, i - 1], ha[fa, i - 1], rb[fb, j - 1], hb[fb, j - 1])
                ts = range(max(0, off), min(len(qa) - 1, off + len(qb) - 1) + 1)
                if not any_collision([qa[t, 2 - i] for t in ts], [place(qb[t - off, 2 - j], pl) for t in ts]):
                    out.append((case, (i, 0) if j == 1 else (0, i), off, pl))
    return out


def test_entries_recheck(world):
    patches, table, pts = world
    assert len(table) > 1000
    for e in RNG.choice(len(table), 500, replace=False):
        a, b = patches[table.source[e]], patches[table.target[e]]
        case = int(table.case[e])
        if table.kind[e] == 0:
            ok, pl = temporal(a, b, case, pts, table)
            assert ok, (e, a.name, b.name, case)
            assert tuple(table.character_map[e]) == {0: (1, 2), 1: (2, 1), 2: (1, 0), 3: (0, 1), 4: (2, 0),
                                                     5: (0, 2)}[case]
            assert table.time_offset[e] == pytest.approx(a.duration, abs=1e-5)
        else:
            got = [s for s in spatial(a, b, pts) if s[0] == case and s[1] == tuple(table.character_map[e])
                   and abs(s[2] / a.fps - table.time_offset[e]) < 1e-4]
            assert got, (e, a.name, b.name, case)
            pl = got[0][3]
        assert np.allclose(table.placement[e][:2], pl[:2], atol=1e-4)
        assert abs(wrap(table.placement[e][2] - pl[2])) < 1e-4


def test_non_entries_recheck(world):
    patches, table, pts = world
    n = len(patches)
    stored_t = {(int(s), int(t), int(c)) for s, t, c, k in zip(table.source, table.target, table.case, table.kind,
                                                                strict=True) if k == 0}
    stored_s = {(int(s), int(t), int(c), tuple(m.tolist()), round(float(o), 3))
                for s, t, c, k, m, o in zip(table.source, table.target, table.case, table.kind, table.character_map,
                                            table.time_offset, strict=True) if k == 1}
    checked_t = checked_s = 0
    tries = 0
    while (checked_t < 400 or checked_s < 100) and tries < 20000:
        tries += 1
        a, b = int(RNG.integers(n)), int(RNG.integers(n))
        A, B = patches[a], patches[b]
        case = int(RNG.integers(6))
        i, j = CONT[case]
        # pose-compatible for the sampled disjunct, so the pair is not trivially out
        if checked_t < 400 and (a, b, case) not in stored_t and A.actor(i).end_pose == B.actor(j).start_pose:
            assert not temporal(A, B, case, pts, table)[0], (A.name, B.name, case)
            checked_t += 1
        if checked_s < 100:
            shares = {u for c in (1, 2) for u in A.actor(c).units} & {u for c in (1, 2) for u in B.actor(c).units}
            if shares:
                for s in spatial(A, B, pts):
                    assert (a, b, s[0], s[1], round(s[2] / A.fps, 3)) in stored_s, (A.name, B.name, s[:3])
                    checked_s += 1
                # and the alignments not holding must not be stored
                held = {(s[0], s[1], round(s[2] / A.fps, 3)) for s in spatial(A, B, pts)}
                for key_ in stored_s:
                    if key_[0] == a and key_[1] == b:
                        assert key_[2:] in held
                checked_s += 1
    assert checked_t == 400 and checked_s >= 100
