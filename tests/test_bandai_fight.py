"""A real-mocap fight crowd: the completed Bandai library with examples/bandai/fight.toml composes scenes
where characters who struck close in again (interaction share), with no torso penetration.

Reduced sampling (three fight patterns, coarse ranges): the whole fight.toml is `make demo-bandai`'s.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from helpers import (
    ROOT,
    assert_no_torso_penetration,
    assert_valid_stage,
    read_stage_motion,
    torso_joints,
)
from pxr import Usd

from usdinteract.actions.skating import skating_counts
from usdinteract.compose.composer import compose
from usdinteract.compose.playback import bake_character, plan_playback
from usdinteract.connect.build import build_connectivity
from usdinteract.motion.fk import forward_kinematics
from usdinteract.motion.plants import foot_sides
from usdinteract.patches import generate_patches, read_patterns
from usdinteract.patches.tracks import library_tracks
from usdinteract.usd.connectivity_io import write_connectivity
from usdinteract.usd.library_io import write_library
from usdinteract.usd.patches_io import write_patches
from usdinteract.usd.scene_io import write_scene
from usdinteract.usd.scene_quality import SKATING_RATIO, scene_skating

FIGHT = ROOT / "examples" / "bandai" / "fight.toml"
# how often a scene's feet slide depends on which units it plays (a step that drags its toes skates in the
# source too): these three give about the unit mix of make demo-bandai's whole fight.toml
PATTERNS = ("jab_step_back", "walk_in_jab", "straight_step_back")
COARSE = {"r": (-0.3, 0.3, 3), "theta1": (-0.35, 0.35, 3), "theta2": (-0.35, 0.35, 3), "delay": (-0.3, 0.3, 3)}


def _synth_share(scene, lib) -> float:
    syn = tot = 0
    for c in scene.characters:
        for k, s in enumerate(c.segments):
            end = c.segments[k + 1].start if k + 1 < len(c.segments) else scene.frames
            n = max(0, end - s.start)
            tot += n
            syn += n if s.unit in lib.synthesized else 0
    return syn / max(tot, 1)


@pytest.fixture(scope="module")
def fight(bandai_lib, tmp_path_factory):
    lib = bandai_lib
    pats = [dataclasses.replace(p, ranges=dict(COARSE), r_absolute=False, top_k=2)
            for p in read_patterns(FIGHT, set(lib.labels())) if p.name in PATTERNS]
    assert len(pats) == len(PATTERNS)
    patches = generate_patches(lib, pats, workers=1, progress=False)
    table = build_connectivity(lib, patches, progress=False)
    folder = tmp_path_factory.mktemp("bandai-fight")
    lib_path = folder / "LIB.usda"
    write_library(lib, lib_path)
    write_patches(lib_path, lib, patches)
    write_connectivity(lib_path, table)
    return lib, patches, table, lib_path, library_tracks(lib)


def test_fight_patterns_read_against_the_library(bandai_lib):
    pats = read_patterns(FIGHT, set(bandai_lib.labels()))
    assert len(pats) >= 6


def test_fight_crowd_interacts(fight, tmp_path):
    lib, patches, table, lib_path, tracks = fight
    shares = []
    for seed in (0, 1):
        scene = compose(lib, patches, table, characters=10, seconds=10.0, arena=(6.0, 6.0), seed=seed,
                        tracks=tracks)
        shares.append(scene.interaction_share())
        print(f"bandai fight seed {seed}: {len(scene.events)} events, share {shares[-1]:.1%}, "
              f"synthesised share of time {_synth_share(scene, lib):.1%}")
    # without completion this library gives 6-9 %; with completion and partner switching 84-92 % here
    assert min(shares) >= 0.5
    rep = write_scene(scene, lib, tmp_path / "scene" / "SCENE.usda", library_path=lib_path)
    assert_valid_stage(rep.root)
    m = read_stage_motion(rep.root, *torso_joints(lib))
    print(f"min torso distance {assert_no_torso_penetration(m):.3f} m")
    # planted feet (compose.footplants): the scene's feet slide no more often than the mocap's own, read back
    sk = scene_skating(Usd.Stage.Open(str(rep.root)))
    print(f"skating {sk.scene_share:.1%} of {sk.scene[1]} contact frames, library {sk.library_share:.1%}, "
          f"ratio {sk.ratio:.2f}")
    assert sk.scene[1] > 1000 and sk.ratio <= SKATING_RATIO
    # and what composition adds (blends, placement changes, held poses) is not what makes them slide: against
    # the same units played as placed, without blends, the scene skates no more often
    plan = plan_playback(scene, lib)
    played, source = np.zeros(2), np.zeros(2)
    for c in plan.characters:
        tl = plan.timelines[c.timeline]
        feet = list(foot_sides(tl.skeleton).values())
        for out, unblended in ((played, False), (source, True)):
            rot, tr = bake_character(c, tl, plan.frames, unblended=unblended)
            out += skating_counts(forward_kinematics(tl.skeleton, rot, tr)[1], lib.fps, feet)
    print(f"as played {played[0] / played[1]:.1%}, the units unblended {source[0] / source[1]:.1%}")
    assert played[0] / played[1] <= SKATING_RATIO * source[0] / source[1]


def test_fight_crowd_changes_partners(fight):
    """Real-mocap pairs end each patch standing ready for another (a step back, a walk in), so without the
    composer's repeat term (settings.repeat_weight) every pair re-formed for the whole scene: 1.0 distinct
    opponents per character in 20 x 30 s. Now long duels give way to new partners, still mostly fighting."""
    from usdinteract.compose.settings import DEFAULT_SETTINGS

    lib, patches, table, _lib_path, tracks = fight

    def crowd(seed: int, **kw):
        scene = compose(lib, patches, table, characters=20, seconds=30.0, seed=seed, tracks=tracks, **kw)
        opp = [len(v) for v in scene.opponents().values() if v]
        return float(np.mean(opp)), scene.interaction_share(), scene

    for seed in (0, 1):
        opponents, share, scene = crowd(seed)
        locked, locked_share, _ = crowd(seed, settings=dataclasses.replace(DEFAULT_SETTINGS, repeat_weight=0.0))
        print(f"bandai seed {seed}: {opponents:.2f} opponents, share {share:.1%}; without the repeat term "
              f"{locked:.2f}, {locked_share:.1%}")
        assert opponents >= 2.0 and locked < 1.5
        assert share >= 0.6
        pairs = {tuple(sorted(e.characters)) for e in scene.events}
        assert len(pairs) >= 15          # 20 characters: more pairs than the 10 duels of a locked crowd


def test_fight_crowd_on_studio_rigs(fight, tmp_path):
    """The real actor's fight composed onto two studio rigs built from its own skeleton (Mixamo names, 0.95x with
    1.1x legs, Z up in centimetres; Unreal names 1.1x) with heights 0.92-1.08: a valid stage of value clips per
    asset, no torso overlap between the resized bodies, feet that slide no more often than the mocap's own, and
    walks as long as each character's legs."""
    from retarget_assets import studio_skeleton, write_asset

    from usdinteract import api
    from usdinteract.ground import TORSO_RADIUS, segment_distance
    from usdinteract.usd.retarget_io import stage_role_paths

    lib, _patches, _table, lib_path, tracks = fight
    source = next(iter(lib.clips.values())).skeleton
    a = write_asset(tmp_path / "assets" / "mixa.usda", studio_skeleton(source, "mixamo", 0.95, legs=1.1), z_up=True,
                    meters_per_unit=0.01, root="/Mixa")
    b = write_asset(tmp_path / "assets" / "unr.usda", studio_skeleton(source, "unreal", 1.1), root="/Unr")
    out = tmp_path / "cast" / "SCENE.usda"
    res = api.compose(lib_path, out, characters=10, seconds=10.0, arena=(6.0, 6.0), seed=0, progress=False,
                      character=[str(a), str(b)], height_range=(0.92, 1.08))
    assert_valid_stage(out)
    assert res.retarget.report.reuse and sorted(res.retarget.report.per_asset.values()) == [5, 5]
    assert res.scene.interaction_share() >= 0.5
    paths = stage_role_paths(out, ("hips", "neck"))
    names = sorted(paths)
    worst = min(float((segment_distance(paths[p][0][both, 0], paths[p][0][both, 1], paths[q][0][both, 0],
                                        paths[q][0][both, 1]) - TORSO_RADIUS * (paths[p][2] + paths[q][2])).min())
                for i, p in enumerate(names) for q in names[i + 1:]
                if (both := paths[p][1] & paths[q][1]).any())
    assert worst >= -1e-4, worst
    sk = scene_skating(Usd.Stage.Open(str(out)))
    assert sk.scene[1] > 1000 and sk.ratio <= SKATING_RATIO, sk
    by = {c.name: c for c in res.scene.characters}
    assert len({round(c.stride, 6) for c in res.scene.characters}) == 10      # every body its own legs
    ratios = []
    for ch in res.scene.characters:
        segs = sorted(ch.segments, key=lambda s: s.start)
        for s, t in zip(segs, segs[1:], strict=False):
            tr = tracks[s.unit]
            if tr.label == "walk" and not s.patch and not t.patch and s.first == 0 and \
                    t.start == s.start + tr.frames - 1:
                ratios.append(float(np.hypot(t.x - s.x, t.z - s.z)) / float(np.hypot(*tr.end[:2])) / by[ch.name].stride)
    assert ratios and np.allclose(ratios, 1.0, atol=1e-6)
