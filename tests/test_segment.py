"""Automatic segmenter on the real Bandai strikes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from usdinteract.actions.annotations import read_annotations, write_annotations
from usdinteract.actions.segment import annotations_from_proposals, body_speed, propose_units

bvh = pytest.importorskip("usdinteract.motion.bvh")


def _clip(d: Path, name: str):
    c = bvh.read_bvh(d / f"dataset-1_{name}.bvh")
    c.name = name
    return c


def _match(units, label, peaks, tol=5):
    got = [u for u in units if u.label == label]
    keys = np.array([u.key_frame for u in got])
    for p in peaks:
        assert np.min(np.abs(keys - p)) <= tol, (label, p, keys)
    return got


def test_jabs_found_at_listed_peaks(bandai_dir: Path) -> None:
    c = _clip(bandai_dir, "punch_normal_001")
    units = propose_units(c)
    jabs = _match(units, "jab", [30, 71, 114, 156, 199])
    assert len(jabs) == 5 and all(u.effector == "l_hand" for u in jabs)
    # contiguous cover of the clip, boundaries slower than the strikes they separate
    assert units[0].start == 0 and units[-1].end == c.num_frames - 1
    assert all(a.end == b.start for a, b in zip(units[:-1], units[1:], strict=True))
    sp = body_speed(c)
    assert max(sp[u.start] for u in units[1:]) < min(sp[u.key_frame - 4] for u in jabs)


def test_kicks_and_right_hand_punches(bandai_dir: Path) -> None:
    kicks = _match(propose_units(_clip(bandai_dir, "kick_normal_001")), "high_kick", [60, 194, 326])
    assert len(kicks) == 3 and all(u.effector == "r_foot" for u in kicks)
    straights = _match(propose_units(_clip(bandai_dir, "punch_normal_002")), "straight", [53, 104, 153, 204, 251])
    assert len(straights) == 5 and all(u.effector == "r_hand" for u in straights)


def test_locomotion_labels(bandai_dir: Path) -> None:
    assert {u.label for u in propose_units(_clip(bandai_dir, "walk_normal_001"))} == {"walk"}
    assert {u.label for u in propose_units(_clip(bandai_dir, "walk-back_normal_001"))} == {"step_back"}


def test_proposal_written_as_annotations(tmp_path: Path, bandai_dir: Path) -> None:
    c = _clip(bandai_dir, "punch_normal_001")
    units = propose_units(c)
    ann = annotations_from_proposals({c.name: bandai_dir / "dataset-1_punch_normal_001.bvh"}, units)
    out = tmp_path / "proposal.toml"
    write_annotations(ann, out)
    back = read_annotations(out)
    specs = back.clips[0].unit_specs
    assert [(s.label, s.frames, s.key_frame) for s in specs] == [(u.label, (u.start, u.end), u.key_frame) for u in units]
