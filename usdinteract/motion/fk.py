"""Vectorized forward kinematics: one pass over joints, all frames at once."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from .quat import qmul, qrotate, qunit
from .skeleton import Skeleton

FEW_FRAMES = 256   # up to this many frames, forward_kinematics goes depth by depth (measured: 1.2-2.3x at
#                    1-200 frames of a 21- or 29-joint skeleton, 0.8x at 1,800)


@lru_cache(maxsize=64)
def _depth_levels(parents: tuple[int, ...]) -> tuple[np.ndarray, list[tuple[np.ndarray, np.ndarray]]]:
    """The roots of a hierarchy, and per depth below them (its joints, their parents)."""
    depth = np.zeros(len(parents), np.int64)
    for j, p in enumerate(parents):
        depth[j] = 0 if p < 0 else depth[p] + 1
    par = np.array(parents, np.int64)
    return np.nonzero(depth == 0)[0], [(np.nonzero(depth == d)[0], par[depth == d])
                                       for d in range(1, int(depth.max(initial=0)) + 1)]


def forward_kinematics(
    skeleton: Skeleton, rotations: np.ndarray, translations: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """World joint rotations (F, J, 4; x, y, z, w) and positions (F, J, 3).

    ``rotations`` are local (F, J, 4) quaternions, ``translations`` local
    (F, J, 3) translations from the parent. The loop runs over joints (tens),
    never over frames.
    """
    rotations = np.asarray(rotations, dtype=np.float64)
    translations = np.asarray(translations, dtype=np.float64)
    nf, nj = rotations.shape[:2]
    local = qunit(rotations)
    gq = np.empty((nf, nj, 4))
    gp = np.empty((nf, nj, 3))
    if nf <= FEW_FRAMES:
        # a few frames: the fixed cost of each product is what counts, so the joints of one depth go together
        # (the same products, element by element: the same bits)
        roots, levels = _depth_levels(tuple(int(p) for p in skeleton.parents))
        gq[:, roots] = local[:, roots]
        gp[:, roots] = translations[:, roots]
        for js, ps in levels:
            pq = gq[:, ps]
            gq[:, js] = qmul(pq, local[:, js])
            gp[:, js] = gp[:, ps] + qrotate(pq, translations[:, js])
        return gq, gp
    for j in range(nj):
        p = skeleton.parents[j]
        if p < 0:
            gq[:, j] = local[:, j]
            gp[:, j] = translations[:, j]
        else:
            gq[:, j] = qmul(gq[:, p], local[:, j])
            gp[:, j] = gp[:, p] + qrotate(gq[:, p], translations[:, j])
    return gq, gp


def end_site_positions(
    skeleton: Skeleton, world_rotations: np.ndarray, world_positions: np.ndarray
) -> dict[int, np.ndarray]:
    """World positions (F, 3) of each End Site, keyed by its parent joint."""
    out: dict[int, np.ndarray] = {}
    for j, off in skeleton.end_sites.items():
        out[j] = world_positions[:, j] + qrotate(world_rotations[:, j], np.broadcast_to(off, world_positions[:, j].shape))
    return out


def world_components(
    skeleton: Skeleton, rotations: np.ndarray, translations: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`forward_kinematics` components first, frames last: world rotations (4, J, F), positions (3, J, F).

    The same values bit for bit (the same products and sums in the same
    order), but every step runs over one long contiguous row of frames into
    preallocated rows: about twice as fast on thousands of frames, and what
    a caller that wants rows per component (a skinning) takes as is.
    """
    return chain_components(np.asarray(skeleton.parents).tolist(), rotations, translations)


def chain_components(parents: list[int], rotations: np.ndarray, translations: np.ndarray,
                     joints: list[int] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`world_components` of the joints ``joints`` (default all; sorted, each one's parent among them or
    a root) of a skeleton with ``parents``: (4, K, F), (3, K, F) in ``joints`` order."""
    rotations = np.asarray(rotations, dtype=np.float64)
    translations = np.asarray(translations, dtype=np.float64)
    if joints is None:
        joints = list(range(rotations.shape[1]))
    at = {j: k for k, j in enumerate(joints)}
    local_parents = [at[parents[j]] if parents[j] >= 0 else -1 for j in joints]
    nf, nj = rotations.shape[0], len(joints)
    # components first, frames last, copied joint by joint (a (F, 4) -> (4, F) transpose each: numpy's copy of
    # the whole (F, K, 4) -> (4, K, F) transpose runs several times slower)
    lq, lt = np.empty((4, nj, nf)), np.empty((3, nj, nf))
    for k, j in enumerate(joints):
        lq[:, k] = rotations[:, j].T
        lt[:, k] = translations[:, j].T
    # normalized as forward_kinematics does: np.linalg.norm over the last axis sums the squares in order
    norm = np.multiply(lq[0], lq[0])
    t, u = np.empty((nj, nf)), np.empty(nf)
    for c in (1, 2, 3):
        np.add(norm, np.multiply(lq[c], lq[c], out=t), out=norm)
    np.divide(lq, np.sqrt(norm, out=norm), out=lq)
    t = t[0]
    gq = np.empty((4, nj, nf))
    gp = np.empty((3, nj, nf))
    tv = np.empty((3, nf))
    mul = np.multiply
    for j, p in enumerate(local_parents):
        if p < 0:
            gq[:, j] = lq[:, j]
            gp[:, j] = lt[:, j]
            continue
        ax, ay, az, aw = gq[:, p]
        bx, by, bz, bw = lq[:, j]
        ox, oy, oz, ow = gq[:, j]
        # quat.qmul, term by term: ((aw bx + ax bw) + ay bz) - az by, ...
        mul(aw, bx, out=ox), mul(ax, bw, out=t), np.add(ox, t, out=ox), mul(ay, bz, out=t), np.add(ox, t, out=ox)
        mul(az, by, out=t), np.subtract(ox, t, out=ox)
        mul(aw, by, out=oy), mul(ax, bz, out=t), np.subtract(oy, t, out=oy), mul(ay, bw, out=t)
        np.add(oy, t, out=oy), mul(az, bx, out=t), np.add(oy, t, out=oy)
        mul(aw, bz, out=oz), mul(ax, by, out=t), np.add(oz, t, out=oz), mul(ay, bx, out=t)
        np.subtract(oz, t, out=oz), mul(az, bw, out=t), np.add(oz, t, out=oz)
        mul(aw, bw, out=ow), mul(ax, bx, out=t), np.subtract(ow, t, out=ow), mul(ay, by, out=t)
        np.subtract(ow, t, out=ow), mul(az, bz, out=t), np.subtract(ow, t, out=ow)
        # quat.qrotate of the local offset by the parent's world rotation: t = 2 (u x v); v + w t + u x t
        v = lt[:, j]
        for i, (a, b, c, d) in enumerate(((ay, 2, az, 1), (az, 0, ax, 2), (ax, 1, ay, 0))):
            mul(a, v[b], out=tv[i]), mul(c, v[d], out=t), np.subtract(tv[i], t, out=tv[i]), mul(tv[i], 2.0, out=tv[i])
        for i, (a, b, c, d) in enumerate(((ay, 2, az, 1), (az, 0, ax, 2), (ax, 1, ay, 0))):
            o = gp[i, j]
            mul(aw, tv[i], out=u), np.add(v[i], u, out=u)
            mul(a, tv[b], out=o), mul(c, tv[d], out=t), np.subtract(o, t, out=o)
            np.add(u, o, out=o), np.add(gp[i, p], o, out=o)
    return gq, gp


def qmul_components(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """:func:`usdinteract.motion.quat.qmul` on quaternions components first, (4, ...) (bit for bit; the
    components broadcast, each a contiguous row when the caller lays frames last)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    # each component written into the result (np.stack's values, without its extra pass)
    out = np.empty((4, *np.broadcast_shapes(ax.shape, bx.shape)), dtype=np.result_type(a, b))
    out[0] = aw * bx + ax * bw + ay * bz - az * by
    out[1] = aw * by - ax * bz + ay * bw + az * bx
    out[2] = aw * bz + ax * by - ay * bx + az * bw
    out[3] = aw * bw - ax * bx - ay * by - az * bz
    return out


def qrotate_components(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """:func:`usdinteract.motion.quat.qrotate` components first: vectors (3, ...) by quaternions (4, ...)."""
    qx, qy, qz, qw = q
    vx, vy, vz = v
    tx = 2.0 * (qy * vz - qz * vy)
    ty = 2.0 * (qz * vx - qx * vz)
    tz = 2.0 * (qx * vy - qy * vx)
    out = np.empty((3, *np.broadcast_shapes(qx.shape, vx.shape)), dtype=np.result_type(q, v))
    out[0] = vx + qw * tx + (qy * tz - qz * ty)
    out[1] = vy + qw * ty + (qz * tx - qx * tz)
    out[2] = vz + qw * tz + (qx * ty - qy * tx)
    return out
