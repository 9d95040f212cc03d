"""motion.ik.place_feet's legs solved components first (rows of frames) and the lowered frames' chains
gathered alone: the same rotations and translations to the bit as the (F, 3) / (F, 4) solve it replaced,
kept here as the reference, on varied poses, targets out of reach, lowered hips and degenerate knees."""

from __future__ import annotations

import numpy as np
import pytest

from usdinteract.motion.fk import chain_components, forward_kinematics
from usdinteract.motion.ik import (
    MAX_HIPS_DROP,
    SOFT,
    STRAIGHT,
    drop_for_targets,
    leg_chains,
    place_feet,
    shortest_arc,
)
from usdinteract.motion.quat import qmul, qrotate, qunit, vdot, vnorm


def _unit(v):
    n = vnorm(v)[..., None]
    return v / np.maximum(n, 1e-12)


def _conj(q):
    return q * np.array([-1.0, -1.0, -1.0, 1.0])


def _two_bone_points(start, target, pole, upper_len, lower_len, max_stretch=0.9995):
    start = np.atleast_2d(np.asarray(start, dtype=np.float64))
    target = np.atleast_2d(np.asarray(target, dtype=np.float64))
    pole = np.atleast_2d(np.asarray(pole, dtype=np.float64))
    a, b = np.asarray(upper_len, dtype=np.float64), np.asarray(lower_len, dtype=np.float64)
    span = target - start
    dist = vnorm(span)
    u = _unit(span)
    d = np.clip(dist, np.abs(a - b) + 1e-6, (a + b) * max_stretch)
    along = (a * a - b * b + d * d) / (2.0 * d)
    height = np.sqrt(np.maximum(a * a - along * along, 0.0))
    p = pole - vdot(pole, u)[:, None] * u
    bad = vnorm(p) < 1e-6
    if np.any(bad):
        alt = np.cross(u[bad], [1.0, 0.0, 0.0])
        alt[vnorm(alt) < 1e-6] = [0.0, 0.0, 1.0]
        p[bad] = alt
    p = _unit(p)
    mid = start + u * along[:, None] + p * height[:, None]
    end = start + u * d[:, None]
    return mid, end, p


def _soft_reach(h, target, soft, straight):
    d = target - h
    dist = vnorm(d)
    room = np.maximum(straight - soft, 1e-9)
    beyond = np.maximum(dist - soft, 0.0)
    eased = np.where(dist > soft, soft + room * -np.expm1(-np.minimum(beyond / room, 700.0)), dist)
    return h + d * (eased / np.maximum(dist, 1e-12))[:, None]


def _with_ancestors(parents, joints):
    need = set()
    for j in joints:
        while j >= 0 and j not in need:
            need.add(j)
            j = parents[j]
    return sorted(need)


def _reference(skeleton, rotations, translations, targets, *, max_drop=MAX_HIPS_DROP, drop=None, bones=None):
    """place_feet as it was: (F, 3) / (F, 4) rows, the lowered frames' whole frames re-solved."""
    rot = np.array(rotations, dtype=np.float64)
    tr = np.array(translations, dtype=np.float64)
    chains = leg_chains(skeleton)
    targets = {s: t for s, t in targets.items() if s in chains}
    if not targets or len(rot) == 0:
        return rot, tr
    pelvis = skeleton.roles.get("hips", int(np.nonzero(np.asarray(skeleton.parents) < 0)[0][0]))
    parents = [int(p) for p in skeleton.parents]
    order = _with_ancestors(parents, [*(j for c in chains.values() for j in c), pelvis])
    cq, cp = chain_components(parents, rot, tr, order)
    col = {j: i for i, j in enumerate(order)}

    def gq(j):
        return cq[:, col[j]].T

    def gp(j):
        return cp[:, col[j]].T

    goals = dict(targets)
    reach = {}
    for side, (h, k, f) in chains.items():
        length = vnorm(tr[:, k]) + vnorm(tr[:, f])
        reach[side] = (gp(h), length, np.minimum(vnorm(gp(f) - gp(h)), STRAIGHT * length))
    if drop is None:
        drop = drop_for_targets(reach, {s: t[0] for s, t in targets.items()}, max_drop)
    drop = np.clip(np.asarray(drop, dtype=np.float64), -max_drop, 0.0)
    low = drop < 0
    if np.any(low):
        for side, (_, _, foot) in chains.items():
            goals.setdefault(side, (gp(foot).copy(), gq(foot).copy()))
        parent = skeleton.parents[pelvis]
        down = np.zeros((len(rot), 3))
        down[:, 1] = drop
        if parent >= 0:
            down = qrotate(_conj(gq(parent)), down)
        tr[:, pelvis] += down
        cq[:, :, low], cp[:, :, low] = chain_components(parents, rot[low], tr[low], order)
    for side, (pos, foot_rot) in goals.items():
        hip, knee, foot = chains[side]
        h, k, f = gp(hip), gp(knee), gp(foot)
        _, length, own = reach[side]
        pos = _soft_reach(h, pos, np.maximum(SOFT * length, own), STRAIGHT * length)
        if bones is not None and side in bones:
            upper, lower = bones[side]
        else:
            upper, lower = vnorm(tr[:, knee]).mean(), vnorm(tr[:, foot]).mean()
        new_k, new_f, _ = _two_bone_points(h, pos, k - 0.5 * (h + f), upper, lower)
        r1 = shortest_arc(k - h, new_k - h).as_quat()
        r2 = shortest_arc(qrotate(r1, f - k), new_f - new_k).as_quat()
        thigh = qmul(r1, gq(hip))
        shin = qmul(qmul(r2, r1), gq(knee))
        parent = skeleton.parents[hip]
        rot[:, hip] = qmul(_conj(gq(parent)), thigh) if parent >= 0 else thigh
        rot[:, knee] = qmul(_conj(thigh), shin)
        foot_rot = np.asarray(foot_rot, dtype=np.float64)
        rot[:, foot] = qmul(_conj(shin), qunit(foot_rot))
    return rot, tr


def _case(builtin_lib, seed, degenerate):
    clip = builtin_lib.unit_motion(builtin_lib.unit("builtin_walk"))
    sk = clip.skeleton
    rng = np.random.default_rng(seed)
    n = 700
    at = rng.integers(0, len(clip.rotations), n)
    rot = clip.rotations[at] * rng.uniform(0.7, 1.3, (n, 1, 1))      # not unit: the FK normalizes
    rot = rot + rng.normal(0.0, 0.05, rot.shape)
    tr = clip.translations[at] + rng.normal(0.0, 0.003, clip.translations[at].shape)
    chains = leg_chains(sk)
    if degenerate:
        # straight legs along the shin (knee on the hip-foot line): the pole falls back to a perpendicular
        for _, knee, foot in chains.values():
            rot[: n // 3, knee] = [0.0, 0.0, 0.0, 1.0]
            tr[: n // 3, foot] = tr[: n // 3, knee] * 1.1
    gq, gp = forward_kinematics(sk, rot, tr)
    targets = {}
    for s, (h, _, f) in chains.items():
        pos = gp[:, f] + rng.normal(0.0, 0.12, (n, 3))                 # some far out of reach
        if degenerate:
            pos[: n // 3] = gp[: n // 3, h] + 0.8 * (gp[: n // 3, f] - gp[: n // 3, h])
        q = gq[:, f] + rng.normal(0.0, 0.1, (n, 4))
        targets[s] = (pos, q * rng.uniform(0.5, 2.0, (n, 1)))
    return sk, rot, tr, targets, rng


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("degenerate", [False, True])
def test_place_feet_rows_is_the_reference_to_the_bit(builtin_lib, seed, degenerate):
    sk, rot, tr, targets, rng = _case(builtin_lib, seed, degenerate)
    n = len(rot)
    chains = leg_chains(sk)
    drops = [None, np.minimum(rng.normal(-0.02, 0.05, n), 0.0), np.zeros(n)]
    bones = {s: (rng.uniform(0.35, 0.45, n), rng.uniform(0.35, 0.45, n)) for s in chains}
    for drop in drops:
        for b in (None, bones):
            for tg in (targets, {s: t for s, t in list(targets.items())[:1]}):
                want = _reference(sk, rot, tr, tg, drop=drop, bones=b)
                got = place_feet(sk, rot, tr, tg, drop=drop, bones=b)
                r, t = rot.copy(), tr.copy()
                place_feet(sk, r, t, tg, drop=drop, bones=b, in_place=True)
                for w, g, i in zip(want, got, (r, t), strict=True):
                    assert w.tobytes() == g.tobytes() == i.tobytes()


def test_rotvec_quaternions_rows_are_scipys_to_the_bit():
    from scipy.spatial.transform import Rotation

    from usdinteract.motion import ik

    rng = np.random.default_rng(7)
    axis = rng.normal(size=(200_000, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    # angles about the series' 1e-3 rad edge, tiny, zero, up to pi and beyond (unwrapped vectors)
    angle = np.concatenate([rng.uniform(0.0, np.pi, 80_000), 1e-3 * (1.0 + rng.normal(0.0, 1e-6, 40_000)),
                            10.0 ** rng.uniform(-12, -2, 40_000), np.zeros(1_000), rng.uniform(np.pi, 20.0, 39_000)])
    rv = axis * angle[:, None]
    rv[:10] = 0.0
    want = Rotation.from_rotvec(rv).as_quat()
    got = ik._quat_rows(np.ascontiguousarray(rv.T)).T
    assert want.tobytes() == np.ascontiguousarray(got).tobytes()
