"""Patterns of three and four characters (issue 10, item 5): parsing and its errors, the search's patches read back
from the written stage (all pairs clear, hits land), their connectivity entries, and a composed scene with
three- and four-character events that passes check without torso penetration."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
from helpers import (
    assert_no_torso_penetration,
    assert_valid_stage,
    copy_stage,
    read_stage_motion,
    segment_distance,
    skel_world_positions,
    torso_joints,
)
from pxr import Usd

from usdinteract import api
from usdinteract.connect import build_connectivity
from usdinteract.connect.logic import GROUP_SPATIAL_CASE, GROUP_TEMPORAL_CASE
from usdinteract.connect.table import NEWCOMER, NO_CHARACTER, SPATIAL, TEMPORAL
from usdinteract.ground import TORSO_RADIUS
from usdinteract.patches import PatternError, read_patterns
from usdinteract.patches.search import search_pattern
from usdinteract.usd.connectivity_io import read_connectivity, write_connectivity
from usdinteract.usd.patches_io import read_patches, write_patches
from usdinteract.usd.strikes import stage_strikes

GROUPS = Path(__file__).resolve().parents[1] / "examples" / "builtin" / "group_patterns.toml"


def _patterns(tmp_path: Path, seq: str, labels=None):
    f = tmp_path / "p.toml"
    f.write_text(f'[[pattern]]\nname = "p"\nsequence = {seq}\n')
    return read_patterns(f, labels), f


def test_three_and_four_character_patterns_parse(tmp_path):
    (three,), _ = _patterns(tmp_path, '[[1, "jab"], [3, "hit_head"], [2, "straight"], [3, "hit_head"]]')
    assert three.characters == (1, 2, 3) and three.labels_of(3) == ["hit_head", "hit_head"]
    (four,), _ = _patterns(tmp_path, '["1:jab", "3:hit_head", "4:straight", "2:avoid"]')
    assert four.characters == (1, 2, 3, 4) and four.labels_of(4) == ["straight"]


@pytest.mark.parametrize("seq,needle,line", [
    ('[[1, "jab"], [5, "hit_head"]]', "entry 2: character must be 1 to 4, got 5", 3),
    ('[[0, "jab"],\n  [2, "hit_head"]]', "entry 1: character must be 1 to 4, got 0", 3),
    ('[[1, "jab"],\n  [3, "hit_head"],\n  [1, "straight"]]', "entry 2: character 3 but character 2 has no entry", 4),
    ('[[1, "jab"], [2, "avoid"],\n  [4, "hit_head"]]', "entry 3: character 4 but character 3 has no entry", 4),
])
def test_bad_characters_name_the_entry(seq, needle, line, tmp_path):
    with pytest.raises(PatternError) as info:
        _patterns(tmp_path, seq)
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith(f"{tmp_path / 'p.toml'}:{line}:") and "pattern 'p'" in msg, msg
    assert needle in msg, msg


@pytest.fixture(scope="module")
def group_patches(builtin_lib, builtin_tracks):
    """The built-in group patterns' patches (two on one, two against two), searched once."""
    pats = read_patterns(GROUPS, set(builtin_lib.labels()))
    return pats, [p for pat in pats for p in search_pattern(pat, builtin_tracks, builtin_lib.fps)]


@pytest.fixture(scope="module")
def group_library(tmp_path_factory, builtin_library, builtin_lib, builtin_patches, builtin_tracks, group_patches):
    """A copy of the built-in library with its 2-character patches and the group ones, connected."""
    root = copy_stage(builtin_library, tmp_path_factory.mktemp("group"))
    patches = list(builtin_patches) + group_patches[1]
    write_patches(root, builtin_lib, patches)
    table = build_connectivity(builtin_lib, patches, progress=False, tracks=builtin_tracks)
    write_connectivity(root, table)
    return root


def test_every_group_pattern_gives_patches_of_its_characters(group_patches):
    pats, found = group_patches
    for pat in pats:
        mine = [p for p in found if p.pattern == pat.name]
        assert mine, pat.name
        assert all(p.characters == len(pat.characters) for p in mine)
        assert all(p.actor(c).initial is not None for p in mine for c in pat.characters[2:])


def test_group_patches_read_back_clear_of_each_other_and_hits_land(group_library, group_patches, builtin_lib):
    back = {p.name: p for p in read_patches(group_library)}
    stage = Usd.Stage.Open(str(group_library))
    hips, neck = torso_joints(builtin_lib)
    names = next(iter(builtin_lib.clips.values())).skeleton.joint_names
    jh, jn = names.index(hips), names.index(neck)
    for p in group_patches[1]:
        q = back[p.name]
        assert q.characters == p.characters and [a.units for a in q.actors] == [a.units for a in p.actors]
        for c in range(3, p.characters + 1):
            assert np.allclose(q.actor(c).initial, p.actor(c).initial, atol=1e-5)
        prim = next(x for x in stage.Traverse() if x.GetName() == p.name and x.GetTypeName())
        pos = [skel_world_positions(stage, prim.GetChild(f"Actor{c}"), range(0, int(round(p.duration * p.fps)) + 1))
               for c in range(1, p.characters + 1)]
        for a, b in itertools.combinations(range(p.characters), 2):
            d = segment_distance(pos[a][:, jh], pos[a][:, jn], pos[b][:, jh], pos[b][:, jn])
            assert d.min() >= 2 * TORSO_RADIUS - 1e-3, (p.name, a + 1, b + 1, float(d.min()))
    strikes = [s for s in stage_strikes(group_library) if s.patch in {p.name for p in group_patches[1]}]
    assert strikes and all(s.lands for s in strikes), [(s.patch, s.distance) for s in strikes if not s.lands]


def test_group_connectivity_entries_pass_the_validator_and_carry_one_character_on(group_library):
    table = read_connectivity(group_library)
    chars = {p.name: p.characters for p in read_patches(group_library)}
    n = np.array([chars[name] for name in table.patches])
    group = (n[table.source] > 2) | (n[table.target] > 2)
    assert table.character_map.shape[1] == 4
    assert np.any(group & (table.kind == TEMPORAL)) and np.any(group & (table.kind == SPATIAL))
    assert np.all(table.case[group & (table.kind == TEMPORAL)] == GROUP_TEMPORAL_CASE)
    assert np.all(table.case[group & (table.kind == SPATIAL)] == GROUP_SPATIAL_CASE)
    for e in np.nonzero(group)[0][:: max(1, int(group.sum()) // 200)]:
        m, nb = table.character_map[e], n[table.target[e]]
        assert np.sum(m[:nb] > 0) == 1 and np.all(m[:nb][m[:nb] <= 0] == NEWCOMER) and np.all(m[nb:] == NO_CHARACTER)
        assert m.max() <= n[table.source[e]]
    # two-character entries keep the seed's maps, padded
    assert np.all(table.character_map[~group, 2:] == NO_CHARACTER)
    assert_valid_stage(group_library)


@pytest.fixture(scope="module")
def group_scene(group_library, tmp_path_factory):
    out = tmp_path_factory.mktemp("group_scene") / "S.usda"
    api.compose(group_library, out, characters=20, seconds=10.0, arena=(7.0, 7.0), seed=1, progress=False)
    return out


def test_composed_scene_with_three_and_four_character_events_passes_check_without_penetration(group_scene, builtin_lib):
    assert_valid_stage(group_scene)
    hips, neck = torso_joints(builtin_lib)
    m = read_stage_motion(group_scene, hips, neck)
    sizes = [len(e[1]) for e in m.events]
    assert {3, 4} <= set(sizes), sizes
    assert_no_torso_penetration(m)


def test_group_temporal_entries_keep_the_others_apart(group_library, builtin_tracks, builtin_lib):
    """The rule itself, re-measured: A's characters that do not carry on (standing at A's end) never touch B's
    newcomers (over B, placed by the entry), for a sample of the temporal entries with a group patch."""
    from usdinteract.connect.geometry import collision_threshold, patch_geometry, transform_xz
    from usdinteract.ground import segment_distance as capsule_distance

    table = read_connectivity(group_library)
    patches = {p.name: p for p in read_patches(group_library)}
    g = patch_geometry([patches[n] for n in table.patches], builtin_tracks, builtin_lib.fps)
    n = g.n_chars
    rows = np.nonzero(((n[table.source] > 2) | (n[table.target] > 2)) & (table.kind == TEMPORAL))[0]
    assert rows.size
    thr = collision_threshold()
    for e in rows[:: max(1, rows.size // 150)]:
        a, b, m = int(table.source[e]), int(table.target[e]), table.character_map[e]
        carried = int(np.argmax(m > 0))
        last = g.offset[a] + g.n_frames[a] - 1
        qb_all = g.torso[g.offset[b]:g.offset[b] + g.n_frames[b]]
        for i in range(n[a]):
            if i == m[carried] - 1:
                continue
            qa = g.torso[last, i]
            for j in range(n[b]):
                if j == carried:
                    continue
                qb = qb_all[:, j]
                x, z = transform_xz(qb[..., 0], qb[..., 2], table.placement[e])
                qb = np.stack([x, qb[..., 1], z], axis=-1)
                d = capsule_distance(qa[0], qa[1], qb[:, 0], qb[:, 1])
                assert d.min() >= thr - 1e-4, (table.patches[a], table.patches[b], i + 1, j + 1, float(d.min()))
