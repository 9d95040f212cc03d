"""The composer knows each character's body: torso capsules and patch distances sized to the assets."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import SMALL_SCENE
from retarget_assets import studio_skeleton, write_asset

from usdinteract import api
from usdinteract.compose.composer import compose
from usdinteract.compose.prepared import prepare_patch, sized_patch
from usdinteract.compose.spatial import BodyScales, any_contact, torso_discs
from usdinteract.ground import TORSO_RADIUS, segment_distance
from usdinteract.retarget.strikes import SegmentKey, patch_space, to_patch_space
from usdinteract.usd.retarget_io import stage_role_paths
from usdinteract.usd.strikes import landing_share, stage_strikes

BIG = 1.25   # an asset this much larger than the library skeleton: library-sized patches let its torsos overlap


@pytest.fixture(scope="module")
def big_asset(tmp_path_factory, builtin_lib):
    source = next(iter(builtin_lib.clips.values())).skeleton
    return write_asset(tmp_path_factory.mktemp("big") / "big.usda", studio_skeleton(source, "unreal", BIG),
                       root="/Big")


def _clearance(path) -> tuple[float, list[float]]:
    """The smallest gap (m) between any two characters' hips-neck capsules, each of radius TORSO_RADIUS times
    its ``usdinteract:bodySize``, read back from the written stage over the frames both are visible (negative:
    they overlap), and the sizes."""
    paths = stage_role_paths(path, ("hips", "neck"))
    names = sorted(paths)
    assert len(names) >= 2
    worst = np.inf
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            (pa, va, sa), (pb, vb, sb) = paths[a], paths[b]
            both = va & vb
            if both.any():
                d = segment_distance(pa[both, 0], pa[both, 1], pb[both, 0], pb[both, 1])
                worst = min(worst, float((d - TORSO_RADIUS * (sa + sb)).min()))
    return worst, [paths[n][2] for n in names]


def test_resized_capsules_touch_where_library_sized_ones_do_not():
    """Two upright torsos 0.25 m apart clear the library's 2 x 0.11 m + 2 cm, not two 1.15x bodies' radii."""
    a = np.array([[[[0.0, 1.0, 0.0], [0.0, 1.5, 0.0]]]], np.float32)      # (T=1, k=1, 2, 3)
    b = a + np.array([0.25, 0.0, 0.0], np.float32)
    assert not any_contact(a, torso_discs(a), b, torso_discs(b))
    r = np.array([TORSO_RADIUS * 1.15])
    assert any_contact(a, torso_discs(a), b, torso_discs(b), r, r)
    body = BodyScales.of([1.15, 1.0], [1.2, 1.0], [1.1, 1.0])
    assert body.part(1, 1).size.tolist() == [1.0] and BodyScales.uniform(1.1).part(5, 3).size.tolist() == [1.1]
    sized = body.torsos(a[0], [0])                                          # hips 1.2x as high, torso 1.1x long
    assert np.allclose(sized[0, 0], [0.0, 1.2, 0.0]) and np.allclose(sized[0, 1], [0.0, 1.2 + 0.55, 0.0])


def test_sized_patch_stands_larger_partners_further_apart(builtin_patches, builtin_tracks):
    patch = next(p for p in builtin_patches if len(p.actors) == 2)
    data = prepare_patch(patch, builtin_tracks)
    same, shift = sized_patch(data, BodyScales.uniform(), [0, 1])
    assert same is data and not shift.any()
    body = BodyScales.of([1.2, 1.2], [1.2, 1.2], [1.2, 1.2])
    big, shift = sized_patch(data, body, [0, 1])
    r0 = np.hypot(*(data.root[0, 1, :2] - data.root[0, 0, :2]))
    r1 = np.hypot(*(big.root[0, 1, :2] - big.root[0, 0, :2]))
    assert r1 >= 1.2 * r0 - 1e-9
    # each actor's own steps 1.2x as long (its legs), from where it starts, then the whole actor shifted
    o = data.segment_placements[1][0, :2]
    assert np.allclose(big.root[:, 1, :2] - shift[1], o + 1.2 * (data.root[:, 1, :2] - o))
    assert np.allclose(big.segment_placements[1][:, :2] - shift[1], o + 1.2 * (data.segment_placements[1][:, :2] - o))
    travel = np.hypot(*(data.root[-1, 1, :2] - data.root[0, 1, :2]))
    assert np.isclose(np.hypot(*(big.root[-1, 1, :2] - big.root[0, 1, :2])), 1.2 * travel)
    ta, tb = body.torsos(big.torso[:, 0], 0), body.torsos(big.torso[:, 1], 1)
    gap = segment_distance(ta[:, 0], ta[:, 1], tb[:, 0], tb[:, 1]) - 2 * TORSO_RADIUS * 1.2
    assert gap.min() >= 0.0


def test_library_sized_bodies_compose_the_same_scene(builtin_lib, builtin_patches, builtin_table, builtin_tracks):
    plain = compose(builtin_lib, builtin_patches, builtin_table, tracks=builtin_tracks, **SMALL_SCENE)
    unit = compose(builtin_lib, builtin_patches, builtin_table, tracks=builtin_tracks, **SMALL_SCENE,
                   body_scale=BodyScales.uniform())
    assert plain.events == unit.events
    assert [c.segments for c in plain.characters] == [c.segments for c in unit.characters]


def test_big_characters_composed_with_their_size_do_not_penetrate(tmp_path, builtin_connected, small_scene,
                                                                 big_asset):
    """Composed knowing the 1.25x asset: no torso overlap on the stage; the same asset retargeted onto a scene
    composed for library-sized bodies overlaps (what the sizing is for)."""
    out = tmp_path / "sized" / "SCENE.usda"
    res = api.compose(builtin_connected, out, progress=False, character=[str(big_asset)], **SMALL_SCENE)
    worst, sizes = _clearance(out)
    assert sizes == pytest.approx([res.retarget.retargeted.sizes[n] for n in sorted(res.retarget.retargeted.sizes)])
    assert min(sizes) == pytest.approx(max(sizes)) and min(sizes) > 1.2
    assert worst >= -1e-4
    hits = stage_strikes(out)
    # bench_retarget lands 90 % of 729 such hits (100 x 60 s); of this scene's 8, one straight misses by 9 mm
    # (0.159 m); without the strike IK's size correction 1 of 6 lands
    assert hits and landing_share(hits) >= 0.85, [round(h.distance, 3) for h in hits]
    api.retarget(small_scene, tmp_path / "blind" / "SCENE.usda", character=[str(big_asset)])
    worst, sizes = _clearance(tmp_path / "blind" / "SCENE.usda")
    assert min(sizes) > 1.2 and worst < -0.005


def test_strike_offset_takes_out_the_size_shift():
    """The attacker stood 0.1 m further along x from its opponent than in the library patch: mapped back into the
    patch's space that difference is gone; another event, frame or no shifts change nothing."""
    events = [("/Lib/p", ("a", "b"), 10, 40), ("/Lib/q", ("a", "c"), 41, 90)]
    shifts = {(("a", "b"), 10): {"a": (0.0, 0.0), "b": (-0.1, 0.02)}}
    key = SegmentKey("a", 20, "r_hand", "/Lib/p")
    pa, pb = np.array([1.0, 1.2, 2.0]), np.array([1.5, 1.4, 2.0])
    ma, mb = to_patch_space(pa, *patch_space(key, "a", events, shifts)), to_patch_space(pb, *patch_space(key, "b",
                                                                                                       events, shifts))
    assert np.allclose((mb - ma) - (pb - pa), [0.1, 0.0, -0.02])
    other = SegmentKey("a", 50, "r_hand", "/Lib/q")
    assert np.allclose(to_patch_space(pb, *patch_space(other, "c", events, shifts)), pb)
    assert np.allclose(to_patch_space(pb, *patch_space(key, "b", events, None)), pb)


def test_strike_offset_takes_out_longer_strides():
    """A 1.25x character that started at (2, 3) (shifted 0.1 m along x for its size) and stepped 0.5 m along z
    in its own strides stood, in the library's patch, 0.4 m further along at 1/1.25 of the height."""
    events = [("/Lib/p", ("a", "b"), 10, 40)]
    shifts = {(("a", "b"), 10): {"a": (0.1, 0.0, 2.0, 3.0, 1.25), "b": (0.0, 0.0, 2.0, 4.0, 1.0)}}
    key = SegmentKey("a", 20, "r_hand", "/Lib/p")
    got = to_patch_space(np.array([2.0, 1.25, 3.5]), *patch_space(key, "a", events, shifts))
    assert np.allclose(got, [1.9, 1.0, 3.4])
    assert np.allclose(to_patch_space(np.array([2.0, 1.0, 4.2]), *patch_space(key, "b", events, shifts)),
                       [2.0, 1.0, 4.2])


def test_tiles_compose_with_their_own_characters_sizes(builtin_lib, builtin_patches, builtin_table, builtin_tracks):
    """Each tile is sized to its own characters: a tile of library-sized characters composes as without sizes,
    while its neighbour of 1.3x characters does not (a crowd's largest body is not imposed on every tile)."""
    from usdinteract.compose.tiles import compose_tiles, interaction_width, plan_tiles

    lane = interaction_width(builtin_patches, builtin_tracks)
    grid = plan_tiles(24, (4 * lane, 2 * lane), 3, 2 * lane, lane)
    assert len(grid.tiles) == 2 and all(t.characters for t in grid.tiles)
    first = grid.tiles[0].characters
    size = np.where(np.arange(24) < first, 1.3, 1.0)
    kw = dict(seconds=4.0, seed=3, tracks=builtin_tracks, workers=1)
    sized = compose_tiles(builtin_lib, builtin_patches, builtin_table, grid, **kw,
                          body_scale=BodyScales.of(size, size, size))
    plain = compose_tiles(builtin_lib, builtin_patches, builtin_table, grid, **kw)

    def of_tile(scene, t):
        return [c.segments for c in scene.characters[t.first:t.first + t.characters]]

    big, small = grid.tiles
    assert of_tile(sized, small) == of_tile(plain, small)
    assert of_tile(sized, big) != of_tile(plain, big)
