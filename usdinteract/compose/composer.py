"""The scene composer: an event-driven simulation that grows a crowd fight from connectable patches.

Every character's committed future is kept as per-frame arrays (ground root
x, z, heading, the two torso-capsule points and their ground disc), extended
past its last commitment by holding the last pose, so any new commitment is
tested against everything already decided: the committed set is
collision-free by construction. Broad phase through a grid hash of each
character's future bounding box, then ground discs per frame, then exact
torso capsules on the few (frame, pair) entries left.

Decisions happen shortly before a character's patch ends (``lookahead_seconds``,
so whoever joins it can walk over while it still plays) and whenever a
character is free: temporal joins from the table (both carry on, or one
carries on and a free or soon-free character is brought by the locomotion
planner, getting up first if it is down), spatial joins onto ongoing patches
nearby (a third character joins through a shared one), and new pairs of free
characters (the patch with the nearest standard configuration, Eq. 2 and 3).
Candidates are generated and scored as arrays: Eq. 1 (density, usage,
preference) minus a wait term, and those that would keep a character waiting
longer than ``max_wait`` are left out (it stays free for someone nearer; a
character left alone grows more patient). The best are planned and
collision-tested in order, and the first that passes is committed. Ties go to
the earlier launch, then to a seeded random draw.

Hero mode (the seed's main character): character 0, the hero, stands in the
arena centre and never walks; ``hero.challengers`` others queue on an arc in
front of it and take it on one by one, each brought over (temporal join from
the hero's last patch, or a new pair when the hero had to get up) while the
hero waits; its last ``hero.rest`` opponents sit out, and one it has not met
scores ``hero.new_opponent_weight`` more. The rest of the crowd fights as usual (and
may join the hero's patches spatially).
"""

from __future__ import annotations

import heapq
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..actions.library import MotionLibrary
from ..connect.table import ConnectivityTable
from ..ground import (
    align_pose,
    compose_pose,
    place_discs,
    place_points,
    rotate_xz,
    wrap_angle,
)
from ..patches.patch import InteractionPatch
from ..patches.tracks import P, UnitTrack, library_tracks
from .locomotion import (
    Locomotion,
    configuration_distance,
    relative_configuration,
)
from .movers import Movers, WalkPlan
from .prepared import PreparedPatches
from .scene import Scene, SceneCharacter, SceneEvent, Segment
from .scoring import DEFAULT_WEIGHTS, Preferences, Scorer
from .settings import DEFAULT_SETTINGS, ComposerSettings, default_arena
from .timelines import NewTimeline, SoloMotion, Timelines

_JOINS = ("new", "temporal", "spatial")


@dataclass
class _Instance:
    patch: int
    characters: tuple[int, int]
    start: int
    end: int
    placement: np.ndarray
    extended: bool = False           # a spatial join already continues one of its characters


@dataclass
class _Candidate:
    patch: int
    start: int                        # earliest launch frame
    placement: np.ndarray
    roles: dict[int, int]             # patch role (1, 2) -> character
    movers: dict[int, int]            # character -> role it must reach
    join: str
    shared: int = -1                  # spatial: the character carried through
    source: _Instance | None = None
    score: float = 0.0


class _Block:
    """Candidates of one kind as parallel arrays (materialised as _Candidate only when tried)."""

    def __init__(self, join: int, b, start, m, r1, r2, mover, delay, source: _Instance | None = None, shared=-1,
                 walk=None):
        k = len(b)
        self.join = np.full(k, join, np.int64)
        self.b = np.asarray(b, np.int64)
        self.start = np.asarray(start, np.int64)
        self.m = np.asarray(m, float).reshape(k, 3)
        self.r1 = np.asarray(r1, np.int64)
        self.r2 = np.asarray(r2, np.int64)
        self.mover = np.asarray(mover, np.int64)
        self.delay = np.asarray(delay, float)
        self.walk = np.zeros(k) if walk is None else np.asarray(walk, float)   # the mover's part of the delay
        self.shared = np.broadcast_to(np.asarray(shared, np.int64), (k,))
        self.source = [source] * k


class Composer:
    """A steppable scene composition (see the module doc); ``scene()`` gives the result at any time.

    ``characters`` over ``seconds`` on ``arena`` (width, depth) metres —
    ``None`` sizes a square one to the crowd, ``arena_area`` m² each
    (:func:`default_arena`, the same as the CLI's default); ``entering`` is the
    fraction that walks in from the edges over the first ``entry_spread`` of
    the scene; ``weights`` and ``prefer`` (a dict, or a (time_s, dict)
    schedule) feed Eq. 1; ``hero`` turns on hero mode; ``seed`` fixes every
    random choice; ``settings`` holds every tunable.
    """

    def __init__(self, library: MotionLibrary, patches: Sequence[InteractionPatch], table: ConnectivityTable, *,
                 characters: int = 50, seconds: float = 20.0, arena: tuple[float, float] | None = None,
                 seed: int = 0, weights: Sequence[float] = DEFAULT_WEIGHTS, prefer: Preferences | None = None,
                 hero: bool = False, tracks: dict[str, UnitTrack] | None = None, entering: float = 0.2,
                 settings: ComposerSettings = DEFAULT_SETTINGS) -> None:
        self.settings = settings
        self.library = library
        self.patches = list(patches)
        self.table = table
        self.fps = float(library.fps)
        self.frames = int(round(seconds * self.fps)) + 1
        arena = default_arena(characters, settings.arena_area) if arena is None else arena
        self.arena = (float(arena[0]), float(arena[1]))
        self.seed = int(seed)
        self.rng = np.random.default_rng(seed)
        self.hero = bool(hero)
        self.tracks = tracks if tracks is not None else library_tracks(library)
        self.locomotion = Locomotion(self.tracks, self.fps)
        self.moves = self.locomotion.moves
        self.prepared = PreparedPatches(patches, table, self.tracks, self.fps, settings.max_rows)
        self.patches = self.prepared.patches
        self.data = self.prepared.data
        self.rows = self.prepared.rows
        self.scorer = Scorer([d.actions for d in self.data], weights, prefer)
        self._lookahead = int(round(self.settings.lookahead_seconds * self.fps))
        self._hero_lookahead = int(round(self.settings.hero.lookahead_seconds * self.fps))
        self._slack = int(round(self.settings.mover_slack_seconds * self.fps))
        self._hero_wait = int(round(self.settings.hero.wait_seconds * self.fps))

        n = int(characters)
        pad = int(round(self.settings.pad_seconds * self.fps))
        self.n = n
        self.timelines = Timelines(n, self.frames + pad, self.locomotion.readiness, settings.grid_cell)
        self.opponents: list[set[int]] = [set() for _ in range(n)]
        self._hero_recent: list[int] = []
        self.challenger = np.zeros(n + 1, bool)
        if self.hero:
            self.challenger[1:min(n, self.settings.hero.challengers + 1)] = True
        self.token = np.zeros(n, np.int64)
        self._fails = np.zeros(n, np.int64)      # failed decisions since its last commitment
        self.events: list[SceneEvent] = []
        self.instances: list[_Instance] = []
        self.now = 0
        self._queue: list[tuple[int, int, int, int, int]] = []   # (frame, priority, seq, char, token)
        self._seq = 0
        self.stats = {"decisions": 0, "checks": 0, "rejected_collision": 0, "rejected_arena": 0,
                      "rejected_plan": 0, "recoveries": 0, "commits": {"new": 0, "temporal": 0, "spatial": 0}}
        self.movers = Movers(self.locomotion, self.timelines, self.prepared, self.stats)
        self._populate(float(entering))

    def _populate(self, entering: float) -> None:
        w, d = self.arena
        n = self.n
        n_enter = int(round(n * min(max(entering, 0.0), 1.0))) if n > 1 else 0
        inside = n - n_enter
        # characters start in pairs, each pair at the start configuration (and standard poses) of a patch,
        # so the first interactions launch at once instead of after a walk across the arena; the ones that
        # start alone or walk in later stand in the commonest start pose they can walk in
        opening, openers = self.prepared.opening_pair()
        pose = self.prepared.walk_pose(self.moves)
        placed = np.zeros((0, 2))
        c = 0
        while c < inside:
            # hero mode: the hero's challengers wait on a ring around it, facing it
            ring = self.hero and 0 < c and self.challenger[c] and c != 1
            pair = c + 1 < inside and bool(openers) and not ring and not (self.hero and self.challenger[c + 1]
                                                                          and c != 0)
            for _attempt in range(60):
                if self.hero and c == 0:
                    p = np.array([w / 2, d / 2])
                elif ring:
                    a, r = self.rng.uniform(-np.pi, np.pi), self.rng.uniform(self.settings.hero.ring[0], self.settings.hero.ring[1])
                    p = np.array([w / 2 + r * np.sin(a), d / 2 + r * np.cos(a)])
                else:
                    p = self.rng.uniform([0.8, 0.8], [w - 0.8, d - 0.8])
                yaw = float(np.arctan2(w / 2 - p[0], d / 2 - p[1])) if ring else float(self.rng.uniform(-np.pi, np.pi))
                p3 = np.array([p[0], p[1], yaw])
                spots = [p3]
                if pair:
                    b = openers[int(self.rng.integers(len(openers)))]
                    spots.append(self.prepared.role_slot(b, align_pose(p3, self.data[b].root[0, 0]), 2))
                xy = np.array([q[:2] for q in spots])
                inside_ok = np.all((xy > 0.8) & (xy < np.array([w, d]) - 0.8))
                if inside_ok and (len(placed) == 0 or np.min(np.linalg.norm(
                        placed[:, None] - xy[None], axis=-1)) > 1.2):
                    break
            else:
                n_enter += inside - c
                break
            placed = np.vstack([placed, xy])
            for k, q in enumerate(spots):
                self.hold(c + k, 0, q, opening[k] if pair else pose)
                self._push(c + k, 0)
            c += len(spots)
        inside = c
        # newcomers: staggered entries from the arena edge
        first = inside
        span = max(1, int(self.frames * self.settings.entry_spread))
        for k, c in enumerate(range(first, n)):
            self.timelines.pose[c] = pose
            self._push(c, int(k * span / max(1, n - first)), priority=2)

    def hold(self, c: int, t: int, pose3: np.ndarray, pose: str) -> None:
        """Character ``c`` appears at frame ``t`` standing at ground pose ``pose3`` in standard pose ``pose``."""
        self.timelines.hold(c, t, pose3, pose, self.prepared.standing_torso(pose3, pose))

    def _push(self, c: int, frame: int, priority: int = 1) -> None:
        """Schedule ``c``'s next decision (only its latest one stays live)."""
        pr = 0 if (self.hero and c == 0) else priority
        self.token[c] += 1
        heapq.heappush(self._queue, (int(frame), pr, self._seq, c, int(self.token[c])))
        self._seq += 1

    # --- public API -------------------------------------------------------------
    def step(self, seconds: float) -> list[SceneEvent]:
        """Advance the simulation by ``seconds``; the events committed meanwhile."""
        stop = min(self.frames - 1, self.now + int(round(seconds * self.fps)))
        n0 = len(self.events)
        while self._queue and self._queue[0][0] <= stop:
            frame, _pr, _seq, c, tok = heapq.heappop(self._queue)
            if tok != self.token[c]:
                continue
            self.now = frame
            self._decide(c, frame)
        self.now = stop
        return self.events[n0:]

    def run(self) -> Scene:
        self.step(self.frames / self.fps + 1.0)
        return self.scene()

    def set_preferences(self, prefer: Preferences | None) -> None:
        """Change the action preferences from the current time on (a dict or a (time_s, dict) schedule)."""
        self.scorer.set_preferences(prefer, now=self.now / self.fps)

    def _name(self, c: int) -> str:
        return "hero" if (self.hero and c == 0) else f"char_{c:04d}"

    def scene(self) -> Scene:
        """The composed scene so far (commitments that run past the end are clipped)."""
        chars = []
        for c in range(self.n):
            segs = []
            for s in self.timelines.segments[c]:
                if s.start >= self.frames:
                    continue
                cnt = s.count if s.count is not None else self.tracks[s.unit].frames - s.first
                cnt = min(cnt, self.frames - s.start)
                segs.append(Segment(s.unit, s.start, s.x, s.z, s.yaw, s.first, cnt, s.patch))
            if 0 <= self.timelines.enter[c] < self.frames:
                chars.append(SceneCharacter(self._name(c), segs, enter=int(self.timelines.enter[c])))
        events = [SceneEvent(e.patch, tuple(self._name(int(x)) for x in e.characters), e.start,
                             min(e.end, self.frames - 1), e.join) for e in self.events if e.start < self.frames]
        meta = {"stats": {k: (dict(v) if isinstance(v, dict) else v) for k, v in self.stats.items()},
                "weights": list(self.scorer.weights), "hero": self.hero}
        return Scene(self.fps, self.frames, chars, events, self.arena, self.seed, self.library.name, meta)

    # --- decisions ----------------------------------------------------------------
    def _pose_at(self, c: int, t: int) -> np.ndarray:
        return self.timelines.root[c, min(t, self.timelines.length - 1)]

    def _pool(self, lo: np.ndarray, hi: np.ndarray, until: int, exclude: Sequence[int],
              only: int | None = None) -> np.ndarray:
        """Characters that can be brought somewhere in box [lo, hi]: entered, able to walk, free by ``until``.

        Nobody brings the hero over; the hero's own opponents (``exclude`` has
        the hero) come from its challengers.
        """
        if only is not None:
            idx = np.array([only], np.int64)
        else:
            near = self.timelines.grid.query(lo, hi)
            if not near:
                return np.zeros(0, np.int64)
            idx = np.fromiter(sorted(near), np.int64, len(near))
        ok = (self.timelines.enter[idx] >= 0) & self.timelines.movable[idx] & (self.timelines.busy_until[idx] <= until)
        for x in exclude:
            ok &= idx != x
        if self.hero:
            ok &= self.challenger[idx] if 0 in exclude else idx != 0
        return idx[ok]

    def _nearest(self, slots: np.ndarray, pool: np.ndarray, t: int, radius: float, k: int):
        """Per slot (S, 3), up to ``k`` nearest of ``pool`` within ``radius``: (slot index, mover, free frame, pose)."""
        free = np.maximum(self.timelines.busy_until[pool], t)
        q = self.timelines.root[pool, np.minimum(free, self.timelines.length - 1)]                         # (M, 3)
        d = np.hypot(slots[:, None, 0] - q[None, :, 0], slots[:, None, 1] - q[None, :, 1])   # (S, M)
        k = min(k, pool.size)
        nearest = np.argsort(d, axis=1, kind="stable")[:, :k] if k < pool.size else \
            np.broadcast_to(np.arange(pool.size), d.shape)
        si = np.repeat(np.arange(slots.shape[0]), k)
        mi = nearest.ravel()
        ok = d[si, mi] <= radius
        return si[ok], pool[mi[ok]], free[mi[ok]], q[mi[ok]]

    def _patience(self, c: int, t: int) -> float:
        """Seconds ``c`` (free) will wait for a new partner to walk over: the longer it stood, the longer."""
        return max(self.settings.max_wait, (t - float(self.timelines.busy_until[c])) / self.fps)

    def _ready(self, mv: np.ndarray) -> np.ndarray:
        return np.array([self.timelines.ready_pose[x] for x in mv], object)

    def _temporal_block(self, c: int, t: int, last: _Instance, only: int | None = None) -> list[_Block]:
        """Successors of ``last`` (temporal rows) in which ``c`` carries on (``only``: with that newcomer)."""
        hero_c = self.hero and c == 0
        role_c = 1 if last.characters[0] == c else 2
        other = last.characters[2 - role_c]
        end = last.end
        out = []
        # both carry on: no walking, the other must still be free to (it plays A to its end)
        if only is None and not (self.hero and (c == 0 or other == 0)) and self.timelines.busy_until[other] == end \
                and self.timelines.last[other] is last:
            rows = self.rows.both_continue(last.patch, role_c)
            if rows.size:
                cm = self.rows.character_map[rows]
                chars = np.asarray(last.characters, np.int64)
                start = np.maximum(last.start + self.rows.start[rows], max(t, end))
                out.append(_Block(1, self.rows.target[rows], start, compose_pose(last.placement, self.rows.placement[rows]),
                                  chars[cm[:, 0] - 1], chars[cm[:, 1] - 1], np.full(rows.size, -1),
                                  (start - max(t, end)) / self.fps))
        rows = self.rows.with_newcomer(last.patch, role_c)
        if rows.size > self.settings.max_rows:
            # pre-ranked by Eq. 1 without the density term (10 against 1000 and 10000)
            pre = self.scorer.score(self.rows.target[rows], np.zeros(rows.size), t / self.fps)
            rows = rows[np.argsort(-pre, kind="stable")[:self.settings.max_rows]]
        if not rows.size:
            return out
        b = self.rows.target[rows]
        j = self.rows.newcomer_role[rows]
        slots = compose_pose(last.placement, self.rows.newcomer_slot[rows])
        base = np.maximum(last.start + self.rows.start[rows], max(t, end))
        radius = self.settings.hero.radius if hero_c else self.settings.mover_radius
        excl = (c, other, *self._resting()) if hero_c else (c,)
        slack = self._hero_wait if self.hero and (hero_c or only is not None) else self._slack
        pool = self._pool(slots[:, :2].min(0) - radius, slots[:, :2].max(0) + radius, int(base.max()) + slack,
                          excl, only)
        if not pool.size:
            return out
        si, mv, free, q = self._nearest(slots, pool, t, radius, self.settings.max_movers)
        ok = (free <= base[si] + slack) & (self.prepared.start_poses[b[si], j[si] - 1] == self._ready(mv))
        si, mv, free, q = si[ok], mv[ok], free[ok], q[ok]
        if si.size:
            walk = self.locomotion.travel_time(q, slots[si]) + self.timelines.ready_frames[mv] / self.fps
            launch = np.maximum(base[si], free + np.round(walk * self.fps))
            delay = (launch - base[si]) / self.fps + walk
            r1 = np.where(j[si] == 1, mv, c)
            r2 = np.where(j[si] == 1, c, mv)
            m = compose_pose(last.placement, self.rows.placement[rows[si]])
            out.append(_Block(1, b[si], base[si], m, r1, r2, mv, delay, walk=walk))
        return out

    def _spatial_blocks(self, c: int, t: int, free_c: int, p: np.ndarray) -> list[_Block]:
        """Join an ongoing patch nearby through one of its characters (c walks to the newcomer's slot)."""
        out = []
        if not self.timelines.walkable[c] or (self.hero and c == 0):
            return out
        near = self.timelines.grid.query(p[:2] - self.settings.mover_radius, p[:2] + self.settings.mover_radius)
        if not near:
            return out
        idx = np.fromiter(near, np.int64, len(near))
        latest = self.timelines.joinable[idx]
        # a patch's newcomer slots lie within _slot_reach of its characters at any of its frames: skip the
        # patches c cannot reach in time even walking straight there (a lower bound of _travel)
        q = self.timelines.root[idx, min(free_c, self.timelines.length - 1)]
        d = np.maximum(np.hypot(q[:, 0] - p[0], q[:, 1] - p[1]) - self.rows.slot_reach, 0.0)
        least = (0.8 * d / 0.6 + 2.0 * self.locomotion.unit_seconds) * self.fps
        ok = (latest > free_c) & (least <= latest - free_c + self.fps)
        if not ok.any():
            return out
        seen: set[int] = set()
        for o in np.sort(idx[ok]):
            inst = self.timelines.last[o]
            if inst is None or id(inst) in seen or inst.extended or c in inst.characters or inst.end <= free_c:
                continue
            seen.add(id(inst))
            if self.hero and 0 in inst.characters and c in self._resting():
                continue
            rows = self.rows.spatial(inst.patch)[:self.settings.max_rows]
            start = inst.start + self.rows.start[rows]
            shared = np.asarray(inst.characters, np.int64)[self.rows.stay_role[rows] - 1]
            j = self.rows.newcomer_role[rows]
            b = self.rows.target[rows]
            ok = (start > free_c) & (self.timelines.busy_until[shared] == inst.end)
            ok &= self.prepared.start_poses[b, j - 1] == self.timelines.pose[c]
            if not ok.any():
                continue
            rows, start, shared, j, b = rows[ok], start[ok], shared[ok], j[ok], b[ok]
            slots = compose_pose(inst.placement, self.rows.newcomer_slot[rows])
            walk = self.locomotion.travel_time(p, slots)
            ok = walk * self.fps <= start - free_c + self.fps
            if not ok.any():
                continue
            rows, start, shared, j, b, walk = rows[ok], start[ok], shared[ok], j[ok], b[ok], walk[ok]
            r1 = np.where(j == 1, c, shared)
            r2 = np.where(j == 1, shared, c)
            out.append(_Block(2, b, start, compose_pose(inst.placement, self.rows.placement[rows]), r1, r2, np.full(rows.size, c),
                              walk, inst, shared, walk))
        return out

    def _new_block(self, c: int, t: int, p: np.ndarray, only: int | None = None) -> list[_Block]:
        """c stays, a free character nearby is brought to the patch whose start configuration is nearest (Eq. 3)."""
        hero_c = self.hero and c == 0
        excl = [c]
        if hero_c:
            excl += self._resting()
        radius = self.settings.hero.radius if hero_c else self.settings.mover_radius
        start = max(t, int(self.timelines.busy_until[c]))
        slack = self._hero_wait if self.hero and (hero_c or only is not None) else self._slack
        pool = self._pool(p[:2] - radius, p[:2] + radius, start + slack, excl, only)
        if not pool.size:
            return []
        _si, mv, free, q = self._nearest(p[None], pool, t, radius, self.settings.max_movers)
        if not mv.size:
            return []
        out = []
        k = self.settings.new_patches // 2
        ready = self._ready(mv)
        for role in (1, 2):
            cur = relative_configuration(p, q) if role == 1 else relative_configuration(q, p)   # (M, 3)
            ok_c = self.prepared.start_poses[:, role - 1] == self.timelines.pose[c]
            if not ok_c.any():
                continue
            f = configuration_distance(cur[:, None, :], self.prepared.start_configs[None, :, :])          # (M, P)
            valid = ok_c[None, :] & (self.prepared.start_poses[None, :, 2 - role] == ready[:, None])
            f = np.where(valid, f, np.inf)
            best = np.argsort(f, axis=1, kind="stable")[:, :k]
            mi = np.repeat(np.arange(mv.size), best.shape[1])
            b = best.ravel()
            ok = np.isfinite(f[mi, b])
            mi, b = mi[ok], b[ok]
            if not b.size:
                continue
            local = self.prepared.start_roots[b]                                                       # (K, 2, 3)
            m = align_pose(p, local[:, role - 1])
            slots = compose_pose(m, local[:, 2 - role])
            walk = self.locomotion.travel_time(q[mi], slots) + self.timelines.ready_frames[mv[mi]] / self.fps
            launch = np.maximum(start, free[mi] + np.round(walk * self.fps))
            delay = (launch - start) / self.fps + walk
            r1 = np.full(b.size, c) if role == 1 else mv[mi]
            r2 = mv[mi] if role == 1 else np.full(b.size, c)
            out.append(_Block(0, b, np.full(b.size, start), m, r1, r2, mv[mi], delay, walk=walk))
        return out

    def _candidates(self, c: int, t: int) -> list[_Block]:
        free_c = max(t, int(self.timelines.busy_until[c]))
        ahead = t < free_c
        last = self.timelines.last[c]
        p = self.timelines.pose_at(c, free_c)
        if self.challenger[c]:
            return self._challenge(c, t, free_c, p)
        out: list[_Block] = []
        # c has not moved since its last patch ended (it may have waited), so that patch's successors apply
        cont = last is not None and last.end == self.timelines.busy_until[c] and not last.extended
        if cont:
            out += self._temporal_block(c, t, last)
        out += self._spatial_blocks(c, t, free_c, p)
        if not ahead and (not out or not cont or last.end < t):
            out += self._new_block(c, t, p)
        return out

    def _resting(self) -> list[int]:
        """Hero mode: the hero's last opponents, who wait for others to have their turn first."""
        k = min(self.settings.hero.rest, int(self.challenger.sum()) // 2)      # a lone challenger takes the hero on again
        return self._hero_recent[-k:] if k else []

    def _challenge(self, c: int, t: int, free_c: int, p: np.ndarray) -> list[_Block]:
        """Hero mode, ``c`` near the hero: it only takes the hero on (who waits for it), next or joining in."""
        out: list[_Block] = []
        if not self.timelines.movable[c] or c in self._resting():
            return out
        h, fh = self.timelines.last[0], int(self.timelines.busy_until[0])
        if fh <= free_c + self._hero_wait:
            if h is not None and h.end == fh and not h.extended and c not in h.characters:
                out += self._temporal_block(0, t, h, only=c)
            elif h is None and self.timelines.walkable[0]:
                out += self._new_block(0, t, self.timelines.pose_at(0, max(t, fh)), only=c)
        out += [k for k in self._spatial_blocks(c, t, free_c, p) if 0 in k.source[0].characters]
        return out

    def _rank(self, blocks: list[_Block], c: int, t: int) -> tuple[np.ndarray, dict]:
        """Eq. 1 minus the wait term (plus hero mode's new-opponent term) for all candidates, best first.

        Candidates whose estimated wait for their mover is over the cap are
        dropped before anything is planned (``_try`` applies the cap exactly).
        """
        cat = {f: np.concatenate([getattr(k, f) for k in blocks]) for f in
               ("join", "b", "start", "r1", "r2", "mover", "delay", "walk", "shared")}
        cat["m"] = np.concatenate([k.m for k in blocks])
        cat["source"] = [s for k in blocks for s in k.source]
        hero = (cat["r1"] == 0) | (cat["r2"] == 0) if self.hero else np.zeros(cat["b"].size, bool)
        cap = np.where(hero, self.settings.hero.max_wait, np.where(cat["join"] == 0, self._patience(c, t), self.settings.max_wait))
        keep = np.nonzero(cat["delay"] - cat["walk"] <= cap + 1e-9)[0]
        if keep.size < cat["b"].size:
            cat = {k: (v[keep] if isinstance(v, np.ndarray) else [v[i] for i in keep]) for k, v in cat.items()}
            hero = hero[keep]
        b, m = cat["b"], cat["m"]
        if not b.size:
            return np.zeros(0, np.int64), cat | {"score": np.zeros(0)}
        centres = compose_pose(m, self.prepared.centres[b])
        # density: characters (other than the candidate's own) within density_radius of where it plays
        lo = centres[:, :2].min(0) - self.settings.density_radius
        hi = centres[:, :2].max(0) + self.settings.density_radius
        near = self.timelines.grid.query(lo, hi)
        if near:
            idx = np.fromiter(sorted(near), np.int64, len(near))
            q = self.timelines.root[idx[None, :], np.minimum(cat["start"], self.timelines.length - 1)[:, None], :2]        # (K, M, 2)
            dd = np.hypot(q[..., 0] - centres[:, None, 0], q[..., 1] - centres[:, None, 1])
            own = (idx[None, :] == cat["r1"][:, None]) | (idx[None, :] == cat["r2"][:, None])
            dens = np.sum((dd <= self.settings.density_radius) & ~own, axis=1).astype(float)
        else:
            dens = np.zeros(b.size)
        bonus = 0.0
        if self.hero:
            # an opponent the hero has not met scores more
            opp = np.where(cat["r1"] == 0, cat["r2"], np.where(cat["r2"] == 0, cat["r1"], -1))
            new = np.array([o >= 0 and o not in self.opponents[0] for o in opp], bool)
            bonus = self.settings.hero.new_opponent_weight * new
        # preferences as they stand when c's next patch can launch (a lookahead decides ahead of that)
        when = max(t, int(self.timelines.busy_until[c])) / self.fps
        scores = self.scorer.score(b, dens, when) - self.settings.wait_weight * cat["delay"] + bonus
        tie = self.rng.random(b.size)
        order = np.lexsort((tie, cat["start"], -np.round(scores, 6)))
        return order, cat | {"score": scores}

    def _decide(self, c: int, t: int) -> None:
        self.stats["decisions"] += 1
        if self.timelines.enter[c] < 0:
            self._enter(c, t)
            return
        ahead = t < self.timelines.busy_until[c]
        blocks = self._candidates(c, t)
        if blocks and sum(len(k.b) for k in blocks):
            order, cat = self._rank(blocks, c, t)
            for i in order[:self.settings.max_checks]:
                roles = {1: int(cat["r1"][i]), 2: int(cat["r2"][i])}
                mv = int(cat["mover"][i])
                movers = {mv: 1 if roles[1] == mv else 2} if mv >= 0 else {}
                cand = _Candidate(int(cat["b"][i]), int(cat["start"][i]), cat["m"][i], roles, movers,
                                  _JOINS[int(cat["join"][i])], int(cat["shared"][i]), cat["source"][i],
                                  float(cat["score"][i]))
                if self.try_candidate(cand, t):
                    return
        if ahead:
            # nothing to join yet: look again once the current patch ends
            self._push(c, int(self.timelines.busy_until[c]))
            return
        if not self.timelines.walkable[c]:
            motion = self.movers.get_up(c, t)
            if motion is not None:
                self._occupy(c, t, motion)
                return
        if self.challenger[c] and self._approach(c, t):
            return
        # back off while nothing works out here: the neighbourhood changes at the pace of patches
        self._fails[c] += 1
        self._push(c, t + min(self.settings.retry_frames * self._fails[c], self.settings.max_retry_frames))

    def _approach(self, c: int, t: int) -> bool:
        """Hero mode: a free challenger takes its place around the hero.

        The next patch's newcomer slot is in front of the hero (about where its
        last opponent stood), so challengers wait on an arc in front of it,
        facing it; the ones that just had their turn step out of that arc.
        """
        if not self.timelines.walkable[c] or self.timelines.enter[0] < 0:
            return False
        p = self.timelines.pose_at(c, t)
        h = self.timelines.pose_at(0, max(t, int(self.timelines.busy_until[0])))
        dx, dz = p[0] - h[0], p[1] - h[1]
        r = float(np.hypot(dx, dz))
        rel = float(wrap_angle(np.arctan2(dx, dz) - h[2]))
        facing = abs(float(wrap_angle(np.arctan2(-dx, -dz) - p[2]))) <= np.radians(40.0)
        resting = c in self._resting()
        lo, hi = self.settings.hero.ring
        if resting:
            ok = r >= lo and abs(rel) >= self.settings.hero.front
            angles = np.sign(rel or 1.0) * np.radians([100.0, 130.0, 160.0])
        else:
            ok = lo <= r <= hi and abs(rel) <= self.settings.hero.front and facing
            angles = np.clip(rel, -self.settings.hero.front, self.settings.hero.front) + np.radians([0.0, -20.0, 20.0, -40.0, 40.0])
            angles = np.unique(np.clip(angles, -self.settings.hero.front, self.settings.hero.front))
            angles = angles[np.argsort(np.abs(angles - rel), kind="stable")]     # nearest spots first
        if ok:
            return False
        w, d = self.arena
        rr = float(np.clip(r, lo, 0.5 * (lo + hi)))
        targets = []
        for a in angles:
            x = float(np.clip(h[0] + rr * np.sin(h[2] + a), 0.5, w - 0.5))
            z = float(np.clip(h[1] + rr * np.cos(h[2] + a), 0.5, d - 0.5))
            targets.append(np.array([x, z, float(np.arctan2(h[0] - x, h[1] - z))]))
        motion = self.movers.walk_to_first(c, t, targets)
        if motion is None:
            return False
        self._occupy(c, t, motion)
        return True

    def _occupy(self, c: int, t: int, motion: SoloMotion) -> None:
        """Commit a solo (non-interaction) motion of ``c`` from frame ``t``."""
        end = self.timelines.occupy(c, t, motion)
        self._fails[c] = 0
        self._push(c, end)

    # --- trying a candidate ---------------------------------------------------------
    def try_candidate(self, cand: _Candidate, t: int) -> bool:
        """Plan ``cand`` at decision frame ``t`` and commit it if it fits (arena, walks, wait, collisions)."""
        self.stats["checks"] += 1
        patch = self.data[cand.patch]
        patch_root = compose_pose(cand.placement, patch.root)                      # (T, 2, 3)
        if not self._inside_arena(patch_root):
            self.stats["rejected_arena"] += 1
            return False
        if cand.start >= self.frames:
            return False
        chars = [cand.roles[1], cand.roles[2]]
        free = {ch: self.timelines.free_from(ch, t) for ch in chars}
        arrival = self._plan_arrivals(cand, free)
        if arrival is None or self._waits_too_long(cand, t, arrival[0], free):
            self.stats["rejected_plan"] += 1
            return False
        launch, plans = arrival
        end = launch + patch.frames - 1
        if end >= self.timelines.length or launch >= self.frames:
            return False
        walks = {}
        for mover, plan in plans.items():
            walks[mover] = self.locomotion.chain_points(plan.units, self.timelines.pose_at(mover, free[mover]),
                                                        plan.yaws)
            if not self._inside_arena(walks[mover][0]):
                self.stats["rejected_arena"] += 1
                return False
        new = self._new_timelines(cand, free, launch, end, walks, patch_root)
        bounds = np.concatenate([tl.root[:, :2] for tl in new.values()])
        if self.timelines.pair_touches_before(new, launch) or self.timelines.collides(new, end, bounds):
            self.stats["rejected_collision"] += 1
            return False
        self._commit(cand, t, launch, end, walks, new)
        return True

    def _inside_arena(self, root: np.ndarray) -> bool:
        """Are all ground poses ``root`` (..., 3) on the arena?"""
        width, depth = self.arena
        x, z = root[..., 0], root[..., 1]
        return not (x.min() < 0 or x.max() > width or z.min() < 0 or z.max() > depth)

    def _plan_arrivals(self, cand: _Candidate, free: dict[int, int]) -> tuple[int, dict[int, WalkPlan]] | None:
        """The frame ``cand`` launches at once its movers have walked over, and their walks; None if one cannot."""
        launch = cand.start
        for ch in (cand.roles[1], cand.roles[2]):
            if ch not in cand.movers and ch != cand.shared:
                launch = max(launch, free[ch])
        plans = {}
        for mover, role in cand.movers.items():
            if self.timelines.ready_pose[mover] != self.data[cand.patch].start_pose[role - 1]:
                return None
            target = self.prepared.role_slot(cand.patch, cand.placement, role)
            plan = self.movers.plan_arrival(mover, free[mover], target, cand.start)
            if plan is None:
                return None
            if plan.units:
                plans[mover] = plan
            launch = max(launch, free[mover] + plan.frames)
        if cand.join == "spatial" and launch > cand.start:
            return None     # the one carried through cannot wait for the newcomer
        return launch, plans

    def _waits_too_long(self, cand: _Candidate, t: int, launch: int, free: dict[int, int]) -> bool:
        """Would those who stay put wait longer for the launch than they will?

        Rather than stand that long, they stay free: someone nearer may come (or take this one) soon.
        """
        chars = [cand.roles[1], cand.roles[2]]
        stayers = [ch for ch in chars if ch not in cand.movers and ch != cand.shared]
        wait = launch - max([cand.start] + [free[ch] for ch in stayers])
        if self.hero and 0 in free:
            cap = self.settings.hero.max_wait
        elif cand.join == "new" and stayers:
            cap = self._patience(stayers[0], t)
        else:
            cap = self.settings.max_wait
        return wait > cap * self.fps

    def _new_timelines(self, cand: _Candidate, free: dict[int, int], launch: int, end: int, walks: dict,
                       patch_root: np.ndarray) -> dict[int, NewTimeline]:
        """Both characters' futures with ``cand`` committed, each from where it first differs from its current one.

        Movers walk just in time to arrive at the launch, the one carried
        through a spatial join switches at the launch, the others wait where
        they are from the frame they are free.
        """
        patch = self.data[cand.patch]
        patch_torso = place_points(cand.placement, patch.torso)                   # (T, 2, 2, 3)
        patch_disc = place_discs(cand.placement, patch.disc)                      # (T, 2, 3)
        new = {}
        for role, ch in cand.roles.items():
            walk = walks.get(ch)
            if ch == cand.shared:
                first = launch
            elif walk is not None:
                first = max(free[ch], launch - (walk[0].shape[0] - 1))
            else:
                first = free[ch]
            new[ch] = self.timelines.lead_in(ch, first, launch, end, patch_root[:, role - 1],
                                             patch_torso[:, role - 1], patch_disc[:, role - 1], walk)
        return new

    def _commit(self, cand: _Candidate, t: int, launch: int, end: int, walks: dict,
                new: dict[int, NewTimeline]) -> None:
        """Write ``cand``'s patch (and its movers' walks) into the timelines, schedule its characters' next looks."""
        patch = self.data[cand.patch]
        name = self.prepared.names[cand.patch]
        inst = _Instance(cand.patch, (cand.roles[1], cand.roles[2]), launch, end, cand.placement)
        tl = self.timelines
        for role, ch in cand.roles.items():
            future = new[ch]
            tl.write(ch, future.first, end, future.root, future.torso, future.disc)
            if cand.join == "spatial" and ch == cand.shared:
                # its old patch's units from the launch on are replaced by the new patch's
                tl.cut_segments(ch, launch, self.tracks)
                cand.source.extended = True
                tl.joinable[list(cand.source.characters)] = -1
            if ch in walks:
                placed = walks[ch][2]
                tl.add_segments(ch, future.first, placed, [where for _, _, where, _ in placed])
            tl.add_segments(ch, launch, patch.segments[role - 1],
                            compose_pose(cand.placement, patch.segment_placements[role - 1]).tolist(), name)
            tl.busy_until[ch] = end
            self._fails[ch] = 0
            tl.set_pose(ch, patch.end_pose[role - 1])
            tl.last[ch] = inst
            tl.joinable[ch] = launch + self.rows.last_spatial_start[cand.patch]
            tl.register(ch, self.now)
            self._push(ch, max(t, self._next_look(ch, cand.patch, role, end)))
        a, b = inst.characters
        if self.hero and 0 in inst.characters:
            self._hero_recent.append(a + b)
        self.opponents[a].add(b)
        self.opponents[b].add(a)
        self.instances.append(inst)
        self.events.append(SceneEvent(name, (a, b), launch, end, cand.join))
        self.scorer.select(cand.patch)
        self.stats["commits"][cand.join] += 1

    def _next_look(self, c: int, patch: int, role: int, end: int) -> int:
        """When ``c``, playing ``role`` of ``patch`` to ``end``, looks for what follows.

        While the patch still plays (so a partner can walk over), unless only getting up can follow.
        """
        lead = self._hero_lookahead if (self.hero and c == 0) else self._lookahead
        if self.timelines.walkable[c] or self.rows.with_newcomer(patch, role).size \
                or self.rows.both_continue(patch, role).size:
            return end - lead
        return end

    # --- newcomers ------------------------------------------------------------------
    def _enter(self, c: int, t: int) -> None:
        """Walk ``c`` in from outside a random arena edge; retry later when the way in is blocked."""
        pose = self.timelines.pose[c] or self.prepared.walk_pose(self.moves)
        motion = self.movers.walk_in(c, t, pose, self.rng, self.arena)
        if motion is None:
            self._push(c, t + 2 * self.settings.retry_frames, priority=2)
            return
        self.timelines.enter[c] = t
        self._occupy(c, t, motion)


def compose(library: MotionLibrary, patches: Sequence[InteractionPatch], table: ConnectivityTable,
            **controls) -> Scene:
    """Compose a whole scene in one go (``controls`` as for :class:`Composer`)."""
    return Composer(library, patches, table, **controls).run()


def segment_points(library_or_tracks: MotionLibrary | dict[str, UnitTrack], character: SceneCharacter,
                   frames: int) -> np.ndarray:
    """Placed track points (frames, P, 3) of ``character`` over the scene; NaN before it enters.

    Each segment is placed rigidly (start root at (x, z) facing yaw, as
    patches.bake.place_clip); between segments the last pose holds.
    """
    tracks = library_or_tracks if isinstance(library_or_tracks, dict) else library_tracks(library_or_tracks)
    npts = len(P)
    out = np.full((frames, npts, 3), np.nan)
    cover = np.full(frames, -1, np.int64)
    pieces = []
    for k, s in enumerate(character.segments):
        tr = tracks[s.unit]
        cnt = s.count if s.count is not None else tr.frames - s.first
        pts = tr.points[s.first: s.first + cnt]
        if s.first:
            o = tr.points[s.first, P["root"]]
            x, z = rotate_xz(pts[..., 0] - o[0], pts[..., 2] - o[2], -tr.heading[s.first])
            pts = np.stack([x, pts[..., 1], z], axis=-1)
        placed = place_points(np.array([s.x, s.z, s.yaw]), pts)
        lo, hi = s.start, min(frames, s.start + cnt)
        if hi <= lo:
            continue
        out[lo:hi] = placed[: hi - lo]
        cover[lo:hi] = k
        pieces.append(k)
    # hold: every uncovered frame after the first covered one takes the last covered frame's pose
    valid = cover >= 0
    if valid.any():
        idx = np.where(valid, np.arange(frames), -1)
        idx = np.maximum.accumulate(idx)
        has = idx >= 0
        out[has] = out[idx[has]]
        # before the first segment it stands where the first segment starts
        first = int(np.argmax(valid))
        out[max(0, character.enter):first] = out[first]
    return out
