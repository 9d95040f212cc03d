"""Scene composer: collisions, speeds, events vs segments, determinism, preferences, hero, share, Eq. 1-3, planner."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from usdinteract.actions.build import library_from_builtin
from usdinteract.actions.unit import LOCOMOTION_LABELS
from usdinteract.compose.candidate_data import Candidate
from usdinteract.compose.composer import Composer, compose, default_arena, segment_points
from usdinteract.compose.locomotion import (
    HEADING_TOLERANCE,
    POSITION_TOLERANCE,
    configuration_distance,
    locomotion_moves,
    nearest_configuration,
    plan_path,
)
from usdinteract.compose.scoring import Scorer
from usdinteract.compose.settings import DEFAULT_SETTINGS, ComposerSettings
from usdinteract.compose.spatial import any_contact, capsules_collide, torso_discs
from usdinteract.connect.build import build_connectivity
from usdinteract.ground import segment_distance, wrap_angle
from usdinteract.patches import generate_patches, read_patterns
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


def _assert_physical(world, scene):
    """No torso penetration, roots at human speed, everyone inside the arena (entries come from just outside)."""
    pts = _points(world, scene)
    hips, neck = pts[:, :, P["hips"]], pts[:, :, P["neck"]]
    c = len(scene.characters)
    i, j = np.triu_indices(c, 1)
    d = segment_distance(hips[i], neck[i], hips[j], neck[j])          # (pairs, F), NaN where absent
    assert np.nanmin(d) >= 2 * 0.11 - 1e-3
    root = pts[:, :, P["root"]][..., [0, 2]]
    step = np.linalg.norm(np.diff(root, axis=1), axis=-1) * scene.fps
    assert np.nanmax(step) < 8.0
    w, dd = scene.arena
    assert np.nanmin(root) >= -0.5 and np.nanmax(root[..., 0]) <= w + 0.5 and np.nanmax(root[..., 1]) <= dd + 0.5
    index = {ch.name: k for k, ch in enumerate(scene.characters)}
    for ev in scene.events:
        for name in ev.characters:
            r = root[index[name], ev.start:ev.end + 1]
            assert r.min() >= 0.0 and r[:, 0].max() <= w and r[:, 1].max() <= dd, (ev, name)


def test_no_torso_penetration_and_speed(world, scene):
    _assert_physical(world, scene)
    assert len(scene.events) > 10


def test_events_agree_with_segments(scene):
    by_name = {ch.name: ch for ch in scene.characters}
    for ev in scene.events:
        assert ev.end >= ev.start          # an event launched on the last frame is clipped to it
        firsts = []
        for name in ev.characters:
            # a later use of the same patch by this character may start on this one's last frame
            later = {e.start for e in scene.events if e is not ev and e.patch == ev.patch and name in e.characters
                     and e.start > ev.start}
            segs = [s for s in by_name[name].segments if s.patch == ev.patch and ev.start <= s.start <= ev.end
                    and s.start not in later]
            assert segs, (ev, name)
            firsts.append(min(s.start for s in segs))
            assert max(s.start + s.count - 1 for s in segs) <= ev.end
        # both play from the event's first frame (an actor whose first unit starts late shows its first frame),
        # but the one a spatial join carries through plays its old patch until the unit both patches share
        if ev.join == "spatial":
            assert min(firsts) == ev.start, ev
        else:
            assert firsts == [ev.start, ev.start], ev


def test_inside_arena_and_share(scene):
    share = sum(s.count for ch in scene.characters for s in ch.segments if s.patch) / sum(
        scene.frames - ch.enter for ch in scene.characters)
    assert share > 0.15
    assert scene.interaction_share() > 0.5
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


@pytest.mark.parametrize("seed", range(5))
def test_hero_meets_opponents(world, seed):
    lib, pats, table, tracks = world
    sc = compose(lib, pats, table, characters=14, seconds=30.0, arena=(10.0, 10.0), seed=seed, tracks=tracks,
                 hero=True)
    mine = [e for e in sc.events if "hero" in e.characters]
    opp = {n for e in mine for n in e.characters if n != "hero"}
    assert len(opp) >= 5, (seed, len(opp))
    # one after another: never the same opponent twice running
    seq = [next(n for n in e.characters if n != "hero") for e in sorted(mine, key=lambda e: e.start)]
    assert all(a != b for a, b in zip(seq, seq[1:], strict=False)), seq
    # the hero waits for its opponents: it never walks (getting up after a knockdown is not a walk)
    hero = next(ch for ch in sc.characters if ch.name == "hero")
    assert not [s for s in hero.segments if s.patch is None and tracks[s.unit].label in LOCOMOTION_LABELS]
    if seed == 0:
        _assert_physical(world, sc)


def test_hero_mode_deterministic(world):
    lib, pats, table, tracks = world
    kw = dict(characters=14, seconds=10.0, arena=(10.0, 10.0), seed=2, tracks=tracks, hero=True)
    a, b = compose(lib, pats, table, **kw), compose(lib, pats, table, **kw)
    assert a.events == b.events and [c.segments for c in a.characters] == [c.segments for c in b.characters]


@pytest.mark.parametrize("seed", range(3))
def test_crowd_interaction_share(world, seed):
    """Most character-time is spent inside an interaction (the 100 x 60 s check runs on the written stage)."""
    lib, pats, table, tracks = world
    sc = compose(lib, pats, table, characters=60, seconds=30.0, arena=None, seed=seed, tracks=tracks)
    assert sc.arena == default_arena(60)
    assert sc.interaction_share() >= 0.60, sc.interaction_share()     # issue 10's floor, with partners switching


def test_partners_walk_over_while_a_patch_still_plays(world):
    """The lookahead: some patches are committed before their characters' current ones end."""
    lib, pats, table, tracks = world
    comp = Composer(lib, pats, table, characters=24, seconds=12.0, arena=(10.0, 10.0), seed=3, tracks=tracks)
    committed_at = {}
    for k in range(48):
        for ev in comp.step(0.25):
            committed_at[id(ev)] = (k + 1) * 0.25 * comp.fps
    early = 0
    last_end: dict[int, int] = {}
    for ev in sorted(comp.events, key=lambda e: e.start):
        if any(last_end.get(c, -1) > committed_at[id(ev)] for c in ev.characters):
            early += 1
        for c in ev.characters:
            last_end[c] = ev.end
    assert early > len(comp.events) // 4


def test_settings_are_the_tunables(world):
    """One frozen settings object (hero's nested) holds the tunables; Composer(settings=...) takes another."""
    lib, pats, table, tracks = world
    kw = dict(characters=16, seconds=6.0, arena=(9.0, 9.0), seed=1, tracks=tracks)
    assert Composer(lib, pats, table, **kw).settings == ComposerSettings() == DEFAULT_SETTINGS
    assert DEFAULT_SETTINGS.hero.challengers == 8 and DEFAULT_SETTINGS.max_checks == 10
    assert 0 < DEFAULT_SETTINGS.retry_checks < DEFAULT_SETTINGS.max_checks
    with pytest.raises(dataclasses.FrozenInstanceError):
        DEFAULT_SETTINGS.max_wait = 1.0
    stats = compose(lib, pats, table, settings=dataclasses.replace(DEFAULT_SETTINGS, max_checks=1), **kw).meta["stats"]
    # one candidate tried per decision at most, and per recruiting after a commit (joins onto the new patch)
    assert 0 < stats["checks"] <= stats["decisions"] + stats["recruits"]


def test_a_character_that_found_nothing_tries_only_its_best_few(world):
    """After a decision that committed nothing, the next decision of that character plans at most retry_checks
    candidates (its own, not counting those a commit's recruiting tries); the first decisions plan up to
    max_checks."""
    lib, pats, table, tracks = world
    settings = dataclasses.replace(DEFAULT_SETTINGS, max_checks=6, retry_checks=1)
    tries: dict[str, list] = {"first": [], "retry": []}

    class Counting(Composer):
        def _decide(self, c, t):
            self._depth, self._tries = 0, 0
            kind = "retry" if self._fails[c] else "first"
            super()._decide(c, t)
            tries[kind].append(self._tries)

        def try_candidate(self, cand, t):
            self._tries += self._depth == 0
            self._depth += 1
            try:
                return super().try_candidate(cand, t)
            finally:
                self._depth -= 1

    Counting(lib, pats, table, characters=24, seconds=12.0, arena=(9.0, 9.0), seed=2, tracks=tracks,
             settings=settings).run()
    assert tries["retry"] and max(tries["retry"]) == 1
    assert max(tries["first"]) > 1 and max(tries["first"]) <= 6


def test_default_arena_scales_with_the_crowd():
    assert default_arena(100) == (20.0, 20.0)
    assert default_arena(1000) == (63.2, 63.2)
    assert default_arena(3) == (8.0, 8.0)


def test_plan_path_arrives_and_keeps_clear(world):
    """The locomotion planner reaches targets within tolerance and walks around what stands in its way."""
    lib, pats, table, tracks = world
    moves = locomotion_moves(tracks)["pose_0"]
    comp = Composer(lib, pats, table, characters=2, seconds=1.0, tracks=tracks)
    rng = np.random.default_rng(0)
    start = np.zeros(3)
    for _ in range(40):
        d, a = rng.uniform(0.3, 4.0), rng.uniform(-np.pi, np.pi)
        target = np.array([d * np.sin(a), d * np.cos(a), rng.uniform(-np.pi, np.pi)])
        seq = plan_path(start, target, moves)
        assert seq is not None
        root, _, _ = comp.locomotion.chain_points([moves.names[i] for i in seq], start, [float(moves.yaw[i]) for i in seq])
        assert np.hypot(*(root[-1, :2] - target[:2])) <= POSITION_TOLERANCE + 1e-9
        assert abs(float(wrap_angle(root[-1, 2] - target[2]))) <= HEADING_TOLERANCE + 1e-9
    # someone stands half way along the straight line: the walk goes round
    target, obstacle = np.array([0.0, 3.0, 0.0]), np.array([[0.0, 1.5]])
    straight = plan_path(start, target, moves)
    seq = plan_path(start, target, moves, obstacles=obstacle)
    path = [comp.locomotion.chain_points([moves.names[i] for i in q], start, [float(moves.yaw[i]) for i in q])[0]
            for q in (straight, seq)]
    gap = [np.hypot(*(p[:, :2] - obstacle[0]).T).min() for p in path]
    assert gap[0] < 0.2 and gap[1] > 0.35, gap


def test_disc_broad_phase_matches_exact_capsules():
    """any_contact (ground discs, then exact distances) agrees with the all-pairs capsule test."""
    rng = np.random.default_rng(1)
    for _ in range(20):
        a = rng.normal(size=(30, 2, 2, 3)).astype(np.float32) * [0.6, 0.3, 0.6]
        b = rng.normal(size=(30, 5, 2, 3)).astype(np.float32) * [0.6, 0.3, 0.6]
        a[:, :, 1, 1] += 0.5
        b[:, :, 1, 1] += 0.5
        b[rng.random(30) < 0.2] = np.nan
        exact = bool(np.any(capsules_collide(a, b)))
        assert any_contact(a, torso_discs(a), b, torso_discs(b)) == exact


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
        comp.hold(0, 0, comp.prepared.role_slot(b, m, 1), comp.timelines.pose[0])
        comp.hold(1, 0, comp.prepared.role_slot(b, m, 2), comp.timelines.pose[1])
        comp.hold(2, 0, np.array([*blocker_xz, 0.0]), comp.timelines.pose[2])
        ok = comp.try_candidate(Candidate(b, 0, m, {1: 0, 2: 1}, {}, "temporal"), 0)
        return ok, comp.stats["rejected_collision"]

    slot = Composer(lib, pats, table, characters=1, seconds=1.0, tracks=tracks).prepared.role_slot(
        0, np.array([5.0, 5.0, 0.0]), 2)
    assert attempt((1.0, 1.0)) == (True, 0)                          # nobody in the way: accepted
    assert attempt((slot[0] + 0.12, slot[1])) == (False, 1)           # a torso 12 cm away: refused


def test_spatial_rows_switch_where_the_shared_unit_starts(world):
    """A spatial join carries its shared character through at the unit both patches play at the same frame,
    placed where that unit starts in the old patch (also when the new patch starts before the old one)."""
    from usdinteract.compose.prepared import PreparedPatches
    from usdinteract.connect.table import SPATIAL
    from usdinteract.ground import compose_pose

    lib, pats, table, tracks = world
    prep = PreparedPatches(pats, table, tracks, lib.fps, DEFAULT_SETTINGS.max_rows)
    rows = prep.rows
    spatial = np.nonzero(np.asarray(table.kind) == SPATIAL)[0]
    assert spatial.size and (rows.start[spatial] < 0).any() and (rows.switch[spatial] > rows.start[spatial]).any()
    for r in spatial:
        a, b = int(table.source[r]), int(table.target[r])
        stay_a, stay_b = int(rows.stay_role[r]), 3 - int(rows.newcomer_role[r])
        switch = int(rows.switch[r])
        assert 0 <= switch < prep.data[a].frames
        lead = switch - int(rows.start[r])
        assert lead == prep.data[b].lead[stay_b - 1]
        there = compose_pose(rows.placement[r], prep.data[b].root[lead, stay_b - 1])
        np.testing.assert_allclose(there[:2], prep.data[a].root[switch, stay_a - 1, :2], atol=1e-6)


def _opponents(scene) -> float:
    met: dict[str, set[str]] = {}
    for e in scene.events:
        for a in e.characters:
            met.setdefault(a, set()).update(b for b in e.characters if b != a)
    return float(np.mean([len(v) for v in met.values()]))


def test_partners_switch_walk_to_meet_and_join_one_against_two(world):
    """With partner switching (the default) characters meet more opponents than pairs locked in their duel,
    walk to each other (both of them, meeting halfway) and join ongoing fights through the table's spatial rows."""
    lib, pats, table, tracks = world
    kw = dict(characters=40, seconds=30.0, arena=None, seed=0, tracks=tracks)
    locked = compose(lib, pats, table, settings=dataclasses.replace(DEFAULT_SETTINGS, switching=0.0), **kw)
    mixed = compose(lib, pats, table, **kw)
    assert _opponents(mixed) >= max(2.5, 1.5 * _opponents(locked)), (_opponents(mixed), _opponents(locked))
    spatial = [e for e in mixed.events if e.join == "spatial"]
    assert len(spatial) >= 0.05 * len(mixed.events) and len(spatial) > 2 * sum(
        e.join == "spatial" for e in locked.events)
    assert mixed.interaction_share() >= 0.55
    by = {c.name: c for c in mixed.characters}
    walk = {n for n, t in tracks.items() if t.label in LOCOMOTION_LABELS}

    def walked_in(name: str, start: int) -> bool:
        return any(s.patch is None and s.unit in walk and start - 40 <= s.start + (s.count or 0) <= start + 1
                   for s in by[name].segments)

    both = [e for e in mixed.events if e.join == "new" and all(walked_in(n, e.start) for n in e.characters)]
    assert both, "no pair walked to meet"
    _assert_physical(world, mixed)
