"""The scene skating measure on a pose budget (usd.scene_quality): frame pairs spread over every character.

The full read is checked against the measure as it was before the budget
(every frame, counted run by run of visible frames, kept here verbatim); the
sampled read against the full one on the same stage.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner
from pxr import Usd, UsdGeom, UsdSkel

from usdinteract.actions.skating import skating_counts
from usdinteract.cli import main
from usdinteract.usd import scene_quality as Q
from usdinteract.usd.skel_io import joint_world_positions, scene_skeletons, visible_frames


def _old_counts(positions, fps, feet, shown):
    """scene_quality._counts before the budget: skating_counts over each run of ``shown`` frames."""
    skate = contact = 0
    edges = np.diff(np.concatenate([[0], shown.astype(np.int8), [0]]))
    for a, b in zip(np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0], strict=True):
        s, c = skating_counts(positions[a:b], fps, feet)
        skate, contact = skate + s, contact + c
    return skate, contact


def _old_scene_counts(stage):
    fps, mpu = stage.GetTimeCodesPerSecond(), UsdGeom.GetStageMetersPerUnit(stage)
    frames = np.arange(int(stage.GetStartTimeCode()), int(stage.GetEndTimeCode()) + 1)
    cache, xf = UsdSkel.Cache(), UsdGeom.XformCache()
    skate = contact = n = 0
    for prim, skel_prim, query in scene_skeletons(stage, cache):
        feet = Q._feet(skel_prim)
        if not feet:
            continue
        pos = joint_world_positions(query, skel_prim, frames, xf) * mpu
        s, c = _old_counts(pos, fps, feet, visible_frames(prim, frames))
        skate, contact, n = skate + s, contact + c, n + 1
    return skate, contact, n


def test_frame_pairs_spread_distinct_and_masked():
    frames = np.arange(10, 131)                      # 121 frames
    for pairs, phase in ((16, 0.0), (16, 0.618), (60, 0.999), (1, 0.5)):
        rows, steps = Q.frame_pairs(frames, pairs, phase)
        assert len(rows) == 2 * pairs and len(steps) == 2 * pairs - 1
        assert np.all(rows[1::2] - rows[::2] == 1)                     # each pair a frame and the next
        assert np.all(np.diff(rows) > 0) and rows[0] >= 10 and rows[-1] <= 130
        assert steps[::2].all() and not steps[1::2].any()             # only within a pair
    # spread: the pairs' starts cover the range evenly (no gap over twice the spacing)
    rows, _ = Q.frame_pairs(frames, 16, 0.3)
    assert np.diff(rows[::2]).max() <= 2 * 120 / 16
    rows, steps = Q.frame_pairs(frames, 61, 0.0)                     # would be half the frames: all of them
    assert np.array_equal(rows, frames) and steps.all() and len(steps) == 120


def test_full_read_is_the_measure_as_it_was(small_scene):
    stage = Usd.Stage.Open(str(small_scene))
    old = _old_scene_counts(stage)
    m = Q.scene_skating(stage, None)
    assert (m.scene[0], m.scene[1], m.characters) == old and not m.sampled and m.poses == m.of
    # the default budget is more than this small scene's poses: the default reads it in full
    d = Q.scene_skating(stage)
    assert d.of < Q.SKATING_POSES and d == m
    with pytest.raises(ValueError, match="at least 1"):
        Q.scene_skating(stage, 0)


def test_budget_read_covers_every_character_within_budget(small_scene):
    stage = Usd.Stage.Open(str(small_scene))
    full = Q.scene_skating(stage, None)
    frames = int(stage.GetEndTimeCode() - stage.GetStartTimeCode()) + 1
    budget = full.of // 4
    m = Q.scene_skating(stage, budget)
    pairs = budget // (2 * m.characters)
    print(f"full: {full.scene} of {full.poses} poses; budget {budget}: {m.scene} of {m.poses}")
    assert m.sampled and m.characters == full.characters == 12 and m.of == full.of
    assert m.poses == 2 * pairs * m.characters <= budget
    # the pairs sample the contact frames as the full read has them: contact per pair read, as per step
    full_rate = full.scene[1] / (full.characters * (frames - 1))
    rate = m.scene[1] / (m.characters * pairs)
    assert abs(rate - full_rate) < 0.1, (rate, full_rate)
    assert 0 < m.scene[0] < full.scene[0] and 0 < m.scene[1] < full.scene[1]
    assert m.library == full.library          # the library's clips are read in full either way


def test_info_cli_reports_the_poses_read(small_scene):
    run = CliRunner().invoke(main, ["info", str(small_scene), "--skating-poses", "400"])
    assert run.exit_code == 0, run.output
    line = next(x for x in run.output.splitlines() if x.startswith("foot skating"))
    assert "read on 384 of 1,452 poses" in line        # 16 pairs of 12 characters; 12 x 121 frames
    data = json.loads(CliRunner().invoke(main, ["info", str(small_scene), "--json", "--skating-poses", "0"]).output)
    sk = data["skating"]
    assert sk["poses_read"] == sk["poses"] == 1452 and sk["characters"] == 12
    full = CliRunner().invoke(main, ["info", str(small_scene)]).output
    assert "poses" not in next(x for x in full.splitlines() if x.startswith("foot skating"))
