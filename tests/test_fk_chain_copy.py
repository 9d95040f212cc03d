"""motion.fk.chain_components with the chains' joints copied components first one joint at a time (an
(F, 4) -> (4, F) transpose each) instead of numpy's copy of the whole (F, K, 4) -> (4, K, F) transpose: the
same world components to the bit as the code before (kept here verbatim)."""

from __future__ import annotations

import numpy as np

from usdinteract.motion.fk import chain_components


def _ref_chain_components(parents: list[int], rotations: np.ndarray, translations: np.ndarray,
                     joints: list[int] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """chain_components as written before joints were copied one by one (verbatim)."""
    rotations = np.asarray(rotations, dtype=np.float64)
    translations = np.asarray(translations, dtype=np.float64)
    if joints is None:
        joints = list(range(rotations.shape[1]))
    at = {j: k for k, j in enumerate(joints)}
    local_parents = [at[parents[j]] if parents[j] >= 0 else -1 for j in joints]
    nf, nj = rotations.shape[0], len(joints)
    pick = slice(None) if nj == rotations.shape[1] else joints
    lq = np.ascontiguousarray(rotations[:, pick].transpose(2, 1, 0))
    lt = np.ascontiguousarray(translations[:, pick].transpose(2, 1, 0))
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


def test_chain_components_match_reference_to_the_bit():
    rng = np.random.default_rng(3)
    parents = [-1, 0, 1, 2, 0, 4, 5, 6, 1, 8, 9, 10, 11, -1, 13]
    for frames in (0, 1, 5, 257, 3000):
        rot = rng.normal(size=(frames, 15, 4))
        tr = rng.normal(size=(frames, 15, 3))
        cases = [(rot, tr), (rot.astype(np.float32), tr.astype(np.float32)),
                 (rot[::-1], tr[::-1]), (np.asfortranarray(rot), tr.tolist() if frames == 5 else tr)]
        for r, t in cases:
            for joints in (None, [0, 1, 2, 3], [0, 4, 5, 6, 7, 13, 14], [13, 14], list(range(15))):
                new = chain_components(parents, r, t, joints)
                ref = _ref_chain_components(parents, r, t, joints)
                for a, b in zip(new, ref, strict=True):
                    assert a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()
