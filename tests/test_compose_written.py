"""A tiled scene composed and written in one run (issue 13: each tile's layers written by the worker pool as soon
as the tile is composed, while the last tiles compose): the same bytes as composing every tile and then writing
the scene; a worker killed while tiles are written ends in the whole scene or a one-line error, never a part."""

from __future__ import annotations

import threading
from pathlib import Path

import pytest
from helpers import kill_pool_once_a_tile_is_written
from test_tiles import TILED, layer_bytes

from usdinteract import api
from usdinteract.compose.tiles import compose_tiles, interaction_width, plan_tiles
from usdinteract.errors import UsdInteractError
from usdinteract.usd.connectivity_io import read_current_connectivity
from usdinteract.usd.library_io import read_library
from usdinteract.usd.patches_io import read_patches
from usdinteract.usd.scene_io import write_scene

KILLED = dict(characters=60, seconds=8.0, seed=2, arena=(30.0, 14.0), tile=14.0)   # 2 x 1 tiles, a longer write


def _compose_then_write(stage: Path, root: Path, kw: dict, **write) -> None:
    """The two-step route: every tile composed and merged (compose_tiles), then the scene written."""
    lib, patches, table = read_library(stage), read_patches(stage), read_current_connectivity(stage)
    from usdinteract.patches.tracks import library_tracks

    grid = plan_tiles(kw["characters"], kw["arena"], kw["seed"], kw["tile"],
                      interaction_width(patches, library_tracks(lib)))
    assert not grid.single
    scene = compose_tiles(lib, patches, table, grid, seconds=kw["seconds"], seed=kw["seed"], workers=1)
    write_scene(scene, lib, root, library_path=stage, **write)


@pytest.mark.parametrize("workers, form", [(1, {}), (2, {}), (2, {"reuse": False})])
def test_one_run_writes_the_bytes_of_compose_then_write(tmp_path, builtin_connected, workers, form):
    one_run, two_steps = tmp_path / "run" / "SCENE.usda", tmp_path / "steps" / "SCENE.usda"   # equally deep
    res = api.compose(builtin_connected, one_run, workers=workers, progress=False, **TILED, **form)
    _compose_then_write(builtin_connected, two_steps, TILED, **form)
    got = layer_bytes(one_run)
    assert got == layer_bytes(two_steps)
    assert {"SCENE_anim_t00.usdc", "SCENE_anim_t01.usdc"} <= set(got)
    # each tile's compose and write measured where it ran
    assert sorted(res.tile_compose_seconds) == sorted(res.report.tile_seconds) == ["t00", "t01"]
    assert all(s > 0 for s in [*res.tile_compose_seconds.values(), *res.report.tile_seconds.values()])
    assert res.report.characters == TILED["characters"] == len(res.scene.characters)


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="finds the pool's workers through Linux's /proc")
def test_a_worker_killed_while_tiles_are_written_leaves_no_partial_scene(tmp_path, builtin_connected):
    root = tmp_path / "out" / "SCENE.usda"
    root.parent.mkdir()
    killed: list[int] = []
    stop = threading.Event()
    killer = threading.Thread(target=kill_pool_once_a_tile_is_written, args=(root.parent, killed, stop))
    killer.start()
    try:
        api.compose(builtin_connected, root, workers=2, progress=False, **KILLED)
    except UsdInteractError as err:
        message = str(err)
        assert "\n" not in message and "worker process died" in message and "untouched" in message, message
        assert not list(root.parent.glob("SCENE*")), "a partial scene"
    else:   # every tile was written before the kill landed: then the whole scene is there
        steps = tmp_path / "steps" / "SCENE.usda"
        _compose_then_write(builtin_connected, steps, KILLED)
        assert layer_bytes(root) == layer_bytes(steps)
    finally:
        stop.set()
        killer.join()
    assert killed, "no worker was seen writing a tile"


def test_a_one_tile_grid_is_composed_then_written(tmp_path, builtin_connected):
    """compose_written of a grid of one tile (which the CLI routes to compose then write itself): the scene and
    bytes of the two steps, not an error about the tiles."""
    from usdinteract.api.scene import compose_written
    from usdinteract.patches.tracks import library_tracks

    stage = builtin_connected
    lib, patches, table = read_library(stage), read_patches(stage), read_current_connectivity(stage)
    kw = dict(characters=8, seconds=3.0, seed=1, arena=(10.0, 10.0))
    grid = plan_tiles(kw["characters"], kw["arena"], kw["seed"], None, interaction_width(patches, library_tracks(lib)))
    assert grid.single
    one, two = tmp_path / "one" / "SCENE.usda", tmp_path / "two" / "SCENE.usda"
    res = compose_written(lib, patches, table, grid, one, seconds=kw["seconds"], seed=kw["seed"], workers=2,
                          library_path=stage)
    scene = compose_tiles(lib, patches, table, grid, seconds=kw["seconds"], seed=kw["seed"])
    write_scene(scene, lib, two, library_path=stage)
    assert layer_bytes(one) == layer_bytes(two) and "SCENE_anim.usdc" in layer_bytes(one)
    assert len(res.scene.events) == len(scene.events) > 0 and list(res.tile_compose_seconds) == [grid.tiles[0].name]
