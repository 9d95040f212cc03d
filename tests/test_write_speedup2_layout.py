"""A tiled write's layout authored tile by tile as the tiles are written (LayoutDraft.add, TiledWrite.lay_out, run_tasks'
``arrived``): the same layer bytes as all at once, whatever order the tiles come in."""

from __future__ import annotations

import threading
from pathlib import Path

import pytest

from usdinteract import api
from usdinteract.compose.playback import skeleton_key
from usdinteract.compose.scene import Scene
from usdinteract.executors import run_tasks
from usdinteract.usd.library_io import read_library
from usdinteract.usd.scene_layers import LayoutDraft, _character_layer
from usdinteract.usd.scene_tiles import TiledWrite, scene_tiles, tile_order, write_tile

TILED = dict(characters=16, seconds=3.0, seed=3, arena=(30.0, 14.0), tile=14.0)   # 2 x 1 tiles


@pytest.fixture(scope="module")
def written(tmp_path_factory, builtin_connected):
    """TILED composed, and each tile's write (in a throwaway folder): (scene, tiles, key_of, order, results)."""
    out = tmp_path_factory.mktemp("layout_by_tile")
    scene = api.compose(builtin_connected, out / "c" / "SCENE.usda", workers=1, progress=False, **TILED).scene
    lib = read_library(builtin_connected)
    tiles = scene_tiles(scene)
    assert tiles is not None and len(tiles) == 2
    key_of, order = tile_order(scene, tiles)
    by_name = {c.name: c for c in scene.characters}
    (out / "w").mkdir()
    with TiledWrite(out / "w" / "SCENE.usda", [t for t, _ in tiles], True, None, 6, 0.01, False, True, 0.0) as tw:
        results = [write_tile(tw.task(t, Scene(scene.fps, scene.frames, [by_name[n] for n in who], [], scene.arena,
                                                scene.seed, scene.library), [key_of[n] for n in who]), lib)
                   for t, who in tiles]
    return scene, tiles, key_of, order, results


def _layers(scene, tiles, order, results, arrivals: list[int], tmp: Path) -> dict[str, bytes]:
    """The layout and character layers' text, the tiles' results handed to ``lay_out`` in ``arrivals`` order."""
    tw = TiledWrite(tmp / "SCENE.usda", [t for t, _ in tiles], True, None, 6, 0.01, False, True, 0.0)
    draft = LayoutDraft(tw.root, scene, order, False)
    got: list = [None] * len(results)
    for k in arrivals:
        got[k] = results[k]
        tw.lay_out(draft, got)
    layout = draft.finish().ExportToString()
    return {"layout": layout, "character": _character_layer(tw.root, scene, tw.skeletons).ExportToString()}


def test_the_layout_by_tile_is_the_layout_at_once_in_any_order(written, tmp_path):
    scene, tiles, _, order, results = written
    at_once = LayoutDraft(tmp_path / "SCENE.usda", scene, order, False)
    placed = []
    skeletons, asset_of = [], {}
    for w in results:
        local = []
        for sk in w.skeletons:
            local.append(asset_of.setdefault(skeleton_key(sk), len(skeletons)))
            if local[-1] == len(skeletons):
                skeletons.append(sk)
        placed += [type(p)(p.key, p.name, local[p.asset], p.extent, p.placement, p.scale) for p in w.placed]
    expected = at_once.finish(placed).ExportToString()
    for arrivals in ([0, 1], [1, 0]):
        got = _layers(scene, tiles, order, results, arrivals, tmp_path)
        assert got["layout"] == expected
    assert _layers(scene, tiles, order, results, [1, 0], tmp_path) == _layers(scene, tiles, order, results, [0, 1],
                                                                               tmp_path)


def test_a_draft_added_to_in_pieces_checks_each_piece_and_the_whole(written, tmp_path):
    scene, _, _, order, results = written
    draft = LayoutDraft(tmp_path / "SCENE.usda", scene, order, False)
    first = results[0].placed
    with pytest.raises(ValueError, match="order"):
        draft.add(results[1].placed)          # not the next characters
    draft.add(first)
    with pytest.raises(ValueError, match="order"):
        draft.finish()                        # the second tile's characters are missing
    assert draft.finish(results[1].placed) is draft.layer


def square(task: int, shared: int) -> int:
    return task * task + shared


@pytest.mark.parametrize("workers", [1, 2])
def test_arrived_sees_every_result_once_on_the_calling_thread(workers):
    seen: list[tuple[int, int, int]] = []
    out = run_tasks(square, list(range(7)), 1, workers=workers, here=True, start_method="fork",
                    arrived=lambda i, r: seen.append((i, r, threading.get_ident())))
    assert out == [i * i + 1 for i in range(7)]
    assert sorted((i, r) for i, r, _ in seen) == [(i, i * i + 1) for i in range(7)]
    assert {t for _, _, t in seen} == {threading.get_ident()}


def test_arrived_needs_here():
    with pytest.raises(ValueError, match="arrived"):
        run_tasks(square, [0, 1], 0, workers=2, arrived=lambda i, r: None)
