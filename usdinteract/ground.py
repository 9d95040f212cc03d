"""Ground-plane geometry shared by every stage: headings, placements, torso capsules.

Conventions (DESIGN.md): Y up, the ground is the XZ plane, a heading of 0
faces +Z and +pi/2 faces +X. A *placement* ``m = (x, z, yaw)`` moves a
character's local frame onto the ground: a point q lands at
``rotate_xz(q, yaw) + (x, z)``. A *ground pose* is ``(x, z, heading)``.
"""

from __future__ import annotations

import math

import numpy as np

TORSO_RADIUS = 0.11  # m; two torso capsules closer than 2 radii penetrate


TWO_PI = 2 * math.pi
_PI = math.pi
_FEW = 12          # compose_pose composes up to this many poses in Python floats
_SCALARS = (float, np.float64)   # wrapped in Python floats: float % is np.mod (fmod, then the divisor's sign)


def wrap_angle(a: np.ndarray | float) -> np.ndarray:
    """Wrap to (-pi, pi], as float64."""
    if type(a) in _SCALARS:
        return np.float64(math.pi - (math.pi - float(a)) % TWO_PI)
    return np.pi - np.mod(np.pi - np.asarray(a, dtype=np.float64), TWO_PI)


def wrap_angle_fast(a: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """:func:`wrap_angle` without the float64 conversion, for hot paths that already pass float arrays (into
    ``out`` when given, which may be ``a`` itself)."""
    if type(a) in _SCALARS:
        return np.float64(math.pi - (math.pi - float(a)) % TWO_PI)
    if out is None:
        return np.pi - np.mod(np.pi - a, TWO_PI)
    np.subtract(np.pi, a, out=out)
    np.mod(out, TWO_PI, out=out)
    return np.subtract(np.pi, out, out=out)


def rotate_xz(x: np.ndarray, z: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotate ground coordinates by heading ``h`` (0 keeps +Z, +pi/2 maps +Z to +X); broadcasts."""
    c, s = np.cos(h), np.sin(h)
    return c * x + s * z, -s * x + c * z


def place_points(m: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """3-D points (..., 3) of a local frame placed on the ground by one placement ``m`` (x, z, yaw)."""
    c, s = math.cos(m[2]), math.sin(m[2])
    out = np.empty(pts.shape, np.result_type(pts.dtype, np.float64))
    if pts.ndim <= 2:
        out[..., 0] = c * pts[..., 0] + s * pts[..., 2] + m[0]
        out[..., 1] = pts[..., 1]
        out[..., 2] = c * pts[..., 2] - s * pts[..., 0] + m[1]
        return out
    # (T, n, 2, 3) torsos: flat column views, 1-D strided loops (a column of a 4-D array iterates row by row);
    # the same operations in pts' dtype, m[0] and m[1] added as above (a float64 m's promote float32 pts)
    px, py, pz = pts.reshape(-1, 3).T
    ox, oy, oz = out.reshape(-1, 3).T
    t = c * px
    u = s * pz
    t += u
    np.add(t, m[0], out=ox)
    oy[...] = py
    np.multiply(c, pz, out=t)
    np.multiply(s, px, out=u)
    t -= u
    np.add(t, m[1], out=oz)
    return out


def place_discs(m: np.ndarray, disc: np.ndarray) -> np.ndarray:
    """Ground discs (..., 3: x, z, radius) placed by one placement ``m``, as float32."""
    c, s = math.cos(m[2]), math.sin(m[2])
    out = np.empty(disc.shape, np.float32)
    out[..., 0] = c * disc[..., 0] + s * disc[..., 1] + m[0]
    out[..., 1] = c * disc[..., 1] - s * disc[..., 0] + m[1]
    out[..., 2] = disc[..., 2]
    return out


def turn_and_move(pos: np.ndarray, yaw: float, offset: np.ndarray) -> np.ndarray:
    """Points (..., 3) turned by ``yaw`` about +Y (as ``yaw_rotation``), then moved by a 3-vector ``offset``."""
    c, s = np.cos(yaw), np.sin(yaw)
    x, z = pos[..., 0], pos[..., 2]
    return np.stack([c * x + s * z, pos[..., 1], c * z - s * x], axis=-1) + offset


def compose_pose(m: np.ndarray, local: np.ndarray) -> np.ndarray:
    """World ground poses of local pose(s) ``local`` (..., 3) under placement(s) ``m`` (..., 3); broadcasts."""
    m = np.asarray(m, float)
    local = np.asarray(local, float)
    if m.ndim == 1:
        # one placement (the common case): scalar trigonometry, no temporaries for the rotation
        mx, mz, myaw = m.tolist()
        c, s = math.cos(myaw), math.sin(myaw)
        if local.ndim == 1:
            # one pose: Python floats (the same IEEE operations as the arrays', without their per-call cost;
            # float % is np.mod, so the heading is wrap_angle_fast's)
            lx, lz, lh = local.tolist()
            return np.array([c * lx + s * lz + mx, c * lz - s * lx + mz, _PI - (_PI - (lh + myaw)) % TWO_PI])
        if local.ndim == 2 and 0 < len(local) <= _FEW:
            # a few poses: as one, row by row (a dozen ufunc calls cost more than the rows' float arithmetic)
            rows = [[c * lx + s * lz + mx, c * lz - s * lx + mz, _PI - (_PI - (lh + myaw)) % TWO_PI]
                    for lx, lz, lh in local.tolist()]
            total = sum(map(sum, rows))
            if total - total == 0.0:
                return np.array(rows)
            # a NaN or infinity met: the arrays' operations below, whose NaNs keep numpy's signs
        out = np.empty(local.shape)
        # c x + s z + mx, c z - s x + mz, wrap(h + yaw): the same operations in the same order, into ``out``,
        # on flat column views (a column of a (T, n, 3) array iterates row by row, a flat one at once)
        if local.ndim > 2:
            local, flat = local.reshape(-1, 3), out.reshape(-1, 3)
        else:
            flat = out
        lx, lz, lh = local[:, 0], local[:, 1], local[:, 2]
        x, z, h = flat[:, 0], flat[:, 1], flat[:, 2]
        t = s * lz
        np.multiply(lx, c, out=x)
        x += t
        x += mx
        np.multiply(lx, s, out=t)
        np.multiply(lz, c, out=z)
        z -= t
        z += mz
        np.add(lh, myaw, out=h)
        np.subtract(_PI, h, out=h)
        np.mod(h, TWO_PI, out=h)
        np.subtract(_PI, h, out=h)
        return out
    x, z = rotate_xz(local[..., 0], local[..., 1], m[..., 2])
    out = np.empty(local.shape if m.shape == local.shape else np.broadcast_shapes(m.shape, local.shape))
    np.add(x, m[..., 0], out=out[..., 0])
    np.add(z, m[..., 1], out=out[..., 1])
    out[..., 2] = wrap_angle_fast(local[..., 2] + m[..., 2])
    return out


def compose_xz(m: np.ndarray, local: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The ground position (x, z) alone of :func:`compose_pose` of placements ``m`` (K, 3) and local poses
    ``local`` (K, 3): the same operations, without the heading's."""
    m, local = np.asarray(m, float), np.asarray(local, float)
    x, z = rotate_xz(local[..., 0], local[..., 1], m[..., 2])
    x += m[..., 0]
    z += m[..., 1]
    return x, z


def align_pose(world: np.ndarray, local: np.ndarray) -> np.ndarray:
    """Placement(s) putting local ground pose(s) ``local`` exactly onto world pose(s) ``world`` (..., 3)."""
    world, local = np.asarray(world, float), np.asarray(local, float)
    yaw = wrap_angle(world[..., 2] - local[..., 2])
    x, z = rotate_xz(local[..., 0], local[..., 1], yaw)
    out = np.empty(local.shape if world.shape == local.shape else np.broadcast_shapes(world.shape, local.shape))
    np.subtract(world[..., 0], x, out=out[..., 0])
    np.subtract(world[..., 1], z, out=out[..., 1])
    out[..., 2] = yaw
    return out


def fit_pose_pair(world: np.ndarray, local: np.ndarray) -> np.ndarray:
    """Placements (..., 3) closest to putting two local poses (..., 2, 3) on two world poses (2-D Procrustes).

    Temporal matches agree only within the table's tolerances; splitting the
    residual between the two characters halves the step either one takes.
    """
    dyaw = wrap_angle(world[..., 2] - local[..., 2])
    yaw = np.arctan2(np.sin(dyaw).sum(-1), np.cos(dyaw).sum(-1))
    x, z = rotate_xz(local[..., 0], local[..., 1], yaw[..., None])
    off = world[..., :2] - np.stack([x, z], axis=-1)
    return np.concatenate([off.mean(axis=-2), yaw[..., None]], axis=-1)


def _unit_clip(a: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """np.clip's values (NaN kept) without its Python-level argument checks, which cost microseconds a call."""
    return np.minimum(np.maximum(a, lo), hi)


def segment_distance(p1, q1, p2, q2) -> np.ndarray:
    """Closest distance between segments p1q1 and p2q2, broadcast over leading axes."""
    # np.add.reduce and sqrt of it are what np.sum and np.linalg.norm compute, without their Python wrappers
    add = np.add.reduce
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a = add(d1 * d1, -1)
    e = add(d2 * d2, -1)
    f = add(d2 * r, -1)
    c = add(d1 * r, -1)
    b = add(d1 * d2, -1)
    denom = a * e - b * b
    eps = 1e-12
    s = np.where(denom > eps, _unit_clip((b * f - c * e) / np.maximum(denom, eps), 0.0, 1.0), 0.0)
    t = (b * s + f) / np.maximum(e, eps)
    t_cl = _unit_clip(t, 0.0, 1.0)
    s = np.where(t < 0.0, _unit_clip(-c / np.maximum(a, eps), 0.0, 1.0),
                 np.where(t > 1.0, _unit_clip((b - c) / np.maximum(a, eps), 0.0, 1.0), s))
    c1 = p1 + d1 * s[..., None]
    c2 = p2 + d2 * t_cl[..., None]
    gap = c1 - c2
    return np.sqrt(add(gap * gap, -1))


def torsos_penetrate(distance: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """Whether torso capsule axes ``distance`` apart overlap (with ``margin`` m of clearance required)."""
    return distance < 2 * TORSO_RADIUS + margin
