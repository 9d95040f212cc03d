"""The junction blends computed in chunks of blend frames (playback.BLEND_CHUNK) are the whole-array
computation to the bit: every chunk size gives the same runs, pieces and jumps left as one chunk of all."""

from __future__ import annotations

import pytest

from usdinteract.actions.build import library_from_builtin
from usdinteract.compose import playback
from usdinteract.compose.playback import plan_playback
from usdinteract.compose.scene import Scene, SceneCharacter, Segment


@pytest.fixture(scope="module")
def lib():
    return library_from_builtin()


def _plan_key(plan) -> list:
    out = []
    for tl in plan.timelines:
        for r in tl.runs:
            out.append((r.name, r.offset, r.blend, r.feet, r.rotations.dtype.str, r.rotations.tobytes(),
                        r.translations.dtype.str, r.translations.tobytes(),
                        None if r.plants is None else r.plants.tobytes(),
                        None if r.source is None else r.source.tobytes()))
    for c in plan.characters:
        out.append([(p.start, p.frame, p.count, p.until, p.yaw, p.translation.tobytes()) for p in c.pieces])
        out.append((c.jumps, c.jumps_blended))
    return out


@pytest.mark.parametrize("plant_feet", [False, True])
def test_blend_chunks_are_one_chunk(lib, monkeypatch, plant_feet):
    chars = [SceneCharacter(f"c{i}", [Segment("builtin_idle", 0, 0.3 * i, 0.0, 0.1 * i),
                                      Segment("builtin_walk", 20 + i, 0.3 * i + 0.2, 0.1, 0.5),
                                      Segment("builtin_jab", 45 + 2 * i, 0.3 * i - 0.1, 0.2, 0.2),
                                      Segment("builtin_idle", 80 + i, 0.3 * i, 0.3, 0.4)]) for i in range(5)]
    scene = Scene(fps=lib.fps, frames=120, characters=chars, events=[])
    keys = []
    for chunk in (10**12, 1, 97, 1000, playback.BLEND_CHUNK):
        monkeypatch.setattr(playback, "BLEND_CHUNK", chunk)
        keys.append(_plan_key(plan_playback(scene, lib, plant_feet=plant_feet)))
    assert sum(1 for k in keys[0] if isinstance(k, tuple) and len(k) == 10 and k[2]) >= 5   # blend runs made
    for k in keys[1:]:
        assert k == keys[0]
