"""The composer's fast paths give the reference computations' results to the bit (issue 13: cheaper per call)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from usdinteract import ground
from usdinteract.compose.candidate_data import NEW_PAIR, SPATIAL_JOIN, CandidateBlock
from usdinteract.compose.composer import Composer
from usdinteract.compose.locomotion import configuration_distance, relative_configuration
from usdinteract.compose.scoring import Scorer
from usdinteract.compose.spatial import GridHash


def _same(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def _wrap_ref(a):
    return np.pi - np.mod(np.pi - np.asarray(a, dtype=np.float64), 2 * np.pi)


def _compose_ref(m, local):
    m, local = np.asarray(m, float), np.asarray(local, float)
    if m.ndim == 1:
        c, s = math.cos(m[2]), math.sin(m[2])
        lx, lz = local[..., 0], local[..., 1]
        out = np.empty(local.shape)
        out[..., 0] = c * lx + s * lz + m[0]
        out[..., 1] = c * lz - s * lx + m[1]
        out[..., 2] = _wrap_ref(local[..., 2] + m[2])
        return out
    x, z = ground.rotate_xz(local[..., 0], local[..., 1], m[..., 2])
    return np.stack([x + m[..., 0], z + m[..., 1], _wrap_ref(local[..., 2] + m[..., 2])], axis=-1)


def _segment_ref(p1, q1, p2, q2):
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e = np.sum(d1 * d1, -1), np.sum(d2 * d2, -1)
    f, c, b = np.sum(d2 * r, -1), np.sum(d1 * r, -1), np.sum(d1 * d2, -1)
    denom = a * e - b * b
    eps = 1e-12
    s = np.where(denom > eps, np.clip((b * f - c * e) / np.maximum(denom, eps), 0.0, 1.0), 0.0)
    t = (b * s + f) / np.maximum(e, eps)
    t_cl = np.clip(t, 0.0, 1.0)
    s = np.where(t < 0.0, np.clip(-c / np.maximum(a, eps), 0.0, 1.0),
                 np.where(t > 1.0, np.clip((b - c) / np.maximum(a, eps), 0.0, 1.0), s))
    return np.linalg.norm(p1 + d1 * s[..., None] - (p2 + d2 * t_cl[..., None]), axis=-1)


def test_scalar_wraps_are_the_array_wrap():
    rng = np.random.default_rng(0)
    values = np.concatenate([rng.uniform(-30.0, 30.0, 3000), np.arange(-12, 13) * np.pi, [0.0, -0.0, 1e-300]])
    for v in values.tolist():
        want = _wrap_ref(v)
        for got in (ground.wrap_angle(v), ground.wrap_angle(np.float64(v)), ground.wrap_angle_fast(np.float64(v))):
            assert type(got) is np.float64 and _same(got, want)
    assert _same(ground.wrap_angle_fast(values), _wrap_ref(values))


@pytest.mark.parametrize("shapes", [((3,), (3,)), ((3,), (1, 3)), ((3,), (7, 3)), ((3,), (5, 2, 3)),
                                    ((7, 3), (7, 3)), ((7, 3), (3,)), ((1, 3), (7, 3)), ((4, 1, 3), (4, 2, 3))])
def test_compose_and_align_pose_are_the_reference(shapes):
    rng = np.random.default_rng(len(shapes[0]) * 10 + len(shapes[1]))
    m, local = rng.uniform(-8.0, 8.0, shapes[0]), rng.uniform(-8.0, 8.0, shapes[1])
    assert _same(ground.compose_pose(m, local), _compose_ref(m, local))
    world = ground.compose_pose(m, local)
    yaw = _wrap_ref(world[..., 2] - local[..., 2])
    x, z = ground.rotate_xz(local[..., 0], local[..., 1], yaw)
    want = np.stack(np.broadcast_arrays(world[..., 0] - x, world[..., 1] - z, yaw), axis=-1)
    assert _same(ground.align_pose(world, local), want)


def test_compose_xz_is_compose_pose_without_the_heading():
    rng = np.random.default_rng(4)
    m, local = rng.uniform(-8.0, 8.0, (30, 3)), rng.uniform(-8.0, 8.0, (30, 3))
    x, z = ground.compose_xz(m, local)
    want = ground.compose_pose(m, local)
    assert _same(x, want[:, 0]) and _same(z, want[:, 1])


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_segment_distance_is_the_reference(dtype):
    rng = np.random.default_rng(3)
    p1, q1, p2, q2 = (rng.uniform(-1.0, 1.0, (400, 3)).astype(dtype) for _ in range(4))
    q1[:50], q2[50:100] = p1[:50], p2[50:100]          # points, not segments
    p2[100:103] = np.nan
    assert _same(ground.segment_distance(p1, q1, p2, q2), _segment_ref(p1, q1, p2, q2))


def test_grid_boxes_left_empty_are_found_by_nobody():
    grid = GridHash(3.0, capacity=2)
    grid.update(0, np.array([1.0, 1.0]), np.array([4.0, 4.0]))
    grid.update(1, np.array([5.0, 5.0]), np.array([2.0, 2.0]))      # lo above hi: an empty box
    grid.update(70, np.array([-4.0, -4.0]), np.array([-1.0, -1.0]))  # past the capacity
    assert grid.query_array(np.array([0.0, 0.0]), np.array([7.0, 7.0])).tolist() == [0]
    assert grid.query_array([-5.0, -5.0], [0.5, 0.5]).tolist() == [0, 70]
    grid.remove(0)
    assert grid.query_array(np.array([0.0, 0.0]), np.array([7.0, 7.0])).tolist() == []


def test_scorer_keeps_usage_until_select_and_finds_its_step():
    s = Scorer([frozenset({"a"}), frozenset({"b"}), frozenset()], prefer=[(0.0, {"a": 1.0}), (2.0, {"b": 2.0})])
    before = s.usage_score().copy()
    s.select(1)
    assert _same(s.usage_score(), 1.0 - np.minimum(s.usage, 1.0)) and not _same(s.usage_score(), before)
    times = [t for t, _ in s._steps]
    for t in (0.0, 1.99, 2.0, 2.5, 100.0):
        assert s._step_at(t) == max(0, int(np.searchsorted(times, t, side="right")) - 1)


def test_blocks_join_and_take_as_fields():
    a = CandidateBlock(NEW_PAIR, [3, 4], [10, 12], np.arange(6.0).reshape(2, 3), [1, 2], [5, 6], [5, -1],
                       [0.5, 1.5], walk=[0.25, 0.0], mover2=[-1, 1])
    b = CandidateBlock(SPATIAL_JOIN, np.array([7]), np.array([30]), np.ones((1, 3)), [8], [9], 8, [2.0], None, 9)
    both = CandidateBlock.concatenate([a, b])
    assert len(both) == 3 and both.patch.tolist() == [3, 4, 7] and both.shared.tolist() == [-1, -1, 9]
    assert both.mover2.tolist() == [-1, 1, -1] and both.delay.tolist() == [0.5, 1.5, 2.0]
    assert both.walk.tolist() == [0.25, 0.0, 0.0] and both.roles().tolist() == [[1, 2, 8], [5, 6, 9], [-1] * 3, [-1] * 3]
    part = both.take(np.array([2, 0]))
    assert part.start.tolist() == [30, 10] and _same(part.placement, both.placement[[2, 0]])
    cand = part.candidate(1, 3.0)
    assert (cand.patch, cand.start, cand.roles, cand.movers, cand.join) == (3, 10, {1: 1, 2: 5}, {5: 2}, "new")
    assert part.candidate(0).shared == 9 and part.candidate(0).join == "spatial"


def test_search_fast_paths_match_their_references(builtin_lib, builtin_patches, builtin_table, builtin_tracks):
    comp = Composer(builtin_lib, builtin_patches, builtin_table, characters=40, seconds=8.0, seed=1,
                    tracks=builtin_tracks)
    comp.step(4.0)
    search, tl = comp.search, comp.timelines
    everyone = np.arange(tl.count)
    want = np.array([search._codes.get(tl.ready_pose[x], -1) for x in everyone], np.int64)
    assert _same(search.pose_codes(everyone), want)
    rng = np.random.default_rng(5)
    config = np.column_stack([rng.uniform(0.0, 3.0, 9), rng.uniform(-7.0, 7.0, (9, 2))])
    ref = configuration_distance(config[:, None, :], search.prepared.start_configs[None, :, :])
    assert _same(search.start_distance(config), ref)
    a, b = rng.uniform(-5.0, 5.0, (2, 11, 3))
    want = relative_configuration(a, b)
    got = search.pair_configuration(a, b)
    assert all(_same(got[i], want[:, i]) for i in range(3))
    assert _same(search.start_distance(got), configuration_distance(want[:, None, :], search.prepared.start_configs))
    # the patch uses' cached spatial rows are what they were computed from
    rows, checked = search.rows, 0
    for inst in {id(i): i for i in tl.last if i is not None}.values():
        r, start, shared, newcomer, patch, unshared, code, slots, placement = search._onto(inst)
        want_r = rows.spatial(inst.patch)[:search.settings.max_rows]
        assert _same(r, want_r) and _same(start, inst.start + rows.start[want_r])
        assert _same(slots, ground.compose_pose(inst.placement, rows.newcomer_slot[want_r]))
        assert _same(placement, ground.compose_pose(inst.placement, rows.placement[want_r]))
        checked += 1
    assert checked
