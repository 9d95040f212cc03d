"""The scene composer: an event-driven simulation that grows a crowd fight from connectable patches.

Every character's committed future is kept as per-frame arrays (ground root
x, z, heading and the two torso-capsule points), extended past its last
commitment by holding the last pose, so any new commitment is tested against
everything already decided: the committed set is collision-free by
construction. Broad phase through a grid hash of each character's future
bounding box, narrow phase torso capsules over the exact frames.

Decisions happen when characters become free (their patch or walk ends):
temporal joins from the table (both carry on, or one carries on and a free
character is brought by the locomotion planner), spatial joins onto ongoing
patches nearby (a third character joins through a shared one), and new pairs
of free characters (the patch with the nearest standard configuration, Eq. 2
and 3). Survivors are scored with Eq. 1, best first; ties go to the earlier
launch, then to a seeded random draw.
"""

from __future__ import annotations

import heapq
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..actions.library import MotionLibrary
from ..connect.table import NEWCOMER, SPATIAL, TEMPORAL, ConnectivityTable
from ..motion.clip import wrap_angle
from ..patches.patch import InteractionPatch
from ..patches.search import _rot_xz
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
from .spatial import GridHash, capsules_collide

TORSO = (P["hips"], P["neck"])
DENSITY_RADIUS = 3.0      # m around a patch's centre counted as its density
MOVER_RADIUS = 6.0        # m: free characters this close can be brought to a patch
MAX_MOVERS = 3            # nearest free characters tried per partner slot
WAIT_WEIGHT = 1000.0      # score lost per second a candidate waits for its movers (not in the seed's Eq. 1)
MAX_ROWS = 24             # table rows per decision considered in full (pre-ranked by Eq. 1)
MAX_CHECKS = 10           # candidates fully planned and collision-tested per decision
NEW_PATCHES = 12          # patches tried (nearest configurations, Eq. 3) for a new pair
RETRY_FRAMES = 8          # a character with nothing to do looks again after this long
PAD_SECONDS = 12.0        # commitments may run past the end of the scene by this much
ENTRY_SPREAD = 0.35       # newcomers enter over this fraction of the scene


def _compose_pose(m: np.ndarray, local: np.ndarray) -> np.ndarray:
    """World (x, z, h) of local pose(s) ``local`` (..., 3) under placement ``m`` (x, z, yaw)."""
    x, z = _rot_xz(local[..., 0], local[..., 1], m[2])
    return np.stack([x + m[0], z + m[1], wrap_angle(local[..., 2] + m[2])], axis=-1)


def _align(world: np.ndarray, local: np.ndarray) -> np.ndarray:
    """Placement putting local pose ``local`` onto world pose ``world``."""
    yaw = float(wrap_angle(world[2] - local[2]))
    x, z = _rot_xz(local[0], local[1], yaw)
    return np.array([world[0] - x, world[1] - z, yaw])


def _place_points(m: np.ndarray, pts: np.ndarray) -> np.ndarray:
    x, z = _rot_xz(pts[..., 0], pts[..., 2], m[2])
    return np.stack([x + m[0], pts[..., 1], z + m[1]], axis=-1)


@dataclass
class _PatchData:
    """A patch precomputed in its own frame."""

    root: np.ndarray                 # (T, 2, 3) x, z, heading
    torso: np.ndarray                # (T, 2, 2, 3)
    segments: tuple[list, list]      # per actor: (unit, rel_start, local (x, z, yaw), count)
    actions: frozenset[str]
    start_pose: tuple[str, str]
    end_pose: tuple[str, str]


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


def _actor_segments(patch: InteractionPatch, tracks: dict[str, UnitTrack], total: int) -> list:
    """Per unit (name, rel_start, local placement, count): the chaining of patches.schedule.frame_index."""
    out = []
    for actor in patch.actors:
        x0, z0, h0 = patch.placement(actor.char)
        starts = np.round(np.asarray(actor.start_times) * patch.fps).astype(np.int64)
        tx = tz = th = 0.0
        segs = []
        for k, name in enumerate(actor.units):
            u = tracks[name]
            px, pz = _rot_xz(np.float64(tx), np.float64(tz), h0)
            nxt = starts[k + 1] if k + 1 < len(starts) else total
            count = int(max(1, min(u.frames, nxt - starts[k])))
            segs.append((name, int(starts[k]), np.array([float(px) + x0, float(pz) + z0, float(wrap_angle(th + h0))]),
                         count))
            ex, ez = _rot_xz(np.float64(u.end[0]), np.float64(u.end[1]), th)
            tx, tz, th = tx + float(ex), tz + float(ez), th + float(u.end[2])
        out.append(segs)
    return out


class Composer:
    """A steppable scene composition (see the module doc); ``scene()`` gives the result at any time."""

    def __init__(self, library: MotionLibrary, patches: Sequence[InteractionPatch], table: ConnectivityTable, *,
                 characters: int = 50, seconds: float = 20.0, arena: tuple[float, float] = (20.0, 20.0),
                 seed: int = 0, weights: Sequence[float] = DEFAULT_WEIGHTS, prefer: Preferences | None = None,
                 hero: bool = False, tracks: dict[str, UnitTrack] | None = None, entering: float = 0.2) -> None:
        self.library = library
        self.patches = list(patches)
        self.table = table
        self.fps = float(library.fps)
        self.frames = int(round(seconds * self.fps)) + 1
        self.arena = (float(arena[0]), float(arena[1]))
        self.seed = int(seed)
        self.rng = np.random.default_rng(seed)
        self.hero = bool(hero)
        self.tracks = tracks if tracks is not None else library_tracks(library)
        self.moves: dict[str, Moves] = locomotion_moves(self.tracks)
        self._paths: dict[tuple[str, ...], object] = {}
        self._recovery: dict[str, list[str] | None] = {}
        index = {name: i for i, name in enumerate(table.patches)}
        if [p.name for p in self.patches] != list(table.patches):
            self.patches = [next(p for p in patches if p.name == n) for n in table.patches if n in
                            {q.name for q in patches}]
            index = {p.name: i for i, p in enumerate(self.patches)}
        self._index = index
        self.data = [self._prepare(p) for p in self.patches]
        self.scorer = Scorer([d.actions for d in self.data], weights, prefer)
        self.start_configs = np.array([p.start_config for p in self.patches], float).reshape(-1, 3)
        # successors per source patch, split by kind, once
        self._succ: dict[tuple[int, int], np.ndarray] = {}
        order = np.lexsort((np.arange(len(table)), table.kind, table.source))
        keys = np.stack([table.source[order], table.kind[order]], 1) if len(table) else np.zeros((0, 2), int)
        if len(order):
            cuts = np.nonzero(np.any(np.diff(keys, axis=0) != 0, axis=1))[0] + 1
            for chunk in np.split(order, cuts):
                self._succ[(int(table.source[chunk[0]]), int(table.kind[chunk[0]]))] = chunk

        n = int(characters)
        pad = int(round(PAD_SECONDS * self.fps))
        self.n = n
        self.len = self.frames + pad
        self.root = np.full((n, self.len, 3), np.nan)
        self.torso = np.full((n, self.len, 2, 3), np.nan, np.float32)
        self.segments: list[list[Segment]] = [[] for _ in range(n)]
        self.enter = [-1] * n
        self.busy_until = np.zeros(n, np.int64)
        self.pose = [""] * n
        self.last: list[_Instance | None] = [None] * n
        self.prev_opponent = [-1] * n
        self.opponents: list[set[int]] = [set() for _ in range(n)]
        self.token = np.zeros(n, np.int64)
        self.events: list[SceneEvent] = []
        self.instances: list[_Instance] = []
        self.grid = GridHash(3.0)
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
        return _PatchData(root, pts[:, :, TORSO].astype(np.float32), tuple(_actor_segments(patch, self.tracks, total)),
                          acts, (patch.actors[0].start_pose, patch.actors[1].start_pose),
                          (patch.actors[0].end_pose, patch.actors[1].end_pose))

    def _default_pose(self) -> str:
        starts = [d.start_pose[0] for d in self.data] + [d.start_pose[1] for d in self.data]
        common = max(sorted(set(starts)), key=starts.count) if starts else ""
        return common

    def _populate(self, entering: float) -> None:
        w, d = self.arena
        n = self.n
        n_enter = int(round(n * min(max(entering, 0.0), 1.0))) if n > 1 else 0
        inside = n - n_enter
        pose = self._default_pose()
        placed = np.zeros((0, 2))
        # characters start in pairs, each pair at the start configuration of a patch, so the first
        # interactions launch at once instead of after a walk across the arena
        openers = [i for i, dd in enumerate(self.data) if dd.start_pose == (pose, pose)]
        c = 0
        while c < inside:
            pair = c + 1 < inside and bool(openers)
            for _attempt in range(60):
                if self.hero and c == 0:
                    p = np.array([w / 2, d / 2])
                else:
                    p = self.rng.uniform([0.8, 0.8], [w - 0.8, d - 0.8])
                p3 = np.array([p[0], p[1], float(self.rng.uniform(-np.pi, np.pi))])
                spots = [p3]
                if pair:
                    b = openers[int(self.rng.integers(len(openers)))]
                    spots.append(self._role_slot(b, _align(p3, self.data[b].root[0, 0]), 2))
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
                self.pose[c + k] = pose
                self._hold(c + k, 0, q, pose)
                self._push(c + k, 0)
            c += len(spots)
        inside = c
        # newcomers: staggered entries from the arena edge
        first = inside
        span = max(1, int(self.frames * ENTRY_SPREAD))
        for k, c in enumerate(range(first, n)):
            self.pose[c] = pose
            self._push(c, int(k * span / max(1, n - first)), priority=2)

    def _hold(self, c: int, t: int, pose3: np.ndarray, pose: str) -> None:
        """Character ``c`` appears at ``t`` standing at ``pose3`` (standard pose ``pose``)."""
        self.enter[c] = t
        self.pose[c] = pose
        pts = self._still_points(pose3, pose)
        self.root[c, t:] = pose3
        self.torso[c, t:] = pts
        self.busy_until[c] = t
        self._register(c, t)

    def _still_points(self, pose3: np.ndarray, pose: str) -> np.ndarray:
        """Torso points of a character standing in ``pose`` at ground pose ``pose3``."""
        for d in self.data:
            for k in range(2):
                if d.start_pose[k] == pose:
                    m = _align(pose3, d.root[0, k])
                    return _place_points(m, d.torso[0, k].astype(np.float64)).astype(np.float32)
        p = np.array([[0.0, 0.95, 0.0], [0.0, 1.45, 0.0]])
        return _place_points(np.array(pose3, float), p).astype(np.float32)

    def _push(self, c: int, frame: int, priority: int = 1) -> None:
        pr = 0 if (self.hero and c == 0) else priority
        heapq.heappush(self._queue, (int(frame), pr, self._seq, c, int(self.token[c])))
        self._seq += 1

    def _register(self, c: int, t: int) -> None:
        r = self.root[c, t:]
        xz = r[:, :2]
        xz = xz[~np.isnan(xz[:, 0])]
        if len(xz) == 0:
            self.grid.remove(c)
            return
        self.grid.update(c, xz.min(axis=0) - 0.6, xz.max(axis=0) + 0.6)

    # --- public API -------------------------------------------------------------
    def step(self, seconds: float) -> list[SceneEvent]:
        """Advance the simulation by ``seconds``; the events committed meanwhile."""
        stop = min(self.frames - 1, self.now + int(round(seconds * self.fps)))
        n0 = len(self.events)
        while self._queue and self._queue[0][0] <= stop:
            frame, _pr, _seq, c, tok = heapq.heappop(self._queue)
            if tok != self.token[c] or self.busy_until[c] > frame:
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
            name = "hero" if (self.hero and c == 0) else f"char_{c:04d}"
            if self.enter[c] >= 0 and self.enter[c] < self.frames:
                chars.append(SceneCharacter(name, segs, enter=self.enter[c]))
        names = {c: ("hero" if (self.hero and c == 0) else f"char_{c:04d}") for c in range(self.n)}
        events = [SceneEvent(e.patch, tuple(names[int(x)] for x in e.characters), e.start, min(e.end, self.frames - 1),
                             e.join) for e in self.events if e.start < self.frames]
        meta = {"stats": {k: (dict(v) if isinstance(v, dict) else v) for k, v in self.stats.items()},
                "weights": list(self.scorer.weights), "hero": self.hero}
        return Scene(self.fps, self.frames, chars, events, self.arena, self.seed, self.library.name, meta)

    # --- decisions ----------------------------------------------------------------
    def _free(self, c: int, t: int) -> bool:
        return self.enter[c] >= 0 and self.busy_until[c] <= t

    def _pose_at(self, c: int, t: int) -> np.ndarray:
        return self.root[c, min(t, self.len - 1)]

    def _free_near(self, p: np.ndarray, t: int, exclude: set[int], radius: float = MOVER_RADIUS) -> list[int]:
        near = self.grid.query(p[:2] - radius, p[:2] + radius)
        out = []
        for m in sorted(near):
            if m in exclude or not self._free(m, t) or self.moves.get(self.pose[m]) is None:
                continue
            if self.hero and m == 0:
                continue
            q = self._pose_at(m, t)
            dist = float(np.hypot(q[0] - p[0], q[1] - p[1]))
            if dist <= radius:
                out.append((dist, m))
        out.sort()
        return [m for _, m in out[:MAX_MOVERS]]

    def _role_slot(self, cand_patch: int, m: np.ndarray, role: int) -> np.ndarray:
        return _compose_pose(m, self.data[cand_patch].root[0, role - 1])

    def _candidates(self, c: int, t: int) -> list[_Candidate]:
        out: list[_Candidate] = []
        hero_c = self.hero and c == 0
        last = self.last[c]
        if last is not None and last.end == t and not last.extended:
            role_c = 1 if last.chars[0] == c else 2
            other = last.chars[2 - role_c]
            rows = self._succ.get((last.patch, TEMPORAL), np.zeros(0, np.int64))
            rows = rows[np.any(self.table.character_map[rows] == role_c, axis=1)]
            both = np.all(self.table.character_map[rows] != NEWCOMER, axis=1)
            if np.count_nonzero(~both) > MAX_ROWS:
                # rows where both carry on need no walking and are cheap to test, so all of them stay; the
                # newcomer rows are pre-ranked by Eq. 1 without the density term (10 against 1000 and 10000)
                new = rows[~both]
                pre = self.scorer.score(self.table.target[new], np.zeros(len(new)), t / self.fps)
                rows = np.concatenate([rows[both], new[np.argsort(-pre, kind="stable")[:MAX_ROWS]]])
            for row in rows:
                cmap = self.table.character_map[row]
                if role_c not in cmap:
                    continue
                b = int(self.table.target[row])
                m = _compose_pose(last.m, self.table.placement[row].astype(np.float64))
                start = last.start + int(round(float(self.table.time_offset[row]) * self.fps))
                start = max(start, t)
                if cmap[0] != NEWCOMER and cmap[1] != NEWCOMER:
                    if hero_c or not self._free(other, t) or (self.hero and other == 0):
                        continue
                    roles = {1: last.chars[cmap[0] - 1], 2: last.chars[cmap[1] - 1]}
                    m = self._fit(b, roles, last.end)
                    out.append(_Candidate(b, start, m, roles, {}, "temporal"))
                    continue
                j = 1 if cmap[0] == NEWCOMER else 2
                # the one who carries on continues exactly from where A left it
                m = _align(self._pose_at(c, last.end), self.data[b].root[0, 2 - j])
                slot = self._role_slot(b, m, j)
                excl = {c} | ({other} if hero_c else set())
                for mv in self._free_near(slot, t, excl):
                    if self.pose[mv] != self.data[b].start_pose[j - 1] and self.pose[mv] not in self.moves:
                        continue
                    out.append(_Candidate(b, start, m, {3 - j: c, j: mv}, {mv: j}, "temporal"))
        # spatial: join an ongoing patch nearby through one of its characters
        p = self._pose_at(c, t)
        near = self.grid.query(p[:2] - MOVER_RADIUS, p[:2] + MOVER_RADIUS)
        seen: set[int] = set()
        for o in sorted(near):
            inst = self.last[o]
            if inst is None or id(inst) in seen or inst.extended or c in inst.chars or inst.end <= t:
                continue
            seen.add(id(inst))
            for row in self._succ.get((inst.patch, SPATIAL), ())[:MAX_ROWS]:
                cmap = self.table.character_map[row]
                b = int(self.table.target[row])
                start = inst.start + int(round(float(self.table.time_offset[row]) * self.fps))
                if start <= t:
                    continue
                j = 1 if cmap[0] == NEWCOMER else 2
                shared = inst.chars[int(cmap[2 - j]) - 1]
                if self.busy_until[shared] != inst.end:
                    continue
                # the shared character takes over exactly from where its ongoing patch has it at the launch
                m = _align(self._pose_at(shared, start), self.data[b].root[0, 2 - j])
                slot = self._role_slot(b, m, j)
                if travel_estimate(p, slot) * self.fps > start - t + self.fps:
                    continue
                if self.data[b].start_pose[j - 1] != self.pose[c] and self.pose[c] not in self.moves:
                    continue
                out.append(_Candidate(b, start, m, {3 - j: shared, j: c}, {c: j}, "spatial", shared, inst))
        if not out or (last is None or last.end != t):
            out += self._new_pairs(c, t, p)
        return out

    def _new_pairs(self, c: int, t: int, p: np.ndarray) -> list[_Candidate]:
        """c stays, a free character nearby is brought to the patch whose start configuration is nearest (Eq. 3)."""
        out = []
        excl = {c}
        if self.hero and c == 0 and self.prev_opponent[0] >= 0:
            excl.add(self.prev_opponent[0])
        for mv in self._free_near(p, t, excl):
            q = self._pose_at(mv, t)
            for role in (1, 2):
                cur = relative_configuration(p, q) if role == 1 else relative_configuration(q, p)
                ok = np.array([d.start_pose[role - 1] == self.pose[c] for d in self.data])
                idx = np.nonzero(ok)[0]
                if not idx.size:
                    continue
                f = configuration_distance(cur, self.start_configs[idx])
                for b in idx[np.argsort(f, kind="stable")[:NEW_PATCHES // 2]]:
                    m = _align(p, self.data[b].root[0, role - 1])
                    out.append(_Candidate(int(b), t, m, {role: c, 3 - role: mv}, {mv: 3 - role}, "new"))
        return out

    def _fit(self, b: int, roles: dict[int, int], t: int) -> np.ndarray:
        """Placement of patch ``b`` closest to where both its characters stand at ``t`` (2-D Procrustes).

        Temporal matches agree only within the table's tolerances; splitting the
        residual between the two characters halves the step either one takes.
        """
        local = self.data[b].root[0]                                   # (2, 3)
        world = np.array([self._pose_at(roles[r], t) for r in (1, 2)])
        dyaw = wrap_angle(world[:, 2] - local[:, 2])
        yaw = float(np.arctan2(np.sin(dyaw).sum(), np.cos(dyaw).sum()))
        x, z = _rot_xz(local[:, 0], local[:, 1], yaw)
        off = world[:, :2] - np.stack([x, z], axis=-1)
        return np.array([*off.mean(axis=0), yaw])

    def _density(self, cand: _Candidate) -> float:
        d = self.data[cand.patch]
        centre = _compose_pose(cand.m, d.root[0].mean(axis=0))
        near = self.grid.query(centre[:2] - DENSITY_RADIUS, centre[:2] + DENSITY_RADIUS)
        near -= set(cand.roles.values())
        if not near:
            return 0.0
        idx = np.array(sorted(near))
        q = self.root[idx, min(cand.start, self.len - 1), :2]
        dist = np.hypot(q[:, 0] - centre[0], q[:, 1] - centre[1])
        return float(np.sum(dist <= DENSITY_RADIUS))

    def _decide(self, c: int, t: int) -> None:
        self.stats["decisions"] += 1
        if self.enter[c] < 0:
            self._enter(c, t)
            return
        cands = self._candidates(c, t)
        if cands:
            dens = np.array([self._density(k) for k in cands])
            scores = self.scorer.score(np.array([k.patch for k in cands]), dens, t / self.fps)
            # Eq. 1 ignores time; a small wait term keeps crowds fighting rather than walking
            delay = np.array([max(k.start - t, 0) / self.fps + max(
                (travel_estimate(self._pose_at(mv, t), self._role_slot(k.patch, k.m, r)) for mv, r in k.movers.items()),
                default=0.0) for k in cands])
            scores = scores - WAIT_WEIGHT * delay
            tie = self.rng.random(len(cands))
            order = np.lexsort((tie, [k.start for k in cands], -np.round(scores, 6)))
            for i in order[:MAX_CHECKS]:
                cands[i].score = float(scores[i])
                if self._try(cands[i], t):
                    return
        if self.moves.get(self.pose[c]) is None and self._recover(c, t):
            return
        self.token[c] += 1
        self._push(c, t + RETRY_FRAMES)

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
        if end >= self.len or self._collides({c: root}, {c: tor}, {c: t}, end, {}):
            return False
        self._occupy(c, t, root, tor, segs, self.tracks[names[-1]].end_pose)
        self.stats["recoveries"] += 1
        return True

    def _occupy(self, c: int, t: int, root: np.ndarray, tor: np.ndarray, segs: list, pose: str) -> None:
        """Commit a solo (non-interaction) motion of ``c`` from frame ``t``."""
        end = min(self.len - 1, t + root.shape[0] - 1)
        n = end - t + 1
        self.root[c, t:end + 1] = root[:n]
        self.torso[c, t:end + 1] = tor[:n]
        self.root[c, end + 1:] = root[n - 1]
        self.torso[c, end + 1:] = tor[n - 1]
        for unit, rel, r, count in segs:
            self.segments[c].append(Segment(unit, t + rel, float(r[0]), float(r[1]), float(r[2]), 0, count, None))
        self.busy_until[c] = end
        self.pose[c] = pose
        self.last[c] = None
        self.token[c] += 1
        self._register(c, t)
        self._push(c, end)

    # --- planning a candidate ---------------------------------------------------------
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
            tr = self.tracks[name]
            pose = np.array([pose[0], pose[1], float(wrap_angle(pose[2] + dy))])
            pts = _place_points(pose, tr.points)
            root = np.stack([pts[:, P["root"], 0], pts[:, P["root"], 2], wrap_angle(tr.heading + pose[2])], -1)
            segs.append((name, rel, pose.copy(), tr.frames))
            sl = slice(1 if k else 0, None)
            roots.append(root[sl])
            tors.append(pts[sl][:, TORSO])
            rel += tr.frames - 1
            pose = root[-1]
        return np.concatenate(roots), np.concatenate(tors).astype(np.float32), segs

    def _try(self, cand: _Candidate, t: int) -> bool:
        self.stats["checks"] += 1
        d = self.data[cand.patch]
        plans: dict[int, tuple] = {}
        launch = cand.start
        for mv, role in cand.movers.items():
            src = self._pose_at(mv, t)
            target = self._role_slot(cand.patch, cand.m, role)
            moves = self.moves.get(self.pose[mv])
            seq = plan_path(src, target, moves) if moves is not None else None
            if seq is None:
                self.stats["rejected_plan"] += 1
                return False
            names = [moves.names[i] for i in seq]
            if names:
                root, tor, segs = self._loco_points(names, src, [float(moves.yaw[i]) for i in seq])
                plans[mv] = (root, tor, segs)
                arrive = t + root.shape[0] - 1
            else:
                arrive = t
            if cand.join == "spatial" and arrive > cand.start:
                self.stats["rejected_plan"] += 1
                return False
            launch = max(launch, arrive)
        total = d.root.shape[0]
        end = launch + total - 1
        if end >= self.len or launch >= self.frames:
            return False
        # timelines from the decision frame on, per involved character
        chars = sorted(set(cand.roles.values()))
        from_frame = {ch: t for ch in chars}
        if cand.join == "spatial":
            from_frame[cand.shared] = launch
        w_root = {}
        w_tor = {}
        world_root = _compose_pose(cand.m, d.root)                           # (T, 2, 3)
        world_tor = _place_points(cand.m, d.torso.astype(np.float64))        # (T, 2, 2, 3)
        for role, ch in cand.roles.items():
            f0 = from_frame[ch]
            n = end - f0 + 1
            r = np.empty((n, 3))
            q = np.empty((n, 2, 3), np.float32)
            r[:] = self._pose_at(ch, f0)
            q[:] = self.torso[ch, f0]
            if ch in plans:
                lr, lt, _ = plans[ch]
                r[: lr.shape[0]] = lr
                q[: lr.shape[0]] = lt
                r[lr.shape[0]:] = lr[-1]
                q[lr.shape[0]:] = lt[-1]
            r[launch - f0:] = world_root[:, role - 1]
            q[launch - f0:] = world_tor[:, role - 1]
            w_root[ch] = r
            w_tor[ch] = q
        w, dd = self.arena
        for ch in chars:
            seg = w_root[ch][launch - from_frame[ch]:]
            if seg[:, 0].min() < 0 or seg[:, 0].max() > w or seg[:, 1].min() < 0 or seg[:, 1].max() > dd:
                self.stats["rejected_arena"] += 1
                return False
        skip = {}
        if cand.join == "spatial":
            a_other = [x for x in cand.source.chars if x != cand.shared][0]
            skip[(cand.shared, a_other)] = cand.source.end
        # the candidate's own characters are only exempt once the patch plays (the search checked that part)
        if launch > t and len(chars) == 2:
            def before(ch: int) -> np.ndarray:
                q = self.torso[ch, t:launch].copy()
                f0 = from_frame[ch]
                if f0 < launch:
                    q[f0 - t:] = w_tor[ch][: launch - f0]
                return q[:, None]
            if np.any(capsules_collide(before(chars[0]), before(chars[1]))):
                self.stats["rejected_collision"] += 1
                return False
        if self._collides(w_root, w_tor, from_frame, end, skip):
            self.stats["rejected_collision"] += 1
            return False
        self._commit(cand, t, launch, end, plans, w_root, w_tor, from_frame)
        return True

    def _collides(self, w_root: dict, w_tor: dict, from_frame: dict, end: int, skip: dict) -> bool:
        chars = list(w_root)
        lo = min(from_frame.values())
        allxz = np.concatenate([w_root[ch][:, :2] for ch in chars])
        near = self.grid.query(allxz.min(axis=0) - 0.8, allxz.max(axis=0) + 0.8) - set(chars)
        others = np.array(sorted(near), np.int64)
        if others.size:
            # others that are still moving after ``end`` must be checked against our held end pose
            hi = end + 1
            tail = self.root[others, end:, :2]
            moving = np.any(np.abs(tail - tail[:, :1]) > 1e-9, axis=(2,))
            last_move = np.where(moving.any(axis=1), moving.shape[1] - np.argmax(moving[:, ::-1], axis=1), 0)
            hi = min(self.len, end + 1 + int(last_move.max()) if last_move.size else end + 1)
            theirs = self.torso[others, lo:hi].transpose(1, 0, 2, 3)             # (T, m, 2, 3)
            mine = np.full((hi - lo, len(chars), 2, 3), np.nan, np.float32)
            for k, ch in enumerate(chars):
                f0 = from_frame[ch]
                mine[f0 - lo: end - lo + 1, k] = w_tor[ch]
                mine[end - lo + 1:, k] = w_tor[ch][-1]
                mine[: f0 - lo, k] = self.torso[ch, lo:f0]
            if np.any(capsules_collide(mine, theirs)):
                return True
        for (a, b), until in skip.items():
            if a in w_tor:
                f0 = max(from_frame[a], until + 1)
                if f0 <= end:
                    theirs = self.torso[b, f0:end + 1][:, None]
                    mine = w_tor[a][f0 - from_frame[a]:][:, None]
                    if np.any(capsules_collide(mine, theirs)):
                        return True
        return False

    def _commit(self, cand: _Candidate, t: int, launch: int, end: int, plans: dict, w_root: dict, w_tor: dict,
                from_frame: dict) -> None:
        d = self.data[cand.patch]
        name = self.patches[cand.patch].name
        inst = _Instance(cand.patch, (cand.roles[1], cand.roles[2]), launch, end, cand.m)
        for role, ch in cand.roles.items():
            f0 = from_frame[ch]
            self.root[ch, f0:end + 1] = w_root[ch]
            self.torso[ch, f0:end + 1] = w_tor[ch]
            self.root[ch, end + 1:] = w_root[ch][-1]
            self.torso[ch, end + 1:] = w_tor[ch][-1]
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
            if ch in plans:
                for unit, rel, r, count in plans[ch][2]:
                    segs.append(Segment(unit, t + rel, float(r[0]), float(r[1]), float(r[2]), 0, count, None))
            for unit, rel, local, count in d.segments[role - 1]:
                pl = _compose_pose(cand.m, local)
                segs.append(Segment(unit, launch + rel, float(pl[0]), float(pl[1]), float(pl[2]), 0, count, name))
            self.busy_until[ch] = end
            self.pose[ch] = d.end_pose[role - 1]
            self.last[ch] = inst
            self.token[ch] += 1
            self._register(ch, self.now)
            self._push(ch, end)
        a, b = inst.chars
        self.prev_opponent[a], self.prev_opponent[b] = b, a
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
        pose = self.pose[c] or self._default_pose()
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
            pos = [(u, -0.4), (u, d + 0.4), (-0.4, u), (w + 0.4, u)][side]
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
            if self._collides({c: root[:n]}, {c: tor[:n]}, {c: t}, end, {}):
                continue
            self.enter[c] = t
            self._occupy(c, t, root[:n], tor[:n], segs, pose)
            return
        self.token[c] += 1
        self._push(c, t + 2 * RETRY_FRAMES, priority=2)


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
            x, z = _rot_xz(pts[..., 0] - o[0], pts[..., 2] - o[2], -tr.heading[s.first])
            pts = np.stack([x, pts[..., 1], z], axis=-1)
        placed = _place_points(np.array([s.x, s.z, s.yaw]), pts)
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
