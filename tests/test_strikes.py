"""Hits that land (issue 11): a hit reaction plays only where the blow reaches the struck bone.

Measured from the written stages: the attacking joint at the attack's key frame against the struck
region's bones (head and neck for hit_head; any bone but the head otherwise; the built-in knockdown's
annotated struck joint is the head). Each measure is cross-checked against pxr's UsdSkel read directly.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from helpers import BUILTIN_PATTERNS_FILE, ROOT, segment_distance, skel_joint_roles, skel_world_positions
from pxr import Gf, Usd

from usdinteract.patches.search import MISS_BAND, enumerate_paths, evaluate_pair
from usdinteract.patches.strikes import BLEND_SLACK, HIT_REACH, LAND_DISTANCE, LAND_SHARE, is_hit
from usdinteract.usd.strikes import landing_share, stage_strikes
from usdinteract.usd.validate import check_stage

HIT_PATTERNS = ("jab_hit_head", "straight_hit_head", "low_kick_hit_body", "high_kick_hit_body", "high_kick_hit_head",
                "straight_knockdown", "high_kick_knockdown", "turn_and_strike", "exchange", "body_then_head")


def _pxr_distance(stage: Usd.Stage, strike) -> float:
    """The same blow measured with pxr alone: effector joint to the struck region's bones of the partner."""
    t = int(strike.time)
    att = stage.GetPrimAtPath(strike.attacker)
    dfd = stage.GetPrimAtPath(strike.defender)
    names_a, roles_a = skel_joint_roles(att)
    names_d, roles_d = skel_joint_roles(dfd)
    unit = next(p for p in stage.Traverse() if p.GetTypeName() == "UsdInteractActionUnit"
                and p.GetAttribute("usdinteract:name").Get() == strike.attack)
    eff = unit.GetAttribute("effector").Get()
    j = roles_a[eff] if eff in roles_a else names_a.index(eff)
    pa = skel_world_positions(stage, att, [t])[0]
    pd = skel_world_positions(stage, dfd, [t])[0]
    skel = next(p for p in Usd.PrimRange(dfd) if p.GetTypeName() == "Skeleton")
    tokens = [str(x) for x in skel.GetAttribute("joints").Get()]
    parents = np.array([tokens.index(x.rsplit("/", 1)[0]) if "/" in x else -1 for x in tokens])
    head, neck = roles_d["head"], roles_d["neck"]
    if strike.region == "head":
        bones = [(neck, head)]   # the built-in head is a leaf: the bone ending at it is the head and neck
    else:
        bones = [(int(parents[k]), k) for k in range(len(parents)) if parents[k] >= 0 and k != head]
    a = np.array([pd[b[0]] for b in bones])
    b = np.array([pd[b[1]] for b in bones])
    p = np.broadcast_to(pa[j], a.shape)
    return float(segment_distance(p, p, a, b).min())


def test_every_builtin_hit_lands_on_the_stage(builtin_patched, builtin_patches):
    strikes = stage_strikes(builtin_patched)
    labels = {s.label for s in strikes}
    assert {"hit_head", "hit_body", "knockdown"} <= labels
    # every hit pattern still gives patches (turn_and_strike through its absolute r range)
    patterns = {p.pattern for p in builtin_patches}
    assert set(HIT_PATTERNS) <= patterns
    assert {s.patch.rsplit("_", 1)[0] for s in strikes} >= set(HIT_PATTERNS)
    worst = max(strikes, key=lambda s: s.distance)
    # the search's constraint, a centimetre inside the measure's 0.15 m for playback's junction blends
    assert worst.distance <= LAND_DISTANCE + 2e-3 < HIT_REACH, worst
    assert landing_share(strikes) == 1.0 and len(strikes) >= 50
    # knockdown takes the blow on the head (the built-in unit's annotated struck joint)
    assert {s.region for s in strikes if s.label == "knockdown"} == {"head"}
    stage = Usd.Stage.Open(str(builtin_patched))
    for s in strikes[::7]:
        assert _pxr_distance(stage, s) == pytest.approx(s.distance, abs=1e-5), s


def test_search_distance_is_never_below_the_stage(builtin_lib, builtin_tracks, builtin_patterns, builtin_patched):
    """The search's bones are a subset of the skeleton's: its landing distance bounds the stage's from above."""
    stage_d = {(s.patch, s.attack, s.time): s.distance for s in stage_strikes(builtin_patched)}
    by_patch: dict[str, list[float]] = {}
    for (patch, _a, _t), d in stage_d.items():
        by_patch.setdefault(patch, []).append(d)
    pats = {p.name: p for p in builtin_patterns}
    from usdinteract.usd.patches_io import read_patches

    checked = 0
    for patch in read_patches(builtin_patched):
        if patch.name not in by_patch or len(patch.actors) != 2:
            continue
        pat = pats[patch.pattern]
        names = {c: tuple(patch.actor(c).units) for c in (1, 2)}
        p1 = next(p for p in enumerate_paths(pat.labels_of(1), builtin_tracks) if p.names == names[1])
        p2 = next(p for p in enumerate_paths(pat.labels_of(2), builtin_tracks) if p.names == names[2])
        grid = ([patch.r], [patch.theta1], [patch.theta2], [round(patch.delay * builtin_lib.fps)])
        cand = evaluate_pair(pat, p1, p2, builtin_lib.fps, grid)
        assert cand.lands[0]
        # the search keeps the worst of the patch's hits; the baked junction blend may move a joint ~1 mm
        assert cand.land_distance[0] >= max(by_patch[patch.name]) - 2e-3, patch.name
        checked += 1
    assert checked >= 20


def test_small_scene_hits_land(small_scene, builtin_connected):
    strikes = stage_strikes(small_scene)
    assert len(strikes) >= 5
    assert landing_share(strikes) >= LAND_SHARE, sorted(s.distance for s in strikes)[-5:]
    # composition keeps each blow where its patch put it, within the slack the search keeps for playback's blends
    in_patch: dict[tuple, list[float]] = {}
    for s in stage_strikes(builtin_connected):
        in_patch.setdefault((s.patch, s.attack, s.reaction), []).append(s.distance)
    for s in strikes:
        ref = in_patch[(s.patch, s.attack, s.reaction)]
        assert min(abs(s.distance - r) for r in ref) <= BLEND_SLACK, s
    issues = check_stage(small_scene)
    assert any(i.validator.endswith("HitsLand") and i.severity == "info" for i in issues)
    assert not any("HitsMiss" in i.message or i.validator.endswith("HitsLand") and i.severity == "warning"
                   for i in issues)


def test_evaded_blows_keep_their_miss_band(builtin_patched, small_scene):
    for root in (builtin_patched, small_scene):
        misses = stage_strikes(root, misses=True)
        d = np.array([s.distance for s in misses])
        assert len(d) >= 3
        # no evaded blow reaches a target joint; nearly all pass within the band's outer edge
        assert d.min() >= MISS_BAND[0] - 0.01, d.min()
        assert np.mean(d <= MISS_BAND[1] + 0.05) >= 0.9, np.sort(d)[-5:]
        assert not any(is_hit(s.label) for s in misses)


def test_check_warns_when_a_partner_is_moved_away(builtin_patched, stage_copy):
    root = stage_copy(builtin_patched)
    before = stage_strikes(root)
    hit_patches = sorted({s.where for s in before})
    moved = hit_patches[: max(2, len(hit_patches) // 6)]
    stage = Usd.Stage.Open(str(root))
    for path in moved:
        xf = stage.GetPrimAtPath(f"{path}/Actor2/Character").GetAttribute("xformOp:translate")
        xf.Set(xf.Get() + Gf.Vec3d(0.6, 0.0, 0.0))
    stage.GetRootLayer().Save()
    after = stage_strikes(root)
    missed = {s.where for s in after if not s.lands}
    assert missed == set(moved)
    assert landing_share(after) < LAND_SHARE
    warn = [i for i in check_stage(root) if i.severity == "warning" and i.validator.endswith("HitsLand")]
    assert len(warn) == 1 and "below 97 %" in warn[0].message
    assert any(p.rsplit("/", 1)[-1] in warn[0].message for p in moved), warn[0].message


def test_patches_build_names_patterns_that_found_fewer(builtin_lib, builtin_patterns):
    from usdinteract.patches.strikes import pattern_shortfalls

    pat = next(p for p in builtin_patterns if p.name == "turn_and_strike")
    # the partner walks in before the blow: started at the straight's reach, no placement lands
    near = dataclasses.replace(pat, ranges={**pat.ranges, "r": (0.55, 1.15, 7)}, r_absolute=True)
    from usdinteract.patches.search import search_pattern

    found = search_pattern(near, {t.name: t for t in _tracks(builtin_lib)}, builtin_lib.fps)
    lines = pattern_shortfalls([near], found)
    assert len(found) < near.top_k and len(lines) == 1
    assert "turn_and_strike" in lines[0] and f"{LAND_DISTANCE:g} m" in lines[0]
    assert BUILTIN_PATTERNS_FILE.name in lines[0]


def _tracks(lib):
    from usdinteract.patches.tracks import library_tracks

    return library_tracks(lib).values()


# --- real mocap ---------------------------------------------------------------------------------
FIGHT = ROOT / "examples" / "bandai" / "fight.toml"
COARSE = {"r": (-0.3, 0.3, 5), "theta1": (-0.35, 0.35, 3), "theta2": (-0.35, 0.35, 3), "delay": (-0.3, 0.3, 5)}


def test_bandai_fight_hits_land(bandai_lib, tmp_path):
    """The fight patterns pair blows with step_back (the data set has no hit reactions); with step_back
    taken as hit_body, the search's landing constraint on the real skeleton holds on the written stage."""
    from usdinteract.actions.library import MotionLibrary
    from usdinteract.patches import generate_patches, read_patterns
    from usdinteract.patches.patterns import Pattern
    from usdinteract.usd.library_io import write_library
    from usdinteract.usd.patches_io import write_patches

    fight = read_patterns(FIGHT, set(bandai_lib.labels()))
    assert not any(is_hit(label) for p in fight for _c, label in p.entries)
    units = [dataclasses.replace(u, label="hit_body") if u.label == "step_back" else u for u in bandai_lib.units]
    lib = MotionLibrary(clips=bandai_lib.clips, units=units, poses=bandai_lib.poses, fps=bandai_lib.fps,
                        name=bandai_lib.name, synthesized=bandai_lib.synthesized)
    pats = [Pattern(f"{p.name}_hit", tuple((c, "hit_body" if lab == "step_back" else lab) for c, lab in p.entries),
                    top_k=2, ranges=dict(COARSE)) for p in fight if p.name in ("jab_step_back", "straight_step_back")]
    patches = generate_patches(lib, pats, workers=1, progress=False)
    assert patches, "no Bandai placement lands a jab or straight within 0.15 m"
    root = tmp_path / "LIB.usda"
    write_library(lib, root)
    write_patches(root, lib, patches)
    strikes = stage_strikes(root)
    assert len(strikes) == len(patches)
    worst = max(strikes, key=lambda s: s.distance)
    print(f"bandai: {len(patches)} patches, hits land {landing_share(strikes):.0%}, worst {worst.distance:.3f} m")
    assert worst.distance <= HIT_REACH, worst
