"""Battle scale (issue 13): the arena in tiles composed independently, merged into one scene; workers; a layer
per tile; bad --workers / --tile / --scheduler are one-line errors that write nothing."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from helpers import (
    assert_no_torso_penetration,
    assert_one_line_error,
    assert_root_speed,
    assert_valid_stage,
    read_stage_motion,
    torso_joints,
)
from pxr import Sdf

from usdinteract import api
from usdinteract.cli import main
from usdinteract.compose.composer import Composer, segment_points
from usdinteract.compose.tiles import compose_tiles, interaction_width, plan_tiles, tile_seed
from usdinteract.errors import UsdInteractError
from usdinteract.patches.tracks import P
from usdinteract.usd.scene_io import write_scene

TILED = dict(characters=24, seconds=6.0, seed=5, arena=(30.0, 14.0), tile=14.0)   # 2 x 1 tiles


def layer_bytes(root: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(root.parent.iterdir()) if p.is_file()}


@pytest.fixture(scope="module")
def lane(builtin_patches, builtin_tracks) -> float:
    return interaction_width(builtin_patches, builtin_tracks)


@pytest.fixture(scope="session")
def tiled(tmp_path_factory, builtin_connected):
    """TILED composed and written with one worker and with two: (root 1, root 2, scene)."""
    out = tmp_path_factory.mktemp("tiled")
    one = api.compose(builtin_connected, out / "w1" / "SCENE.usda", workers=1, progress=False, **TILED)
    api.compose(builtin_connected, out / "w2" / "SCENE.usda", workers=2, progress=False, **TILED)
    return out / "w1" / "SCENE.usda", out / "w2" / "SCENE.usda", one.scene


def test_the_grid_shares_the_arena_out(lane):
    one = plan_tiles(300, (30.0, 30.0), 7, None, lane)
    assert one.single and one.tiles[0].seed == 7 and one.tiles[0].size == (30.0, 30.0)
    grid = plan_tiles(1003, (100.0, 61.0), 7, 30.0, lane)
    assert (grid.columns, grid.rows) == (3, 2)
    assert sum(t.characters for t in grid.tiles) == 1003
    assert [t.first for t in grid.tiles] == list(np.cumsum([0] + [t.characters for t in grid.tiles[:-1]]))
    areas = np.array([t.size[0] * t.size[1] for t in grid.tiles])
    counts = np.array([t.characters for t in grid.tiles])
    assert np.all(np.abs(counts - 1003 * areas / areas.sum()) < 1.0)    # by sub-arena area
    # neighbours' sub-arenas are a lane apart, the outer ones touch the arena's edges
    a, b = grid.tiles[0], grid.tiles[1]
    assert b.origin[0] - (a.origin[0] + a.size[0]) == pytest.approx(lane)
    assert a.origin == (0.0, 0.0) and grid.tiles[-1].origin[0] + grid.tiles[-1].size[0] == pytest.approx(100.0)
    assert [t.seed for t in grid.tiles] == [tile_seed(7, k) for k in range(6)]
    assert len({t.seed for t in grid.tiles}) == 6
    assert plan_tiles(1003, (100.0, 61.0), 7, 30.0, lane) == grid
    with pytest.raises(ValueError, match="--tile 6: smaller than one interaction"):
        plan_tiles(100, (100.0, 100.0), 0, 6.0, lane)


def test_tiles_merge_into_one_scene_and_nothing_crosses_a_lane(builtin_lib, builtin_patches, builtin_table,
                                                               builtin_tracks, lane):
    grid = plan_tiles(40, (40.0, 16.0), 3, 16.0, lane)
    assert len(grid.tiles) == 2
    scene = compose_tiles(builtin_lib, builtin_patches, builtin_table, grid, seconds=6.0, seed=3,
                          tracks=builtin_tracks, workers=1)
    names = [c.name for c in scene.characters]
    assert len(set(names)) == len(names) == 40 and names == sorted(names)
    assert {n for e in scene.events for n in e.characters} <= set(names)
    assert [e.start for e in scene.events] == sorted(e.start for e in scene.events)
    assert scene.arena == (40.0, 16.0) and scene.seed == 3
    assert [len(t["characters"]) for t in scene.meta["tiles"]] == [20, 20]
    # tile 1 is the composer's own scene on its sub-arena with its seed, moved over
    t = grid.tiles[1]
    alone = Composer(builtin_lib, builtin_patches, builtin_table, characters=t.characters, seconds=6.0,
                     arena=t.size, seed=t.seed, tracks=builtin_tracks).run()
    mine = [c for c in scene.characters if c.name in scene.meta["tiles"][1]["characters"]]
    assert len(mine) == len(alone.characters) and len(alone.events) > 5
    for a, b in zip(alone.characters, mine, strict=True):
        assert [(s.unit, s.start, s.x + t.origin[0], s.z, s.yaw) for s in a.segments] == \
               [(s.unit, s.start, s.x, s.z, s.yaw) for s in b.segments]
    # every body point stays within half a lane of its tile's sub-arena: nothing reaches across a lane
    worst = 0.0
    for tile, meta in zip(grid.tiles, scene.meta["tiles"], strict=True):
        lo, hi = np.array(tile.origin), np.array(tile.origin) + np.array(tile.size)
        for c in (c for c in scene.characters if c.name in meta["characters"]):
            pts = segment_points(builtin_tracks, c, scene.frames)[..., [0, 2]].reshape(-1, 2)
            pts = pts[~np.isnan(pts[:, 0])]
            worst = max(worst, float(np.max(np.maximum(lo - pts, pts - hi))))
    assert 0.0 < worst < lane / 2, (worst, lane)


def test_one_tile_is_todays_composition(tmp_path, builtin_connected):
    from usdinteract.usd.connectivity_io import read_current_connectivity
    from usdinteract.usd.library_io import read_library
    from usdinteract.usd.patches_io import read_patches

    kw = dict(characters=12, seconds=4.0, seed=1)
    res = api.compose(builtin_connected, tmp_path / "api" / "SCENE.usda", progress=False, **kw)
    lib = read_library(builtin_connected)
    scene = Composer(lib, read_patches(builtin_connected), read_current_connectivity(builtin_connected), **kw).run()
    write_scene(scene, lib, tmp_path / "direct" / "SCENE.usda", library_path=builtin_connected)
    assert "tiles" not in res.scene.meta
    assert layer_bytes(tmp_path / "api" / "SCENE.usda") == layer_bytes(tmp_path / "direct" / "SCENE.usda")
    assert sorted(layer_bytes(tmp_path / "api" / "SCENE.usda")) == [
        "SCENE.usda", "SCENE_anim.usdc", "SCENE_character.usda", "SCENE_events.usda", "SCENE_layout.usda",
        "SCENE_units.usdc", "SCENE_units_manifest.usda"]


def test_two_workers_write_the_same_bytes_as_one(tiled):
    one, two, _scene = tiled
    a, b = layer_bytes(one), layer_bytes(two)
    assert a == b
    assert {"SCENE_anim_t00.usdc", "SCENE_anim_t01.usdc", "SCENE_units_t00.usdc", "SCENE_units_t01.usdc"} <= set(a)
    assert "SCENE_anim.usdc" not in a


def test_a_tiled_scene_is_a_valid_stage_with_a_layer_per_tile(tiled, builtin_lib):
    root, _two, scene = tiled
    layer = Sdf.Layer.FindOrOpen(str(root))
    assert list(layer.subLayerPaths) == ["./SCENE_events.usda", "./SCENE_layout.usda", "./SCENE_anim_t00.usdc",
                                         "./SCENE_anim_t01.usdc"]
    anim = Sdf.Layer.FindOrOpen(str(root.with_name("SCENE_anim_t01.usdc")))
    held = {p.name for p in anim.GetPrimAtPath("/Scene/Animations").nameChildren}
    assert held == set(scene.meta["tiles"][1]["characters"])
    assert_valid_stage(root)
    m = read_stage_motion(root, *torso_joints(builtin_lib))
    assert len(m.chars) == 24
    assert_no_torso_penetration(m)
    assert_root_speed(m)
    info = api.info(root)
    assert info["characters"] == 24 and info["events"] == len(scene.events)


def test_a_tiled_scene_packages_with_every_tile(tiled, tmp_path):
    root, _two, _scene = tiled
    rep = api.package(root, tmp_path / "SCENE.usdz")
    inside = set(rep.files.values())
    assert {"SCENE_anim_t00.usdc", "SCENE_anim_t01.usdc", "SCENE_units_t01.usdc"} <= {Path(p).name for p in inside}
    assert_valid_stage(rep.output)


@pytest.mark.parametrize("args,needle", [
    (["--workers", "0"], "--workers must be a whole number of at least 1, got 0"),
    (["--tile", "6", "--arena", "40,40"], "--tile 6: smaller than one interaction"),
    (["--tile", "-2"], "--tile must be a positive size"),
    (["--scheduler", "tcp://127.0.0.1:9"], "--scheduler tcp://127.0.0.1:9: cannot reach a Dask scheduler"),
])
def test_bad_executor_options_are_one_line_errors_that_write_nothing(tmp_path, builtin_connected, args, needle):
    out = tmp_path / "out"
    res = CliRunner().invoke(main, ["compose", str(builtin_connected), "-o", str(out / "SCENE.usda"),
                                    "--characters", "10", "--seconds", "2", *args])
    assert_one_line_error(res, needle)
    assert not out.exists() or not any(out.iterdir())


def test_api_refuses_a_bad_tile_before_reading(tmp_path):
    with pytest.raises(UsdInteractError, match="--tile"):
        api.compose(tmp_path / "missing.usda", tmp_path / "S.usda", tile=float("nan"))


def test_root_points_of_a_tiled_scene_are_in_the_arena(tiled, builtin_tracks):
    _one, _two, scene = tiled
    w, d = scene.arena
    for c in scene.characters:
        root = segment_points(builtin_tracks, c, scene.frames)[:, P["root"]]
        root = root[~np.isnan(root[:, 0])]
        assert np.all((root[:, 0] > -1.0) & (root[:, 0] < w + 1.0) & (root[:, 2] > -1.0) & (root[:, 2] < d + 1.0))


def test_a_tiled_scene_previews(tiled, tmp_path):
    root, _two, _scene = tiled
    out = api.preview(root, tmp_path / "pv", frames=(0, 1), size=(320, 180), sheet=True, workers=1, progress=False)
    names = {p.name for p in out}
    assert "sheet.png" in names and sum(n.startswith("frame_") for n in names) == 2, names
    assert all(p.stat().st_size > 1000 for p in out)


def test_a_tiled_scene_plays_in_blender(tiled, tmp_path):
    from bpy_run import blender_python, round_trip
    from test_blender import assert_plays_in_blender, skel_roots

    py, why = blender_python()
    if py is None:
        pytest.skip(why)
    root, _two, _scene = tiled
    assert_plays_in_blender(round_trip(root, tmp_path), skel_roots(root))


@pytest.mark.parametrize("kw", [{**TILED, "seconds": 2.0}, dict(characters=12, seconds=2.0)],
                         ids=["tiled-arena", "small-arena"])
def test_hero_mode_composes_one_arena(tmp_path, builtin_connected, kw):
    res = api.compose(builtin_connected, tmp_path / "SCENE.usda", hero=True, progress=False, **kw)
    assert "tiles" not in res.scene.meta and "hero" in {c.name for c in res.scene.characters}
    assert (tmp_path / "SCENE_anim.usdc").exists() and not list(tmp_path.glob("SCENE_anim_t*"))


def test_rewriting_a_scene_drops_the_other_layout_s_layers(tmp_path, builtin_connected):
    root = tmp_path / "SCENE.usda"
    api.compose(builtin_connected, root, workers=1, progress=False, **{**TILED, "seconds": 2.0})
    assert {p.name for p in tmp_path.glob("SCENE_anim*")} == {"SCENE_anim_t00.usdc", "SCENE_anim_t01.usdc"}
    api.compose(builtin_connected, root, characters=8, seconds=2.0, progress=False)
    assert {p.name for p in tmp_path.glob("SCENE_anim*")} == {"SCENE_anim.usdc"}
    assert not list(tmp_path.glob("SCENE_units_*t0*"))
    api.compose(builtin_connected, root, workers=1, progress=False, **{**TILED, "seconds": 2.0})
    assert not (tmp_path / "SCENE_anim.usdc").exists() and not (tmp_path / "SCENE_units.usdc").exists()
    assert_valid_stage(root)


def test_a_tiled_scene_retargets_with_its_tiles_clips(tiled, tmp_path, builtin_lib):
    """``retarget`` reads a tiled scene's playback from every tile's clip asset: one shared clip per tile and
    asset, the joints where the baked form puts them."""
    from retarget_assets import studio_skeleton, write_asset

    from usdinteract.usd.retarget_io import stage_role_paths

    root = tiled[0]
    source = next(iter(builtin_lib.clips.values())).skeleton
    asset = write_asset(tmp_path / "a.usda", studio_skeleton(source, "unreal", 1.1), root="/A")
    clips = api.retarget(root, tmp_path / "clips" / "SCENE.usda", character=[str(asset)])
    baked = api.retarget(root, tmp_path / "baked" / "SCENE.usda", character=[str(asset)], height_range=(1.0, 1.0))
    tiles = len(list(Path(root).parent.glob("SCENE_units_t*.usdc")))
    assert tiles >= 2 and clips.report.reuse and not baked.report.reuse
    units = Sdf.Layer.FindOrOpen(str(tmp_path / "clips" / "SCENE_units.usdc"))
    assert len(units.GetPrimAtPath("/Units").nameChildren) == tiles
    a = stage_role_paths(tmp_path / "clips" / "SCENE.usda", ("hips", "r_hand"))
    b = stage_role_paths(tmp_path / "baked" / "SCENE.usda", ("hips", "r_hand"))
    assert sorted(a) == sorted(b) and max(float(np.abs(a[n][0] - b[n][0]).max()) for n in a) < 0.005
