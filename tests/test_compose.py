"""Scene composer: collisions, speeds, events vs segments, determinism, preferences, hero, Eq. 1 usage decay."""

from __future__ import annotations

import numpy as np
import pytest

from usdinteract.actions.build import library_from_builtin
from usdinteract.compose.composer import Composer, _Candidate, compose, segment_points
from usdinteract.compose.locomotion import configuration_distance, nearest_configuration
from usdinteract.compose.scoring import Scorer
from usdinteract.connect.build import build_connectivity
from usdinteract.patches import generate_patches, read_patterns
from usdinteract.patches.search import segment_distance
from usdinteract.patches.tracks import P, library_tracks


@pytest.fixture(scope="module")
def world():
    lib = library_from_builtin()
    pats = generate_patches(lib, read_patterns("examples/builtin/patterns.toml", set(lib.labels())),
                            workers=1, progress=False)
    table = build_connectivity(lib, pats, progress=False)
    return lib, pats, table, library_tracks(lib)


@pytest.fixture(scope="module")
def scene(world):
    lib, pats, table, tracks = world
    return compose(lib, pats, table, characters=24, seconds=12.0, arena=(10.0, 10.0), seed=3, tracks=tracks)


def _points(world, scene):
    tracks = world[3]
    return np.stack([segment_points(tracks, ch, scene.frames) for ch in scene.characters])  # (C, F, P, 3)


def test_no_torso_penetration_and_speed(world, scene):
    pts = _points(world, scene)
    hips, neck = pts[:, :, P["hips"]], pts[:, :, P["neck"]]
    c = len(scene.characters)
    i, j = np.triu_indices(c, 1)
    d = segment_distance(hips[i], neck[i], hips[j], neck[j])          # (pairs, F), NaN where absent
    assert np.nanmin(d) >= 2 * 0.11 - 1e-3
    root = pts[:, :, P["root"]][..., [0, 2]]
    step = np.linalg.norm(np.diff(root, axis=1), axis=-1) * scene.fps
    assert np.nanmax(step) < 8.0
    assert len(scene.events) > 10


def test_events_agree_with_segments(scene):
    by_name = {ch.name: ch for ch in scene.characters}
    for ev in scene.events:
        assert ev.end >= ev.start          # an event launched on the last frame is clipped to it
        for name in ev.characters:
            segs = [s for s in by_name[name].segments if s.patch == ev.patch and ev.start <= s.start <= ev.end]
            assert segs, (ev, name)
            assert min(s.start for s in segs) >= ev.start
            assert max(s.start + s.count - 1 for s in segs) <= ev.end


def test_inside_arena_and_share(scene):
    share = sum(s.count for ch in scene.characters for s in ch.segments if s.patch) / sum(
        scene.frames - ch.enter for ch in scene.characters)
    assert share > 0.15
    for ch in scene.characters:
        for s in ch.segments:
            if s.patch:
                assert 0.0 <= s.x <= scene.arena[0] and 0.0 <= s.z <= scene.arena[1]


def test_deterministic(world, scene):
    lib, pats, table, tracks = world
    again = compose(lib, pats, table, characters=24, seconds=12.0, arena=(10.0, 10.0), seed=3, tracks=tracks)
    assert again.events == scene.events
    assert [c.segments for c in again.characters] == [c.segments for c in scene.characters]
    other = compose(lib, pats, table, characters=24, seconds=12.0, arena=(10.0, 10.0), seed=4, tracks=tracks)
    assert other.events != scene.events


def test_stepping_matches_one_go(world, scene):
    lib, pats, table, tracks = world
    comp = Composer(lib, pats, table, characters=24, seconds=12.0, arena=(10.0, 10.0), seed=3, tracks=tracks)
    got = []
    for _ in range(6):
        got += comp.step(2.5)
    assert comp.scene().events == scene.events
    assert len(got) == len(scene.events)


def test_preferences_steer(world):
    lib, pats, table, tracks = world

    def share(prefer):
        sc = compose(lib, pats, table, characters=16, seconds=10.0, arena=(9.0, 9.0), seed=1, tracks=tracks,
                     prefer=prefer)
        acts = {p.name: {tracks[u].label for a in p.actors for u in a.units} for p in pats}
        return np.mean([("high_kick" in acts[e.patch]) for e in sc.events])

    base, steered = share({}), share({"high_kick": 1.0})
    assert steered > base + 0.2


def test_hero_meets_opponents(world):
    lib, pats, table, tracks = world
    sc = compose(lib, pats, table, characters=14, seconds=30.0, arena=(10.0, 10.0), seed=0, tracks=tracks,
                 hero=True)
    opp = {n for e in sc.events if "hero" in e.characters for n in e.characters if n != "hero"}
    assert len(opp) >= 5


def test_usage_decay_eq1():
    s = Scorer([frozenset({"jab"}), frozenset({"high_kick"}), frozenset({"low_kick"})], prefer={"high_kick": 1.0})
    s.select(0)
    s.select(0)
    s.select(1)
    # f_p += 1 on use, *= 0.9 when another is selected: f_0 = 2 * 0.9, f_1 = 1, f_2 = 0
    assert np.allclose(s.usage, [1.8, 1.0, 0.0])
    s.select(2)
    assert np.allclose(s.usage, [1.62, 0.9, 1.0])
    sc = s.score(np.array([0, 1, 2]), np.array([0.0, 1.0, 3.0]), 0.0)
    assert np.allclose(sc, [10.0, 5 + 1000 * 0.1 + 10000, 2.5])


def test_preference_schedule():
    s = Scorer([frozenset({"jab"}), frozenset({"high_kick"})], prefer=[(0.0, {"jab": 1.0}), (5.0, {"high_kick": 2})])
    assert list(s.preference(1.0)) == [1.0, 0.0]
    assert list(s.preference(6.0)) == [0.0, 2.0]


def test_nearest_configuration_eq2():
    cur = np.array([1.0, 0.1, -3.1])
    std = np.array([[1.0, 0.1, 3.1], [1.05, 0.5, 0.0]])
    # -3.1 and 3.1 are 0.083 rad apart once wrapped, so the first is nearest
    assert np.isclose(configuration_distance(cur, std[0]), (2 * np.pi - 6.2) ** 2)
    assert nearest_configuration(cur, std) == 0


def test_collision_rejected(world):
    lib, pats, table, tracks = world

    def attempt(blocker_xz):
        comp = Composer(lib, pats, table, characters=3, seconds=5.0, arena=(10.0, 10.0), seed=0, tracks=tracks,
                        entering=0.0)
        b, m = 0, np.array([5.0, 5.0, 0.0])
        comp._hold(0, 0, comp._role_slot(b, m, 1), comp.pose[0])
        comp._hold(1, 0, comp._role_slot(b, m, 2), comp.pose[1])
        comp._hold(2, 0, np.array([*blocker_xz, 0.0]), comp.pose[2])
        ok = comp._try(_Candidate(b, 0, m, {1: 0, 2: 1}, {}, "temporal"), 0)
        return ok, comp.stats["rejected_collision"]

    slot = Composer(lib, pats, table, characters=1, seconds=1.0, tracks=tracks)._role_slot(
        0, np.array([5.0, 5.0, 0.0]), 2)
    assert attempt((1.0, 1.0)) == (True, 0)                          # nobody in the way: accepted
    assert attempt((slot[0] + 0.12, slot[1])) == (False, 1)           # a torso 12 cm away: refused
