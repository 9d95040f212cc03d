"""playback_data's fast paths (frame maps, dropping unused runs) against the piece-by-piece reference."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from usdinteract.actions.build import library_from_builtin
from usdinteract.compose.playback import plan_playback
from usdinteract.compose.playback_data import CharacterPlayback, PlaybackPiece, UnitRun, UnitsTimeline
from usdinteract.compose.scene import Scene, SceneCharacter, Segment


def _pieces(rng, frames: int, first: int) -> list[PlaybackPiece]:
    pool = np.arange(first + 1, frames)
    cuts = np.sort(rng.choice(pool, size=min(len(pool), int(rng.integers(0, 6))), replace=False))
    bounds = [first, *cuts.tolist(), frames]
    return [PlaybackPiece(a, int(rng.integers(0, 500)), int(rng.integers(1, 40)), b - 1, 0.0, np.zeros(3))
            for a, b in zip(bounds[:-1], bounds[1:], strict=True)]


def test_frame_map_fast_path_is_the_loop():
    rng = np.random.default_rng(0)
    for k in range(300):
        frames = int(rng.integers(2, 120))
        cp = CharacterPlayback("c", "c", 0, _pieces(rng, frames, int(rng.integers(0, frames)) if k % 2 else 0))
        got, ref = cp.frame_map(frames), cp._frame_map_loop(frames)
        assert all(np.array_equal(g, r) and g.dtype == r.dtype for g, r in zip(got, ref, strict=True))
    # pieces that do not tile the scene in order: the loop (a later piece overrides)
    cp = CharacterPlayback("c", "c", 0, [PlaybackPiece(0, 5, 3, 9, 0.0, np.zeros(3)),
                                         PlaybackPiece(4, 40, 2, 7, 0.0, np.zeros(3))])
    assert np.array_equal(cp.frame_map(10)[0], cp._frame_map_loop(10)[0])


def _drop_unused_reference(tl: UnitsTimeline, characters) -> None:
    """drop_unused piece by piece, run by run (the implementation it replaced)."""
    shown = np.zeros(tl.length + 1, dtype=np.int64)
    for c in characters:
        for p in c.pieces:
            shown[p.frame] += 1
            shown[p.frame + p.count] -= 1
    used = np.cumsum(shown)[:-1] > 0
    keep = [r for r in tl.runs if not r.blend or used[r.offset:r.offset + r.num_frames].any()]
    if len(keep) == len(tl.runs):
        return
    starts = np.array([r.offset for r in tl.runs])
    shift = {}
    at = 0
    for r in keep:
        shift[r.offset] = at - r.offset
        at += r.num_frames
    for c in characters:
        for p in c.pieces:
            p.frame += shift[int(starts[np.searchsorted(starts, p.frame, side="right") - 1])]
    tl.runs, tl.by_name, tl.length = [], {}, 0
    for r in keep:
        if r.source is not None:
            r.source = r.source + np.array([shift[int(starts[i])] for i in
                                            np.searchsorted(starts, r.source, side="right") - 1])
        tl.add(r)


@pytest.fixture(scope="module")
def lib():
    return library_from_builtin()


def test_drop_unused_is_the_reference(lib):
    # junctions whose blends planted feet then replace: runs dropped, pieces and sources shifted
    chars = [SceneCharacter(f"c{i}", [Segment("builtin_idle", 0, 0.3 * i, 0.0, 0.1 * i),
                                      Segment("builtin_walk", 20 + i, 0.3 * i + 0.2, 0.1, 0.5),
                                      Segment("builtin_jab", 60 + i, 0.3 * i - 0.1, 0.2, 0.2)]) for i in range(6)]
    scene = Scene(fps=lib.fps, frames=120, characters=chars, events=[])
    plan = plan_playback(scene, lib, plant_feet=False)
    tl = plan.timelines[0]
    ref_tl, ref_chars = copy.deepcopy((tl, plan.characters))
    # every other blend run shown by nobody: point its pieces elsewhere
    blends = [r for r in tl.runs if r.blend]
    assert len(blends) >= 4
    hidden = {r.offset for r in blends[::2]}
    for chars_ in (plan.characters, ref_chars):
        for c in chars_:
            for p in c.pieces:
                if p.frame in hidden:
                    p.frame = 0
    for t in (tl, ref_tl):   # a planner run made over unit frames (as planted feet are)
        t.runs[-1].source = np.arange(t.runs[-1].num_frames, dtype=np.int64)
    tl.drop_unused(plan.characters)
    _drop_unused_reference(ref_tl, ref_chars)
    assert [(r.name, r.offset) for r in tl.runs] == [(r.name, r.offset) for r in ref_tl.runs]
    assert len(tl.runs) < len(blends) + sum(not r.blend for r in tl.runs)
    for a, b in zip(tl.runs, ref_tl.runs, strict=True):
        assert (a.source is None) == (b.source is None)
        if a.source is not None:
            assert np.array_equal(a.source, b.source) and a.source.dtype == b.source.dtype
    assert [[(p.frame, type(p.frame)) for p in c.pieces] for c in plan.characters] == \
        [[(p.frame, type(p.frame)) for p in c.pieces] for c in ref_chars]


def test_unit_run_lengths_are_kept():
    tl = UnitsTimeline(None)
    tl.add(UnitRun("a", np.zeros((3, 1, 4)), np.zeros((3, 1, 3))))
    tl.add(UnitRun("b", np.zeros((2, 1, 4)), np.zeros((2, 1, 3)), blend=True))
    cp = CharacterPlayback("c", "c", 0, [PlaybackPiece(0, 0, 3, 9, 0.0, np.zeros(3))])
    tl.drop_unused([cp])
    assert [r.name for r in tl.runs] == ["a"] and tl.length == 3


def _key(pieces):
    return [(p.start, p.frame, p.count, p.until, p.yaw) for p in pieces]


def test_split_pieces_many_is_one_split_after_the_other():
    from usdinteract.compose.playback_data import split_pieces, split_pieces_many

    rng = np.random.default_rng(3)
    for k in range(300):
        frames = int(rng.integers(20, 200))
        pieces = _pieces(rng, frames, 0)
        ranges, at = [], int(rng.integers(0, 10))
        while at < frames - 2 and len(ranges) < 5:
            a = at
            b = min(frames - 1, a + int(rng.integers(0, 30)))
            cut = int(rng.integers(a, b + 1))
            new = [PlaybackPiece(a, 900 + k, 3, cut, 1.0, np.ones(3))]
            if cut < b:
                new.append(PlaybackPiece(cut + 1, 950 + k, 2, b, 1.0, np.ones(3)))
            ranges.append((a, b, new))
            at = b + 1 + int(rng.integers(1, 12)) if k % 3 else b + 1   # apart, or touching (the general loop)
        ref = pieces
        for a, b, new in ranges:
            ref = split_pieces(ref, a, b, new)
        assert _key(split_pieces_many(pieces, ranges)) == _key(ref)
