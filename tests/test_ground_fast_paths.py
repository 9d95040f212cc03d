"""ground's fast paths (compose_pose of one placement, place_points, place_discs) against the computations they
replaced, to the bit: many shapes, float32 and float64, contiguous or not, lists for placements."""

from __future__ import annotations

import math

import numpy as np
import pytest

from usdinteract.ground import (
    align_pose,
    compose_pose,
    compose_xz,
    place_discs,
    place_points,
    rotate_xz,
    wrap_angle,
    wrap_angle_fast,
)


def ref_compose_pose(m, local):
    """compose_pose as it was written before its flat-column paths."""
    m = np.asarray(m, float)
    local = np.asarray(local, float)
    if m.ndim == 1:
        c, s = math.cos(m[2]), math.sin(m[2])
        if local.ndim == 1:
            mx, mz, myaw = m.tolist()
            lx, lz, lh = local.tolist()
            return np.array([c * lx + s * lz + mx, c * lz - s * lx + mz, wrap_angle_fast(lh + myaw)])
        mx, mz, myaw = m.tolist()
        lx, lz = local[..., 0], local[..., 1]
        out = np.empty(local.shape)
        x, z, h = out[..., 0], out[..., 1], out[..., 2]
        np.multiply(lx, c, out=x)
        x += s * lz
        x += mx
        np.multiply(lz, c, out=z)
        z -= s * lx
        z += mz
        np.add(local[..., 2], myaw, out=h)
        wrap_angle_fast(h, out=h)
        return out
    x, z = rotate_xz(local[..., 0], local[..., 1], m[..., 2])
    out = np.empty(np.broadcast_shapes(m.shape, local.shape))
    np.add(x, m[..., 0], out=out[..., 0])
    np.add(z, m[..., 1], out=out[..., 1])
    out[..., 2] = wrap_angle_fast(local[..., 2] + m[..., 2])
    return out


def ref_compose_xz(m, local):
    m, local = np.asarray(m, float), np.asarray(local, float)
    x, z = rotate_xz(local[..., 0], local[..., 1], m[..., 2])
    x += m[..., 0]
    z += m[..., 1]
    return x, z


def ref_align_pose(world, local):
    world, local = np.asarray(world, float), np.asarray(local, float)
    yaw = wrap_angle(world[..., 2] - local[..., 2])
    x, z = rotate_xz(local[..., 0], local[..., 1], yaw)
    out = np.empty(np.broadcast_shapes(world.shape, local.shape))
    np.subtract(world[..., 0], x, out=out[..., 0])
    np.subtract(world[..., 1], z, out=out[..., 1])
    out[..., 2] = yaw
    return out


def ref_place_points(m, pts):
    c, s = math.cos(m[2]), math.sin(m[2])
    out = np.empty(pts.shape, np.result_type(pts.dtype, np.float64))
    out[..., 0] = c * pts[..., 0] + s * pts[..., 2] + m[0]
    out[..., 1] = pts[..., 1]
    out[..., 2] = c * pts[..., 2] - s * pts[..., 0] + m[1]
    return out


def ref_place_discs(m, disc):
    c, s = math.cos(m[2]), math.sin(m[2])
    out = np.empty(disc.shape, np.float32)
    out[..., 0] = c * disc[..., 0] + s * disc[..., 1] + m[0]
    out[..., 1] = c * disc[..., 1] - s * disc[..., 0] + m[1]
    out[..., 2] = disc[..., 2]
    return out


SHAPES = [(3,), (0, 3), (1, 3), (2, 3), (7, 3), (12, 3), (13, 3), (300, 3), (1, 2, 3), (63, 2, 3), (5, 3, 3), (4, 1, 2, 3),
          (61, 2, 2, 3), (2, 0, 3)]


def _arrays(rng, shape, dtype):
    """Values like the scenes' (metres, headings past +-pi), plus edge values, as a contiguous array and a
    strided view of the same values."""
    a = rng.uniform(-60.0, 60.0, shape)
    a[..., -1] = rng.uniform(-9.0, 9.0, shape[:-1])
    flat = a.reshape(-1)
    if flat.size > 6:
        flat[:6] = [0.0, -0.0, math.pi, -math.pi, 1e-300, 2 * math.pi]
    a = a.astype(dtype)
    wide = np.zeros(shape[:-1] + (shape[-1] + 2,), dtype)
    wide[..., 1:-1] = a
    return [a, wide[..., 1:-1]]


def _placements(rng):
    out = [np.zeros(3), np.array([1.0, -2.0, math.pi]), np.array([3.0, 4.0, -math.pi]), np.array([0.0, 0.0, -0.0])]
    for _ in range(12):
        out.append(np.array([rng.uniform(-80, 80), rng.uniform(-80, 80), rng.uniform(-7, 7)]))
    return out


def _same(a, b):
    assert a.dtype == b.dtype and a.shape == b.shape
    assert a.tobytes() == b.tobytes()


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_compose_pose_one_placement(shape, dtype):
    rng = np.random.default_rng(len(shape) * 100 + shape[0])
    for m in _placements(rng):
        for local in _arrays(rng, shape, dtype):
            _same(compose_pose(m, local), ref_compose_pose(m, local))
            _same(compose_pose(m.astype(np.float32), local), ref_compose_pose(m.astype(np.float32), local))
            if local.size:
                _same(compose_pose(m.tolist(), local.tolist()), ref_compose_pose(m.tolist(), local.tolist()))


@pytest.mark.parametrize("k", [0, 1, 2, 3, 7, 64, 301])
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_pose_by_pose(k, dtype):
    """compose_pose, compose_xz and align_pose of K placements and K poses (K, 3)."""
    rng = np.random.default_rng(k + 7)
    for _ in range(6):
        for m in _arrays(rng, (k, 3), dtype):
            for local in _arrays(rng, (k, 3), dtype):
                _same(compose_pose(m, local), ref_compose_pose(m, local))
                _same(align_pose(m, local), ref_align_pose(m, local))
                for a, b in zip(compose_xz(m, local), ref_compose_xz(m, local), strict=True):
                    _same(a, b)
                if k:
                    _same(compose_pose(m.tolist(), local.tolist()), ref_compose_pose(m.tolist(), local.tolist()))
                    _same(align_pose(m.tolist(), local), ref_align_pose(m.tolist(), local))


def test_compose_pose_broadcasts_unchanged():
    rng = np.random.default_rng(5)
    m = rng.uniform(-5, 5, (7, 3))
    local = rng.uniform(-5, 5, (7, 3))
    _same(compose_pose(m, local), ref_compose_pose(m, local))
    _same(compose_pose(m[:, None], local[None]), ref_compose_pose(m[:, None], local[None]))
    _same(align_pose(m[0], local[0]), ref_align_pose(m[0], local[0]))
    _same(align_pose(m[:, None], local[None]), ref_align_pose(m[:, None], local[None]))
    _same(compose_pose(m[:4].reshape(2, 2, 3), local[:4].reshape(2, 2, 3)),
          ref_compose_pose(m[:4].reshape(2, 2, 3), local[:4].reshape(2, 2, 3)))


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_place_points_and_discs(shape, dtype):
    rng = np.random.default_rng(len(shape) * 10 + shape[0] + 1)
    for m in _placements(rng):
        for ms in (m, m.astype(np.float32), m.tolist()):
            for pts in _arrays(rng, shape, dtype):
                _same(place_points(ms, pts), ref_place_points(ms, pts))
                _same(place_discs(ms, pts), ref_place_discs(ms, pts))


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_non_finite_values():
    """NaN and infinities come out as before (the sign and payload of a NaN included)."""
    odd = np.array([np.nan, -np.nan, np.inf, -np.inf, 0.0, -0.0, 1.0, 5e300, -5e300])
    rng = np.random.default_rng(3)
    for k in (1, 5, 12, 40):
        local = rng.choice(odd, (k, 3))
        for m in (np.array([1.0, 2.0, 0.3]), np.array([np.nan, np.inf, np.nan]), np.array([0.0, -0.0, -0.0])):
            _same(compose_pose(m, local), ref_compose_pose(m, local))
            _same(compose_pose(m, local[None]), ref_compose_pose(m, local[None]))
            _same(place_points(m, local[None, None]), ref_place_points(m, local[None, None]))


def test_results_are_fresh_arrays():
    """Callers write into the results: never a view of the inputs."""
    m, pts = np.array([1.0, 2.0, 0.5]), np.ones((4, 2, 3))
    k = np.ones((4, 3))
    for out in (compose_pose(m, pts), place_points(m, pts), place_discs(m, pts), compose_pose(k, k), align_pose(k, k)):
        assert out.base is None and out.flags.c_contiguous and out.flags.writeable
