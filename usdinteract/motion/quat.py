"""Batched quaternion products for the hot paths (x, y, z, w order, as scipy).

scipy's Rotation is the reference for conversions, Euler orders and slerp;
composing millions of rotations through Rotation objects costs ~0.25 ms per
call in object overhead, so forward kinematics multiplies raw arrays here.
"""

from __future__ import annotations

import numpy as np


def qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b over leading axes (apply b first, then a)."""
    ax, ay, az, aw = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bx, by, bz, bw = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    # each component written into the result (np.stack's values, without its extra pass)
    out = np.empty(np.broadcast_shapes(a.shape, b.shape), dtype=np.result_type(a, b))
    out[..., 0] = aw * bx + ax * bw + ay * bz - az * by
    out[..., 1] = aw * by - ax * bz + ay * bw + az * bx
    out[..., 2] = aw * bz + ax * by - ay * bx + az * bw
    out[..., 3] = aw * bw - ax * bx - ay * by - az * bz
    return out


def vnorm(v: np.ndarray) -> np.ndarray:
    """Lengths (...) of short vectors ``v`` (..., 2 to 4): ``np.linalg.norm(v, axis=-1)`` bit for bit.

    numpy's reduction over a last axis shorter than 8 sums the squares in order, as here; but it runs a
    loop of a few elements per row, an eighth of the speed of these whole-array products.
    """
    return np.sqrt(vdot(v, v))


def qunit(q: np.ndarray) -> np.ndarray:
    """Quaternions (..., 4) scaled to unit length (as scipy's from_quat normalizes; :func:`vnorm`'s lengths)."""
    return q / vnorm(q)[..., None]


def vdot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Dot products (...) of short vectors ``a``, ``b`` (..., 2 to 4): ``np.sum(a * b, axis=-1)`` bit for bit
    (the products summed in order, as :func:`vnorm`)."""
    s = a[..., 0] * b[..., 0]
    for k in range(1, a.shape[-1]):
        s = s + a[..., k] * b[..., k]
    return s


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross(a, b)`` of 3-vectors (..., 3) bit for bit (its products and differences), written in place."""
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    bx, by, bz = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape), dtype=np.result_type(a, b))
    out[..., 0] = ay * bz - az * by
    out[..., 1] = az * bx - ax * bz
    out[..., 2] = ax * by - ay * bx
    return out


def qconj(q: np.ndarray) -> np.ndarray:
    """Conjugates (the inverses of unit quaternions) ``q`` (..., 4)."""
    return q * np.array([-1.0, -1.0, -1.0, 1.0])


def qyaw(angles: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) of turns by ``angles`` about +Y (as ``motion.clip.yaw_rotation``)."""
    half = 0.5 * np.asarray(angles, dtype=np.float64)
    zero = np.zeros_like(half)
    return np.stack([zero, np.sin(half), zero, np.cos(half)], axis=-1)


def rotvec_of(q: np.ndarray) -> np.ndarray:
    """Rotation vectors (..., 3) of unit quaternions ``q`` (..., 4), angles in [0, pi] (as scipy's as_rotvec)."""
    q = np.where(q[..., 3:] < 0.0, -q, q)
    v = q[..., :3]
    s = vnorm(v)
    angle = 2.0 * np.arctan2(s, q[..., 3])
    small = angle <= 1e-3
    # angle / sin(angle / 2), its series where the angle is small
    a2 = angle * angle
    scale = np.where(small, 2.0 + a2 / 12.0 + 7.0 * a2 * a2 / 2880.0, angle / np.where(small, 1.0, s))
    return v * scale[..., None]


def quat_of(rotvec: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) of rotation vectors ``rotvec`` (..., 3) (as scipy's from_rotvec)."""
    angle = vnorm(rotvec)
    small = angle <= 1e-3
    a2 = angle * angle
    # sin(angle / 2) / angle, its series where the angle is small
    scale = np.where(small, 0.5 - a2 / 48.0 + a2 * a2 / 3840.0, np.sin(0.5 * angle) / np.where(small, 1.0, angle))
    # written into the result (the concatenation's values, without its passes over the parts)
    out = np.empty((*np.shape(angle), 4), dtype=np.result_type(rotvec, scale))
    np.multiply(rotvec, scale[..., None], out=out[..., :3])
    out[..., 3] = np.cos(0.5 * angle)
    return out


def qrotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v`` (..., 3) by unit quaternions ``q`` (..., 4)."""
    qx, qy, qz, qw = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    vx, vy, vz = v[..., 0], v[..., 1], v[..., 2]
    # t = 2 (u x v); v' = v + w t + u x t
    tx = 2.0 * (qy * vz - qz * vy)
    ty = 2.0 * (qz * vx - qx * vz)
    tz = 2.0 * (qx * vy - qy * vx)
    out = np.empty((*np.broadcast_shapes(q.shape[:-1], v.shape[:-1]), 3), dtype=np.result_type(q, v))
    out[..., 0] = vx + qw * tx + (qy * tz - qz * ty)
    out[..., 1] = vy + qw * ty + (qz * tx - qx * tz)
    out[..., 2] = vz + qw * tz + (qx * ty - qy * tx)
    return out
