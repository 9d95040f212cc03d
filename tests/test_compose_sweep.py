"""No lost runs: every seed x crowd size x mode composes a scene whose every character plays and whose events agree.

The sweep composes 50 seeds x both modes (crowd, hero) with a character count
drawn per run from 2..80 over a short scene, checks each Scene in memory by
the rules the stage validator applies to the written stage (every character
has segments; every event's characters start their patch actor's units at its
frames, until a later event of theirs takes over; every segment labelled with
a patch lies in an event of that patch naming the character), and writes and
``check``s a subset, among them the runs of issue 10 that used to die with
"character ... has no segments".
"""

from __future__ import annotations

import numpy as np
import pytest

from usdinteract import api
from usdinteract.compose.composer import Composer
from usdinteract.compose.scene import Scene
from usdinteract.usd.scene_io import write_scene

SEEDS = 50
CHUNKS = 10              # xdist spreads the chunks over its workers
SWEEP_SECONDS = 2.0
COUNTS = (2, 80)


def pose_breaks(scene: Scene, tracks: dict) -> list[str]:
    """Unit changes between different standard poses (a unit played to its end is followed by one that starts
    in its end pose; one shown for a frame, by one that starts where it does)."""
    out = []
    for c in scene.characters:
        segs = sorted(c.segments, key=lambda s: s.start)
        for a, b in zip(segs, segs[1:], strict=False):
            ta, tb = tracks[a.unit], tracks[b.unit]
            shown = min(a.count if a.count is not None else ta.frames - a.first, b.start - a.start)
            if a.first + shown >= ta.frames:
                want = ta.end_pose
            elif a.first + shown == 1:
                want = ta.start_pose
            else:
                continue          # cut mid-unit (a spatial join carries it on with the same unit)
            if tb.start_pose != want:
                out.append(f"{c.name}: {a.unit} ({want}) then {b.unit} ({tb.start_pose}) at frame {b.start}")
                break
    return out


def scene_problems(scene: Scene, patches: dict, tracks: dict) -> list[str]:
    """What the stage validator would report about ``scene`` once written (events against segments)."""
    out = [f"{c.name}: no segments" for c in scene.characters if not c.segments]
    out += pose_breaks(scene, tracks)
    by = {c.name: c for c in scene.characters}
    windows: dict[str, list[tuple[int, int, str, int]]] = {}
    for k, e in enumerate(scene.events):
        for n in e.characters:
            windows.setdefault(n, []).append((e.start, e.end, e.patch, k))
    for k, e in enumerate(scene.events):
        for actor, n in zip(patches[e.patch].actors, e.characters, strict=True):
            played = {(s.unit, s.start) for s in by[n].segments}
            for unit, st in zip(actor.units, actor.start_times, strict=True):
                f = e.start + int(round(st * scene.fps))
                if f > scene.frames - 1 or (unit, f) in played:
                    continue
                if any(w[3] != k and e.start <= w[0] <= f for w in windows[n]):
                    break    # a later event of this character takes it over
                out.append(f"{e.patch}: {n} should start {unit} at frame {f}")
                break
    for c in scene.characters:
        lost = [s for s in c.segments if s.patch and not any(
            w[2] == s.patch and w[0] <= s.start <= w[1] for w in windows.get(c.name, []))]
        if lost:
            out.append(f"{c.name}: segment {lost[0].unit} at {lost[0].start} outside every event of {lost[0].patch}")
    return out


def _runs(chunk: int) -> list[tuple[int, int, bool]]:
    per = SEEDS // CHUNKS
    out = []
    for seed in range(chunk * per, (chunk + 1) * per):
        rng = np.random.default_rng(10_000 + seed)
        for hero in (False, True):
            out.append((seed, int(rng.integers(COUNTS[0], COUNTS[1] + 1)), hero))
    return out


@pytest.mark.parametrize("chunk", range(CHUNKS))
def test_every_run_composes_a_valid_scene(chunk, builtin_lib, builtin_patches, builtin_table, builtin_tracks):
    by_name = {p.name: p for p in builtin_patches}
    for seed, n, hero in _runs(chunk):
        scene = Composer(builtin_lib, builtin_patches, builtin_table, characters=n, seconds=SWEEP_SECONDS,
                         seed=seed, hero=hero, tracks=builtin_tracks).run()
        assert len(scene.characters) <= n
        problems = scene_problems(scene, by_name, builtin_tracks)
        assert not problems, (seed, n, hero, problems[:5])


def test_the_sweep_covers_the_sizes():
    runs = [r for c in range(CHUNKS) for r in _runs(c)]
    counts = [n for _, n, _ in runs]
    assert len(runs) == 2 * SEEDS and min(counts) <= 10 and max(counts) >= 70


# the runs of issue 10 that used to stop with "character 'char_0032' has no segments", and a few more
WRITTEN = [(41, 20.0, 0, False), (4, 5.0, 0, False), (4, 6.0, 0, False), (4, 9.0, 0, False), (4, 16.0, 0, False),
           (23, 6.0, 3, True), (2, 3.0, 1, True)]


@pytest.mark.parametrize("n,seconds,seed,hero", WRITTEN)
def test_written_runs_pass_check(n, seconds, seed, hero, builtin_lib, builtin_patches, builtin_table,
                                 builtin_tracks, builtin_connected, tmp_path):
    scene = Composer(builtin_lib, builtin_patches, builtin_table, characters=n, seconds=seconds, seed=seed,
                     hero=hero, tracks=builtin_tracks).run()
    assert len(scene.characters) == n
    rep = write_scene(scene, builtin_lib, tmp_path / "SCENE.usda", library_path=builtin_connected)
    issues = api.check(rep.root)
    assert not [i for i in issues if i.is_error], api.format_issues(issues)


def test_a_character_that_never_moves_idles_in_place(builtin_lib, builtin_patches, builtin_table,
                                                       builtin_tracks):
    """Characters left without a partner play the idle unit where they stand (whole loops, collision-free),
    or hold their pose when less than a loop is left."""
    loop = builtin_tracks["builtin_idle"].frames - 1
    lonely, idled = [], 0
    for n, seconds in ((4, 5.0), (3, 8.0)):
        scene = Composer(builtin_lib, builtin_patches, builtin_table, characters=n, seconds=seconds, seed=0,
                         tracks=builtin_tracks).run()
        for c in scene.characters:
            if all(s.patch is None for s in c.segments):
                lonely.append(c.name)
                units = {builtin_tracks[s.unit].label for s in c.segments}
                assert units <= {"idle", "walk", "turn_left", "turn_right", "sidestep", "step_back"}, units
                last = max(c.segments, key=lambda s: s.start)
                assert last.start + last.count >= scene.frames - 1 - loop
                idled += "idle" in units
    assert lonely and idled
