"""The crowd's controls of issue 10: arrivals, departures, elimination (crowd and hero), in the composer, the
written stage (visibility, the events layer's presence times, check) and ``info``; bad values are one-line errors
naming the option, and the library is left untouched."""

from __future__ import annotations

import pytest
from click.testing import CliRunner
from helpers import assert_one_line_error
from pxr import Sdf, Usd, UsdGeom

from usdinteract import api
from usdinteract.actions.unit import LOCOMOTION_LABELS
from usdinteract.cli import main
from usdinteract.compose.composer import Composer
from usdinteract.errors import UsdInteractError
from usdinteract.usd.names import ENTRY_TIME, EXIT_TIME
from usdinteract.usd.scene_io import write_scene
from usdinteract.usd.validate import check_stage, format_issues


@pytest.fixture(scope="module")
def comings(builtin_lib, builtin_patches, builtin_table, builtin_tracks):
    """30 characters x 20 s with arrivals, departures, elimination (removed after 2 s)."""
    return Composer(builtin_lib, builtin_patches, builtin_table, characters=30, seconds=20.0, seed=2,
                    tracks=builtin_tracks, arrivals=0.3, departures=0.4, eliminate=1.0, remove_after=2.0).run()


def test_departing_characters_walk_off_the_arena_and_are_gone(comings, builtin_tracks):
    scene = comings
    w, d = scene.arena
    gone = [c for c in scene.characters if c.exit is not None and c.eliminated is None]
    assert len(gone) >= 3
    for c in gone:
        last = max(c.segments, key=lambda s: s.start)
        assert builtin_tracks[last.unit].label in LOCOMOTION_LABELS and last.patch is None
        end = last.start + last.count - 1
        assert end == c.exit
        assert any(e for e in scene.events if c.name in e.characters), "it leaves once a fight is over"
        assert all(e.end <= c.exit for e in scene.events if c.name in e.characters)
    # the last walk ends off the arena
    from usdinteract.compose.composer import segment_points
    from usdinteract.patches.tracks import P

    for c in gone:
        x, _, z = segment_points(builtin_tracks, c, scene.frames)[c.exit, P["root"]]
        assert not (0.0 <= x <= w and 0.0 <= z <= d), (c.name, x, z)


def test_arrivals_share(builtin_lib, builtin_patches, builtin_table, builtin_tracks):
    kw = dict(characters=20, seconds=4.0, seed=0, tracks=builtin_tracks)
    none = Composer(builtin_lib, builtin_patches, builtin_table, arrivals=0.0, **kw).run()
    half = Composer(builtin_lib, builtin_patches, builtin_table, arrivals=0.5, **kw).run()
    assert all(c.enter == 0 for c in none.characters)
    assert sum(c.enter > 0 for c in half.characters) >= 10


def test_eliminated_characters_stay_down_then_are_removed(comings, builtin_tracks):
    scene = comings
    down = [c for c in scene.characters if c.eliminated is not None]
    assert down
    for c in down:
        # lying from the end of a knockdown on: nothing more is played, no event starts
        assert max(s.start for s in c.segments) < c.eliminated
        assert all(e.start <= c.eliminated for e in scene.events if c.name in e.characters)
        last = max(c.segments, key=lambda s: s.start)
        assert builtin_tracks[last.unit].end_pose != builtin_tracks[last.unit].start_pose
        if c.exit is not None:
            assert c.exit == c.eliminated + 60     # removed after 2 s
    assert scene.meta["controls"]["eliminate"] == 1.0


def test_written_comings_and_goings(comings, builtin_lib, builtin_connected, tmp_path):
    scene = comings
    rep = write_scene(scene, builtin_lib, tmp_path / "SCENE.usda", library_path=builtin_connected)
    issues = check_stage(rep.root)
    assert not [i for i in issues if i.is_error], format_issues(issues)
    stage = Usd.Stage.Open(str(rep.root))
    for c in scene.characters:
        prim = stage.GetPrimAtPath(f"/Scene/Characters/{c.name}")
        vis = UsdGeom.Imageable(prim)
        if c.exit is not None:
            assert vis.ComputeVisibility(c.exit) == UsdGeom.Tokens.inherited
            assert vis.ComputeVisibility(c.exit + 1) == UsdGeom.Tokens.invisible
            assert prim.GetAttribute(EXIT_TIME).Get() == c.exit
        if c.enter > 0:
            assert prim.GetAttribute(ENTRY_TIME).Get() == c.enter
    info = api.info(rep.root)
    moves = scene.comings_and_goings()
    assert set(info["arrivals"]) == set(moves["arrivals"]) and len(info["arrivals"]) >= 5
    assert set(info["departures"]) == set(moves["departures"]) and info["departures"]
    assert set(info["eliminations"]) == set(moves["eliminations"])
    assert all(v["removed"] is None or v["removed"] > v["down"] for v in info["eliminations"].values())
    opp = scene.opponents()
    assert info["opponents_per_character"] == {n: len(v) for n, v in opp.items()}
    assert info["distinct_opponents_mean"] > 1.0
    assert sum(info["events_by_join"].values()) == len(scene.events)
    # the check notices presence times that disagree with visibility
    events = Sdf.Layer.FindOrOpen(str(tmp_path / "SCENE_events.usda"))
    who = next(iter(moves["departures"]))
    events.GetPrimAtPath(f"/Scene/Characters/{who}").attributes[EXIT_TIME].default = 3.0
    events.Save()
    bad = [i for i in check_stage(rep.root) if i.is_error]
    assert bad and all("PresenceTimes" in i.validator or "exitTime" in i.message for i in bad), format_issues(bad)


def test_hero_defeated_challengers_leave(builtin_lib, builtin_patches, builtin_table, builtin_tracks):
    scene = Composer(builtin_lib, builtin_patches, builtin_table, characters=16, seconds=30.0, arena=(10.0, 10.0),
                     seed=1, tracks=builtin_tracks, hero=True, eliminate=1.0).run()
    beaten = {c.name for c in scene.characters if c.eliminated is not None}
    by_hero = {n for e in scene.events if "hero" in e.characters for n in e.characters if n != "hero"}
    assert beaten and "hero" not in beaten
    assert len(by_hero) >= 5, by_hero          # new challengers take the defeated ones' places


def test_controls_in_the_api_and_cli_alike(builtin_connected, tmp_path):
    lib_files = {p: p.read_bytes() for p in builtin_connected.parent.iterdir() if p.is_file()}
    out = tmp_path / "S.usda"
    for kw, option in (({"arrivals": 1.5}, "--arrivals"), ({"departures": -1.0}, "--departures"),
                       ({"switching": 2.0}, "--switching"), ({"eliminate": -0.1}, "--eliminate"),
                       ({"remove_after": -1.0}, "--remove-after"), ({"density": 0.0}, "--density")):
        with pytest.raises(UsdInteractError, match=option):
            api.compose(builtin_connected, out, characters=4, seconds=1.0, progress=False, **kw)
    runner = CliRunner()
    for args, option in ((["--arrivals", "1.5"], "--arrivals"), (["--departures", "-1"], "--departures")):
        res = runner.invoke(main, ["compose", str(builtin_connected), "-o", str(out), "--characters", "4",
                                   "--seconds", "1", *args])
        assert_one_line_error(res, option)
    assert not out.exists()
    assert {p: p.read_bytes() for p in builtin_connected.parent.iterdir() if p.is_file()} == lib_files
    res = runner.invoke(main, ["compose", str(builtin_connected), "-o", str(out), "--characters", "12",
                               "--seconds", "6", "--arrivals", "0.5", "--departures", "0.3", "--switching", "0.8",
                               "--eliminate", "--remove-after", "1", "--density", "0.3"])
    assert res.exit_code == 0, res.output
    info = runner.invoke(main, ["info", str(out)])
    assert info.exit_code == 0 and "distinct opponents per character" in info.stdout
    for word in ("arrivals:", "departures:", "eliminations:"):
        assert word in info.stdout


@pytest.mark.parametrize("seq,needle", [('[[1, "jab"], [5, "hit_head"]]', "entry 2"),
                                         ('[[0, "jab"], [2, "hit_head"]]', "entry 1"),
                                         ('[[1, "jab"], [3, "hit_head"]]', "entry 2")])
def test_pattern_errors_name_the_entry(seq, needle, tmp_path, builtin_connected, stage_copy):
    lib = stage_copy(builtin_connected)
    before = {p: p.read_bytes() for p in lib.parent.iterdir() if p.is_file()}
    bad = tmp_path / "bad.toml"
    bad.write_text(f'[[pattern]]\nname = "p"\nsequence = {seq}\n')
    res = CliRunner().invoke(main, ["patches", "build", str(lib), "--patterns", str(bad), "--workers", "1"])
    assert_one_line_error(res, "pattern 'p'", needle, str(bad))
    assert {p: p.read_bytes() for p in lib.parent.iterdir() if p.is_file()} == before


def test_composer_rejects_out_of_range_controls(builtin_lib, builtin_patches, builtin_table, builtin_tracks):
    with pytest.raises(ValueError, match="arrivals"):
        Composer(builtin_lib, builtin_patches, builtin_table, characters=4, seconds=1.0, arrivals=1.5,
                 tracks=builtin_tracks)
