"""plan_playback with Python's cycle collector paused: the same plan to the bit as planned with it running,
and the collector left as it was (enabled or not, also when planning raises)."""

from __future__ import annotations

import gc

import pytest

from usdinteract.actions.build import library_from_builtin
from usdinteract.compose import playback
from usdinteract.compose.playback import plan_playback
from usdinteract.compose.scene import Scene, SceneCharacter, Segment
from usdinteract.errors import UsdInteractError


@pytest.fixture(scope="module")
def lib():
    return library_from_builtin()


def _scene(lib) -> Scene:
    chars = [SceneCharacter(f"c{i}", [Segment("builtin_idle", 0, 0.3 * i, 0.0, 0.1 * i),
                                      Segment("builtin_walk", 20 + i, 0.3 * i + 0.2, 0.1, 0.5),
                                      Segment("builtin_jab", 45 + 2 * i, 0.3 * i - 0.1, 0.2, 0.2)]) for i in range(4)]
    return Scene(fps=lib.fps, frames=90, characters=chars, events=[])


def _key(plan) -> list:
    out = []
    for tl in plan.timelines:
        rot, tr = tl.arrays()
        out.append((rot.tobytes(), tr.tobytes(), [(r.name, r.offset, r.blend, r.feet) for r in tl.runs]))
    out += [[(p.start, p.frame, p.count, p.until, p.yaw, p.translation.tobytes()) for p in c.pieces]
            for c in plan.characters]
    return out


def test_the_same_plan_with_the_collector_running(lib, monkeypatch):
    scene = _scene(lib)
    seen = []
    monkeypatch.setattr(playback, "_gc_paused", lambda: _running(seen))
    running = plan_playback(scene, lib)
    assert seen == [True]
    monkeypatch.undo()
    assert _key(plan_playback(scene, lib)) == _key(running)


class _running:
    def __init__(self, seen):
        self.seen = seen

    def __enter__(self):
        self.seen.append(gc.isenabled())

    def __exit__(self, *exc):
        return False


@pytest.mark.parametrize("enabled", [True, False])
def test_the_collector_is_left_as_it_was(lib, enabled):
    was = gc.isenabled()
    try:
        gc.enable() if enabled else gc.disable()
        seen = []
        orig = playback._plan_playback

        def spy(*a, **k):
            seen.append(gc.isenabled())
            return orig(*a, **k)

        playback._plan_playback = spy
        try:
            plan_playback(_scene(lib), lib)
            bad = Scene(fps=lib.fps, frames=90, characters=[SceneCharacter("x", [Segment("no_such_unit", 0, 0, 0, 0)])],
                        events=[])
            with pytest.raises(UsdInteractError):
                plan_playback(bad, lib)
        finally:
            playback._plan_playback = orig
        assert seen == [False, False]          # paused while planning
        assert gc.isenabled() is enabled       # as it was, after a plan and after a failure
    finally:
        gc.enable() if was else gc.disable()
