"""What a character could do next, as arrays of candidates (ranked by :mod:`.ranking`: Eq. 1 and a wait term).

A character looks for its next patch shortly before its current one ends
(so whoever joins it can walk over while it still plays) and whenever it is
free. Its candidates:

- temporal joins from the table after its last patch: both carry on, or it
  carries on and a free or soon-free character nearby is brought over (a
  *mover*, walked there by the locomotion planner, getting up first if it is
  down);
- spatial joins onto ongoing patches nearby: it walks to the newcomer's slot
  and joins through one of that patch's characters, who is carried through;
- new pairs with a free character nearby: the patches whose standard start
  configuration is nearest to the two as they stand (Eq. 2 and 3); the other
  walks over, or (partners switching) it walks over to the other, or both
  walk to meet halfway: a character whose patch is ending may disengage and
  go to someone else;
- new groups: a patch of three or four characters placed where it stands in
  one of its roles, each other role's slot taken by the nearest free
  character standing in that role's pose, who walks over (several movers,
  each walk planned and collision-tested); and, after its patch, the table's
  temporal rows into a group patch that it carries on into (a duel grows
  into one against two), the other roles filled the same way.

When a patch use is committed, the characters free nearby are offered its
spatial rows (:meth:`CandidateSearch.recruits`): one walks to a newcomer's
slot in time for the row's start, one against two.

Candidates of one kind come as a :class:`.candidate_data.CandidateBlock` of parallel arrays.
They are scored together: Eq. 1 (density, usage, preference) minus a wait
term per second the launch waits for its mover; with partners switching,
plus a bonus for a partner not fought yet, one for a spatial join (or a
patch a free character nearby could join spatially in time) and one for a
new group of three or four. Those that
would keep a character waiting longer than ``max_wait`` are left out (it
stays free for someone nearer; a character left alone grows more patient).
Ties go to the earlier launch, then to a seeded random draw. A
:class:`.candidate_data.Candidate` is made only for the few the composer then plans and
collision-tests.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from ..ground import TWO_PI, align_pose, compose_pose, wrap_angle
from .candidate_data import NEW_PAIR, SPATIAL_JOIN, TEMPORAL_JOIN, CandidateBlock, Instance
from .locomotion import Locomotion
from .prepared import PreparedPatches
from .ranking import CandidateRanking
from .scoring import Scorer
from .settings import ComposerSettings
from .timelines import Timelines

if TYPE_CHECKING:
    from .strategy import CrowdStrategy

ONTO_CACHE = 4096   # patch uses whose spatial rows CandidateSearch keeps (then it starts over)


class CandidateSearch(CandidateRanking):
    """Generates and ranks the candidates of a deciding character against the committed ``timelines``."""

    def __init__(self, prepared: PreparedPatches, timelines: Timelines, locomotion: Locomotion, scorer: Scorer,
                 settings: ComposerSettings, rng: np.random.Generator, strategy: CrowdStrategy) -> None:
        self.prepared = prepared
        self.rows = prepared.rows
        self.timelines = timelines
        self.locomotion = locomotion
        self.scorer = scorer
        self.settings = settings
        self.fps = locomotion.fps
        self.rng = rng
        self.strategy = strategy
        self.meet = settings.switching > 0.0      # a character may walk over to a new partner (or meet it halfway)
        self.walk_pose = prepared.walk_pose(locomotion.moves)   # the pose walks are estimated in
        # start poses as integer codes: comparing object arrays of names costs a Python call per element
        self._codes = {p: i for i, p in enumerate(sorted({str(p) for p in prepared.start_poses.ravel()}))}
        self.start_codes = np.vectorize(lambda p: self._codes[str(p)], otypes=[np.int64])(prepared.start_poses) \
            if prepared.start_poses.size else np.zeros(prepared.start_poses.shape, np.int64)
        self._name_codes = np.zeros(0, np.int64)     # per timelines.pose_names, its code (pose_codes)
        self._roles_of: dict[int, tuple[list[int], np.ndarray]] = {}
        self._onto_cache: dict[int, tuple] = {}       # id(patch use) -> (it, _onto(it))
        self._has_spatial = self.rows.spatial_rows[:, 0] >= 0    # per patch: the table has spatial rows onto it
        self._row_start_max = int(self.rows.start.max(initial=0))
        self._start_config = np.ascontiguousarray(np.asarray(prepared.start_configs, float).reshape(-1, 3).T)

    # --- who can come ------------------------------------------------------------------
    def patience(self, c: int, t: int) -> float:
        """Seconds ``c`` (free) will wait for a new partner to walk over: the longer it stood, the longer."""
        return max(self.settings.max_wait, (t - float(self.timelines.busy_until[c])) / self.fps)

    def movers_near(self, lo: np.ndarray, hi: np.ndarray, until: int, exclude: Sequence[int],
                    only: int | None = None) -> np.ndarray:
        """Characters that can be brought somewhere in box [lo, hi]: entered, able to walk, free by ``until``.

        ``only``: that character alone, if it can; the strategy may rule out more.
        """
        tl = self.timelines
        idx = np.array([only], np.int64) if only is not None else tl.nearby(lo, hi)
        if not idx.size:
            return idx
        ok = tl.in_play(idx) & tl.movable[idx] & (tl.busy_until[idx] <= until)
        # not departing by ``until``: no departure (-1) or a later one, i.e. above ``until`` read unsigned
        until = int(until)
        if until >= 0:
            ok &= tl.departs[idx].view(np.uint64) > until
        for x in exclude:
            ok &= idx != x
        return idx[self.strategy.filter_movers(idx, exclude, ok)]

    def departing(self, c: np.ndarray | int, t: int) -> np.ndarray | bool:
        """Does ``c`` (or each of an array) leave the scene by frame ``t`` (its departure time is past)?"""
        d = self.timelines.departs[c]
        return (d >= 0) & (d <= t)

    def nearest(self, slots: np.ndarray, pool: np.ndarray, t: int, radius: float,
                k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per slot (S, 3), up to ``k`` nearest of ``pool`` within ``radius``: (slot index, mover, free frame, pose)."""
        tl = self.timelines
        free = np.maximum(tl.busy_until[pool], t)
        where = tl.root[pool, np.minimum(free, tl.length - 1)]                               # (M, 3)
        dist = np.hypot(slots[:, None, 0] - where[None, :, 0], slots[:, None, 1] - where[None, :, 1])   # (S, M)
        k = min(k, pool.size)
        n = slots.shape[0]
        if k < pool.size:
            mover = dist.argsort(axis=1, kind="stable")[:, :k].ravel()
        else:
            mover = np.arange(pool.size) if n == 1 else np.tile(np.arange(pool.size), n)
        slot = np.zeros(k, np.int64) if n == 1 else np.repeat(np.arange(n), k)
        ok = dist[slot, mover] <= radius
        mover = mover[ok]
        return slot[ok], pool[mover], free[mover], where[mover]

    def _pair_roles(self, mine_code: int) -> tuple[list[int], np.ndarray]:
        """The roles (1, 2) some patch starts in pose code ``mine_code``, and per such role and patch (R, 1, P)
        whether it is a pair starting c's role in it (computed once per code)."""
        got = self._roles_of.get(mine_code)
        if got is None:
            roles = [role for role in (1, 2) if (self.start_codes[:, role - 1] == mine_code).any()]
            ok = np.array([(self.start_codes[:, role - 1] == mine_code) & self.prepared.pairs for role in roles],
                          bool).reshape(len(roles), 1, self.start_codes.shape[0])
            got = self._roles_of[mine_code] = (roles, ok)
        return got

    def start_distance(self, config: np.ndarray | tuple[np.ndarray, ...]) -> np.ndarray:
        """Eq. 2 from each relative configuration (N, 3), or its three components, to every patch's standard
        start one: (N, P), as :func:`.locomotion.configuration_distance` computes it (the same operations, per
        component)."""
        s = self._start_config
        parts = (config[:, 0], config[:, 1], config[:, 2]) if isinstance(config, np.ndarray) else config
        d = [parts[i][:, None] - s[i] for i in range(3)]
        for angle in d[1:]:
            np.subtract(np.pi, angle, out=angle)
            np.mod(angle, TWO_PI, out=angle)
            np.subtract(np.pi, angle, out=angle)
        out = d[0] * d[0]
        out += d[1] * d[1]
        out += d[2] * d[2]
        return out

    @staticmethod
    def pair_configuration(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:func:`.locomotion.relative_configuration` of ground poses ``a`` and ``b`` (N, 3) as its three
        components (r, theta1, theta2): the same operations, without stacking them."""
        dx, dz = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
        line = np.arctan2(dx, dz)
        return np.hypot(dx, dz), wrap_angle(line - a[:, 2]), wrap_angle(line + np.pi - b[:, 2])

    def ready_poses(self, movers: np.ndarray) -> np.ndarray:
        """The pose each of ``movers`` walks in (object array)."""
        return np.array([self.timelines.ready_pose[x] for x in movers], object)

    def pose_codes(self, movers: np.ndarray) -> np.ndarray:
        """The pose each of ``movers`` walks in, as :attr:`start_codes`' integer codes (-1: a pose no patch starts in)."""
        tl = self.timelines
        if len(tl.pose_names) != self._name_codes.size:
            self._name_codes = np.array([self._codes.get(p, -1) for p in tl.pose_names], np.int64)
        return self._name_codes[tl.ready_index[movers]]

    # --- generation ---------------------------------------------------------------------
    def for_character(self, c: int, t: int) -> list[CandidateBlock]:
        """Everything ``c``, deciding at ``t``, could do next (as the strategy has it)."""
        free = self.timelines.free_from(c, t)
        return self.strategy.candidates(self, c, t, free, self.timelines.pose_at(c, free))

    def usual(self, c: int, t: int, free: int, here: np.ndarray) -> list[CandidateBlock]:
        """Temporal joins after ``c``'s last patch, spatial joins nearby, and (once it is free) new pairs.

        ``c`` is free from ``free`` on, standing at ground pose ``here``.
        """
        last = self.timelines.last[c]
        out: list[CandidateBlock] = []
        # c has not moved since its last patch ended (it may have waited), so that patch's successors apply
        carries_on = last is not None and last.end == self.timelines.busy_until[c] and not last.extended
        if carries_on:
            out += self.temporal(c, t, last)
        out += self.spatial(c, t, free, here)
        if self.meet or (t >= free and (not out or not carries_on or last.end < t)):
            out += self.new_pair(c, t, here)
            out += self.new_group(c, t, here)
        return out

    def temporal(self, c: int, t: int, last: Instance, only: int | None = None) -> list[CandidateBlock]:
        """Successors of ``last`` (temporal rows) in which ``c`` carries on (``only``: with that newcomer)."""
        tl = self.timelines
        role = last.characters.index(c) + 1
        pair = len(last.characters) == 2
        other = last.characters[2 - role] if pair else -1
        out = []
        # both carry on: no walking, the other must still be free to (it plays A to its end)
        if pair and only is None and not self.strategy.involves_hero((c, other)) and tl.busy_until[other] == last.end \
                and tl.last[other] is last and tl.in_play(other) and not self.departing(other, last.end):
            out += self._both_continue(t, last, role)
        if only is None:
            out += self._into_group(c, t, last, role)
        return out + self._with_newcomer(c, t, last, role, other, only)

    def _into_group(self, c: int, t: int, last: Instance, role: int) -> list[CandidateBlock]:
        """Temporal rows after ``last`` into a patch of three or four characters that ``c`` carries on into, the
        others brought over (one against two grows out of a duel)."""
        rows = self.prepared.group_rows
        r = rows.after(last.patch, role)
        if not r.size or self.strategy.hero:
            return []
        if r.size > self.settings.max_rows:
            # pre-ranked by Eq. 1 without the density term, as the rows with a newcomer are
            pre = self.scorer.score(rows.target[r], np.zeros(r.size), t / self.fps)
            r = r[np.argsort(-pre, kind="stable")[:self.settings.max_rows]]
        start = np.maximum(last.start + rows.start[r], max(t, last.end))
        placement = compose_pose(last.placement, rows.placement[r])
        return self._group_block(TEMPORAL_JOIN, c, t, start, rows.target[r], rows.carried[r] - 1, placement)

    def _both_continue(self, t: int, last: Instance, role: int) -> list[CandidateBlock]:
        """Temporal rows after ``last`` that both its characters play on."""
        rows = self.rows
        both = rows.both_continue(last.patch, role)
        if not both.size:
            return []
        earliest = max(t, last.end)
        cmap = rows.character_map[both]
        chars = np.asarray(last.characters, np.int64)
        start = np.maximum(last.start + rows.start[both], earliest)
        placement = compose_pose(last.placement, rows.placement[both])
        return [CandidateBlock(TEMPORAL_JOIN, rows.target[both], start, placement,
                               chars[cmap[:, 0] - 1], chars[cmap[:, 1] - 1], np.full(both.size, -1),
                               (start - earliest) / self.fps)]

    def _with_newcomer(self, c: int, t: int, last: Instance, role: int, other: int,
                       only: int | None) -> list[CandidateBlock]:
        """Temporal rows after ``last`` that ``c`` plays on with a newcomer brought over (``only``: that one)."""
        tl, rows, fps = self.timelines, self.rows, self.fps
        rows_new = rows.with_newcomer(last.patch, role)
        if rows_new.size > self.settings.max_rows:
            # pre-ranked by Eq. 1 without the density term (10 against 1000 and 10000)
            pre = self.scorer.score(rows.target[rows_new], np.zeros(rows_new.size), t / fps)
            rows_new = rows_new[np.argsort(-pre, kind="stable")[:self.settings.max_rows]]
        if not rows_new.size:
            return []
        patch = rows.target[rows_new]
        newcomer = rows.newcomer_role[rows_new]
        slots = compose_pose(last.placement, rows.newcomer_slot[rows_new])
        base = np.maximum(last.start + rows.start[rows_new], max(t, last.end))
        recruit = self.strategy.recruiting(c, other, only)
        reach = recruit.radius
        pool = self.movers_near(np.minimum.reduce(slots[:, :2]) - reach, np.maximum.reduce(slots[:, :2]) + reach,
                                int(np.maximum.reduce(base)) + recruit.slack, recruit.exclude, only)
        if not pool.size:
            return []
        slot, mover, free, where = self.nearest(slots, pool, t, reach, self.settings.max_movers)
        ok = (free <= base[slot] + recruit.slack) & \
            (self.start_codes[patch[slot], newcomer[slot] - 1] == self.pose_codes(mover))
        slot, mover, free, where = slot[ok], mover[ok], free[ok], where[ok]
        if not slot.size:
            return []
        walk = self.locomotion.travel_time(where, slots[slot]) + tl.ready_frames[mover] / fps
        launch = np.maximum(base[slot], free + (walk * fps).round())
        delay = (launch - base[slot]) / fps + walk
        role1 = np.where(newcomer[slot] == 1, mover, c)
        role2 = np.where(newcomer[slot] == 1, c, mover)
        placement = compose_pose(last.placement, rows.placement[rows_new[slot]])
        return [CandidateBlock(TEMPORAL_JOIN, patch[slot], base[slot], placement, role1, role2, mover, delay,
                               walk=walk)]

    def spatial(self, c: int, t: int, free: int, here: np.ndarray) -> list[CandidateBlock]:
        """Join an ongoing patch nearby through one of its characters (``c`` walks to the newcomer's slot)."""
        tl, rows, fps = self.timelines, self.rows, self.fps
        out = []
        # without switching pairs stay locked in their duel: joining one takes its character from its partner
        if self.settings.switching <= 0.0 or not tl.walkable[c] or self.strategy.stays_put(c):
            return out
        radius = self.settings.mover_radius
        near = tl.nearby(here[:2] - radius, here[:2] + radius)
        if not near.size:
            return out
        latest = tl.joinable[near]
        # a patch's newcomer slots lie within slot_reach of its characters at any of its frames: skip the
        # patches c cannot reach in time even walking straight there (a lower bound of travel_time: the
        # straight line at travel_estimate's 0.6 m/s, times its 0.8, plus two units)
        where = tl.root[near, min(free, tl.length - 1)]
        dist = np.maximum(np.hypot(where[:, 0] - here[0], where[:, 1] - here[1]) - rows.slot_reach, 0.0)
        least = (0.8 * dist / 0.6 + 2.0 * self.locomotion.unit_seconds) * fps
        ok = (latest > free) & (least <= latest - free + fps)
        if not np.count_nonzero(ok):
            return out
        seen: set[int] = set()
        found = []
        for o in near[ok]:
            inst = tl.last[o]
            if inst is None or id(inst) in seen or inst.extended or c in inst.characters or inst.end <= free:
                continue
            seen.add(id(inst))
            if not self.strategy.may_join(c, inst):
                continue
            rows_onto = self._spatial_rows(c, free, inst)
            if rows_onto is not None:
                found.append((inst, rows_onto))
        if not found:
            return out
        # the walks' lower bounds to every patch use's newcomer slots in one go
        walks = self.locomotion.walk_lower_bound(here, np.concatenate([f[1][-1] for f in found]), self.walk_pose)
        at = 0
        for inst, rows_onto in found:
            n = rows_onto[0].size
            block = self._spatial_onto(c, free, inst, rows_onto, walks[at:at + n])
            at += n
            if block is not None:
                out.append(block)
        return out

    def _onto(self, inst: Instance) -> tuple:
        """The table's spatial rows onto ``inst`` (the first ``max_rows``), computed once per patch use:
        (rows, start, shared, newcomer, patch, unshared, newcomer's start pose code, newcomer slots (k, 3),
        placements (k, 3)). A committed use does not change but for ``extended``, which callers test."""
        got = self._onto_cache.get(id(inst))
        if got is not None and got[0] is inst:
            return got[1]
        rows = self.rows
        r = rows.spatial(inst.patch)[:self.settings.max_rows]
        start = inst.start + rows.start[r]
        shared = np.asarray(inst.characters, np.int64)[rows.stay_role[r] - 1]
        newcomer = rows.newcomer_role[r]
        patch = rows.target[r]
        out = (r, start, shared, newcomer, patch, self._unshared(inst, r, shared),
               self.start_codes[patch, newcomer - 1], compose_pose(inst.placement, rows.newcomer_slot[r]),
               compose_pose(inst.placement, rows.placement[r]))
        if len(self._onto_cache) >= ONTO_CACHE:
            self._onto_cache.clear()      # old uses are rarely joined again (and recomputing gives the same)
        self._onto_cache[id(inst)] = (inst, out)
        return out

    def _spatial_rows(self, c: int, free: int, inst: Instance) -> tuple[np.ndarray, ...] | None:
        """The spatial rows onto ``inst`` that ``c`` (free at ``free``) could join, standing in the newcomer's
        pose: (their indices in :meth:`_onto`, start, shared, newcomer, patch, newcomer slots (k, 3)); None if
        none."""
        _r, start, shared, newcomer, patch, unshared, code, slots, _placement = self._onto(inst)
        tl = self.timelines
        ok = (start > free) & (tl.busy_until[shared] == inst.end) & unshared
        ok &= code == self._codes.get(tl.pose[c], -1)
        if not np.count_nonzero(ok):
            return None
        at = np.nonzero(ok)[0]
        return at, start[at], shared[at], newcomer[at], patch[at], slots[at]

    def _spatial_onto(self, c: int, free: int, inst: Instance, rows_onto: tuple[np.ndarray, ...],
                      walk: np.ndarray) -> CandidateBlock | None:
        """Of :meth:`_spatial_rows` onto ``inst``, those ``c`` can walk to in time (``walk``: each slot's
        walk_lower_bound from where ``c`` stands), as a block."""
        at, start, shared, newcomer, patch, _slots = rows_onto
        ok = walk * self.fps <= start - free
        if not np.count_nonzero(ok):
            return None
        at, start, shared, newcomer, patch, walk = at[ok], start[ok], shared[ok], newcomer[ok], patch[ok], walk[ok]
        role1 = np.where(newcomer == 1, c, shared)
        role2 = np.where(newcomer == 1, shared, c)
        placement = self._onto(inst)[8][at]
        return CandidateBlock(SPATIAL_JOIN, patch, start, placement, role1, role2, c, walk, inst, shared, walk)

    def _unshared(self, inst: Instance, r: np.ndarray, shared: np.ndarray) -> np.ndarray:
        """Rows that do not carry ``inst``'s carried character on while it still plays the unit it shares with
        its old patch: one reaction answers the blows of two patches, not of a chain of them."""
        return (shared != inst.carried) | (inst.start + self.rows.switch[r] >= inst.carried_until)

    def recruits(self, inst: Instance, t: int) -> list[CandidateBlock]:
        """Spatial joins onto ``inst`` (just committed at ``t``) by characters free nearby, one against two.

        For each of the table's spatial rows onto its patch, the nearest
        characters free in time walk to the newcomer's slot and start the new
        patch with the one the row carries through, at the row's frame.
        """
        tl, fps = self.timelines, self.fps
        if inst.extended:
            return []
        r, start, shared, newcomer, patch, unshared, code, slots, placement = self._onto(inst)
        if not r.size:
            return []
        ok = (start > t) & (tl.busy_until[shared] == inst.end) & unshared
        if not np.count_nonzero(ok):
            return []
        at = np.nonzero(ok)[0]
        start, shared, newcomer, patch, code, slots, placement = \
            start[at], shared[at], newcomer[at], patch[at], code[at], slots[at], placement[at]
        radius = self.settings.mover_radius
        pool = self.movers_near(np.minimum.reduce(slots[:, :2]) - radius, np.maximum.reduce(slots[:, :2]) + radius,
                                int(np.maximum.reduce(start)),
                                inst.characters)
        pool = pool[[self.strategy.may_join(int(m), inst) for m in pool]] if pool.size else pool
        if not pool.size:
            return []
        slot, mover, free, where = self.nearest(slots, pool, t, radius, self.settings.max_movers)
        # short walks take less than travel_time says (it is fitted on longer ones): the planner has the last word
        walk = self.locomotion.walk_lower_bound(where, slots[slot], self.walk_pose) + tl.ready_frames[mover] / fps
        ok = (free + (walk * fps).round() <= start[slot]) & (code[slot] == self.pose_codes(mover))
        slot, mover, walk = slot[ok], mover[ok], walk[ok]
        if not slot.size:
            return []
        role1 = np.where(newcomer[slot] == 1, mover, shared[slot])
        role2 = np.where(newcomer[slot] == 1, shared[slot], mover)
        return [CandidateBlock(SPATIAL_JOIN, patch[slot], start[slot], placement[slot], role1, role2, mover, walk, inst,
                               shared[slot], walk)]

    def new_pair(self, c: int, t: int, here: np.ndarray, only: int | None = None) -> list[CandidateBlock]:
        """``c`` and a free character nearby start a patch of the nearest start configurations (Eq. 3).

        The other walks over to ``c``; when ``c`` may walk too (``meet``), also
        ``c`` walks over to it, and both walk to meet halfway. One block, per
        role of ``c`` (1, then 2): the walks over to ``c``, to the other, to
        meet; their placements and walks computed for all of them at once.
        """
        tl, prepared, fps = self.timelines, self.prepared, self.fps
        recruit = self.strategy.recruiting(c, None, only)
        reach = recruit.radius
        start = max(t, int(tl.busy_until[c]))
        pool = self.movers_near(here[:2] - reach, here[:2] + reach, start + recruit.slack, recruit.exclude, only)
        if not pool.size:
            return []
        _slot, movers, free, where = self.nearest(here[None], pool, t, reach, self.settings.max_movers)
        if not movers.size:
            return []
        per_mover = self.settings.new_patches // 2
        ready = self.pose_codes(movers)
        meet = self.meet and only is None and bool(tl.walkable[c]) and not self.strategy.stays_put(c)
        mine_code = self._codes.get(tl.pose[c], -1)
        roles, mine_ok = self._pair_roles(mine_code)
        if not roles:
            return []
        # the configurations of c and each mover, c in each of its roles, in one go: (len(roles) * M, 3)
        size = movers.size
        there = np.empty_like(where)        # here, once per mover (np.broadcast_to costs more)
        there[:] = here
        a = np.concatenate([there if role == 1 else where for role in roles])
        b = np.concatenate([where if role == 1 else there for role in roles])
        dist = self.start_distance(self.pair_configuration(a, b))                             # (R * M, P)
        # valid: c's role starts in c's pose, the other's in the mover's, and the patch is a pair
        theirs_code = np.concatenate([self.start_codes[:, 2 - role] for role in roles]).reshape(len(roles), 1, -1)
        valid = ((theirs_code == ready[:, None]) & mine_ok).reshape(dist.shape)
        dist = np.where(valid, dist, np.inf)
        best = dist.argsort(axis=1, kind="stable")[:, :per_mover]
        # per role of c (in order), per mover, its nearest start configurations (those that exist)
        row = np.repeat(np.arange(dist.shape[0]), best.shape[1])
        patch = best.ravel()
        ok = np.isfinite(dist[row, patch])
        if not np.count_nonzero(ok):
            return []
        row, patch = row[ok], patch[ok]
        # the three ways, each over both roles (role order within): a = it walks over to c, b = c walks over to
        # it (standing in its pose: one that must get up first is walked over instead), m = both walk to meet
        # halfway (further apart than meet_distance)
        role = np.asarray(roles, np.int64)[row // size]
        mi = row % size
        local = prepared.start_roots[patch]                                                  # (K, 2, 3)
        first = role == 1
        mine = np.where(first[:, None], local[:, 0], local[:, 1])
        theirs = np.where(first[:, None], local[:, 1], local[:, 0])
        m, m_free, m_where = movers[mi], free[mi], where[mi]
        m_ready = tl.ready_frames[m] / fps
        a = np.arange(patch.size)
        b = a[tl.walkable[m]] if meet else a[:0]
        w = m_where[b]
        mm = b[np.hypot(w[:, 0] - here[0], w[:, 1] - here[1]) > self.settings.meet_distance]
        w = m_where[mm]
        mid = 0.5 * (here[None, :2] + w[:, :2])
        line = np.arctan2(w[:, 0] - here[0], w[:, 1] - here[1])
        mid_mine, mid_theirs = mine[mm], theirs[mm]
        local_mid = 0.5 * (mid_mine[:, :2] + mid_theirs[:, :2])
        local_line = np.arctan2(mid_theirs[:, 0] - mid_mine[:, 0], mid_theirs[:, 1] - mid_mine[:, 1])
        na, nb, nm = a.size, b.size, mm.size
        at_c = np.empty((max(na, nb + nm), 3))
        at_c[:] = here
        placement = align_pose(
            np.concatenate([at_c[:na], m_where[b], np.concatenate([mid, line[:, None]], axis=1)]),
            np.concatenate([mine, theirs[b], np.concatenate([local_mid, local_line[:, None]], axis=1)]))
        pa, pb, pm = placement[:na], placement[na:na + nb], placement[na + nb:]
        # every walk's estimate in one go: a's mover, b's c, m's c and m's mover
        goal = compose_pose(np.concatenate([pa, pb, pm, pm]), np.concatenate([theirs, mine[b], mine[mm], theirs[mm]]))
        frm = np.concatenate([m_where, at_c[:nb + nm], m_where[mm]])
        walk = self.locomotion.travel_time(frm, goal)
        walk_a = walk[:na] + m_ready
        walk_b = walk[na:na + nb]
        walk_c, walk_m = walk[na + nb:na + nb + nm], walk[na + nb + nm:] + m_ready[mm]
        launch_a = np.maximum(start, m_free + (walk_a * fps).round())
        delay_a = (launch_a - start) / fps + walk_a
        launch_b = np.maximum(start + (walk_b * fps).round(), m_free[b])
        delay_b = (launch_b - start) / fps + walk_b
        waits_b = (launch_b - np.maximum(start, m_free[b])) / fps
        launch_m = np.maximum(start + (walk_c * fps).round(), m_free[mm] + (walk_m * fps).round())
        delay_m = (launch_m - start) / fps + np.maximum(walk_c, walk_m)
        role1 = np.where(first, c, m)
        role2 = np.where(first, m, c)
        # the blocks' order: by role of c, then a, b, m (each in its own order)
        rows = np.concatenate([a, b, mm])
        order = np.argsort(role[rows], kind="stable")
        rows = rows[order]
        mover = np.empty(na + nb + nm, np.int64)
        mover[:na], mover[na:na + nb], mover[na + nb:] = m, c, m[mm]
        mover2 = np.full(na + nb + nm, -1, np.int64)
        mover2[na + nb:] = c
        return [CandidateBlock(NEW_PAIR, patch[rows], start, placement[order], role1[rows], role2[rows], mover[order],
                               np.concatenate([delay_a, delay_b, delay_m])[order], None, -1,
                               np.concatenate([walk_a, delay_b - waits_b, delay_m])[order], mover2[order])]

    def new_group(self, c: int, t: int, here: np.ndarray) -> list[CandidateBlock]:
        """``c`` and free characters nearby start a patch of three or four characters.

        ``c`` takes each role whose start pose it stands in, the patch placed
        where it stands; the other roles are filled by :meth:`_group_block`.
        """
        tl, prepared = self.timelines, self.prepared
        if not prepared.groups.size or self.strategy.hero or not tl.walkable[c]:
            return []
        combos = [(g, r) for g in prepared.groups.tolist() for r in range(prepared.data[g].characters)
                  if prepared.data[g].start_pose[r] == tl.pose[c]]
        if not combos:
            return []
        patch = np.array([g for g, _ in combos], np.int64)
        mine = np.array([r for _, r in combos], np.int64)
        placement = align_pose(here, np.array([prepared.data[g].root[0, r] for g, r in combos]))
        start = np.full(len(combos), max(t, int(tl.busy_until[c])))
        return self._group_block(NEW_PAIR, c, t, start, patch, mine, placement)

    def _group_block(self, join: int, c: int, t: int, start: np.ndarray, patch: np.ndarray, mine: np.ndarray,
                     placement: np.ndarray) -> list[CandidateBlock]:
        """Candidates of group patches ``patch`` (K,) placed at ``placement`` with ``c`` in role ``mine`` (0-based):
        every other role's slot gets, in role order, the nearest free character within ``mover_radius`` standing
        (or getting up) in that role's pose and not already taken, who walks over; the launch (no earlier than
        ``start``) waits for the slowest walk. Vectorised over the candidates, one pass per role."""
        tl, prepared, fps = self.timelines, self.prepared, self.fps
        recruit = self.strategy.recruiting(c, None, None)
        slots0 = placement[:, :2]
        pool = self.movers_near(slots0.min(0) - recruit.radius, slots0.max(0) + recruit.radius,
                                int(start.max()) + recruit.slack, recruit.exclude)
        if pool.size < 2:
            return []
        free = np.maximum(tl.busy_until[pool], t)
        where = tl.root[pool, np.minimum(free, tl.length - 1)]                              # (M, 3)
        ready = self.ready_poses(pool)
        k = len(patch)
        roles = np.full((k, 4), -1, np.int64)
        roles[np.arange(k), mine] = c
        movers = np.full((k, 4), -1, np.int64)     # per role, the mover's index into pool
        taken = np.zeros((k, pool.size), bool)
        walk = np.zeros(k)
        launch = start.astype(np.int64).copy()
        ok = np.ones(k, bool)
        for role in range(4):
            rows = np.nonzero(ok & (roles[:, role] < 0) & (prepared.characters[patch] > role))[0]
            if not rows.size:
                continue
            slot = compose_pose(placement[rows], prepared.role_roots[patch[rows], role])
            pose = prepared.role_poses[patch[rows], role]
            dist = np.hypot(slot[:, None, 0] - where[None, :, 0], slot[:, None, 1] - where[None, :, 1])
            dist = np.where((pose[:, None] == ready[None, :]) & ~taken[rows] & (dist <= recruit.radius), dist, np.inf)
            best = np.argmin(dist, axis=1)
            found = np.isfinite(dist[np.arange(rows.size), best])
            ok[rows[~found]] = False
            rows, best, slot = rows[found], best[found], slot[found]
            roles[rows, role] = pool[best]
            movers[rows, role] = best
            taken[rows, best] = True
            w = self.locomotion.travel_time(where[best], slot) + tl.ready_frames[pool[best]] / fps
            walk[rows] = np.maximum(walk[rows], w)
            launch[rows] = np.maximum(launch[rows], free[best] + (w * fps).round())
        ok = np.nonzero(ok)[0]
        if not ok.size:
            return []
        delay = (launch[ok] - start[ok]) / fps + walk[ok]
        mv = np.where(movers[ok] >= 0, pool[np.maximum(movers[ok], 0)], -1)
        r = roles[ok]
        return [CandidateBlock(join, patch[ok], start[ok], placement[ok], r[:, 0], r[:, 1], mv[:, 0], delay,
                               walk=walk[ok], mover2=mv[:, 1], role3=r[:, 2], role4=r[:, 3], mover3=mv[:, 2],
                               mover4=mv[:, 3])]
