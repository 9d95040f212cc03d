"""Each seed disjunct fires alone on hand-made patches; broken continuity or a collision removes it."""

from __future__ import annotations

import numpy as np
import pytest

from usdinteract.connect.build import build_connectivity, build_naive, equi_join
from usdinteract.connect.geometry import configs_from_roots, patch_geometry
from usdinteract.connect.table import SPATIAL, TEMPORAL
from usdinteract.patches.patch import InteractionPatch, PatchActor

FPS = 30.0


@pytest.fixture(scope="module")
def lib(builtin_lib, builtin_tracks):
    return builtin_lib, builtin_tracks


def mk(tracks, name, u1, u2, r, th1, th2, t1=None, t2=None, poses=None):
    """A patch over builtin units; units chained back to back unless start times are given."""
    def times(units):
        out, f = [], 0
        for u in units:
            out.append(f / FPS)
            f += tracks[u].frames - 1
        return out

    t1, t2 = t1 or times(u1), t2 or times(u2)
    poses = poses or {}
    actors = []
    ends = []
    for c, (u, t) in enumerate(((u1, t1), (u2, t2)), start=1):
        actors.append(PatchActor(c, list(u), list(t), poses.get((c, "start"), tracks[u[0]].start_pose),
                                 poses.get((c, "end"), tracks[u[-1]].end_pose)))
        ends.append(round(t[-1] * FPS) + tracks[u[-1]].frames - 1)
    p = InteractionPatch(name, "test", [], (actors[0], actors[1]), r, th1, th2, 0.0, np.zeros(3), np.zeros(3),
                         max(ends) / FPS, 0.0)
    s, e = configs_from_roots(patch_geometry([p], tracks, FPS))
    p.start_config, p.end_config = s[0], e[0]
    return p


def entries(lib, a, b, kind):
    library, tracks = lib
    t = build_connectivity(library, [a, b], progress=False, tracks=tracks)
    m = (t.source == 0) & (t.target == 1) & (t.kind == kind)
    return t, sorted(int(c) for c in t.case[m]), np.nonzero(m)[0]


IDLE = ["builtin_idle"]


def poses_for(cont_a, cont_b, crossed_too=False):
    """Pose names so that only A(cont_a) end == B(cont_b) start (and the other pair if ``crossed_too``)."""
    pa = {(1, "end"): "pa1", (2, "end"): "pa2"}
    pb = {(1, "start"): "pb1", (2, "start"): "pb2"}
    pb[(cont_b, "start")] = pa[(cont_a, "end")]
    if crossed_too:
        pb[(3 - cont_b, "start")] = pa[(3 - cont_a, "end")]
    return pa, pb


@pytest.mark.parametrize("case,cont", [(2, (1, 1)), (3, (1, 2)), (4, (2, 1)), (5, (2, 2))])
def test_single_continue_cases(lib, case, cont):
    _, tracks = lib
    ca, cb = cont
    pa, pb = poses_for(ca, cb)
    a = mk(tracks, "A", IDLE, IDLE, 1.0, 0.0, 0.0, poses=pa)
    # the newcomer stands behind the continuing character: the leaver is in front of it
    th = {1: 0.0, 2: 0.0}
    th[cb] = np.pi
    b = mk(tracks, "B", IDLE, IDLE, 1.0, th[1], th[2], poses=pb)
    t, cases, rows = entries(lib, a, b, TEMPORAL)
    assert cases == [case]
    e = rows[0]
    assert t.time_offset[e] == pytest.approx(a.duration, abs=1e-6)
    assert np.count_nonzero(t.character_map[e]) == 1 and t.character_map[e][cb - 1] == ca
    # collision present: the newcomer on the leaver's spot removes the entry
    b2 = mk(tracks, "B", IDLE, IDLE, 1.0, 0.0, 0.0, poses=pb)
    assert entries(lib, a, b2, TEMPORAL)[1] == []
    # continuity broken: the continuing character's poses differ
    pb_bad = dict(pb)
    pb_bad[(cb, "start")] = "elsewhere"
    assert entries(lib, a, mk(tracks, "B", IDLE, IDLE, 1.0, th[1], th[2], poses=pb_bad), TEMPORAL)[1] == []


def test_both_continue_straight(lib):
    _, tracks = lib
    pa, pb = poses_for(1, 1, crossed_too=True)
    a = mk(tracks, "A", IDLE, IDLE, 1.0, 0.5, 0.1, poses=pa)
    ec = a.end_config
    b = mk(tracks, "B", IDLE, IDLE, ec[0], ec[1], ec[2], poses=pb)
    t, cases, rows = entries(lib, a, b, TEMPORAL)
    assert cases == [0]
    assert tuple(t.character_map[rows[0]]) == (1, 2)
    # B's character 2 lands on A's character 2: the configuration carries over
    assert np.allclose(t.placement[rows[0]][:2], [0, 0], atol=0.05)
    # configuration outside the r tolerance: no joint continuation; the literal NOT MATCH then lets one
    # character continue while the other leaves (0.3 m apart: no collision)
    b_far = mk(tracks, "B", IDLE, IDLE, ec[0] + 0.3, ec[1], ec[2], poses=pb)
    assert entries(lib, a, b_far, TEMPORAL)[1] == [2, 5]
    # the tolerance is settable
    library, _ = lib
    wide = build_connectivity(library, [a, b_far], r_tolerance=0.4, progress=False, tracks=tracks)
    m = (wide.source == 0) & (wide.target == 1) & (wide.kind == TEMPORAL)
    assert sorted(wide.case[m].tolist()) == [0]


def test_both_continue_crossed(lib):
    _, tracks = lib
    pa, pb = poses_for(1, 2, crossed_too=True)
    a = mk(tracks, "A", IDLE, IDLE, 1.0, 0.5, 0.1, poses=pa)
    ec = a.end_config
    b = mk(tracks, "B", IDLE, IDLE, ec[0], ec[2], ec[1], poses=pb)
    t, cases, rows = entries(lib, a, b, TEMPORAL)
    assert cases == [1]
    assert tuple(t.character_map[rows[0]]) == (2, 1)
    # angle outside tolerance (20 deg > 15 deg) breaks the joint continuation
    b_bad = mk(tracks, "B", IDLE, IDLE, ec[0], ec[2] + np.radians(20), ec[1], poses=pb)
    assert 1 not in entries(lib, a, b_bad, TEMPORAL)[1]


JAB, STRAIGHT, AVOID, WALK = "builtin_jab", "builtin_straight", "builtin_avoid", "builtin_walk"


@pytest.mark.parametrize("case,shared", [(0, (1, 1)), (1, (2, 1)), (2, (1, 2)), (3, (2, 2))])
def test_end_action_start_action(lib, case, shared):
    _, tracks = lib
    ca, cb = shared
    ua = {ca: [JAB], 3 - ca: IDLE}
    ub = {cb: [JAB, STRAIGHT], 3 - cb: [AVOID]}
    tha = {1: 0.0, 2: 0.0}
    thb = {1: 0.0, 2: 0.0}
    thb[cb] = np.pi   # B's unshared character behind the shared one, A's in front
    a = mk(tracks, "A", ua[1], ua[2], 1.0, tha[1], tha[2])
    b = mk(tracks, "B", ub[1], ub[2], 1.0, thb[1], thb[2])
    t, cases, rows = entries(lib, a, b, SPATIAL)
    assert cases == [case]
    e = rows[0]
    assert t.time_offset[e] == pytest.approx(0.0)
    assert t.character_map[e][cb - 1] == ca and t.character_map[e][2 - cb] == 0
    # the unshared characters on the same spot collide: no entry
    b2 = mk(tracks, "B", ub[1], ub[2], 1.0, 0.0, 0.0)
    assert entries(lib, a, b2, SPATIAL)[1] == []
    # a different first unit: the shared character does not perform the same action
    ub[cb] = [STRAIGHT, JAB]
    assert entries(lib, a, mk(tracks, "B", ub[1], ub[2], 1.0, thb[1], thb[2]), SPATIAL)[1] == []


def test_subset(lib):
    _, tracks = lib
    a = mk(tracks, "A", [WALK, JAB, STRAIGHT], IDLE, 3.0, 0.0, 0.0)
    b = mk(tracks, "B", [JAB], [AVOID], 1.0, np.pi, 0.0)
    t, cases, rows = entries(lib, a, b, SPATIAL)
    assert cases == [4]
    e = rows[0]
    assert tuple(t.character_map[e]) == (1, 0)
    assert t.time_offset[e] == pytest.approx(a.actor(1).start_times[1])
    # B placed where A's character 1 starts its jab (after walking forward)
    g = patch_geometry([a], tracks, FPS)
    f = round(a.actor(1).start_times[1] * FPS)
    assert np.allclose(t.placement[e], g.root[f, 0], atol=1e-4)
    # B's unshared character on A's unshared one: collision removes it
    g_a = g.root[f, 1]
    d = np.hypot(g_a[0] - g.root[f, 0, 0], g_a[1] - g.root[f, 0, 1])
    bearing = np.arctan2(g_a[0] - g.root[f, 0, 0], g_a[1] - g.root[f, 0, 1]) - g.root[f, 0, 2]
    b2 = mk(tracks, "B", [JAB], [AVOID], d, bearing, 0.0)
    assert entries(lib, a, b2, SPATIAL)[1] == []


def test_vectorized_equals_naive_on_builtin_patterns(lib):
    library, tracks = lib
    patches = [mk(tracks, f"P{i}", u1, u2, r, t1, t2) for i, (u1, u2, r, t1, t2) in enumerate([
        (IDLE, IDLE, 1.0, 0.0, 0.0), ([JAB], IDLE, 1.0, 0.0, 0.3), ([JAB, STRAIGHT], [AVOID], 0.9, 0.2, 0.0),
        ([WALK, JAB], [AVOID, JAB], 1.5, 0.0, 0.1), ([AVOID], [JAB], 1.1, -0.3, 0.0), (IDLE, [JAB], 0.5, 2.0, 0.0),
    ])]
    g = patch_geometry(patches, tracks, FPS)
    fast = build_connectivity(library, patches, progress=False, tracks=tracks)
    slow = build_naive(g)
    assert len(fast) > 20
    for f in ("kind", "source", "target", "case", "character_map", "time_offset"):
        assert np.array_equal(getattr(fast, f), getattr(slow, f)), f
    assert np.allclose(fast.placement, slow.placement, atol=1e-5)


def test_equi_join():
    ia, ib = equi_join(np.array([3, 1, 3, 7]), np.array([1, 3, 3, 5]))
    pairs = sorted(zip(ia.tolist(), ib.tolist(), strict=True))
    assert pairs == [(0, 1), (0, 2), (1, 0), (2, 1), (2, 2)]
