"""Every character's committed future, frame by frame, and the collision queries against it.

Each character's future is kept as per-frame arrays (ground root x, z,
heading, the two torso-capsule points and their ground disc), extended past
its last commitment by holding the last pose, so any new commitment is tested
against everything already decided: the committed set is collision-free by
construction. Broad phase through a grid hash of each character's future
bounding box, then ground discs per frame, then exact torso capsules on the
few (frame, pair) entries left.

Besides the arrays, per character: its unit segments (what the scene plays),
when it enters, until when it is busy, and how its future ends (the pose it
is left in, whether it can walk from there, the patch use it ends with).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..actions.blend import smoothstep
from ..ground import segment_distance, wrap_angle
from ..patches.tracks import UnitTrack
from .locomotion import Readiness
from .prepared import UnitPlacement
from .scene import Segment
from .spatial import COLLISION_MARGIN, REACH, BodyScales, GridHash, any_contact, torso_discs

GRID_MARGIN = 0.6    # m a registered future box is grown by (torsos reach beyond the root)
BLEND_FRAMES = 6     # frames the scene writer's junction blend spreads a pose jump over (write_scene's blend_frames)


def junction_fade(m: int) -> np.ndarray:
    """Weights (m,) of a pose jump over the ``m`` frames after a unit change, as the scene writer blends it
    (compose.playback's blend runs): just below 1 on the first frame, fading to 0."""
    return 1.0 - smoothstep((np.arange(m) + 1.0) / (m + 1.0))


_FADES: dict[int, np.ndarray] = {}


def _fade(m: int) -> np.ndarray:
    """:func:`junction_fade` of ``m``, computed once (read only)."""
    got = _FADES.get(m)
    if got is None:
        got = _FADES[m] = junction_fade(m)
        got.flags.writeable = False
    return got
QUERY_MARGIN = 0.8   # m a collision query's box is grown by


@dataclass
class NewTimeline:
    """A character's proposed future from frame ``first`` on (then its last frame held)."""

    first: int
    torso: np.ndarray      # (n, 2, 3) float32
    disc: np.ndarray       # (n, 3) float32
    root: np.ndarray | None = None   # (n, 3)


@dataclass
class SoloMotion:
    """A placed motion one character plays alone (walking, getting up), from its first frame on."""

    root: np.ndarray                 # (n, 3)
    torso: np.ndarray                # (n, 2, 3) float32
    disc: np.ndarray                 # (n, 3) float32
    segments: list[UnitPlacement]    # its units, placed (x, z, yaw) in the world
    pose: str                        # the standard pose it ends in


class Timelines:
    """Per-frame committed futures of ``characters`` over ``length`` frames; ``readiness`` says what a pose allows."""

    def __init__(self, characters: int, length: int, readiness: Callable[[str], Readiness],
                 grid_cell: float, body: BodyScales | None = None) -> None:
        n = int(characters)
        self.count = n
        # characters of other sizes (retargeted assets): their torso capsules are resized in every collision
        # query; the arrays keep the library skeleton's torso points (None: every body is the library's)
        self.body = None if body is None or body.is_unit else body.for_characters(n)
        self.length = int(length)
        self.root = np.full((n, self.length, 3), np.nan)
        self.torso = np.full((n, self.length, 2, 3), np.nan, np.float32)
        self.disc = np.full((n, self.length, 3), np.nan, np.float32)
        self.segments: list[list[Segment]] = [[] for _ in range(n)]
        self.enter = np.full(n, -1, np.int64)
        self.busy_until = np.zeros(n, np.int64)
        # how each future ends
        self.pose = [""] * n
        self.walkable = np.zeros(n, bool)        # the pose it is in has locomotion units
        self.movable = np.zeros(n, bool)         # ... or it can get up (or the like) into one that has
        self.ready_pose = [""] * n               # the pose it walks in (after getting up); set through set_pose
        # ... as an index into pose_names (an array to gather from: a name per character costs a Python step)
        self.pose_names: list[str] = [""]
        self._pose_index = {"": 0}
        self.ready_index = np.zeros(n, np.int64)
        self.ready_frames = np.zeros(n, np.int64)  # frames getting up takes
        self.last: list[Any] = [None] * n        # the patch use (candidate_data.Instance) it ends with
        self.joinable = np.full(n, -1, np.int64)  # the latest frame a spatial join onto last[c] could start
        self.met: list[set[int]] = [set() for _ in range(n)]   # whom each has fought (committed patches)
        # the duel each is in: its partner in its last two-character patch (-1: none) and how many patches in a
        # row it has fought that partner
        self.partner = np.full(n, -1, np.int64)
        self.streak = np.zeros(n, np.int64)
        # leaving play: when each may walk off (departures), when it was knocked out for good, when it is gone
        self.departs = np.full(n, -1, np.int64)      # from this frame on it walks off once its fight is over
        self.eliminated = np.full(n, -1, np.int64)   # the frame its knockdown ends (it stays down)
        self.exit = np.full(n, -1, np.int64)         # its last frame in the scene (-1: to the end)
        self.grid = GridHash(grid_cell, n)
        self._readiness = readiness

    # --- reading ------------------------------------------------------------------
    def pose_at(self, c: int, t: int) -> np.ndarray:
        """``c``'s ground pose (x, z, heading) at frame ``t`` (its last one held)."""
        return self.root[c, min(t, self.length - 1)]

    def free_from(self, c: int, t: int) -> int:
        """The first frame from ``t`` on at which ``c`` is free."""
        return max(t, int(self.busy_until[c]))

    def nearby(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Characters whose future box may overlap [lo, hi] (x, z), sorted."""
        return self.grid.query_array(lo, hi)

    # --- writing ------------------------------------------------------------------
    def set_pose(self, c: int, pose: str) -> None:
        """``c``'s future ends in standard pose ``pose``."""
        ready = self._readiness(pose)
        self.pose[c] = pose
        self.walkable[c] = ready.walkable
        self.movable[c] = ready.movable
        self.ready_pose[c] = ready.pose
        index = self._pose_index.get(ready.pose)
        if index is None:
            index = self._pose_index[ready.pose] = len(self.pose_names)
            self.pose_names.append(ready.pose)
        self.ready_index[c] = index
        self.ready_frames[c] = ready.frames

    def hold(self, c: int, t: int, pose3: np.ndarray, pose: str, torso: np.ndarray) -> None:
        """Character ``c`` appears at ``t`` standing at ``pose3`` (standard pose ``pose``, torso points (2, 3))."""
        self.enter[c] = t
        self.set_pose(c, pose)
        self.root[c, t:] = pose3
        self.torso[c, t:] = torso
        self.disc[c, t:] = torso_discs(torso)
        self.busy_until[c] = t
        self.register(c, t)

    def write(self, c: int, first: int, end: int, root: np.ndarray, torso: np.ndarray, disc: np.ndarray) -> None:
        """``c``'s timeline from ``first`` to ``end``, then its last pose held to the end of the arrays."""
        self.root[c, first:end + 1] = root
        self.torso[c, first:end + 1] = torso
        self.disc[c, first:end + 1] = disc
        self.root[c, end + 1:] = root[-1]
        self.torso[c, end + 1:] = torso[-1]
        self.disc[c, end + 1:] = disc[-1]

    def lead_in(self, c: int, first: int, launch: int, end: int, patch_root: np.ndarray, patch_torso: np.ndarray,
                patch_disc: np.ndarray, walk: tuple | None = None) -> NewTimeline:
        """``c``'s future from ``first`` to ``end`` playing a patch (placed, per frame) from ``launch`` on.

        Before the launch it plays ``walk`` (root, torso, _) from ``first`` and
        stands at its end, or without one stands where it is at ``first``.
        """
        n = end - first + 1
        before = launch - first
        root = np.empty((n, 3))
        torso = np.empty((n, 2, 3), np.float32)
        if walk is not None:
            walk_root, walk_torso, _ = walk
            k = walk_root.shape[0]
            root[:k] = walk_root
            torso[:k] = walk_torso
            root[k:before] = walk_root[-1]
            torso[k:before] = walk_torso[-1]
        else:
            root[:before] = self.root[c, first]
            torso[:before] = self.torso[c, first]
        root[before:] = patch_root
        torso[before:] = patch_torso
        disc = np.empty((n, 3), np.float32)
        disc[before:] = patch_disc
        # the scene writer blends a pose jump onto the patch's first frame away over the frames after it
        # (usd.scene_io's junction blend): the future has it too, so what is tested is what plays
        if before:
            prev_root, prev_torso = root[before - 1], torso[before - 1]
        elif first > 0 and not math.isnan(self.root[c, first - 1, 0]):
            prev_root, prev_torso = self.root[c, first - 1], self.torso[c, first - 1]
        else:
            prev_root = None
        if prev_root is not None:
            fade = _fade(min(BLEND_FRAMES, n - before))
            m = fade.size
            jump = prev_root - root[before]
            jump[2] = wrap_angle(jump[2])
            root[before:before + m] += fade[:, None] * jump
            root[before:before + m, 2] = wrap_angle(root[before:before + m, 2])
            torso[before:before + m] += (fade[:, None, None] * (prev_torso - torso[before])).astype(np.float32)
            # the discs of the frames before the launch and of the blended ones, in one go (one per frame)
            disc[:before + m] = torso_discs(torso[:before + m])
        return NewTimeline(first, torso, disc, root)

    def add_segments(self, c: int, first: int, units: Sequence[UnitPlacement], placements: Sequence,
                     patch: str | None = None) -> None:
        """Append ``units`` (name, frame offset, _, count) played from frame ``first``, placed at ``placements``."""
        segs = self.segments[c]
        for (unit, offset, _local, count), (x, z, yaw) in zip(units, placements, strict=True):
            segs.append(Segment(unit, first + offset, float(x), float(z), float(yaw), 0, count, patch))

    def cut_segments(self, c: int, frame: int, tracks: dict[str, UnitTrack]) -> None:
        """Drop ``c``'s segments from ``frame`` on (one that runs over ``frame`` is shortened to end before it)."""
        kept = []
        for s in self.segments[c]:
            if s.start >= frame:
                continue
            full = s.count if s.count is not None else tracks[s.unit].frames - s.first
            if s.start + full > frame:
                s = Segment(s.unit, s.start, s.x, s.z, s.yaw, s.first, max(1, frame - s.start), s.patch)
            kept.append(s)
        self.segments[c][:] = kept

    def occupy(self, c: int, t: int, motion: SoloMotion) -> int:
        """Commit a solo motion of ``c`` from frame ``t`` (clipped to the arrays); its last frame."""
        end = min(self.length - 1, t + motion.root.shape[0] - 1)
        n = end - t + 1
        self.write(c, t, end, motion.root[:n], motion.torso[:n], motion.disc[:n])
        self.add_segments(c, t, motion.segments, [placed for _, _, placed, _ in motion.segments])
        self.busy_until[c] = end
        self.set_pose(c, motion.pose)
        self.last[c] = None
        self.joinable[c] = -1
        self.register(c, t)
        return end

    def register(self, c: int, t: int) -> None:
        """Grid-register ``c`` by the box of its future from ``t`` (after busy_until it holds one pose)."""
        hi = min(self.length, max(int(self.busy_until[c]), t) + 1)
        xz = self.root[c, t:hi, :2]
        # fmin / fmax skip NaN as nanmin / nanmax do, without their copies
        lo_xy = np.fmin.reduce(xz, axis=0) if xz.size else np.array([np.nan, np.nan])
        if np.isnan(lo_xy[0]):
            self.grid.remove(c)
            return
        hi_xy = np.fmax.reduce(xz, axis=0)
        self.grid.update(c, lo_xy - GRID_MARGIN, hi_xy + GRID_MARGIN)

    # --- collision queries -----------------------------------------------------------
    def collides(self, new: dict[int, NewTimeline], end: int, bounds: np.ndarray) -> bool:
        """Do the new timelines (each from its ``first`` frame to ``end``, then held) touch anyone else's?

        ``bounds`` (k, 2) are ground points whose box (grown a little) finds
        the others to test. Frames before a timeline's ``first`` are unchanged
        and were checked when they were committed.
        """
        chars = list(new)
        lo = min(tl.first for tl in new.values())
        others = self.grid.query_array(np.minimum.reduce(bounds) - QUERY_MARGIN,
                                       np.maximum.reduce(bounds) + QUERY_MARGIN)
        if others.size:
            mask = others != chars[0]
            for c in chars[1:]:
                mask &= others != c
            others = others[mask]
        if not others.size:
            return False
        # others that still move after ``end`` are checked against our held end pose, until they too hold
        hi = min(self.length, max(end, int(np.maximum.reduce(self.busy_until[others]))) + 2)
        body = self.body
        mine_torso = {c: tl.torso if body is None else body.torsos(tl.torso, c) for c, tl in new.items()}
        if body is None:
            theirs_disc = self.disc[others, lo:hi].transpose(1, 0, 2)                   # (T, m, 3)
            gap: np.ndarray | float = REACH
        else:
            theirs_disc = torso_discs(body.torsos(self.torso[others, lo:hi], others)).transpose(1, 0, 2)
            gap = (body.radius(chars)[:, None] + body.radius(others)[None, :] + COLLISION_MARGIN)[None]
        mine_disc = np.full((hi - lo, len(chars), 3), np.nan, np.float32)
        for k, (c, tl) in enumerate(new.items()):
            disc = tl.disc if body is None else torso_discs(mine_torso[c])
            mine_disc[tl.first - lo: end - lo + 1, k] = disc
            mine_disc[end - lo + 1:, k] = disc[-1]
        dx = mine_disc[:, :, None, 0] - theirs_disc[:, None, :, 0]
        dz = mine_disc[:, :, None, 1] - theirs_disc[:, None, :, 1]
        reach = mine_disc[:, :, None, 2] + theirs_disc[:, None, :, 2] + gap
        frame, mine_k, other_k = (dx * dx + dz * dz < reach * reach).nonzero()
        if not frame.size:
            return False
        mine = np.empty((frame.size, 2, 3), np.float32)
        for k, (c, tl) in enumerate(new.items()):
            sel = mine_k == k
            if np.count_nonzero(sel):
                f = frame[sel] + lo - tl.first
                mine[sel] = mine_torso[c][np.minimum(f, tl.torso.shape[0] - 1)]
        theirs = self.torso[others[other_k], frame + lo]
        if body is not None:
            theirs = body.torsos(theirs, others[other_k])
        dist = segment_distance(mine[:, 0], mine[:, 1], theirs[:, 0], theirs[:, 1])
        limit = gap if body is None else gap[0, mine_k, other_k]
        return bool(np.any(dist < limit))

    def in_play(self, c: np.ndarray | int) -> np.ndarray | bool:
        """Is ``c`` (or each of an array) entered and neither eliminated nor gone?"""
        # both below 0: their bitwise "and" is (the sign bits)
        return (self.enter[c] >= 0) & ((self.eliminated[c] & self.exit[c]) < 0)

    def leave(self, c: int, last: int, now: int) -> None:
        """``c`` leaves the scene after frame ``last`` (decided at ``now``): from then on it is nowhere."""
        self.exit[c] = last
        self.root[c, last + 1:] = np.nan
        self.torso[c, last + 1:] = np.nan
        self.disc[c, last + 1:] = np.nan
        self.busy_until[c] = self.length - 1
        self.movable[c] = self.walkable[c] = False
        self.joinable[c] = -1
        self.register(c, min(now, last))

    def knock_out(self, c: int, down: int) -> None:
        """``c`` stays down from frame ``down`` on (its knockdown's end): nobody brings it anywhere again."""
        self.eliminated[c] = down
        self.movable[c] = self.walkable[c] = False
        self.joinable[c] = -1
        self.busy_until[c] = self.length - 1

    def touches_anyone(self, c: int, first: int, torso: np.ndarray,
                       replaced: dict[int, tuple[int, np.ndarray]] | None = None) -> bool:
        """Does ``c``'s torso (n, 2, 3) from frame ``first`` touch anyone else's over those frames?

        Every character is tested (the grid only knows futures from the time
        each was registered, so it cannot answer for frames already decided);
        ``replaced`` holds torsos (from a frame on) that stand in for the
        committed ones (motions added after the fact).
        """
        n = torso.shape[0]
        others = np.nonzero(self.enter >= 0)[0]
        others = others[others != c]
        if not others.size or n <= 0:
            return False
        theirs = self.torso[others, first:first + n].copy()                   # (m, n, 2, 3)
        for k, o in enumerate(others.tolist()):
            if replaced and o in replaced:
                start, q = replaced[o]
                lo, hi = max(first, start), min(first + n, start + q.shape[0])
                if lo < hi:
                    theirs[k, lo - first:hi - first] = q[lo - start:hi - start]
        theirs = theirs.transpose(1, 0, 2, 3)                                  # (n, m, 2, 3)
        mine = torso[:, None].astype(np.float32)
        if self.body is None:
            return any_contact(mine, torso_discs(mine), theirs, torso_discs(theirs))
        b = self.body
        mine, theirs = b.torsos(mine, [c], axis=1), b.torsos(theirs, others, axis=1)
        return any_contact(mine, torso_discs(mine), theirs, torso_discs(theirs), b.radius([c]), b.radius(others))

    def pair_touches_before(self, new: dict[int, NewTimeline], launch: int) -> bool:
        """Do any two characters of ``new`` touch each other before ``launch`` (while walking over or waiting)?

        From ``launch`` on they play their patch, which was checked when it was made.
        """
        lo = min(tl.first for tl in new.values())
        if launch <= lo:
            return False
        parts = [self._until(c, tl, lo, launch) for c, tl in new.items()]
        if self.body is not None:
            b, chars = self.body, list(new)
            sized = [b.torsos(torso, [c], axis=1) for (torso, _), c in zip(parts, chars, strict=True)]
            parts = [(q, torso_discs(q), b.radius([c])) for q, c in zip(sized, chars, strict=True)]
            return any(any_contact(parts[i][0], parts[i][1], parts[j][0], parts[j][1], parts[i][2], parts[j][2])
                       for i in range(len(parts)) for j in range(i + 1, len(parts)))
        return any(any_contact(*parts[i], *parts[j]) for i in range(len(parts)) for j in range(i + 1, len(parts)))

    def partners_touch(self, new: dict[int, NewTimeline], end: int) -> bool:
        """Do any two characters of ``new`` touch each other up to ``end`` (their walks over, the junction blends
        into the patch and the patch itself, with the bodies' sizes)?

        A patch was made collision-free for the library skeleton's bodies;
        with characters of other sizes (:class:`BodyScales`) its partners are
        tested too. Without sizes: :meth:`pair_touches_before` the launch.
        """
        if self.body is None:
            return False
        return self.pair_touches_before(new, min(end + 1, self.length))

    def _until(self, c: int, tl: NewTimeline, lo: int, launch: int) -> tuple[np.ndarray, np.ndarray]:
        """``c``'s torso (k, 1, 2, 3) and discs (k, 1, 3) over ``lo``..``launch``-1 with ``tl`` in place."""
        torso = self.torso[c, lo:launch].copy()
        disc = self.disc[c, lo:launch].copy()
        if tl.first < launch:
            torso[tl.first - lo:] = tl.torso[: launch - tl.first]
            disc[tl.first - lo:] = tl.disc[: launch - tl.first]
        return torso[:, None], disc[:, None]
