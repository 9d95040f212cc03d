"""The ranking's fast paths give the reference computations' results to the bit (issue 13: cheaper per call)."""

from __future__ import annotations

import numpy as np

from usdinteract import ground
from usdinteract.compose.candidate_data import SPATIAL_JOIN, CandidateBlock
from usdinteract.compose.composer import Composer


def _join_ref(search, block: CandidateBlock, c: int, t: int) -> np.ndarray:
    """The join bonus as first written: every slot's whole pose, the (V, M) differences kept for the exact test."""
    weight = search.settings.switching * search.settings.join_weight
    tl, rows, fps = search.timelines, search.rows, search.fps
    out = block.join == SPATIAL_JOIN
    k = np.nonzero(search._has_spatial[block.patch] & ~out & (block.delay <= search.settings.join_delay))[0]
    if not k.size:
        return weight * out
    radius = search.settings.mover_radius
    at_k = block.placement[k, :2]
    pool = search.movers_near(at_k.min(0) - radius, at_k.max(0) + radius,
                              int(block.start[k].max()) + search._row_start_max, (c,))
    if not pool.size:
        return weight * out
    free = np.maximum(tl.busy_until[pool], t)
    r = rows.spatial_rows[block.patch[k]]
    vk, vr = np.nonzero(r >= 0)
    rid = r[vk, vr]
    begin = block.start[k[vk]] + rows.start[rid]
    need_code = search.start_codes[rows.target[rid], rows.newcomer_role[rid] - 1]
    codes = search.pose_codes(pool)
    where = tl.root[pool, np.minimum(free, tl.length - 1)]
    slots = ground.compose_pose(block.placement[k[vk]], rows.newcomer_slot[rid])
    fastest = search.locomotion.fastest
    dx = slots[:, None, 0] - where[None, :, 0]
    dz = slots[:, None, 1] - where[None, :, 1]
    lead = begin[:, None] - free[None, :]
    dist = np.hypot(dx, dz)
    cand = k[vk]
    ok = (lead > 0) & ((lead * fastest >= dist * fps) | (dist <= 0.15)) & (need_code[:, None] == codes[None, :]) \
        & (pool[None, :] != block.role1[cand][:, None]) & (pool[None, :] != block.role2[cand][:, None])
    vv, mm = ok.nonzero()
    if vv.size:
        need = search.locomotion.walk_lower_bound(where[mm], slots[vv], search.walk_pose) * fps
        out[k[vk[vv]][lead[vv, mm] >= need]] = True
    return weight * out


def _decision_blocks(comp: Composer):
    """(character, its candidates as one block) for every character in play with candidates at ``comp.now``."""
    for c in range(comp.n):
        if comp.timelines.enter[c] < 0 or comp.timelines.exit[c] >= 0:
            continue
        blocks = comp.search.for_character(c, comp.now)
        if blocks and sum(len(k) for k in blocks):
            yield c, CandidateBlock.concatenate(blocks) if len(blocks) > 1 else blocks[0]


def test_join_bonus_is_the_reference(builtin_lib, builtin_patches, builtin_table, builtin_tracks):
    comp = Composer(builtin_lib, builtin_patches, builtin_table, characters=60, seconds=12.0, seed=2,
                    tracks=builtin_tracks)
    comp.step(6.0)
    search, t, compared, joined = comp.search, comp.now, 0, 0
    rng = np.random.default_rng(3)
    for c, block in _decision_blocks(comp):
        want = np.broadcast_to(_join_ref(search, block, c, t), len(block))
        got = np.broadcast_to(search.join_bonus(block, c, t), len(block))
        assert got.tobytes() == want.tobytes()
        only = np.sort(rng.choice(len(block), max(1, len(block) // 2), replace=False))
        part = np.broadcast_to(search.join_bonus(block, c, t, only), only.size)
        assert part.tobytes() == want[only].tobytes()
        compared += 1
        joined += int(np.count_nonzero(want[block.join != SPATIAL_JOIN]))
    assert compared > 10 and joined


def _density_ref(search, block: CandidateBlock) -> np.ndarray:
    tl, radius = search.timelines, search.settings.density_radius
    cx, cz = ground.compose_xz(block.placement, search.prepared.centres[block.patch])
    near = tl.nearby(np.array([cx.min() - radius, cz.min() - radius]), np.array([cx.max() + radius, cz.max() + radius]))
    if not near.size:
        return np.zeros(len(block))
    where = tl.root[near[None, :], np.minimum(block.start, tl.length - 1)[:, None]]
    dist = np.hypot(where[..., 0] - cx[:, None], where[..., 1] - cz[:, None])
    own = (near == block.roles()[:, :, None]).any(axis=0)
    return np.count_nonzero((dist <= radius) & ~own, axis=1).astype(float)


def test_opponent_bonus_and_density_are_the_reference(builtin_lib, builtin_patches, builtin_table, builtin_tracks):
    comp = Composer(builtin_lib, builtin_patches, builtin_table, characters=60, seconds=12.0, seed=2,
                    tracks=builtin_tracks)
    comp.step(6.0)
    search, compared, crowded = comp.search, 0, 0
    s = search.settings
    weight, repeat = s.switching * s.opponent_weight, s.switching * s.repeat_weight
    tl = comp.timelines
    met, repeated = tl.met, 0
    for _c, block in _decision_blocks(comp):
        pairs = zip(block.role1.tolist(), block.role2.tolist(), block.role3.tolist(), strict=True)
        want = np.array([weight * (b not in met[a]) - (repeat * max(int(tl.streak[a]) - s.repeat_free, 0)
                                                       if tl.partner[a] == b and r3 < 0 else 0.0)
                         for a, b, r3 in pairs])
        repeated += int(np.count_nonzero(want < 0))
        assert search.opponent_bonus(block).tobytes() == want.tobytes()
        want = _density_ref(search, block)
        assert search.density(block).tobytes() == want.tobytes()
        compared += 1
        crowded += int(np.count_nonzero(want))
    assert compared > 10 and crowded and repeated
