"""Longer legs, longer strides: characters of other sizes travel by their own legs, composed and written."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import SMALL_SCENE
from pxr import Usd, UsdGeom

from usdinteract.compose.composer import compose, segment_points
from usdinteract.compose.locomotion import Locomotion
from usdinteract.compose.spatial import BodyScales
from usdinteract.patches.tracks import P
from usdinteract.usd.retarget_io import stage_role_paths
from usdinteract.usd.scene_io import write_scene

LEGS = 1.2
WALK_SCENE = {**SMALL_SCENE, "seconds": 8.0}


def chained_walks(scene, tracks) -> list[tuple[str, int, int, float, float]]:
    """Walk units a character plays whole on its way somewhere, the next unit (a walk, turn or step) starting at its
    last frame: (character, start frame,
    end frame, the library unit's ground travel, the ground distance between the two units' placements) in m."""
    out = []
    for ch in scene.characters:
        segs = sorted(ch.segments, key=lambda s: s.start)
        for a, b in zip(segs, segs[1:], strict=False):
            tr = tracks[a.unit]
            whole = a.first == 0 and (a.count is None or a.count == tr.frames)
            walked_on = a.patch is None and b.patch is None and tracks[b.unit].kind == tr.kind
            if tr.label == "walk" and whole and walked_on and b.start == a.start + tr.frames - 1:
                out.append((ch.name, a.start, b.start, float(np.hypot(tr.end[0], tr.end[1])),
                            float(np.hypot(b.x - a.x, b.z - a.z))))
    return out


@pytest.fixture(scope="module")
def long_legged(builtin_lib, builtin_patches, builtin_table, builtin_tracks):
    """A crowd of bodies 1.2x the library skeleton's, composed knowing it."""
    return compose(builtin_lib, builtin_patches, builtin_table, tracks=builtin_tracks, **WALK_SCENE,
                   body_scale=BodyScales.uniform(LEGS, LEGS, LEGS))


def test_chained_units_step_by_the_legs(builtin_tracks):
    """A chain of walks for 1.2x legs is the library's chain scaled 1.2x about its start on the ground; turns,
    frames and the planner's moves follow."""
    loco = Locomotion(builtin_tracks, 30.0)
    pose = next(iter(loco.moves))
    names = [loco.moves[pose].names[0]] * 3
    start = np.array([1.0, 2.0, 0.4])
    r1, t1, p1 = loco.chain_points(names, start)
    r2, t2, p2 = loco.chain_points(names, start, stride=LEGS)
    assert r1.shape == r2.shape and np.allclose(r1[:, 2], r2[:, 2])
    assert np.allclose(r2[:, :2], start[:2] + LEGS * (r1[:, :2] - start[:2]))
    assert np.allclose(t2[..., 1], t1[..., 1])          # torso points go with the root, heights as they were
    assert np.allclose(t2[..., 0] - r2[:, None, 0], t1[..., 0] - r1[:, None, 0], atol=1e-5)
    assert [p[1] for p in p1] == [p[1] for p in p2]
    moves, longer = loco.moves_for(pose), loco.moves_for(pose, LEGS)
    assert np.allclose(longer.dx, LEGS * moves.dx) and np.allclose(longer.dh, moves.dh)
    assert longer.fastest == pytest.approx(LEGS * moves.fastest) and longer.frames is moves.frames
    assert loco.moves_for(pose, 1.0) is moves and loco.moves_for(pose, LEGS) is longer


def test_composed_walks_are_longer_for_longer_legs(long_legged, builtin_lib, builtin_patches, builtin_table,
                                                    builtin_tracks):
    """Every whole walk unit a 1.2x character plays takes it 1.2x as far as the library's unit; characters know
    their stride, and the library-sized crowd is unchanged (stride 1)."""
    walks = chained_walks(long_legged, builtin_tracks)
    assert len(walks) >= 3
    assert np.allclose([placed / lib for *_, lib, placed in walks], LEGS, rtol=1e-6)
    assert {c.stride for c in long_legged.characters} == {LEGS}
    plain = compose(builtin_lib, builtin_patches, builtin_table, tracks=builtin_tracks, **WALK_SCENE)
    assert {c.stride for c in plain.characters} == {1.0}
    lib_walks = chained_walks(plain, builtin_tracks)
    assert lib_walks and np.allclose([placed / lib for *_, lib, placed in lib_walks], 1.0, rtol=1e-6)


def test_written_stage_scales_the_body_and_its_strides(tmp_path, long_legged, builtin_lib, builtin_tracks):
    """The plain stage of that crowd shows the library body 1.2x (a uniform scale on each SkelRoot, value clips
    still shared): hips 1.2x as high, walks 1.2x as long, read back through UsdSkel."""
    out = tmp_path / "SCENE.usda"
    write_scene(long_legged, builtin_lib, out)
    stage = Usd.Stage.Open(str(out))
    prim = stage.GetPrimAtPath("/Scene/Characters").GetChildren()[0]
    ops = UsdGeom.Xformable(prim).GetOrderedXformOps()
    assert [op.GetOpName() for op in ops][-1] == "xformOp:scale"
    assert tuple(ops[-1].Get()) == pytest.approx((LEGS,) * 3)
    paths = stage_role_paths(out, ("hips",))
    by = {c.name: c for c in long_legged.characters}
    lib_hips = float(np.median([t.points[0, P["hips"], 1] for t in builtin_tracks.values() if t.label == "walk"]))
    walks = chained_walks(long_legged, builtin_tracks)
    for n, a, b, _lib, _ in walks:
        # the stage plays what the composer placed (blends and all), the body 1.2x the library's
        pts = segment_points(builtin_tracks, by[n], long_legged.frames)[[a, b], P["hips"]]
        assert np.abs(paths[n][0][[a, b], 0] - pts).max() < 0.03, (n, a, b)
    ratios = [float(np.hypot(*(paths[n][0][b, 0, [0, 2]] - paths[n][0][a, 0, [0, 2]]))) / lib
              for n, a, b, lib, _ in walks]
    assert np.median(ratios) == pytest.approx(LEGS, rel=0.03), ratios
    heights = [float(paths[n][0][a, 0, 1]) for n, a, *_ in walks]
    assert np.median(heights) == pytest.approx(LEGS * lib_hips, rel=0.05)

