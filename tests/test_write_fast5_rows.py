"""A planted timeline's arrays as one view of its runs' rows (planted_runs stores the feet runs in one pair of
arrays, UnitsTimeline.store_runs lays the runs before them out in front): the same values to the bit as the
concatenation UnitsTimeline.arrays made before (kept here), the same plan as without the layout; and the
writer's time samples authored from doubles, the same layer bytes as from the float copy it made before
(scene_layers._author_samples' former body kept here)."""

from __future__ import annotations

from collections import deque
from itertools import repeat

import numpy as np
import pytest
from pxr import Sdf, Vt

from usdinteract.actions.build import library_from_builtin
from usdinteract.compose.playback import plan_playback
from usdinteract.compose.playback_data import UnitRun, UnitsTimeline
from usdinteract.compose.scene import Scene, SceneCharacter, Segment
from usdinteract.motion.skeleton import Skeleton
from usdinteract.usd import scene_layers as SL
from usdinteract.usd.stage import attr, define_prim


@pytest.fixture(scope="module")
def lib():
    return library_from_builtin()


def _concatenated(tl: UnitsTimeline) -> tuple[np.ndarray, np.ndarray]:
    """UnitsTimeline.arrays before: the runs concatenated."""
    return (np.concatenate([r.rotations for r in tl.runs]),
            np.concatenate([r.translations for r in tl.runs]))


def _scene(lib, n: int = 6, frames: int = 150) -> Scene:
    chars = [SceneCharacter(f"c{i}", [Segment("builtin_idle", 0, 0.3 * i, 0.0, 0.1 * i),
                                      Segment("builtin_walk", 20 + i, 0.3 * i + 0.2, 0.1, 0.5),
                                      Segment("builtin_jab", 45 + 2 * i, 0.3 * i - 0.1, 0.2, 0.2),
                                      Segment("builtin_walk", 70 + 3 * i, 0.3 * i + 0.4, 0.2, 1.2),
                                      Segment("builtin_idle", 110 + i, 0.3 * i, 0.3, 0.4)]) for i in range(n)]
    return Scene(fps=lib.fps, frames=frames, characters=chars, events=[])


def _plan_key(plan) -> list:
    out = []
    for tl in plan.timelines:
        rot, tr = _concatenated(tl)
        out.append((tl.length, rot.tobytes(), tr.tobytes()))
        for r in tl.runs:
            out.append((r.name, r.offset, r.blend, r.feet, r.rotations.dtype.str, r.rotations.tobytes(),
                        r.translations.tobytes(), None if r.plants is None else r.plants.tobytes(),
                        None if r.source is None else r.source.tobytes()))
    for c in plan.characters:
        out.append([(p.start, p.frame, p.count, p.until, p.yaw, p.translation.tobytes()) for p in c.pieces])
        out.append((c.jumps, c.jumps_blended))
    return out


@pytest.mark.parametrize("group", [None, 150, 300])
def test_planted_arrays_are_a_view_of_the_concatenation(lib, monkeypatch, group):
    from usdinteract.compose import planted_runs

    if group is not None:   # several groups of characters: each group's rows after the one before
        monkeypatch.setattr(planted_runs, "PLANT_GROUP", group)
    scene = _scene(lib)
    plan = plan_playback(scene, lib)
    assert plan.feet_count > 0
    for tl in plan.timelines:
        rot, tr = tl.arrays()
        want = _concatenated(tl)
        assert rot.base is not None and rot.base is tl.runs[-1].rotations.base    # a view of the runs' rows
        assert not rot.flags.writeable and not tr.flags.writeable
        assert rot.dtype == want[0].dtype and rot.shape == want[0].shape and tr.shape == want[1].shape
        assert rot.tobytes() == want[0].tobytes() and tr.tobytes() == want[1].tobytes()
    # the same plan as with every run in arrays of its own (no layout: arrays() concatenates)
    monkeypatch.setattr(UnitsTimeline, "store_runs", lambda self, rows, end: False)
    other = plan_playback(scene, lib)
    for tl in other.timelines:
        assert tl.arrays()[0].flags.writeable          # concatenated
    assert _plan_key(other) == _plan_key(plan)


def test_frames_past_the_reserved_room_get_arrays_of_their_own(lib, monkeypatch):
    from usdinteract.compose import planted_runs

    scene = _scene(lib)
    want = _plan_key(plan_playback(scene, lib))
    monkeypatch.setattr(planted_runs, "PLANT_GROUP", 150)          # a group per character
    monkeypatch.setattr(planted_runs, "STORE_BYTES", 1)            # room for the timeline's own frames only
    plan = plan_playback(scene, lib)
    assert plan.timelines[0].arrays()[0].flags.writeable           # concatenated
    assert _plan_key(plan) == want


def _timeline(runs: list[tuple[int, int]], joints: int = 3, seed: int = 0) -> UnitsTimeline:
    sk = Skeleton(joint_names=[f"j{k}" for k in range(joints)], parents=np.array([-1] + list(range(joints - 1))),
                  offsets=np.zeros((joints, 3)))
    tl = UnitsTimeline(sk)
    rng = np.random.default_rng(seed)
    for k, (n, _) in enumerate(runs):
        tl.add(UnitRun(f"r{k}", rng.normal(size=(n, joints, 4)), rng.normal(size=(n, joints, 3)), blend=k > 0))
    return tl


def test_store_runs_lays_out_in_front_and_keeps_runs_in_place():
    tl = _timeline([(5, 0), (7, 0), (3, 0)])
    want = _concatenated(tl)
    rows = (np.full((40, 3, 4), np.nan), np.full((40, 3, 3), np.nan))
    # the last run already in its rows (as planted_runs leaves its runs), the others copied in before it
    end = 30
    rows[0][27:30], rows[1][27:30] = tl.runs[2].rotations, tl.runs[2].translations
    tl.runs[2].rotations, tl.runs[2].translations = rows[0][27:30], rows[1][27:30]
    assert tl.store_runs(rows, end)
    rot, tr = tl.arrays()
    assert rot.base is rows[0] and tr.base is rows[1]
    assert rot.tobytes() == want[0].tobytes() and tr.tobytes() == want[1].tobytes()
    assert np.isnan(rows[0][:15]).all() and np.isnan(rows[0][30:]).all()   # nothing else written


def test_store_runs_refuses_what_does_not_fit_or_is_out_of_place():
    tl = _timeline([(5, 0), (7, 0)])
    want = _concatenated(tl)
    rows = (np.zeros((20, 3, 4)), np.zeros((20, 3, 3)))
    assert not tl.store_runs(rows, 10)         # 12 frames before row 10
    assert not tl.store_runs(rows, 21)         # past the rows
    # a run in the rows but not at its place: nothing changes, arrays() concatenates
    tl.runs[1].rotations = rows[0][0:7]
    rows[0][0:7] = want[0][5:]
    assert not tl.store_runs(rows, 15)
    rot, tr = tl.arrays()
    assert rot.flags.writeable and rot.tobytes() == want[0].tobytes() and tr.tobytes() == want[1].tobytes()


def test_arrays_of_runs_not_consecutive_are_concatenated():
    tl = _timeline([(4, 0), (6, 0), (2, 0)])
    big = (np.arange(30 * 12, dtype=np.float64).reshape(30, 3, 4).copy(),
           np.arange(30 * 9, dtype=np.float64).reshape(30, 3, 3).copy())
    # rows of one array but a gap between the runs, or out of order: the concatenation
    for at in ([(0, 4), (5, 11), (11, 13)], [(6, 10), (0, 6), (10, 12)]):
        for r, (a, b) in zip(tl.runs, at, strict=True):
            r.rotations, r.translations = big[0][a:b], big[1][a:b]
        rot, tr = tl.arrays()
        want = _concatenated(tl)
        assert rot.flags.writeable and rot.tobytes() == want[0].tobytes() and tr.tobytes() == want[1].tobytes()
    # consecutive from row 3 on: a view
    for r, (a, b) in zip(tl.runs, [(3, 7), (7, 13), (13, 15)], strict=True):
        r.rotations, r.translations = big[0][a:b], big[1][a:b]
    rot, tr = tl.arrays()
    assert not rot.flags.writeable and rot.tobytes() == big[0][3:15].tobytes() and tr.tobytes() == big[1][3:15].tobytes()


def _author_samples_before(layer, spec, rot, tr, start=0):
    """scene_layers._author_samples before: the frames copied to floats first."""
    t_spec = attr(spec, "translations", SL.VT.Float3Array)
    r_spec = attr(spec, "rotations", SL.VT.QuatfArray)
    trans = np.ascontiguousarray(tr, dtype=np.float32)
    rots = np.ascontiguousarray(rot, dtype=np.float32)
    n = rot.shape[0]
    times = np.arange(start, start + n, dtype=np.float64).tolist()
    for path, values in ((t_spec.path, map(Vt.Vec3fArray.FromNumpy, trans)),
                         (r_spec.path, map(Vt.QuatfArray.FromNumpy, rots))):
        deque(map(layer.SetTimeSample, repeat(path, n), times, values), maxlen=0)


def _edge_values(rng, n: int) -> np.ndarray:
    parts = [rng.normal(size=n), rng.normal(size=n) * 1e-40, rng.normal(size=n) * 1e38, rng.normal(size=n) * 3.5e38,
             rng.uniform(-1, 1, n) * 1e-45, np.resize([0.0, -0.0, np.inf, -np.inf, 1e-320, -1e-320,
                                                       3.4028235677973366e38, 3.4028235e38, 1.4e-45, 7e-46], n)]
    v = np.concatenate(parts)
    return v[rng.permutation(len(v))]


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("kind", ["doubles", "floats", "strided", "view", "ints", "empty"])
def test_samples_from_doubles_are_the_float_copy(tmp_path, seed, kind):
    rng = np.random.default_rng(seed)
    n, joints = 300, 5
    rot = _edge_values(rng, n * joints * 4 // 6 + 1)[: n * joints * 4].reshape(n, joints, 4)
    tr = _edge_values(rng, n * joints * 3 // 6 + 1)[: n * joints * 3].reshape(n, joints, 3)
    if kind == "floats":
        with np.errstate(over="ignore"):
            rot, tr = rot.astype(np.float32), tr.astype(np.float32)
    elif kind == "strided":
        rot, tr = np.repeat(rot, 2, axis=0)[::2], np.repeat(tr, 2, axis=1)[:, ::2]
    elif kind == "view":
        rot.flags.writeable = False
    elif kind == "ints":
        rot, tr = (np.clip(rot, -1e6, 1e6) * 1000).astype(np.int64), (np.clip(tr, -1e6, 1e6) * 1000).astype(np.int32)
    elif kind == "empty":
        rot, tr = rot[:0], tr[:0]
    files = []
    for k, author in enumerate((_author_samples_before, SL._author_samples)):
        layer = Sdf.Layer.CreateAnonymous(".usdc")
        with Sdf.ChangeBlock():
            spec = define_prim(layer, "/A", "SkelAnimation")
            with np.errstate(over="ignore"):
                author(layer, spec, rot, tr, start=3)
        path = tmp_path / f"a{k}.usdc"
        assert layer.Export(str(path))
        files.append(path.read_bytes())
    assert files[0] == files[1]
