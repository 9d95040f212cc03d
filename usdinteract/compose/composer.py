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
from ..connect.table import NEWCOMER, SPATIAL, TEMPORAL, ConnectivityTable
from ..ground import (
    align_pose,
    compose_pose,
    fit_pose_pair,
    place_discs,
    place_points,
    rotate_xz,
    segment_distance,
    wrap_angle,
)
from ..patches.patch import InteractionPatch
from ..patches.tracks import P, UnitTrack, library_tracks
from ..patches.trajectory import patch_points
from .locomotion import (
    Moves,
    configuration_distance,
    locomotion_moves,
    plan_path,
    relative_configuration,
    travel_estimate,
)
from .scene import Scene, SceneCharacter, SceneEvent, Segment
from .scoring import DEFAULT_WEIGHTS, Preferences, Scorer
from .settings import DEFAULT_SETTINGS, ComposerSettings, default_arena
from .spatial import REACH, GridHash, any_contact, torso_discs

TORSO = (P["hips"], P["neck"])
_JOINS = ("new", "temporal", "spatial")


@dataclass
class _PatchData:
    """A patch precomputed in its own frame."""

    root: np.ndarray                 # (T, 2, 3) x, z, heading
    torso: np.ndarray                # (T, 2, 2, 3)
    segments: tuple[list, list]      # per actor: (unit, rel_start, local (x, z, yaw), count)
    actions: frozenset[str]
    start_pose: tuple[str, str]
    end_pose: tuple[str, str]
    disc: np.ndarray | None = None   # (T, 2, 3) torso ground discs
    centre: np.ndarray | None = None  # (3,) middle of the start configuration (density is counted around it)
    seg_local: tuple | None = None    # per actor, its segments' local placements stacked (k, 3)


@dataclass
class _Instance:
    patch: int
    chars: tuple[int, int]
    start: int
    end: int
    m: np.ndarray
    extended: bool = False           # a spatial join already continues one of its characters


@dataclass
class _Candidate:
    patch: int
    start: int                        # earliest launch frame
    m: np.ndarray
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


def _actor_segments(patch: InteractionPatch, tracks: dict[str, UnitTrack], total: int) -> list:
    """Per unit (name, rel_start, local placement, count): the chaining of patches.schedule.frame_index.

    An actor whose first unit starts late shows that unit's first frame from
    the patch start (as patch_points has it), so a one-frame lead-in segment
    marks the patch start.
    """
    out = []
    for actor in patch.actors:
        x0, z0, h0 = patch.placement(actor.char)
        starts = np.round(np.asarray(actor.start_times) * patch.fps).astype(np.int64)
        tx = tz = th = 0.0
        segs = []
        for k, name in enumerate(actor.units):
            u = tracks[name]
            px, pz = rotate_xz(np.float64(tx), np.float64(tz), h0)
            nxt = starts[k + 1] if k + 1 < len(starts) else total
            count = int(max(1, min(u.frames, nxt - starts[k])))
            local = np.array([float(px) + x0, float(pz) + z0, float(wrap_angle(th + h0))])
            if k == 0 and starts[0] > 0:
                segs.append((name, 0, local, 1))
            segs.append((name, int(starts[k]), local, count))
            ex, ez = rotate_xz(np.float64(u.end[0]), np.float64(u.end[1]), th)
            tx, tz, th = tx + float(ex), tz + float(ez), th + float(u.end[2])
        out.append(segs)
    return out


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
        self.moves: dict[str, Moves] = locomotion_moves(self.tracks)
        self._recovery: dict[str, list[str] | None] = {}
        if [p.name for p in self.patches] != list(table.patches):
            have = {q.name: q for q in patches}
            self.patches = [have[n] for n in table.patches if n in have]
        self.data = [self._prepare(p) for p in self.patches]
        self.scorer = Scorer([d.actions for d in self.data], weights, prefer)
        self.start_configs = np.array([p.start_config for p in self.patches], float).reshape(-1, 3)
        self._start_pose = np.array([d.start_pose for d in self.data], object).reshape(-1, 2)
        self._centres = np.array([d.centre for d in self.data]).reshape(-1, 3)
        self._lookahead = int(round(self.settings.lookahead_seconds * self.fps))
        self._hero_lookahead = int(round(self.settings.hero.lookahead_seconds * self.fps))
        self._slack = int(round(self.settings.mover_slack_seconds * self.fps))
        self._hero_wait = int(round(self.settings.hero.wait_seconds * self.fps))
        unit_frames = [int(f) for mv in self.moves.values() for f in mv.frames]
        self._unit_seconds = float(np.median(unit_frames)) / self.fps if unit_frames else 1.0
        self._start_local = np.array([d.root[0] for d in self.data]).reshape(-1, 2, 3)
        self._prepare_rows()
        self._still: dict[str, np.ndarray] = {}
        self._loco_cache: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

        n = int(characters)
        pad = int(round(self.settings.pad_seconds * self.fps))
        self.n = n
        self.len = self.frames + pad
        self.root = np.full((n, self.len, 3), np.nan)
        self.torso = np.full((n, self.len, 2, 3), np.nan, np.float32)
        self.disc = np.full((n, self.len, 3), np.nan, np.float32)
        self.segments: list[list[Segment]] = [[] for _ in range(n)]
        self.enter = np.full(n, -1, np.int64)
        self.busy_until = np.zeros(n, np.int64)
        self.pose = [""] * n
        self.walkable = np.zeros(n, bool)        # the pose it is in has locomotion units
        self.movable = np.zeros(n, bool)         # ... or it can get up (or the like) into one that has
        self.ready_pose = [""] * n               # the pose it walks in (after getting up)
        self.ready_frames = np.zeros(n, np.int64)  # frames getting up takes
        self.last: list[_Instance | None] = [None] * n
        self._joinable = np.full(n, -1, np.int64)  # the latest frame a spatial join onto last[c] could start
        self.opponents: list[set[int]] = [set() for _ in range(n)]
        self._hero_recent: list[int] = []
        self.challenger = np.zeros(n + 1, bool)
        if self.hero:
            self.challenger[1:min(n, self.settings.hero.challengers + 1)] = True
        self.token = np.zeros(n, np.int64)
        self._fails = np.zeros(n, np.int64)      # failed decisions since its last commitment
        self.events: list[SceneEvent] = []
        self.instances: list[_Instance] = []
        self.grid = GridHash(settings.grid_cell)
        self.now = 0
        self._queue: list[tuple[int, int, int, int, int]] = []   # (frame, priority, seq, char, token)
        self._seq = 0
        self.stats = {"decisions": 0, "checks": 0, "rejected_collision": 0, "rejected_arena": 0,
                      "rejected_plan": 0, "recoveries": 0, "commits": {"new": 0, "temporal": 0, "spatial": 0}}
        self._populate(float(entering))

    # --- setup ----------------------------------------------------------------
    def _prepare(self, patch: InteractionPatch) -> _PatchData:
        pts, heads = patch_points(patch, self.tracks)
        root = np.stack([pts[:, :, P["root"], 0], pts[:, :, P["root"], 2], heads], axis=-1)
        total = pts.shape[0]
        acts = frozenset(self.tracks[u].label for a in patch.actors for u in a.units)
        torso = pts[:, :, TORSO].astype(np.float32)
        data = _PatchData(root, torso, tuple(_actor_segments(patch, self.tracks, total)),
                          acts, (patch.actors[0].start_pose, patch.actors[1].start_pose),
                          (patch.actors[0].end_pose, patch.actors[1].end_pose), torso_discs(torso),
                          root[0].mean(axis=0))
        data.seg_local = tuple(np.array([s[2] for s in segs]).reshape(-1, 3) for segs in data.segments)
        return data

    def _prepare_rows(self) -> None:
        """Per table row, B's placement and its newcomer's slot in A's patch frame, and successor lists.

        The one who carries on continues exactly from where A left it (temporal:
        A's end; spatial: the frame B starts at), so each row's placement is a
        fixed transform of A's placement, computed here once for all rows.
        """
        tab = self.table
        n = len(tab)
        self._row_start = np.round(np.asarray(tab.time_offset, float) * self.fps).astype(np.int64)
        self._row_m = np.full((n, 3), np.nan)
        self._row_slot = np.full((n, 3), np.nan)
        cmap = np.asarray(tab.character_map, np.int64).reshape(-1, 2)
        src = np.asarray(tab.source, np.int64)
        tgt = np.asarray(tab.target, np.int64)
        kind = np.asarray(tab.kind, np.int64)
        new = np.where(cmap[:, 0] == NEWCOMER, 1, np.where(cmap[:, 1] == NEWCOMER, 2, 0))
        self._row_new = new                                        # B's role of the newcomer (0: both carry on)
        self._row_stay = np.where(new == 1, cmap[:, 1], cmap[:, 0])  # A's role of the (first) one who carries on
        a_end = np.array([d.root[-1] for d in self.data]).reshape(-1, 2, 3)
        b_start = np.array([d.root[0] for d in self.data]).reshape(-1, 2, 3)
        t_len = np.array([d.root.shape[0] for d in self.data], np.int64)
        rows = np.arange(n)
        # both carry on: B's role k is A's role cmap[k]
        both = rows[(new == 0) & (kind == TEMPORAL)]
        if both.size:
            world = a_end[src[both][:, None], cmap[both] - 1]              # (R, 2, 3)
            self._row_m[both] = fit_pose_pair(world, b_start[tgt[both]])
        one = rows[new > 0]
        if one.size:
            j = new[one]
            stay_b = 3 - j
            stay_a = self._row_stay[one]
            k = np.where(kind[one] == SPATIAL, np.clip(self._row_start[one], 0, t_len[src[one]] - 1),
                         t_len[src[one]] - 1)
            flat = np.concatenate([d.root for d in self.data])                       # all patches' frames
            offset = np.concatenate([[0], np.cumsum(t_len)[:-1]])
            carried = flat[offset[src[one]] + k, stay_a - 1]
            m = align_pose(carried, b_start[tgt[one], stay_b - 1])
            self._row_m[one] = m
            self._row_slot[one] = compose_pose(m, b_start[tgt[one], j - 1])
        # successor lists keyed (A, kind, who carries on): -1/-2 both carry on (listed for either of A's
        # characters), 1/2 that character of A with a newcomer, 0 spatial; rows in table order
        temporal = kind == TEMPORAL
        parts = [(both, -1), (both, -2), (rows[temporal & (new > 0)], None), (rows[~temporal], 0)]
        r_all = np.concatenate([r for r, _ in parts])
        key = np.concatenate([np.full(r.size, k) if k is not None else self._row_stay[r] for r, k in parts])
        self._succ: dict[tuple[int, int, int], np.ndarray] = {}
        if r_all.size:
            order = np.lexsort((r_all, key, kind[r_all], src[r_all]))
            r_all, key = r_all[order], key[order]
            group = np.stack([src[r_all], kind[r_all], key], axis=1)
            cuts = np.nonzero(np.any(np.diff(group, axis=0) != 0, axis=1))[0] + 1
            for chunk, g in zip(np.split(r_all, cuts), group[np.concatenate([[0], cuts])], strict=True):
                self._succ[(int(g[0]), int(g[1]), int(g[2]))] = chunk
        self._none = np.zeros(0, np.int64)
        spatial = rows[kind == SPATIAL]
        reach = [np.hypot(*(self.data[a].root[:, :, :2] - self._row_slot[r, :2]).reshape(-1, 2).T).max()
                 for a, r in zip(src[spatial], spatial, strict=True)]
        self._slot_reach = float(max(reach, default=0.0)) + 0.1      # m: newcomer slot to its patch's characters
        self._spat_last = np.array([int(self._row_start[self._rows(i, SPATIAL, 0)[:self.settings.max_rows]].max(initial=-10**9))
                                    for i in range(len(self.data))], np.int64)

    def _rows(self, patch: int, kind: int, key: int) -> np.ndarray:
        return self._succ.get((patch, kind, key), self._none)

    def _walk_pose(self) -> str:
        """The commonest patch start pose a character can walk in (else the commonest start pose)."""
        starts = [p for d in self.data for p in d.start_pose]
        walk = [p for p in starts if p in self.moves]
        return max(sorted(set(walk)), key=walk.count) if walk else self._default_pose()

    def _default_pose(self) -> str:
        starts = [d.start_pose[0] for d in self.data] + [d.start_pose[1] for d in self.data]
        common = max(sorted(set(starts)), key=starts.count) if starts else ""
        return common

    def _populate(self, entering: float) -> None:
        w, d = self.arena
        n = self.n
        n_enter = int(round(n * min(max(entering, 0.0), 1.0))) if n > 1 else 0
        inside = n - n_enter
        # characters start in pairs, each pair at the start configuration (and standard poses) of a patch,
        # so the first interactions launch at once instead of after a walk across the arena; the ones that
        # start alone or walk in later stand in the commonest start pose they can walk in
        pairs = [dd.start_pose for dd in self.data]
        opening = max(sorted(set(pairs)), key=pairs.count) if pairs else ("", "")
        openers = [i for i, dd in enumerate(self.data) if dd.start_pose == opening]
        pose = self._walk_pose()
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
                    spots.append(self._role_slot(b, align_pose(p3, self.data[b].root[0, 0]), 2))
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
                self._hold(c + k, 0, q, opening[k] if pair else pose)
                self._push(c + k, 0)
            c += len(spots)
        inside = c
        # newcomers: staggered entries from the arena edge
        first = inside
        span = max(1, int(self.frames * self.settings.entry_spread))
        for k, c in enumerate(range(first, n)):
            self.pose[c] = pose
            self._push(c, int(k * span / max(1, n - first)), priority=2)

    def _set_pose(self, c: int, pose: str) -> None:
        self.pose[c] = pose
        self.walkable[c] = pose in self.moves
        rec = [] if self.walkable[c] else self._recovery_units(pose)
        self.movable[c] = rec is not None
        self.ready_pose[c] = self.tracks[rec[-1]].end_pose if rec else pose if rec is not None else ""
        self.ready_frames[c] = sum(self.tracks[u].frames - 1 for u in rec) if rec else 0

    def _hold(self, c: int, t: int, pose3: np.ndarray, pose: str) -> None:
        """Character ``c`` appears at ``t`` standing at ``pose3`` (standard pose ``pose``)."""
        self.enter[c] = t
        self._set_pose(c, pose)
        pts = self._still_points(pose3, pose)
        self.root[c, t:] = pose3
        self.torso[c, t:] = pts
        self.disc[c, t:] = torso_discs(pts)
        self.busy_until[c] = t
        self._register(c, t)

    def _still_points(self, pose3: np.ndarray, pose: str) -> np.ndarray:
        """Torso points of a character standing in ``pose`` at ground pose ``pose3``."""
        local = self._still.get(pose)
        if local is None:
            local = np.array([[0.0, 0.95, 0.0], [0.0, 1.45, 0.0]])
            for d in self.data:
                k = 0 if d.start_pose[0] == pose else 1 if d.start_pose[1] == pose else -1
                if k >= 0:
                    m = align_pose(np.zeros(3), d.root[0, k])
                    local = place_points(m, d.torso[0, k].astype(np.float64))
                    break
            self._still[pose] = local
        return place_points(np.asarray(pose3, float), local).astype(np.float32)

    def _push(self, c: int, frame: int, priority: int = 1) -> None:
        """Schedule ``c``'s next decision (only its latest one stays live)."""
        pr = 0 if (self.hero and c == 0) else priority
        self.token[c] += 1
        heapq.heappush(self._queue, (int(frame), pr, self._seq, c, int(self.token[c])))
        self._seq += 1

    def _register(self, c: int, t: int) -> None:
        """Grid-register ``c`` by the box of its future from ``t`` (after busy_until it holds one pose)."""
        hi = min(self.len, max(int(self.busy_until[c]), t) + 1)
        xz = self.root[c, t:hi, :2]
        lo_xy = np.nanmin(xz, axis=0) if xz.size else np.array([np.nan, np.nan])
        if np.isnan(lo_xy[0]):
            self.grid.remove(c)
            return
        hi_xy = np.nanmax(xz, axis=0)
        self.grid.update(c, lo_xy - 0.6, hi_xy + 0.6)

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
            for s in self.segments[c]:
                if s.start >= self.frames:
                    continue
                cnt = s.count if s.count is not None else self.tracks[s.unit].frames - s.first
                cnt = min(cnt, self.frames - s.start)
                segs.append(Segment(s.unit, s.start, s.x, s.z, s.yaw, s.first, cnt, s.patch))
            if 0 <= self.enter[c] < self.frames:
                chars.append(SceneCharacter(self._name(c), segs, enter=int(self.enter[c])))
        events = [SceneEvent(e.patch, tuple(self._name(int(x)) for x in e.characters), e.start,
                             min(e.end, self.frames - 1), e.join) for e in self.events if e.start < self.frames]
        meta = {"stats": {k: (dict(v) if isinstance(v, dict) else v) for k, v in self.stats.items()},
                "weights": list(self.scorer.weights), "hero": self.hero}
        return Scene(self.fps, self.frames, chars, events, self.arena, self.seed, self.library.name, meta)

    # --- decisions ----------------------------------------------------------------
    def _pose_at(self, c: int, t: int) -> np.ndarray:
        return self.root[c, min(t, self.len - 1)]

    def _role_slot(self, cand_patch: int, m: np.ndarray, role: int) -> np.ndarray:
        return compose_pose(m, self.data[cand_patch].root[0, role - 1])

    def _pool(self, lo: np.ndarray, hi: np.ndarray, until: int, exclude: Sequence[int],
              only: int | None = None) -> np.ndarray:
        """Characters that can be brought somewhere in box [lo, hi]: entered, able to walk, free by ``until``.

        Nobody brings the hero over; the hero's own opponents (``exclude`` has
        the hero) come from its challengers.
        """
        if only is not None:
            idx = np.array([only], np.int64)
        else:
            near = self.grid.query(lo, hi)
            if not near:
                return self._none
            idx = np.fromiter(sorted(near), np.int64, len(near))
        ok = (self.enter[idx] >= 0) & self.movable[idx] & (self.busy_until[idx] <= until)
        for x in exclude:
            ok &= idx != x
        if self.hero:
            ok &= self.challenger[idx] if 0 in exclude else idx != 0
        return idx[ok]

    def _nearest(self, slots: np.ndarray, pool: np.ndarray, t: int, radius: float, k: int):
        """Per slot (S, 3), up to ``k`` nearest of ``pool`` within ``radius``: (slot index, mover, free frame, pose)."""
        free = np.maximum(self.busy_until[pool], t)
        q = self.root[pool, np.minimum(free, self.len - 1)]                         # (M, 3)
        d = np.hypot(slots[:, None, 0] - q[None, :, 0], slots[:, None, 1] - q[None, :, 1])   # (S, M)
        k = min(k, pool.size)
        nearest = np.argsort(d, axis=1, kind="stable")[:, :k] if k < pool.size else \
            np.broadcast_to(np.arange(pool.size), d.shape)
        si = np.repeat(np.arange(slots.shape[0]), k)
        mi = nearest.ravel()
        ok = d[si, mi] <= radius
        return si[ok], pool[mi[ok]], free[mi[ok]], q[mi[ok]]

    def _travel(self, start: np.ndarray, target: np.ndarray) -> np.ndarray:
        """Seconds a planned walk from ``start`` to ``target`` (..., 3) takes, about.

        The rough turn-walk-turn estimate, corrected for walks coming in whole
        units (fitted on the planner's walks: about two units more, and the
        trims make turns a little cheaper).
        """
        est = travel_estimate(start, target)
        return np.where(est > 0.3, 0.8 * est + 2.0 * self._unit_seconds, est)

    def _patience(self, c: int, t: int) -> float:
        """Seconds ``c`` (free) will wait for a new partner to walk over: the longer it stood, the longer."""
        return max(self.settings.max_wait, (t - float(self.busy_until[c])) / self.fps)

    def _ready(self, mv: np.ndarray) -> np.ndarray:
        return np.array([self.ready_pose[x] for x in mv], object)

    def _temporal_block(self, c: int, t: int, last: _Instance, only: int | None = None) -> list[_Block]:
        """Successors of ``last`` (temporal rows) in which ``c`` carries on (``only``: with that newcomer)."""
        hero_c = self.hero and c == 0
        role_c = 1 if last.chars[0] == c else 2
        other = last.chars[2 - role_c]
        end = last.end
        out = []
        # both carry on: no walking, the other must still be free to (it plays A to its end)
        if only is None and not (self.hero and (c == 0 or other == 0)) and self.busy_until[other] == end \
                and self.last[other] is last:
            rows = self._rows(last.patch, TEMPORAL, -role_c)
            if rows.size:
                cm = self.table.character_map[rows]
                chars = np.asarray(last.chars, np.int64)
                start = np.maximum(last.start + self._row_start[rows], max(t, end))
                out.append(_Block(1, self.table.target[rows], start, compose_pose(last.m, self._row_m[rows]),
                                  chars[cm[:, 0] - 1], chars[cm[:, 1] - 1], np.full(rows.size, -1),
                                  (start - max(t, end)) / self.fps))
        rows = self._rows(last.patch, TEMPORAL, role_c)
        if rows.size > self.settings.max_rows:
            # pre-ranked by Eq. 1 without the density term (10 against 1000 and 10000)
            pre = self.scorer.score(self.table.target[rows], np.zeros(rows.size), t / self.fps)
            rows = rows[np.argsort(-pre, kind="stable")[:self.settings.max_rows]]
        if not rows.size:
            return out
        b = self.table.target[rows]
        j = self._row_new[rows]
        slots = compose_pose(last.m, self._row_slot[rows])
        base = np.maximum(last.start + self._row_start[rows], max(t, end))
        radius = self.settings.hero.radius if hero_c else self.settings.mover_radius
        excl = (c, other, *self._resting()) if hero_c else (c,)
        slack = self._hero_wait if self.hero and (hero_c or only is not None) else self._slack
        pool = self._pool(slots[:, :2].min(0) - radius, slots[:, :2].max(0) + radius, int(base.max()) + slack,
                          excl, only)
        if not pool.size:
            return out
        si, mv, free, q = self._nearest(slots, pool, t, radius, self.settings.max_movers)
        ok = (free <= base[si] + slack) & (self._start_pose[b[si], j[si] - 1] == self._ready(mv))
        si, mv, free, q = si[ok], mv[ok], free[ok], q[ok]
        if si.size:
            walk = self._travel(q, slots[si]) + self.ready_frames[mv] / self.fps
            launch = np.maximum(base[si], free + np.round(walk * self.fps))
            delay = (launch - base[si]) / self.fps + walk
            r1 = np.where(j[si] == 1, mv, c)
            r2 = np.where(j[si] == 1, c, mv)
            m = compose_pose(last.m, self._row_m[rows[si]])
            out.append(_Block(1, b[si], base[si], m, r1, r2, mv, delay, walk=walk))
        return out

    def _spatial_blocks(self, c: int, t: int, free_c: int, p: np.ndarray) -> list[_Block]:
        """Join an ongoing patch nearby through one of its characters (c walks to the newcomer's slot)."""
        out = []
        if not self.walkable[c] or (self.hero and c == 0):
            return out
        near = self.grid.query(p[:2] - self.settings.mover_radius, p[:2] + self.settings.mover_radius)
        if not near:
            return out
        idx = np.fromiter(near, np.int64, len(near))
        latest = self._joinable[idx]
        # a patch's newcomer slots lie within _slot_reach of its characters at any of its frames: skip the
        # patches c cannot reach in time even walking straight there (a lower bound of _travel)
        q = self.root[idx, min(free_c, self.len - 1)]
        d = np.maximum(np.hypot(q[:, 0] - p[0], q[:, 1] - p[1]) - self._slot_reach, 0.0)
        least = (0.8 * d / 0.6 + 2.0 * self._unit_seconds) * self.fps
        ok = (latest > free_c) & (least <= latest - free_c + self.fps)
        if not ok.any():
            return out
        seen: set[int] = set()
        for o in np.sort(idx[ok]):
            inst = self.last[o]
            if inst is None or id(inst) in seen or inst.extended or c in inst.chars or inst.end <= free_c:
                continue
            seen.add(id(inst))
            if self.hero and 0 in inst.chars and c in self._resting():
                continue
            rows = self._rows(inst.patch, SPATIAL, 0)[:self.settings.max_rows]
            start = inst.start + self._row_start[rows]
            shared = np.asarray(inst.chars, np.int64)[self._row_stay[rows] - 1]
            j = self._row_new[rows]
            b = self.table.target[rows]
            ok = (start > free_c) & (self.busy_until[shared] == inst.end)
            ok &= self._start_pose[b, j - 1] == self.pose[c]
            if not ok.any():
                continue
            rows, start, shared, j, b = rows[ok], start[ok], shared[ok], j[ok], b[ok]
            slots = compose_pose(inst.m, self._row_slot[rows])
            walk = self._travel(p, slots)
            ok = walk * self.fps <= start - free_c + self.fps
            if not ok.any():
                continue
            rows, start, shared, j, b, walk = rows[ok], start[ok], shared[ok], j[ok], b[ok], walk[ok]
            r1 = np.where(j == 1, c, shared)
            r2 = np.where(j == 1, shared, c)
            out.append(_Block(2, b, start, compose_pose(inst.m, self._row_m[rows]), r1, r2, np.full(rows.size, c),
                              walk, inst, shared, walk))
        return out

    def _new_block(self, c: int, t: int, p: np.ndarray, only: int | None = None) -> list[_Block]:
        """c stays, a free character nearby is brought to the patch whose start configuration is nearest (Eq. 3)."""
        hero_c = self.hero and c == 0
        excl = [c]
        if hero_c:
            excl += self._resting()
        radius = self.settings.hero.radius if hero_c else self.settings.mover_radius
        start = max(t, int(self.busy_until[c]))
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
            ok_c = self._start_pose[:, role - 1] == self.pose[c]
            if not ok_c.any():
                continue
            f = configuration_distance(cur[:, None, :], self.start_configs[None, :, :])          # (M, P)
            valid = ok_c[None, :] & (self._start_pose[None, :, 2 - role] == ready[:, None])
            f = np.where(valid, f, np.inf)
            best = np.argsort(f, axis=1, kind="stable")[:, :k]
            mi = np.repeat(np.arange(mv.size), best.shape[1])
            b = best.ravel()
            ok = np.isfinite(f[mi, b])
            mi, b = mi[ok], b[ok]
            if not b.size:
                continue
            local = self._start_local[b]                                                       # (K, 2, 3)
            m = align_pose(p, local[:, role - 1])
            slots = compose_pose(m, local[:, 2 - role])
            walk = self._travel(q[mi], slots) + self.ready_frames[mv[mi]] / self.fps
            launch = np.maximum(start, free[mi] + np.round(walk * self.fps))
            delay = (launch - start) / self.fps + walk
            r1 = np.full(b.size, c) if role == 1 else mv[mi]
            r2 = mv[mi] if role == 1 else np.full(b.size, c)
            out.append(_Block(0, b, np.full(b.size, start), m, r1, r2, mv[mi], delay, walk=walk))
        return out

    def _candidates(self, c: int, t: int) -> list[_Block]:
        free_c = max(t, int(self.busy_until[c]))
        ahead = t < free_c
        last = self.last[c]
        p = self._pose_at(c, free_c)
        if self.challenger[c]:
            return self._challenge(c, t, free_c, p)
        out: list[_Block] = []
        # c has not moved since its last patch ended (it may have waited), so that patch's successors apply
        cont = last is not None and last.end == self.busy_until[c] and not last.extended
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
        if not self.movable[c] or c in self._resting():
            return out
        h, fh = self.last[0], int(self.busy_until[0])
        if fh <= free_c + self._hero_wait:
            if h is not None and h.end == fh and not h.extended and c not in h.chars:
                out += self._temporal_block(0, t, h, only=c)
            elif h is None and self.walkable[0]:
                out += self._new_block(0, t, self._pose_at(0, max(t, fh)), only=c)
        out += [k for k in self._spatial_blocks(c, t, free_c, p) if 0 in k.source[0].chars]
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
        centres = compose_pose(m, self._centres[b])
        # density: characters (other than the candidate's own) within density_radius of where it plays
        lo = centres[:, :2].min(0) - self.settings.density_radius
        hi = centres[:, :2].max(0) + self.settings.density_radius
        near = self.grid.query(lo, hi)
        if near:
            idx = np.fromiter(sorted(near), np.int64, len(near))
            q = self.root[idx[None, :], np.minimum(cat["start"], self.len - 1)[:, None], :2]        # (K, M, 2)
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
        when = max(t, int(self.busy_until[c])) / self.fps
        scores = self.scorer.score(b, dens, when) - self.settings.wait_weight * cat["delay"] + bonus
        tie = self.rng.random(b.size)
        order = np.lexsort((tie, cat["start"], -np.round(scores, 6)))
        return order, cat | {"score": scores}

    def _decide(self, c: int, t: int) -> None:
        self.stats["decisions"] += 1
        if self.enter[c] < 0:
            self._enter(c, t)
            return
        ahead = t < self.busy_until[c]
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
                if self._try(cand, t):
                    return
        if ahead:
            # nothing to join yet: look again once the current patch ends
            self._push(c, int(self.busy_until[c]))
            return
        if not self.walkable[c] and self._recover(c, t):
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
        if not self.walkable[c] or self.enter[0] < 0:
            return False
        p = self._pose_at(c, t)
        h = self._pose_at(0, max(t, int(self.busy_until[0])))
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
        for a in angles:
            x = float(np.clip(h[0] + rr * np.sin(h[2] + a), 0.5, w - 0.5))
            z = float(np.clip(h[1] + rr * np.cos(h[2] + a), 0.5, d - 0.5))
            target = np.array([x, z, float(np.arctan2(h[0] - x, h[1] - z))])
            eta = t + int(self._travel(p, target) * self.fps)
            plan = self._mover_plan(c, p, target, t, eta)
            if plan is None or not plan[0]:
                continue
            root, tor, segs = self._loco_points(plan[0], p, plan[1])
            end = t + root.shape[0] - 1
            if end >= self.len:
                return False
            disc = torso_discs(tor)
            if self._collides([c], {c: t}, {c: tor}, {c: disc}, end, {c: root}):
                self.stats["rejected_collision"] += 1
                continue
            self._occupy(c, t, root, tor, segs, self.pose[c], disc)
            return True
        return False

    def _recovery_units(self, pose: str) -> list[str] | None:
        """Shortest unit chain (breadth first, by name) from ``pose`` to a pose the locomotion planner can walk from."""
        if pose in self._recovery:
            return self._recovery[pose]
        by_start: dict[str, list] = {}
        for tr in sorted(self.tracks.values(), key=lambda u: u.name):
            if tr.start_pose != tr.end_pose and tr.frames > 1:
                by_start.setdefault(tr.start_pose, []).append(tr)
        frontier, seen, found = [(pose, [])], {pose}, None
        while frontier and found is None:
            nxt = []
            for p, chain in frontier:
                for tr in by_start.get(p, ()):
                    if tr.end_pose in seen:
                        continue
                    if tr.end_pose in self.moves:
                        found = chain + [tr.name]
                        break
                    seen.add(tr.end_pose)
                    nxt.append((tr.end_pose, chain + [tr.name]))
                if found is not None:
                    break
            frontier = nxt
        self._recovery[pose] = found
        return found

    def _recover(self, c: int, t: int) -> bool:
        """A character no patch takes in a pose it cannot walk from (knocked down) gets back up on its own."""
        names = self._recovery_units(self.pose[c])
        if not names:
            return False
        root, tor, segs = self._loco_points(names, self._pose_at(c, t))
        end = t + root.shape[0] - 1
        if end >= self.len:
            return False
        disc = torso_discs(tor)
        if self._collides([c], {c: t}, {c: tor}, {c: disc}, end):
            self.stats["rejected_collision"] += 1
            return False
        self._occupy(c, t, root, tor, segs, self.tracks[names[-1]].end_pose, disc)
        self.stats["recoveries"] += 1
        return True

    def _occupy(self, c: int, t: int, root: np.ndarray, tor: np.ndarray, segs: list, pose: str,
                disc: np.ndarray | None = None) -> None:
        """Commit a solo (non-interaction) motion of ``c`` from frame ``t``."""
        end = min(self.len - 1, t + root.shape[0] - 1)
        n = end - t + 1
        disc = torso_discs(tor) if disc is None else disc
        self._write(c, t, end, root[:n], tor[:n], disc[:n])
        for unit, rel, r, count in segs:
            self.segments[c].append(Segment(unit, t + rel, float(r[0]), float(r[1]), float(r[2]), 0, count, None))
        self.busy_until[c] = end
        self._fails[c] = 0
        self._set_pose(c, pose)
        self.last[c] = None
        self._joinable[c] = -1
        self._register(c, t)
        self._push(c, end)

    def _write(self, c: int, f0: int, end: int, root: np.ndarray, tor: np.ndarray, disc: np.ndarray) -> None:
        """c's timeline from f0 to end, then its last pose held to the end of the arrays."""
        self.root[c, f0:end + 1] = root
        self.torso[c, f0:end + 1] = tor
        self.disc[c, f0:end + 1] = disc
        self.root[c, end + 1:] = root[-1]
        self.torso[c, end + 1:] = tor[-1]
        self.disc[c, end + 1:] = disc[-1]

    # --- planning a candidate ---------------------------------------------------------
    def _unit_local(self, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A unit's root (F, 3: x, z, heading) and torso points (F, 2, 3) in its start frame, cached."""
        got = self._loco_cache.get(name)
        if got is None:
            tr = self.tracks[name]
            root = np.stack([tr.points[:, P["root"], 0], tr.points[:, P["root"], 2], tr.heading], -1)
            got = (root, tr.points[:, TORSO].astype(np.float64), tr.end)
            self._loco_cache[name] = got
        return got

    def _loco_points(self, names: list[str], start3: np.ndarray,
                     yaws: list[float] | None = None) -> tuple[np.ndarray, np.ndarray, list]:
        """Root (n, 3) and torso (n, 2, 3) of a chain of locomotion units from ``start3``, and its segments.

        Unit k is placed where unit k-1 ended, turned by ``yaws[k]`` (the planner's junction trim).
        """
        yaws = yaws or [0.0] * len(names)
        pose = np.array(start3, float)
        roots, tors, segs = [], [], []
        rel = 0
        for k, (name, dy) in enumerate(zip(names, yaws, strict=True)):
            lroot, ltor, _ = self._unit_local(name)
            pose = np.array([pose[0], pose[1], float(wrap_angle(pose[2] + dy))])
            c, s = np.cos(pose[2]), np.sin(pose[2])
            sl = slice(1 if k else 0, None)
            r = lroot[sl]
            q = ltor[sl]
            root = np.stack([c * r[:, 0] + s * r[:, 1] + pose[0], -s * r[:, 0] + c * r[:, 1] + pose[1],
                             wrap_angle(r[:, 2] + pose[2])], -1)
            tor = np.stack([c * q[..., 0] + s * q[..., 2] + pose[0], q[..., 1],
                            -s * q[..., 0] + c * q[..., 2] + pose[1]], -1)
            segs.append((name, rel, pose.copy(), lroot.shape[0]))
            roots.append(root)
            tors.append(tor)
            rel += lroot.shape[0] - 1
            pose = root[-1]
        return np.concatenate(roots), np.concatenate(tors).astype(np.float32), segs

    def _mover_plan(self, mv: int, src: np.ndarray, target: np.ndarray, t0: int,
                    t1: int) -> tuple[list[str], list[float], int] | None:
        """The seed's locomotion planner for a character brought to ``target``: to the nearest standard pose
        it can walk in (getting up first when it is down), then unit by unit to the target.

        The walk keeps clear of where the characters near its way are between
        ``t0`` (it sets off) and ``t1`` (about when it arrives). (units, their
        junction yaws, frames it takes) — no units when it is already there — or None.
        """
        rec = [] if self.walkable[mv] else (self._recovery_units(self.pose[mv]) or [])
        start = src
        if rec:
            start = self._loco_points(rec, src)[0][-1]
        moves = self.moves.get(self.ready_pose[mv])
        if moves is None:
            return None
        lo = np.minimum(start[:2], target[:2]) - 1.0
        hi = np.maximum(start[:2], target[:2]) + 1.0
        near = self.grid.query(lo, hi)
        near.discard(mv)
        obstacles = None
        if near:
            idx = np.fromiter(sorted(near), np.int64, len(near))
            times = np.minimum(np.array([t0, (t0 + t1) // 2, t1]), self.len - 1)
            obstacles = self.disc[idx[:, None], times[None, :], :2].reshape(-1, 2)
            obstacles = obstacles[~np.isnan(obstacles[:, 0])]
        seq = plan_path(start, target, moves, obstacles=obstacles)
        if seq is None:
            return None
        names = rec + [moves.names[i] for i in seq]
        frames = sum(self.tracks[u].frames - 1 for u in names)
        return names, [0.0] * len(rec) + [float(moves.yaw[i]) for i in seq], frames

    def _try(self, cand: _Candidate, t: int) -> bool:
        self.stats["checks"] += 1
        d = self.data[cand.patch]
        w, dd = self.arena
        world_root = compose_pose(cand.m, d.root)                           # (T, 2, 3)
        xz = world_root[..., :2]
        if xz[..., 0].min() < 0 or xz[..., 0].max() > w or xz[..., 1].min() < 0 or xz[..., 1].max() > dd:
            self.stats["rejected_arena"] += 1
            return False
        if cand.start >= self.frames:
            return False
        chars = [cand.roles[1], cand.roles[2]]
        free = {ch: max(t, int(self.busy_until[ch])) for ch in chars}
        launch = cand.start
        for ch in chars:
            if ch not in cand.movers and ch != cand.shared:
                launch = max(launch, free[ch])
        plans: dict[int, tuple] = {}
        for mv, role in cand.movers.items():
            src = self._pose_at(mv, free[mv])
            target = self._role_slot(cand.patch, cand.m, role)
            if self.ready_pose[mv] != d.start_pose[role - 1]:
                self.stats["rejected_plan"] += 1
                return False
            eta = free[mv] + int(self._travel(src, target) * self.fps) + int(self.ready_frames[mv])
            plan = self._mover_plan(mv, src, target, free[mv], max(cand.start, eta))
            if plan is None:
                self.stats["rejected_plan"] += 1
                return False
            if plan[0]:
                plans[mv] = plan
            launch = max(launch, free[mv] + plan[2])
        if cand.join == "spatial" and launch > cand.start:
            self.stats["rejected_plan"] += 1
            return False
        stayers = [ch for ch in chars if ch not in cand.movers and ch != cand.shared]
        wait = launch - max([cand.start] + [free[ch] for ch in stayers])
        if self.hero and 0 in free:
            cap = self.settings.hero.max_wait
        elif cand.join == "new" and stayers:
            cap = self._patience(stayers[0], t)
        else:
            cap = self.settings.max_wait
        if wait > cap * self.fps:
            # rather than stand that long, stay free: someone nearer may come (or take this one) soon
            self.stats["rejected_plan"] += 1
            return False
        total = d.root.shape[0]
        end = launch + total - 1
        if end >= self.len or launch >= self.frames:
            return False
        for mv, (names, yaws, _) in plans.items():
            plans[mv] = self._loco_points(names, self._pose_at(mv, free[mv]), yaws)
            lr = plans[mv][0][:, :2]
            if lr[:, 0].min() < 0 or lr[:, 0].max() > w or lr[:, 1].min() < 0 or lr[:, 1].max() > dd:
                self.stats["rejected_arena"] += 1
                return False
        # each character's new timeline starts where it first differs from its committed one: movers walk
        # just in time to arrive at the launch, the one carried through a spatial join switches at the launch
        from_frame = {}
        for ch in chars:
            if ch == cand.shared:
                from_frame[ch] = launch
            elif ch in plans:
                from_frame[ch] = max(free[ch], launch - (plans[ch][0].shape[0] - 1))
            else:
                from_frame[ch] = free[ch]
        world_tor = place_points(cand.m, d.torso)                           # (T, 2, 2, 3)
        world_disc = place_discs(cand.m, d.disc)                            # (T, 2, 3)
        w_root, w_tor, w_disc = {}, {}, {}
        for role, ch in cand.roles.items():
            f0 = from_frame[ch]
            n = end - f0 + 1
            k0 = launch - f0
            r = np.empty((n, 3))
            q = np.empty((n, 2, 3), np.float32)
            if ch in plans:
                lr, lt, _ = plans[ch]
                r[: lr.shape[0]] = lr
                q[: lr.shape[0]] = lt
                r[lr.shape[0]:k0] = lr[-1]
                q[lr.shape[0]:k0] = lt[-1]
            else:
                r[:k0] = self.root[ch, f0]
                q[:k0] = self.torso[ch, f0]
            r[k0:] = world_root[:, role - 1]
            q[k0:] = world_tor[:, role - 1]
            disc = np.empty((n, 3), np.float32)
            disc[k0:] = world_disc[:, role - 1]
            if k0:
                disc[:k0] = torso_discs(q[:k0])
            w_root[ch], w_tor[ch], w_disc[ch] = r, q, disc
        # the candidate's own characters are only exempt once the patch plays (the search checked that part)
        lo = min(from_frame.values())
        if launch > lo:
            def before(ch: int) -> tuple[np.ndarray, np.ndarray]:
                q = self.torso[ch, lo:launch].copy()
                dq = self.disc[ch, lo:launch].copy()
                f0 = from_frame[ch]
                if f0 < launch:
                    q[f0 - lo:] = w_tor[ch][: launch - f0]
                    dq[f0 - lo:] = w_disc[ch][: launch - f0]
                return q[:, None], dq[:, None]
            (qa, da), (qb, db) = before(chars[0]), before(chars[1])
            if any_contact(qa, da, qb, db):
                self.stats["rejected_collision"] += 1
                return False
        if self._collides(chars, from_frame, w_tor, w_disc, end, w_root):
            self.stats["rejected_collision"] += 1
            return False
        self._commit(cand, t, launch, end, plans, w_root, w_tor, w_disc, from_frame)
        return True

    def _collides(self, chars: list[int], from_frame: dict, w_tor: dict, w_disc: dict, end: int,
                  w_root: dict | None = None) -> bool:
        """Do the new timelines (from each one's ``from_frame`` to ``end``, then held) touch anyone else's?

        Frames before a character's ``from_frame`` are unchanged and were
        checked when they were committed.
        """
        lo = min(from_frame.values())
        if w_root is not None:
            allxz = np.concatenate([w_root[ch][:, :2] for ch in chars])
        else:
            allxz = np.concatenate([w_disc[ch][:, :2] for ch in chars])
        near = self.grid.query(allxz.min(axis=0) - 0.8, allxz.max(axis=0) + 0.8)
        near.difference_update(chars)
        if not near:
            return False
        others = np.fromiter(sorted(near), np.int64, len(near))
        # others that still move after ``end`` are checked against our held end pose, until they too hold
        hi = min(self.len, max(end, int(self.busy_until[others].max())) + 2)
        theirs_d = self.disc[others, lo:hi].transpose(1, 0, 2)                   # (T, m, 3)
        mine_d = np.full((hi - lo, len(chars), 3), np.nan, np.float32)
        for k, ch in enumerate(chars):
            f0 = from_frame[ch]
            mine_d[f0 - lo: end - lo + 1, k] = w_disc[ch]
            mine_d[end - lo + 1:, k] = w_disc[ch][-1]
        dx = mine_d[:, :, None, 0] - theirs_d[:, None, :, 0]
        dz = mine_d[:, :, None, 1] - theirs_d[:, None, :, 1]
        reach = mine_d[:, :, None, 2] + theirs_d[:, None, :, 2] + REACH
        ti, ki, oi = np.nonzero(dx * dx + dz * dz < reach * reach)
        if not ti.size:
            return False
        mine = np.empty((ti.size, 2, 3), np.float32)
        for k, ch in enumerate(chars):
            sel = ki == k
            if sel.any():
                f = ti[sel] + lo - from_frame[ch]
                mine[sel] = w_tor[ch][np.minimum(f, w_tor[ch].shape[0] - 1)]
        theirs = self.torso[others[oi], ti + lo]
        dist = segment_distance(mine[:, 0], mine[:, 1], theirs[:, 0], theirs[:, 1])
        return bool(np.any(dist < REACH))

    def _commit(self, cand: _Candidate, t: int, launch: int, end: int, plans: dict, w_root: dict, w_tor: dict,
                w_disc: dict, from_frame: dict) -> None:
        d = self.data[cand.patch]
        name = self.patches[cand.patch].name
        inst = _Instance(cand.patch, (cand.roles[1], cand.roles[2]), launch, end, cand.m)
        for role, ch in cand.roles.items():
            f0 = from_frame[ch]
            self._write(ch, f0, end, w_root[ch], w_tor[ch], w_disc[ch])
            segs = self.segments[ch]
            if cand.join == "spatial" and ch == cand.shared:
                # its old patch's units from the launch on are replaced by the new patch's
                kept = []
                for s in segs:
                    if s.start >= launch:
                        continue
                    full = s.count if s.count is not None else self.tracks[s.unit].frames - s.first
                    if s.start + full > launch:
                        s = Segment(s.unit, s.start, s.x, s.z, s.yaw, s.first, max(1, launch - s.start), s.patch)
                    kept.append(s)
                segs[:] = kept
                cand.source.extended = True
                self._joinable[list(cand.source.chars)] = -1
            if ch in plans:
                for unit, rel, r, count in plans[ch][2]:
                    segs.append(Segment(unit, f0 + rel, float(r[0]), float(r[1]), float(r[2]), 0, count, None))
            placed = compose_pose(cand.m, d.seg_local[role - 1]).tolist()
            for (unit, rel, _local, count), (x, z, yaw) in zip(d.segments[role - 1], placed, strict=True):
                segs.append(Segment(unit, launch + rel, x, z, yaw, 0, count, name))
            self.busy_until[ch] = end
            self._fails[ch] = 0
            self._set_pose(ch, d.end_pose[role - 1])
            self.last[ch] = inst
            self._joinable[ch] = launch + self._spat_last[cand.patch]
            self._register(ch, self.now)
            # look for the next patch while this one still plays, unless only getting up can follow
            lead = self._hero_lookahead if (self.hero and ch == 0) else self._lookahead
            ahead = end - lead if self.walkable[ch] or self._rows(cand.patch, TEMPORAL, role).size \
                or self._rows(cand.patch, TEMPORAL, -role).size else end
            self._push(ch, max(t, ahead))
        a, b = inst.chars
        if self.hero and 0 in inst.chars:
            self._hero_recent.append(a + b)
        self.opponents[a].add(b)
        self.opponents[b].add(a)
        self.instances.append(inst)
        self.events.append(SceneEvent(name, (a, b), launch, end, cand.join))
        self.scorer.select(cand.patch)
        self.stats["commits"][cand.join] += 1

    # --- newcomers ------------------------------------------------------------------
    def _enter(self, c: int, t: int) -> None:
        """Walk ``c`` in from outside a random arena edge; retry later when the way in is blocked."""
        w, d = self.arena
        pose = self.pose[c] or self._walk_pose()
        moves = self.moves.get(pose)
        walk = None
        if moves is not None:
            for k, nm in enumerate(moves.names):
                if self.tracks[nm].label == "walk" and moves.yaw[k] == 0.0 and walk is None:
                    walk = k
        for _attempt in range(4):
            side = int(self.rng.integers(4))
            u = float(self.rng.uniform(1.0, (w if side < 2 else d) - 1.0))
            inward = [0.0, np.pi, np.pi / 2, -np.pi / 2][side]        # heading pointing into the arena
            edge = -0.4 if walk is not None else 0.4       # one that cannot walk in appears at the edge
            pos = [(u, edge), (u, d - edge), (edge, u), (w - edge, u)][side]
            if walk is None:
                start3 = np.array([pos[0], pos[1], inward])
                root = start3[None]
                tor = self._still_points(start3, pose)[None]
                segs = []
            else:
                # walk units drift off their heading (a bladed guard), so aim the walk's displacement inward
                drift = float(np.arctan2(moves.dx[walk], moves.dz[walk]))
                start3 = np.array([pos[0], pos[1], float(wrap_angle(inward - drift))])
                root, tor, segs = self._loco_points([moves.names[walk]] * 2, start3)
            inside = (root[:, 0] >= 0) & (root[:, 0] <= w) & (root[:, 1] >= 0) & (root[:, 1] <= d)
            if not inside[-1]:
                continue
            end = min(self.len - 1, t + root.shape[0] - 1)
            n = end - t + 1
            disc = torso_discs(tor[:n])
            if self._collides([c], {c: t}, {c: tor[:n]}, {c: disc}, end):
                continue
            self.enter[c] = t
            self._occupy(c, t, root[:n], tor[:n], segs, pose, disc)
            return
        self._push(c, t + 2 * self.settings.retry_frames, priority=2)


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
