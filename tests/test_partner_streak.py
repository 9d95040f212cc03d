"""The composer's duel bookkeeping (timelines.partner / streak) and the repeat term it feeds in the ranking."""

from __future__ import annotations

import dataclasses

import numpy as np

from usdinteract.compose.candidate_data import NEW_PAIR, TEMPORAL_JOIN, CandidateBlock
from usdinteract.compose.composer import Composer
from usdinteract.compose.settings import DEFAULT_SETTINGS


def _replayed(instances, n: int) -> tuple[np.ndarray, np.ndarray]:
    partner, streak = np.full(n, -1), np.zeros(n, int)
    for inst in instances:
        chars = inst.characters
        for a in chars:
            if len(chars) == 2:
                b = chars[1] if chars[0] == a else chars[0]
                streak[a] = streak[a] + 1 if partner[a] == b else 1
                partner[a] = b
            else:
                partner[a], streak[a] = -1, 0
    return partner, streak


def test_streaks_follow_the_committed_patches(builtin_lib, builtin_patches, builtin_table, builtin_tracks):
    comp = Composer(builtin_lib, builtin_patches, builtin_table, characters=24, seconds=30.0, seed=3,
                    tracks=builtin_tracks)
    comp.run(progress=False)
    partner, streak = _replayed(comp.instances, 24)
    tl = comp.timelines
    assert np.array_equal(tl.partner, partner) and np.array_equal(tl.streak, streak)
    assert streak.max() >= 2                       # some pairs did fight on, so the replay tests something


def test_repeat_term_scores_re_formed_pairs(builtin_lib, builtin_patches, builtin_table, builtin_tracks):
    """The repeat term, exactly: switching x repeat_weight per patch beyond repeat_free, on every candidate of
    the pair (a new pair, rows both play on, one walked over), not on a group or another partner."""
    comp = Composer(builtin_lib, builtin_patches, builtin_table, characters=6, seconds=5.0, seed=0,
                    tracks=builtin_tracks)
    tl, s = comp.timelines, comp.settings
    tl.partner[:] = [1, 0, 3, 2, -1, -1]
    tl.streak[:] = [5, 5, 1, 1, 0, 0]
    tl.met[0].update({1, 2})
    tl.met[1].add(0)
    tl.met[2].add(0)
    # new pair 0-1, both play on 0-1 (no mover), 0-1 with 1 walked over, new pair 0-4, group 0-1-2, new pair 2-3
    block = CandidateBlock(NEW_PAIR, np.zeros(6, np.int64), np.zeros(6, np.int64), np.zeros((6, 3)),
                           np.array([0, 0, 0, 0, 0, 2]), np.array([1, 1, 1, 4, 1, 3]),
                           np.array([-1, -1, 1, 4, 1, -1]), np.zeros(6), role3=np.array([-1, -1, -1, -1, 2, -1]))
    block.join[1:3] = TEMPORAL_JOIN
    bonus = comp.search.opponent_bonus(block)
    fresh = s.switching * s.opponent_weight
    cut = s.switching * s.repeat_weight * (5 - s.repeat_free)
    assert cut > 0
    assert np.array_equal(bonus, [-cut, -cut, -cut, fresh, 0.0, fresh])
    comp.settings = dataclasses.replace(s, repeat_weight=0.0)
    comp.search.settings = comp.settings
    assert np.array_equal(comp.search.opponent_bonus(block), [0.0, 0.0, 0.0, fresh, 0.0, fresh])


def test_repeat_term_off_without_switching(builtin_lib, builtin_patches, builtin_table, builtin_tracks):
    """switching 0 keeps pairs together: the repeat term is switching x repeat_weight, so it is off too."""
    off = dataclasses.replace(DEFAULT_SETTINGS, repeat_weight=0.0)
    locked = [Composer(builtin_lib, builtin_patches, builtin_table, characters=20, seconds=20.0, seed=0,
                       tracks=builtin_tracks, switching=0.0, settings=s).run(progress=False).events
              for s in (DEFAULT_SETTINGS, off)]
    assert [(e.patch, e.characters, e.start) for e in locked[0]] == [(e.patch, e.characters, e.start)
                                                                     for e in locked[1]]
