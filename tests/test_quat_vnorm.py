"""quat.vnorm: np.linalg.norm over a short last axis, to the bit, for the layouts the planner passes."""

from __future__ import annotations

import numpy as np
import pytest

from usdinteract.motion.quat import cross3, qmul, qrotate, quat_of, vdot, vnorm


@pytest.mark.parametrize("k", [2, 3, 4])
def test_vnorm_is_numpys_norm_bit_for_bit(k):
    rng = np.random.default_rng(k)
    scale = rng.uniform(1e-4, 1e3, size=(300_000, 1))
    flat = rng.normal(size=(300_000, k)) * scale
    cube = rng.normal(size=(4000, 21, k)) * rng.uniform(1e-3, 10, size=(4000, 21, 1))
    for v in (flat, cube, cube[:, 7], cube[::3, 2:9], flat.astype(np.float32), flat[:1][0]):
        got, ref = vnorm(v), np.linalg.norm(v, axis=-1)
        assert np.shape(got) == np.shape(ref) and np.asarray(got).dtype == np.asarray(ref).dtype
        assert np.array_equal(got, ref)


def _stacked_qmul(a, b):
    ax, ay, az, aw = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bx, by, bz, bw = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack((aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz), axis=-1)


def _stacked_qrotate(q, v):
    qx, qy, qz, qw = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    vx, vy, vz = v[..., 0], v[..., 1], v[..., 2]
    tx, ty, tz = 2.0 * (qy * vz - qz * vy), 2.0 * (qz * vx - qx * vz), 2.0 * (qx * vy - qy * vx)
    return np.stack((vx + qw * tx + (qy * tz - qz * ty), vy + qw * ty + (qz * tx - qx * tz),
                     vz + qw * tz + (qx * ty - qy * tx)), axis=-1)


def _concatenated_quat_of(rotvec):
    angle = np.linalg.norm(rotvec, axis=-1)
    small = angle <= 1e-3
    a2 = angle * angle
    scale = np.where(small, 0.5 - a2 / 48.0 + a2 * a2 / 3840.0, np.sin(0.5 * angle) / np.where(small, 1.0, angle))
    return np.concatenate([rotvec * scale[..., None], np.cos(0.5 * angle)[..., None]], axis=-1)


def test_products_written_in_place_are_the_stacked_ones():
    rng = np.random.default_rng(5)
    a, b = rng.normal(size=(3000, 21, 4)), rng.normal(size=(3000, 21, 4))
    v = rng.normal(size=(3000, 21, 3))
    cases = [(a, b, v), (a[:, :1], b, v), (a[:, 3], b[:, 5], v[:, 2]), (a[0, 0], b[0, 0], v[0, 0]),
             (a.astype(np.float32), b.astype(np.float32), v.astype(np.float32)), (a[:, 4], b[:, 4], np.array([0.0, 0.0, 1.0]))]
    for x, y, w in cases:
        for got, ref in ((qmul(x, y), _stacked_qmul(x, y)), (qrotate(x, w), _stacked_qrotate(x, w))):
            assert got.shape == ref.shape and got.dtype == ref.dtype and np.array_equal(got, ref)
    for rv in (v * 0.1, v[:, 0] * 1e-4, v[0, 0], v.astype(np.float32)):
        got, ref = quat_of(rv), _concatenated_quat_of(rv)
        assert got.shape == ref.shape and got.dtype == ref.dtype and np.array_equal(got, ref)


def test_vdot_and_cross3_are_numpys():
    rng = np.random.default_rng(7)
    a, b = rng.normal(size=(20000, 3)) * 5, rng.normal(size=(20000, 3))
    for x, y in ((a, b), (a[::2], b[1::2]), (a[:, None], b[None, :50]), (a.astype(np.float32), b.astype(np.float32))):
        for got, ref in ((vdot(x, y), np.sum(x * y, axis=-1)), (cross3(x, y), np.cross(x, y))):
            assert got.shape == ref.shape and got.dtype == ref.dtype and np.array_equal(got, ref)
