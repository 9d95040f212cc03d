"""The scene composer: an event-driven simulation that grows a crowd fight from connectable patches.

A :class:`Composer` keeps a queue of decisions, one live per character, and
steps through it in frame order. A character decides shortly before its
patch ends (``lookahead_seconds``, so whoever joins it can walk over while
it still plays) and whenever it is free; newcomers walk in from the arena
edges over the first ``entry_spread`` of the scene. A decision ranks the
character's candidates (:mod:`.candidates`), then plans the best few in
order (movers' walks, :mod:`.movers`) and tests them against every committed
future (:mod:`.timelines`); the first that passes is committed, and someone
free nearby may be recruited to join it spatially. When none does, a
character that is down gets up, the strategy (:mod:`.strategy`, the crowd or
hero mode) may move it, else it looks again after a back-off.

Leaving play: the ``departures`` share walks off the arena once a fight is
over after its departure time, then is gone (its futures empty, nobody can
touch it); with ``eliminate``, a knocked-down character may stay down for
good (an obstacle where it lies, or removed ``remove_after`` seconds later).
A character standing to the end idles in place (:mod:`.idle`).
"""

from __future__ import annotations

import heapq
from collections.abc import Sequence
from dataclasses import replace

import numpy as np
from tqdm import tqdm

from ..actions.library import MotionLibrary
from ..connect.table import ConnectivityTable
from ..ground import align_pose, compose_pose, place_discs, place_points, rotate_xz
from ..patches.patch import InteractionPatch
from ..patches.tracks import UnitTrack, library_tracks
from .candidate_data import Candidate, Instance
from .candidates import CandidateSearch
from .idle import Idle
from .locomotion import Locomotion
from .movers import Movers, WalkPlan
from .prepared import PreparedPatch, PreparedPatches, sized_patch
from .scene import Scene, SceneCharacter, SceneEvent, Segment
from .scene_points import segment_points
from .scoring import DEFAULT_WEIGHTS, Preferences, Scorer
from .settings import DEFAULT_SETTINGS, ComposerSettings, default_arena, with_controls
from .spatial import BodyScales
from .strategy import CrowdStrategy, HeroStrategy
from .timelines import NewTimeline, SoloMotion, Timelines

__all__ = ["Composer", "compose", "default_arena", "segment_points"]

OPENING_TRIES = 60         # spots tried for each opening character (or pair) before the rest walk in instead
OPENING_MARGIN = 0.8       # m from the arena edge the opening characters stand at least
OPENING_SPACING = 1.2      # m between opening characters at least
ENTRY_PRIORITY = 2         # a newcomer's entry decides after the others on its frame


class DecisionQueue:
    """Characters' next decisions by frame, then priority, then scheduling order; only each one's latest is live."""

    def __init__(self, characters: int) -> None:
        self._heap: list[tuple[int, int, int, int, int]] = []   # (frame, priority, seq, char, token)
        self._token = np.zeros(characters, np.int64)
        self._seq = 0

    def push(self, c: int, frame: int, priority: int) -> None:
        """Schedule ``c``'s next decision at ``frame`` (its earlier one, if any, is dropped)."""
        self._token[c] += 1
        heapq.heappush(self._heap, (int(frame), priority, self._seq, c, int(self._token[c])))
        self._seq += 1

    def pop_until(self, stop: int):
        """Yield (frame, character) of the live decisions up to frame ``stop`` in order, those pushed meanwhile too."""
        heap = self._heap
        while heap and heap[0][0] <= stop:
            frame, _priority, _seq, c, token = heapq.heappop(heap)
            if token == self._token[c]:
                yield frame, c


class Composer:
    """A steppable scene composition (see the module doc); ``scene()`` gives the result at any time.

    ``characters`` over ``seconds`` on ``arena`` (width, depth) metres —
    ``None`` sizes a square one to the crowd, ``1 / density`` m² each
    (:func:`default_arena`, the same as the CLI's default); ``weights`` and
    ``prefer`` (a dict, or a (time_s, dict) schedule) feed Eq. 1; ``hero``
    turns on hero mode; ``seed`` fixes every random choice; ``settings``
    holds every tunable. The crowd's controls, each overriding the setting
    of its name when given: ``arrivals`` (the share that walks in from the
    edges over the first ``entry_spread`` of the scene; ``entering`` is its
    old name), ``departures`` (the share that walks off once a fight is
    over), ``switching`` (0..1, how much characters prefer new partners and
    joining others' fights), ``eliminate`` (the chance a knocked-down
    character stays down) and ``remove_after`` (s it lies before it is
    removed), ``density`` (characters per m² of the default arena).
    ``body_scale``: each character's body against the library skeleton's
    (characters retargeted onto other assets): collision tests use its
    torso, and patches place partners apart by their sizes (None: the
    library's body for everyone).
    """

    def __init__(self, library: MotionLibrary, patches: Sequence[InteractionPatch], table: ConnectivityTable, *,
                 characters: int = 50, seconds: float = 20.0, arena: tuple[float, float] | None = None,
                 seed: int = 0, weights: Sequence[float] = DEFAULT_WEIGHTS, prefer: Preferences | None = None,
                 hero: bool = False, tracks: dict[str, UnitTrack] | None = None, arrivals: float | None = None,
                 departures: float | None = None, switching: float | None = None, eliminate: float | None = None,
                 remove_after: float | None = None, density: float | None = None, entering: float | None = None,
                 settings: ComposerSettings = DEFAULT_SETTINGS, body_scale: BodyScales | None = None) -> None:
        settings = with_controls(settings, arrivals=arrivals if arrivals is not None else entering,
                                 departures=departures, switching=switching, eliminate=eliminate,
                                 remove_after=remove_after, density=density)
        self.settings = settings
        self.library = library
        self.fps = float(library.fps)
        self.seconds = float(seconds)
        self.frames = int(round(seconds * self.fps)) + 1
        arena = default_arena(characters, settings.arena_area) if arena is None else arena
        self.arena = (float(arena[0]), float(arena[1]))
        self.seed = int(seed)
        self.rng = np.random.default_rng(seed)
        self.tracks = tracks if tracks is not None else library_tracks(library)
        self.locomotion = Locomotion(self.tracks, self.fps)
        self.idle = Idle(self.locomotion)
        self.prepared = PreparedPatches(patches, table, self.tracks, self.fps, settings.max_rows)
        self.patches = self.prepared.patches
        self.scorer = Scorer([d.actions for d in self.prepared.data], weights, prefer)
        self.n = int(characters)
        pad = int(round(settings.pad_seconds * self.fps))
        self.timelines = Timelines(self.n, self.frames + pad, self.locomotion.readiness, settings.grid_cell,
                                   body_scale)
        self.stats = {"decisions": 0, "checks": 0, "rejected_collision": 0, "rejected_arena": 0,
                      "rejected_plan": 0, "recoveries": 0, "departures": 0, "eliminations": 0, "recruits": 0,
                      "commits": {"new": 0, "temporal": 0, "spatial": 0}}
        self.movers = Movers(self.locomotion, self.timelines, self.prepared, self.stats)
        strategy = HeroStrategy if hero else CrowdStrategy
        self.strategy = strategy(settings, self.n, self.fps, self.arena, self.timelines, self.movers)
        self.search = CandidateSearch(self.prepared, self.timelines, self.locomotion, self.scorer, settings, self.rng,
                                      self.strategy)
        self._fails = np.zeros(self.n, np.int64)      # failed decisions since its last commitment
        # one that never fought leaves this long after its departure time anyway
        self._departure_grace = int(round(settings.departure_grace * self.fps))
        self.events: list[SceneEvent] = []
        self.body_shifts: dict[tuple[tuple[int, ...], int], np.ndarray] = {}   # (characters, launch) -> (n, 2)
        self.instances: list[Instance] = []
        self.now = 0
        self._queue = DecisionQueue(self.n)
        self._populate(settings.arrivals)
        self._plan_departures(settings.departures)

    # --- the opening ------------------------------------------------------------------
    def _populate(self, entering: float) -> None:
        """Place the characters that open the scene and schedule everyone's first decision.

        Characters start in pairs, each pair at the start configuration (and
        standard poses) of a patch, so the first interactions launch at once
        instead of after a walk across the arena; with patches of three or four
        characters in the library, a ``group_openings`` share of the openings
        stands in one of those instead. The ones that start alone or walk in
        later stand in the commonest start pose they can walk in.
        """
        n = self.n
        n_enter = int(round(n * min(max(entering, 0.0), 1.0))) if n > 1 else 0
        inside = n - n_enter
        opening, openers = self.prepared.opening_pair()
        pose = self.prepared.walk_pose(self.locomotion.moves)
        placed = np.zeros((0, 2))
        c = 0
        groups = self.prepared.groups if not self.strategy.hero else np.zeros(0, np.int64)
        while c < inside:
            ring = self.strategy.waits_on_ring(c)
            pair = c + 1 < inside and bool(openers) and not ring and self.strategy.may_open_pair(c)
            group = None
            if pair and groups.size and self.rng.random() < self.settings.group_openings:
                g = int(groups[int(self.rng.integers(groups.size))])
                group = g if c + self.prepared.data[g].characters <= inside else None
            spots = self._opening_spots(c, pair, openers, placed, group)
            if spots is None:
                break           # no room left: the rest walk in
            placed = np.vstack([placed, [q[:2] for q in spots]])
            poses = self.prepared.data[group].start_pose if group is not None else opening if pair else (pose,)
            for k, q in enumerate(spots):
                self.hold(c + k, 0, q, poses[k])
                self._push(c + k, 0)
            c += len(spots)
        # newcomers: staggered entries from the arena edge
        first = c
        span = max(1, int(self.frames * self.settings.entry_spread))
        for k, c in enumerate(range(first, n)):
            self.timelines.pose[c] = pose
            self._push(c, int((k + 1) * span / max(1, n - first)), priority=ENTRY_PRIORITY)   # all after the start

    def _plan_departures(self, share: float) -> None:
        """Pick the ``share`` of the crowd that leaves (never the hero) and when each may go (``departure_window``)."""
        k = int(round(self.n * min(max(share, 0.0), 1.0)))
        if k <= 0:
            return
        who = self.rng.permutation(np.arange(self.n))
        who = who[~self.strategy.stays_put_array(who)][:k]
        lo, hi = self.settings.departure_window
        when = self.rng.uniform(lo, hi, who.size) * (self.frames - 1)
        self.timelines.departs[np.sort(who)] = np.round(when[np.argsort(who)]).astype(np.int64)

    def _opening_spots(self, c: int, pair: bool, openers: list[int], placed: np.ndarray,
                       group: int | None = None) -> list[np.ndarray] | None:
        """Ground poses for ``c`` (and ``c + 1`` when ``pair``, in a random opener's start configuration; the
        next characters in ``group``'s start configuration when given), or None.

        All inside the arena and clear of those ``placed`` (k, 2) already.
        """
        w, d = self.arena
        for _attempt in range(OPENING_TRIES):
            p3 = self.strategy.opening_pose(c, self.rng)
            spots = [p3]
            if group is not None:
                at = align_pose(p3, self.prepared.data[group].root[0, 0])
                spots += [self.prepared.role_slot(group, at, k) for k in range(2, self.prepared.data[group].characters + 1)]
            elif pair:
                b = openers[int(self.rng.integers(len(openers)))]
                spots.append(self.prepared.role_slot(b, align_pose(p3, self.prepared.data[b].root[0, 0]), 2))
            spots = self._sized_spots(c, spots)
            xy = np.array([q[:2] for q in spots])
            inside = np.all((xy > OPENING_MARGIN) & (xy < np.array([w, d]) - OPENING_MARGIN))
            if inside and (len(placed) == 0 or np.min(np.linalg.norm(
                    placed[:, None] - xy[None], axis=-1)) > OPENING_SPACING):
                return spots
        return None

    def _sized_spots(self, c: int, spots: list[np.ndarray]) -> list[np.ndarray]:
        """Opening spots of ``c, c + 1, ...`` moved from the first as their patch's sizing moves them."""
        body = self.timelines.body
        if body is None or len(spots) < 2:
            return spots
        s = body.sizes(np.arange(c, c + len(spots)))
        m = np.minimum(s[0], s)
        return [np.concatenate([q[:2] + (mk - 1.0) * (q[:2] - spots[0][:2]), q[2:]]) for q, mk in zip(spots, m, strict=True)]

    def hold(self, c: int, t: int, pose3: np.ndarray, pose: str) -> None:
        """Character ``c`` appears at frame ``t`` standing at ground pose ``pose3`` in standard pose ``pose``."""
        self.timelines.hold(c, t, pose3, pose, self.prepared.standing_torso(pose3, pose))

    def _push(self, c: int, frame: int, priority: int = 1) -> None:
        """Schedule ``c``'s next decision (only its latest one stays live)."""
        self._queue.push(c, frame, self.strategy.priority(c, priority))

    # --- public API -------------------------------------------------------------
    def step(self, seconds: float) -> list[SceneEvent]:
        """Advance the simulation by ``seconds``; the events committed meanwhile."""
        stop = min(self.frames - 1, self.now + int(round(seconds * self.fps)))
        n0 = len(self.events)
        for frame, c in self._queue.pop_until(stop):
            self.now = frame
            self._decide(c, frame)
        self.now = stop
        return self.events[n0:]

    def run(self, progress: bool = False) -> Scene:
        """Step to the end of the scene in 1 s chunks (a tqdm bar over scene seconds if ``progress``); the scene."""
        with tqdm(total=round(self.seconds, 3), unit="s", desc="compose", disable=not progress,
                  bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} s scene time [{elapsed}<{remaining}]") as bar:
            done = 0.0
            while done < self.seconds:
                chunk = min(1.0, self.seconds - done)
                self.step(chunk)
                done += chunk
                bar.update(chunk)
            self.step(1.0)  # rounding of the chunks must not leave the last frame undecided
        return self.scene()

    def set_preferences(self, prefer: Preferences | None) -> None:
        """Change the action preferences from the current time on (a dict or a (time_s, dict) schedule)."""
        self.scorer.set_preferences(prefer, now=self.now / self.fps)

    def scene(self) -> Scene:
        """The composed scene so far (commitments that run past the end are clipped)."""
        name = self.strategy.name
        standing = self._standing()
        chars = []
        for c in range(self.n):
            segs = []
            for s in self.timelines.segments[c] + standing.get(c, []):
                if s.start >= self.frames:
                    continue
                cnt = s.count if s.count is not None else self.tracks[s.unit].frames - s.first
                cnt = min(cnt, self.frames - s.start)
                segs.append(Segment(s.unit, s.start, s.x, s.z, s.yaw, s.first, cnt, s.patch))
            tl = self.timelines
            if 0 <= tl.enter[c] < self.frames:
                exit_ = int(tl.exit[c]) if 0 <= tl.exit[c] < self.frames - 1 else None
                down = int(tl.eliminated[c]) if 0 <= tl.eliminated[c] < self.frames else None
                chars.append(SceneCharacter(name(c), segs, enter=int(tl.enter[c]), exit=exit_, eliminated=down,
                                            stride=self.movers.stride(c)))
        events = [SceneEvent(e.patch, tuple(name(int(x)) for x in e.characters), e.start,
                             min(e.end, self.frames - 1), e.join) for e in self.events if e.start < self.frames]
        st = self.settings
        meta = {"stats": {k: (dict(v) if isinstance(v, dict) else v) for k, v in self.stats.items()},
                "weights": list(self.scorer.weights), "hero": self.strategy.hero,
                "controls": {"arrivals": st.arrivals, "departures": st.departures, "switching": st.switching,
                             "eliminate": st.eliminate, "remove_after": st.remove_after,
                             "density": 1.0 / st.arena_area}}
        if self.body_shifts:
            # how far each body's size moved it from its place in the library patch, where it started and its
            # stride (the retarget's strike IK takes them out again): (event characters, start) -> character ->
            # (dx, dz, start x, start z, stride)
            meta["body_shifts"] = {(tuple(name(int(x)) for x in who), start): {name(int(x)): tuple(map(float, d))
                                                                                for x, d in zip(who, sh, strict=True)}
                                   for (who, start), sh in self.body_shifts.items() if start < self.frames}
        return Scene(self.fps, self.frames, chars, events, self.arena, self.seed, self.library.name, meta)

    def _standing(self) -> dict[int, list[Segment]]:
        """Per character, what it plays from its last motion to the end of the scene: idle loops where they touch
        nobody, else it holds its pose (one that never moved holds a unit's first frame from its entry on)."""
        tl, out = self.timelines, {}
        replaced: dict[int, tuple[int, np.ndarray]] = {}
        for c in range(self.n):
            enter = int(tl.enter[c])
            if not 0 <= enter < self.frames:
                continue
            if tl.exit[c] >= 0 and tl.segments[c]:
                continue        # it has left
            played = [s.start + (s.count if s.count is not None else self.tracks[s.unit].frames - s.first) - 1
                      for s in tl.segments[c]]
            last = max(played + [enter])
            pose, add = tl.pose[c], []
            loop = self.idle.loop_frames(pose)
            if loop and self.frames - last > loop:
                _root, torso, placed = self.idle.loops(pose, tl.pose_at(c, last), self.frames - last,
                                                             self.movers.stride(c))
                if not tl.touches_anyone(c, last, torso, replaced):
                    replaced[c] = (last, torso)
                    add = [Segment(u, last + off, float(w[0]), float(w[1]), float(w[2]), 0, count)
                           for u, off, w, count in placed]
            if not tl.segments[c] and not add:
                x, z, yaw = (float(v) for v in tl.pose_at(c, enter))
                add = [Segment(self.idle.hold_unit(pose), enter, x, z, yaw, 0, 1)]
            out[c] = add
        return out

    # --- decisions ----------------------------------------------------------------
    def _decide(self, c: int, t: int) -> None:
        """``c``'s decision at frame ``t``: commit the best candidate that fits, else get up, move or wait."""
        self.stats["decisions"] += 1
        tl = self.timelines
        if tl.enter[c] < 0:
            self._enter(c, t)
            return
        if tl.exit[c] >= 0 or tl.eliminated[c] >= 0:
            return              # out of play
        if self.search.departing(c, t) and (tl.met[c] or t >= tl.departs[c] + self._departure_grace):
            self._depart(c, t)
            return
        ahead = t < tl.busy_until[c]
        blocks = self.search.for_character(c, t)
        if blocks and sum(len(k) for k in blocks):
            # after a decision that found nothing, only the best few: its neighbourhood changes at the pace of
            # patches, and what failed a moment ago mostly fails again (a busy tile's failed decisions were 40 %
            # of its compose, trying all max_checks)
            top = self.settings.max_checks
            if self._fails[c]:
                top = min(top, self.settings.retry_checks)
            order, ranked, scores = self.search.rank(blocks, c, t, top=top)
            for i in order[:top]:
                if self.try_candidate(ranked.candidate(i, scores[i]), t):
                    return
        if ahead:
            # nothing to join yet: look again once the current patch ends
            self._push(c, int(self.timelines.busy_until[c]))
            return
        motion = self.movers.get_up(c, t) if not self.timelines.walkable[c] else None
        if motion is None:
            motion = self.strategy.idle(c, t)
        if motion is not None:
            self._occupy(c, t, motion)
            return
        # back off while nothing works out here: the neighbourhood changes at the pace of patches
        self._fails[c] += 1
        self._push(c, t + min(self.settings.retry_frames * self._fails[c], self.settings.max_retry_frames))

    def _depart(self, c: int, t: int) -> None:
        """``c``'s fight is over (or it never found one): it walks off the arena, then it is gone."""
        tl = self.timelines
        if t < tl.busy_until[c]:
            self._push(c, int(tl.busy_until[c]))       # it finishes what it plays first
            return
        motion = self.movers.get_up(c, t) if not tl.walkable[c] else self.movers.walk_out(c, t, self.arena)
        if motion is None:
            self._fails[c] += 1
            self._push(c, t + min(self.settings.retry_frames * self._fails[c], self.settings.max_retry_frames))
            return
        end = tl.occupy(c, t, motion)
        self._fails[c] = 0
        x, z = motion.root[-1, :2]
        if not (0.0 <= x <= self.arena[0] and 0.0 <= z <= self.arena[1]):
            tl.leave(c, end, t)                      # it is off the arena: gone
            self.stats["departures"] += 1
            self.strategy.left_play(c)
        else:
            self._push(c, end)                       # getting up, or a first stretch of a long way out

    def _occupy(self, c: int, t: int, motion: SoloMotion) -> None:
        """Commit a solo (non-interaction) motion of ``c`` from frame ``t``."""
        end = self.timelines.occupy(c, t, motion)
        self._fails[c] = 0
        self._push(c, end)

    # --- trying a candidate ---------------------------------------------------------
    def try_candidate(self, cand: Candidate, t: int) -> bool:
        """Plan ``cand`` at decision frame ``t`` and commit it if it fits (arena, walks, wait, collisions)."""
        self.stats["checks"] += 1
        patch, cand, shifts = self._sized(cand)
        chars = list(cand.roles.values())
        free = {ch: self.timelines.free_from(ch, t) for ch in chars}
        patch_root = compose_pose(cand.placement, patch.root)                      # (T, n, 3)
        if not self._inside_arena(patch_root):
            self.stats["rejected_arena"] += 1
            return False
        if cand.start >= self.frames:
            return False
        arrival = self._plan_arrivals(cand, free, t, patch)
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
                                                        plan.yaws, self.movers.stride(mover))
            if not self._inside_arena(walks[mover][0]):
                self.stats["rejected_arena"] += 1
                return False
        new = self._new_timelines(cand, free, launch, end, walks, patch_root, patch)
        bounds = np.concatenate([tl.root[:, :2] for tl in new.values()])
        if self.timelines.pair_touches_before(new, launch) or self.timelines.partners_touch(new, end) or \
                self.timelines.collides(new, end, bounds):
            self.stats["rejected_collision"] += 1
            return False
        self._commit(cand, t, launch, end, walks, new, patch, shifts)
        return True

    def _sized(self, cand: Candidate) -> tuple[PreparedPatch, Candidate, np.ndarray | None]:
        """``cand``'s patch for its characters' bodies, the candidate re-placed to match, and per role (n, 5) its
        world shift for its size, where it starts (x, z) and its stride (None: library bodies, nothing changes).

        The patch's actors step as far as their legs reach and move apart by
        their sizes (:func:`.prepared.sized_patch`); the placement then moves
        so that those who do not walk over start where their timelines have
        them (a character carried on from a patch use ends where its own
        strides and size took it, not where the library's patch ends).
        """
        data = self.prepared.data[cand.patch]
        body = self.timelines.body
        if body is None:
            return data, cand, None
        roles = sorted(cand.roles)
        patch, local = sized_patch(data, body, [cand.roles[r] for r in roles])
        if patch is data:
            return data, cand, None
        tl = self.timelines
        moves = []
        for r in roles:
            ch = cand.roles[r]
            if ch in cand.movers:
                continue
            # the shared character of a spatial join switches patches where both play the unit they share
            k = patch.lead[r - 1] if cand.join == "spatial" and ch == cand.shared else 0
            at = cand.start + k if k else tl.free_from(ch, cand.start)
            moves.append(tl.pose_at(ch, at)[:2] - compose_pose(cand.placement, patch.root[k, r - 1])[:2])
        if moves:
            cand = replace(cand, placement=cand.placement + np.concatenate([np.mean(moves, axis=0), [0.0]]))
        world = np.stack(rotate_xz(local[:, 0], local[:, 1], cand.placement[2]), axis=-1)
        starts = compose_pose(cand.placement, patch.root[0])[:, :2]
        return patch, cand, np.concatenate([world, starts, body.strides([cand.roles[r] for r in roles])[:, None]],
                                           axis=1)

    def _inside_arena(self, root: np.ndarray) -> bool:
        """Are all ground poses ``root`` (..., 3) on the arena?"""
        width, depth = self.arena
        x, z = root[..., 0], root[..., 1]
        return not (x.min() < 0 or x.max() > width or z.min() < 0 or z.max() > depth)

    def _plan_arrivals(self, cand: Candidate, free: dict[int, int], t: int,
                       patch: PreparedPatch) -> tuple[int, dict[int, WalkPlan]] | None:
        """The frame ``cand`` launches at once its movers have walked over, and their walks; None if one cannot
        (or the launch would be too late: a spatial join cannot wait, the others only so long)."""
        tl = self.timelines
        launch = cand.start
        start_pose = self.prepared.data[cand.patch].start_pose
        for role, ch in cand.roles.items():
            if ch not in cand.movers and ch != cand.shared:
                if tl.pose[ch] != start_pose[role - 1]:
                    return None     # it stays where it is, so it must stand in the patch's pose already
                launch = max(launch, free[ch])
        targets, soonest = {}, launch
        for mover, role in cand.movers.items():
            if tl.ready_pose[mover] != start_pose[role - 1]:
                return None
            targets[mover] = compose_pose(cand.placement, patch.root[0, role - 1])
            least = self.locomotion.walk_lower_bound(tl.pose_at(mover, free[mover]), targets[mover],
                                                     stride=self.movers.stride(mover))
            soonest = max(soonest, free[mover] + int(tl.ready_frames[mover]) + int(float(least) * self.fps))
        # what no walk can beat rules a candidate out before anything is planned
        if (cand.join == "spatial" and soonest > cand.start) or self._waits_too_long(cand, t, soonest, free):
            return None
        base, most = self._wait_limit(cand, t, free)
        # a walk that arrives after this is of no use: the planner gives up on it early
        latest = min(cand.start, base + most) if cand.join == "spatial" else base + most
        plans = {}
        for mover, target in targets.items():
            plan = self.movers.plan_arrival(mover, free[mover], target, cand.start, latest)
            if plan is None:
                return None
            if plan.units:
                plans[mover] = plan
            launch = max(launch, free[mover] + plan.frames)
        if cand.join == "spatial" and launch > cand.start:
            return None     # the one carried through cannot wait for the newcomer
        return launch, plans

    def _waits_too_long(self, cand: Candidate, t: int, launch: int, free: dict[int, int]) -> bool:
        """Would those who stay put wait longer for the launch than they will?

        Rather than stand that long, they stay free: someone nearer may come (or take this one) soon.
        """
        base, most = self._wait_limit(cand, t, free)
        return launch - base > most

    def _wait_limit(self, cand: Candidate, t: int, free: dict[int, int]) -> tuple[int, float]:
        """(the frame those who stay put are ready from, the frames they wait at most for the launch)."""
        chars = list(cand.roles.values())
        stayers = [ch for ch in chars if ch not in cand.movers and ch != cand.shared]
        cap = self.strategy.wait_cap(chars)
        if cap is None:
            gathering = cand.join == "new" or len(cand.roles) > 2
            cap = self.search.patience(stayers[0], t) if gathering and stayers else self.settings.max_wait
        return max([cand.start] + [free[ch] for ch in stayers]), cap * self.fps

    def _new_timelines(self, cand: Candidate, free: dict[int, int], launch: int, end: int, walks: dict,
                       patch_root: np.ndarray, patch: PreparedPatch) -> dict[int, NewTimeline]:
        """Every character's future with ``cand`` committed, each from where it first differs from its current one.

        Movers walk just in time to arrive at the launch, the one carried
        through a spatial join switches at the launch, the others wait where
        they are from the frame they are free.
        """
        patch_torso = place_points(cand.placement, patch.torso)                   # (T, n, 2, 3)
        patch_disc = place_discs(cand.placement, patch.disc)                      # (T, n, 3)
        new = {}
        for role, ch in cand.roles.items():
            walk = walks.get(ch)
            if ch == cand.shared:
                # it plays its old patch until the unit both share starts, then the new one
                k = patch.lead[role - 1]
                new[ch] = NewTimeline(launch + k, patch_torso[k:, role - 1], patch_disc[k:, role - 1],
                                      patch_root[k:, role - 1])
                continue
            if walk is not None:
                first = max(free[ch], launch - (walk[0].shape[0] - 1))
            else:
                first = free[ch]
            new[ch] = self.timelines.lead_in(ch, first, launch, end, patch_root[:, role - 1],
                                             patch_torso[:, role - 1], patch_disc[:, role - 1], walk)
        return new

    def _commit(self, cand: Candidate, t: int, launch: int, end: int, walks: dict,
                new: dict[int, NewTimeline], patch: PreparedPatch, shifts: np.ndarray | None = None) -> None:
        """Write ``cand``'s patch (and its movers' walks) into the timelines, schedule its characters' next looks;
        ``shifts`` (n, 5) per role its world shift for its body size, start and stride (:meth:`_sized`; None: none)."""
        inst = Instance(cand.patch, tuple(cand.roles[r] for r in sorted(cand.roles)), launch, end, cand.placement)
        if shifts is not None:
            self.body_shifts[(inst.characters, launch)] = shifts
        if cand.join == "spatial":
            inst.carried, inst.carried_until = cand.shared, min(cand.source.end, end)
        for role, ch in cand.roles.items():
            self._commit_role(cand, inst, role, new[ch], walks.get(ch), patch)
            self._push(ch, max(t, self._next_look(ch, cand.patch, role, end)))
        tl = self.timelines
        for a in inst.characters:
            tl.met[a].update(b for b in inst.characters if b != a)
        if len(inst.characters) == 2:
            for a, b in (inst.characters, inst.characters[::-1]):
                tl.streak[a] = tl.streak[a] + 1 if tl.partner[a] == b else 1
                tl.partner[a] = b
        else:
            tl.partner[list(inst.characters)] = -1
            tl.streak[list(inst.characters)] = 0
        self.strategy.committed(inst)
        self.instances.append(inst)
        self.events.append(SceneEvent(self.prepared.names[cand.patch], inst.characters, launch, end, cand.join))
        self.scorer.select(cand.patch)
        self.stats["commits"][cand.join] += 1
        self._recruit(inst, t)

    def _recruit(self, inst: Instance, t: int) -> None:
        """Someone free nearby joins the patch use just committed, through the table's spatial combinations."""
        if self.settings.switching <= 0.0:
            return
        blocks = self.search.recruits(inst, t)
        if not blocks:
            return
        self.stats["recruits"] += 1
        tries = max(1, self.settings.max_checks // 2)
        order, ranked, scores = self.search.rank(blocks, inst.characters[0], t, top=tries)
        for i in order[:tries]:
            if self.try_candidate(ranked.candidate(i, scores[i]), t):
                return

    def _commit_role(self, cand: Candidate, inst: Instance, role: int, future: NewTimeline,
                     walk: tuple | None, patch: PreparedPatch) -> None:
        """The character of ``role`` in ``inst``: its new future, segments and how that future ends."""
        tl = self.timelines
        ch, launch, end = cand.roles[role], inst.start, inst.end
        tl.write(ch, future.first, end, future.root, future.torso, future.disc)
        units, placements = patch.segments[role - 1], patch.segment_placements[role - 1]
        if cand.join == "spatial" and ch == cand.shared:
            # its old patch's units from the switch on are replaced by the new patch's (the first the same)
            tl.cut_segments(ch, future.first, self.tracks)
            cand.source.extended = True
            tl.joinable[list(cand.source.characters)] = -1
            keep = [k for k, u in enumerate(units) if launch + u[1] >= future.first]
            units, placements = [units[k] for k in keep], placements[keep]
        if walk is not None:
            placed = walk[2]
            tl.add_segments(ch, future.first, placed, [where for _, _, where, _ in placed])
        tl.add_segments(ch, launch, units, compose_pose(cand.placement, placements).tolist(),
                        self.prepared.names[cand.patch])
        tl.busy_until[ch] = end
        self._fails[ch] = 0
        tl.set_pose(ch, patch.end_pose[role - 1])
        tl.last[ch] = inst
        tl.joinable[ch] = launch + self.prepared.rows.last_spatial_start[cand.patch]
        if not tl.walkable[ch] and self.strategy.knocked_out(ch, inst, self.rng):
            # knocked down for good: it lies there (an obstacle still), or until it is removed
            tl.knock_out(ch, end)
            self.stats["eliminations"] += 1
            if self.settings.remove_after is not None:
                tl.leave(ch, end + int(round(self.settings.remove_after * self.fps)), self.now)
            self.strategy.left_play(ch)
        tl.register(ch, self.now)

    def _next_look(self, c: int, patch: int, role: int, end: int) -> int:
        """When ``c``, playing ``role`` of ``patch`` to ``end``, looks for what follows.

        While the patch still plays (so a partner can walk over), unless only getting up can follow.
        """
        lead = self.strategy.lookahead(c)
        if self.timelines.walkable[c] or self.prepared.rows.with_newcomer(patch, role).size \
                or self.prepared.rows.both_continue(patch, role).size:
            return end - lead
        return end

    # --- newcomers ------------------------------------------------------------------
    def _enter(self, c: int, t: int) -> None:
        """Walk ``c`` in from outside a random arena edge; retry later when the way in is blocked."""
        pose = self.timelines.pose[c] or self.prepared.walk_pose(self.locomotion.moves)
        motion = self.movers.walk_in(c, t, pose, self.rng, self.arena)
        if motion is None:
            self._push(c, t + 2 * self.settings.retry_frames, priority=ENTRY_PRIORITY)
            return
        self.timelines.enter[c] = t
        self._occupy(c, t, motion)


def compose(library: MotionLibrary, patches: Sequence[InteractionPatch], table: ConnectivityTable,
            **controls) -> Scene:
    """Compose a whole scene in one go (``controls`` as for :class:`Composer`)."""
    return Composer(library, patches, table, **controls).run()
