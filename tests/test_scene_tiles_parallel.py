"""A tiled scene's write (issue 13): the whole-scene layers that need no tile built beside the tiles' workers,
the layout finished from their results; the same bytes as one process, errors of either side one-line and
nothing written."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from pxr import Sdf

from usdinteract import api
from usdinteract.errors import UsdInteractError
from usdinteract.usd import names as N
from usdinteract.usd.library_io import read_library
from usdinteract.usd.scene_io import write_scene
from usdinteract.usd.scene_layers import LayoutDraft, PlacedCharacter, author_placement

TILED = dict(characters=16, seconds=3.0, seed=3, arena=(30.0, 14.0), tile=14.0)   # 2 x 1 tiles


def layer_bytes(root: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(root.parent.iterdir()) if p.is_file()}


@pytest.fixture(scope="module")
def composed(tmp_path_factory, builtin_connected):
    """TILED composed (one worker): (its scene, the library, the library stage)."""
    out = tmp_path_factory.mktemp("tiles_parallel")
    res = api.compose(builtin_connected, out / "SCENE.usda", workers=1, progress=False, **TILED)
    assert len(res.scene.meta["tiles"]) == 2 and res.scene.events
    return res.scene, read_library(builtin_connected), builtin_connected


@pytest.mark.parametrize("kw", [dict(reuse=False), dict(instanceable=True)])
def test_two_workers_write_each_form_as_one_process(composed, tmp_path, kw):
    scene, lib, stage = composed
    for w in (1, 2):
        write_scene(scene, lib, tmp_path / f"w{w}" / "SCENE.usda", library_path=stage, workers=w, **kw)
    one, two = layer_bytes(tmp_path / "w1" / "SCENE.usda"), layer_bytes(tmp_path / "w2" / "SCENE.usda")
    assert one == two
    assert {"SCENE.usda", "SCENE_events.usda", "SCENE_layout.usda", "SCENE_character.usda",
            "SCENE_anim_t00.usdc", "SCENE_anim_t01.usdc"} <= set(one)


def test_the_events_and_layout_specs_are_what_the_readers_expect(composed, tmp_path):
    scene, lib, stage = composed
    root = tmp_path / "SCENE.usda"
    write_scene(scene, lib, root, library_path=stage, workers=2)
    events = Sdf.Layer.FindOrOpen(str(root.with_name("SCENE_events.usda")))
    prims = list(events.GetPrimAtPath(N.EVENTS).nameChildren)
    assert len(prims) == len(scene.events)
    for e, spec in zip(scene.events, prims, strict=True):
        assert spec.specifier == Sdf.SpecifierDef and spec.typeName == "UsdInteractInteractionEvent"
        chars = spec.relationships[N.EVENT_CHARACTERS]
        assert not chars.custom
        assert [p.name for p in chars.targetPathList.explicitItems] == list(e.characters)
        assert str(spec.relationships[N.EVENT_PATCH].targetPathList.explicitItems[0]).startswith(
            f"{N.LIBRARY_REF}/Patches/")
        start, end = spec.attributes[N.START_TIME], spec.attributes[N.END_TIME]
        assert (start.default, end.default) == (float(e.start), float(e.end))
        assert start.variability == Sdf.VariabilityVarying and not start.custom
        name, join = spec.attributes[N.PATCH_NAME], spec.attributes[N.JOIN]
        assert (name.default, join.default) == (e.patch, e.join)
        assert name.custom and name.variability == Sdf.VariabilityUniform and join.custom
    layout = Sdf.Layer.FindOrOpen(str(root.with_name("SCENE_layout.usda")))
    chars = [p.name for p in layout.GetPrimAtPath(N.CHARACTERS).nameChildren]
    assert chars == [n for t in scene.meta["tiles"] for n in t["characters"]]   # tile by tile
    first = layout.GetPrimAtPath(f"{N.CHARACTERS}/{chars[0]}")
    assert list(first.GetInfo("apiSchemas").prependedItems) == ["SkelBindingAPI", "GeomModelAPI"]
    assert first.referenceList.prependedItems[0].assetPath == "./SCENE_character.usda"
    assert layout.ListTimeSamplesForPath(first.path.AppendProperty("xformOp:translate"))


def test_an_event_the_library_lacks_fails_the_parallel_write_and_writes_nothing(composed, tmp_path):
    scene, lib, stage = composed
    bad = dataclasses.replace(scene, events=[dataclasses.replace(scene.events[0], patch="no_such_patch"),
                                             *scene.events[1:]])
    root = tmp_path / "out" / "SCENE.usda"
    with pytest.raises(UsdInteractError, match="no_such_patch"):
        write_scene(bad, lib, root, library_path=stage, workers=2)
    assert not root.parent.exists() or not any(root.parent.iterdir())


def _placed(key: str, name: str, keys: int = 3) -> PlacedCharacter:
    times = np.arange(keys, dtype=np.float64) * 10.0
    return PlacedCharacter(key, name, 0, np.array([[-1.0, 0.0, -1.0], [1.0, 2.0, 1.0]]),
                   (times, times * 3.0, np.stack([times, 0.0 * times, -times], axis=1)))


def test_a_layout_draft_finishes_only_with_its_characters_in_its_order(composed):
    scene = composed[0]
    a, b = scene.characters[0].name, scene.characters[1].name
    draft = LayoutDraft(Path("/x/SCENE.usda"), scene, [("ka", a), ("kb", b)], False)
    with pytest.raises(ValueError, match="order"):
        draft.finish([_placed("kb", b), _placed("ka", a)])
    layer = draft.finish([_placed("ka", a), _placed("kb", b)])
    path = Sdf.Path(f"{N.CHARACTERS}/kb.xformOp:rotateY")
    assert layer.ListTimeSamplesForPath(path) == [0.0, 10.0, 20.0]
    assert layer.QueryTimeSample(path, 20.0) == 60.0


def test_placement_of_a_scaled_body_scales_its_offsets_and_checks_lengths():
    layer = Sdf.Layer.CreateAnonymous(".usda")
    spec = Sdf.CreatePrimInLayer(layer, "/A")
    times = np.array([0.0, 5.0])
    author_placement(layer, spec, times, np.array([0.0, 90.0]), np.array([[1.0, 0.0, 2.0], [3.0, 0.0, 4.0]]),
                      scale=1.5)
    t = spec.path.AppendProperty("xformOp:translate")
    assert tuple(layer.QueryTimeSample(t, 5.0)) == (4.5, 0.0, 6.0)
    assert list(spec.attributes["xformOpOrder"].default) == ["xformOp:translate", "xformOp:rotateY",
                                                              "xformOp:scale"]
    with pytest.raises(ValueError, match="placement times"):
        author_placement(layer, Sdf.CreatePrimInLayer(layer, "/B"), times, np.array([0.0]), np.zeros((2, 3)))
