"""Ranking a deciding character's candidates: Eq. 1 (density, usage, preference) minus a wait term, plus the
strategy's, a new opponent's, a spatial join's and a group's bonuses (see :mod:`.candidates`).
"""

from __future__ import annotations

import operator
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from ..ground import compose_pose, compose_xz
from .candidate_data import NEW_PAIR, SPATIAL_JOIN, CandidateBlock

if TYPE_CHECKING:
    from .locomotion import Locomotion
    from .prepared import PreparedPatches
    from .scoring import Scorer
    from .settings import ComposerSettings
    from .strategy import CrowdStrategy
    from .timelines import Timelines


class CandidateRanking:
    """The scoring half of :class:`.candidates.CandidateSearch` (which generates the candidates and holds what
    this reads: the timelines, the table's rows, settings, scorer, strategy and seeded draws, and who is near)."""

    prepared: PreparedPatches
    timelines: Timelines
    locomotion: Locomotion
    scorer: Scorer
    settings: ComposerSettings
    strategy: CrowdStrategy
    rng: np.random.Generator
    fps: float

    def rank(self, blocks: Sequence[CandidateBlock], c: int, t: int,
             top: int | None = None) -> tuple[np.ndarray, CandidateBlock, np.ndarray]:
        """Eq. 1 minus the wait term (plus the strategy's bonus) for all candidates: (order best first, them, scores).

        Candidates whose estimated wait for their mover is over the cap are
        dropped before anything is planned (the composer applies the cap
        exactly once the walk is planned). With ``top``, only the first
        ``top`` of the order are the full ranking's: the density and join
        terms (the costly ones) are computed only for the candidates that
        their bounds leave a chance of being among those, the others score
        -inf and come last.
        """
        block = CandidateBlock.concatenate(blocks) if len(blocks) > 1 else blocks[0]
        # gathering a new pair or a group, the one who stays waits as long as its patience
        cap = np.where((block.join == NEW_PAIR) | (block.role3 >= 0), self.patience(c, t), self.settings.max_wait)
        cap = self.strategy.wait_caps(block, cap)
        keep = np.nonzero(block.delay - block.walk <= cap + 1e-9)[0]
        if keep.size < len(block):
            block = block.take(keep)
        if not len(block):
            return np.zeros(0, np.int64), block, np.zeros(0)
        # preferences as they stand when c's next patch can launch (a lookahead decides ahead of that)
        when = max(t, int(self.timelines.busy_until[c])) / self.fps
        bonus = self.strategy.score_bonus(block)
        opponent = self.opponent_bonus(block)
        group = self.settings.switching * self.settings.group_weight * (block.role3 >= 0)
        chance = self._contenders(block, c, t, when, bonus, opponent, group, top)
        if chance is None:
            density, join = self.density(block), self.join_bonus(block, c, t)
            scores = self.scorer.score(block.patch, density, when) - self.settings.wait_weight * block.delay \
                + bonus + opponent + join + group
        else:
            part = block.take(chance)

            def at(v):
                return v[chance] if isinstance(v, np.ndarray) else v

            # the same sums as above, element by element, on the contenders
            scores = np.full(len(block), -np.inf)
            scores[chance] = self.scorer.score(part.patch, self.density(part), when) \
                - self.settings.wait_weight * part.delay + at(bonus) + at(opponent) \
                + self.join_bonus(block, c, t, chance) + at(group)
        tie = self.rng.random(len(block))
        order = np.lexsort((tie, block.start, -scores.round(6)))
        return order, block, scores

    def _contenders(self, block: CandidateBlock, c: int, t: int, when: float, bonus, opponent, group,
                    top: int | None) -> np.ndarray | None:
        """The candidates that may rank among the first ``top`` whatever their density and join terms (None: all).

        The density term lies in (0, w_d], the join bonus is 0 or its weight
        (known for spatial joins, possible for candidates with spatial rows):
        one whose highest score is below the ``top``-th best lowest score
        (less a margin far above rounding) cannot make it.
        """
        k = len(block)
        if top is None or k <= top:
            return None
        wd = self.scorer.weights[0]
        weight = max(self.settings.switching * self.settings.join_weight, 0.0)
        spatial = block.join == SPATIAL_JOIN
        maybe = spatial | (self._has_spatial[block.patch] & (block.delay <= self.settings.join_delay))
        base = self.scorer.score(block.patch, np.zeros(k), when) - self.settings.wait_weight * block.delay \
            + bonus + opponent + group
        lo = base - wd + weight * spatial
        hi = base + weight * maybe
        least = np.partition(lo, k - top)[k - top]
        chance = np.nonzero(hi >= least - 1.0)[0]
        return None if chance.size == k else chance

    def opponent_bonus(self, block: CandidateBlock) -> np.ndarray | float:
        """``switching`` x ``opponent_weight`` for each candidate whose two characters have not fought yet, less
        ``switching`` x ``repeat_weight`` for each patch beyond ``repeat_free`` that its pair has fought in a
        row (not in hero mode)."""
        weight = self.settings.switching * self.settings.opponent_weight
        if weight <= 0.0:
            return 0.0
        # whether each has met the other, by map in C (a generator's frame per candidate costs more), then negated
        met = self.timelines.met
        bonus = weight * ~np.fromiter(map(operator.contains, map(met.__getitem__, block.role1.tolist()),
                                          block.role2.tolist()), bool, len(block))
        repeat = self.settings.switching * self.settings.repeat_weight
        # hero mode's challengers fight the hero until one is down: its strategy picks the opponents
        if repeat > 0.0 and not self.strategy.hero:
            # real mocap's pairs end a patch standing ready for another (a step back, a walk in, a row both play
            # on), so they re-formed however much a new partner scored: one opponent a minute. The longer a duel
            # runs, the more a change is worth.
            tl = self.timelines
            same = (tl.partner[block.role1] == block.role2) & (block.role3 < 0)
            bonus = bonus - repeat * np.where(same, np.maximum(tl.streak[block.role1] - self.settings.repeat_free, 0),
                                              0)
        return bonus

    def join_bonus(self, block: CandidateBlock, c: int, t: int,
                   only: np.ndarray | None = None) -> np.ndarray | float:
        """``switching`` x ``join_weight`` for each spatial join, and for each candidate that a character free
        nearby could join in time through one of the table's spatial rows (one against two): it stands close
        enough to a newcomer slot (``walk_lower_bound``), in the pose the row's newcomer starts in.

        ``only`` (sorted indices): those candidates' bonuses alone, the same as in the whole block's (the
        characters free nearby are still gathered around all of them).
        """
        weight = self.settings.switching * self.settings.join_weight
        if weight <= 0.0 or not len(block):
            return 0.0
        tl, rows, fps = self.timelines, self.rows, self.fps
        out = block.join == SPATIAL_JOIN
        k = np.nonzero(self._has_spatial[block.patch] & ~out & (block.delay <= self.settings.join_delay))[0]
        if only is not None:
            out = out[only]
        if not k.size:
            return weight * out
        radius = self.settings.mover_radius
        at_k = block.placement[k, :2]
        lo, hi = np.minimum.reduce(at_k) - radius, np.maximum.reduce(at_k) + radius
        pool = self.movers_near(lo, hi, int(np.maximum.reduce(block.start[k])) + self._row_start_max, (c,))
        if only is not None:
            # the candidates asked for, as positions in ``out``
            at = np.searchsorted(only, k)
            mine = (at < only.size) & (only[np.minimum(at, only.size - 1)] == k)
            k, pos = k[mine], at[mine]
            if not k.size:
                return weight * out
        else:
            pos = k
        if not pool.size:
            return weight * out
        free = np.maximum(tl.busy_until[pool], t)
        # the (candidate, row) pairs that exist (most patches have few spatial rows: the table pads to R)
        r = rows.spatial_rows[block.patch[k]]                                                      # (K', R)
        vk, vr = np.nonzero(r >= 0)
        rid = r[vk, vr]                                                                            # (V,)
        begin = block.start[k[vk]] + rows.start[rid]
        need_code = self.start_codes[rows.target[rid], rows.newcomer_role[rid] - 1]
        codes = self.pose_codes(pool)
        # only those free before some row starts, standing in some row's newcomer pose, can count: the tests
        # below on the rest alone (the same pairs, in the same order)
        wanted = np.zeros(len(self._codes) + 1, bool)      # by pose code; -1 (no patch's start pose) stays False
        wanted[need_code] = True
        can = (free < np.maximum.reduce(begin)) & wanted[codes]
        if not can.all():
            pool, free, codes = pool[can], free[can], codes[can]
            if not pool.size:
                return weight * out
        where = tl.root[pool, np.minimum(free, tl.length - 1)]
        wx, wz = where[:, 0].copy(), where[:, 1].copy()
        place = block.placement[k[vk]]
        local = rows.newcomer_slot[rid]
        sx, sz = compose_xz(place, local)          # the slots' x, z (compose_pose's), (V,) each
        fastest = self.locomotion.fastest
        # the walking speed alone rules most out: first a box test no pair that passes the exact one fails (the
        # furthest any mover could walk to each slot, with a margin for rounding), then the exact test on the
        # pairs left, then the estimate only for the rest
        reach = np.maximum((begin - np.minimum.reduce(free)) * fastest / fps, 0.15) * (1.0 + 1e-6) + 1e-9
        d2 = sx[:, None] - wx                                                                      # (V, M)
        np.multiply(d2, d2, out=d2)
        dz2 = sz[:, None] - wz
        np.multiply(dz2, dz2, out=dz2)
        d2 += dz2
        cv, cm = (d2 <= (reach * reach)[:, None]).nonzero()
        if not cv.size:
            return weight * out
        lead = begin[cv] - free[cm]
        dist = np.hypot(sx[cv] - wx[cm], sz[cv] - wz[cm])       # the same differences as the box test's
        cand = k[vk[cv]]
        ok = (lead > 0) & ((lead * fastest >= dist * fps) | (dist <= 0.15)) & (need_code[cv] == codes[cm]) \
            & (pool[cm] != block.role1[cand]) & (pool[cm] != block.role2[cand])
        vv, mm = cv[ok], cm[ok]
        if vv.size:
            slots = compose_pose(place[vv], local[vv])        # the whole poses of those slots alone
            need = self.locomotion.walk_lower_bound(where[mm], slots, self.walk_pose) * fps
            out[pos[vk[cv]][ok][lead[ok] >= need]] = True
        return weight * out

    def density(self, block: CandidateBlock) -> np.ndarray:
        """Per candidate, the characters (other than its own) within ``density_radius`` of where it plays."""
        tl = self.timelines
        radius = self.settings.density_radius
        cx, cz = compose_xz(block.placement, self.prepared.centres[block.patch])
        near = tl.nearby(np.array([np.minimum.reduce(cx) - radius, np.minimum.reduce(cz) - radius]),
                         np.array([np.maximum.reduce(cx) + radius, np.maximum.reduce(cz) + radius]))
        if not near.size:
            return np.zeros(len(block))
        # everyone near where it stands at each candidate's launch: (K, M) rows of the (n * frames, 3) roots
        frames = tl.length
        flat = near * frames + np.minimum(block.start, frames - 1)[:, None]
        where = tl.root.reshape(-1, 3).take(flat, axis=0)                                        # (K, M, 3)
        dist = np.hypot(where[..., 0] - cx[:, None], where[..., 1] - cz[:, None])
        own = np.logical_or.reduce(near == block.roles()[:, :, None], axis=0)              # (K, M)
        # np.count_nonzero's count along an axis (its Python wrapper sums the mask as ints: so does add.reduce)
        return np.add.reduce((dist <= radius) & ~own, axis=1).astype(float)
