"""The playback's data: unit runs, pieces, units timelines, character playbacks and plans, and the placing of
timeline frames on the ground (:mod:`usdinteract.compose.playback` plans them; writers store them).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..motion.quat import qmul, qrotate
from ..motion.skeleton import Skeleton

JUMP_LEAD = 0.5   # frames before a piece's first frame that the clip times jump to it (see CharacterPlayback.clip_times)


@dataclass
class UnitRun:
    """A run of normalized local joint arrays in a units timeline, from timeline frame ``offset`` on.

    ``blend`` marks a run the planner made (a junction blend, or with
    ``feet`` a stretch re-solved to keep planted feet fixed) rather than a
    library unit's motion. ``plants`` (n, S) are the source's foot plants at
    each frame (:func:`usdinteract.motion.plants.plant_mask`, sides in
    :func:`~usdinteract.motion.plants.foot_sides` order); ``source`` (n,) the
    timeline frames whose unit pose a planner run is made over (None: its own).
    """

    name: str
    rotations: np.ndarray     # (n, J, 4)
    translations: np.ndarray  # (n, J, 3)
    offset: int = 0
    blend: bool = False
    plants: np.ndarray | None = None
    source: np.ndarray | None = None
    feet: bool = False

    @property
    def num_frames(self) -> int:
        return int(self.rotations.shape[0])


@dataclass
class PlaybackPiece:
    """Scene frames ``start``..``until`` play timeline frames ``frame``..``frame+count-1`` (then hold the last).

    The piece is placed on the ground by a turn of ``yaw`` (radians about +Y)
    then ``translation`` (3,), applied to the root joints.
    """

    start: int
    frame: int
    count: int
    until: int
    yaw: float
    translation: np.ndarray


def _address(a: np.ndarray) -> int:
    return a.__array_interface__["data"][0]


def _rows_of_one(runs: Sequence[UnitRun], name: str) -> np.ndarray | None:
    """The runs' arrays ``name`` as one read-only view when they are consecutive rows of one C-contiguous
    array, in order; None otherwise."""
    if not runs:
        return None
    arrays = [getattr(r, name) for r in runs]
    base = arrays[0].base
    if not isinstance(base, np.ndarray) or base.ndim != arrays[0].ndim or not base.flags.c_contiguous:
        return None
    row = base.strides[0] if base.ndim else 0
    at = _address(arrays[0])
    first, rest = divmod(at - _address(base), row) if row else (0, 1)
    if rest or first < 0:
        return None
    n = 0
    for a in arrays:
        if (a.base is not base or _address(a) != at or a.dtype != base.dtype or a.shape[1:] != base.shape[1:]
                or not a.flags.c_contiguous):
            return None
        at += a.shape[0] * row
        n += a.shape[0]
    view = base[first:first + n]
    view.flags.writeable = False
    return view


@dataclass
class UnitsTimeline:
    """The runs of one skeleton topology, concatenated along time (a writer stores it once).

    ``skeleton`` (the first used unit's) is the bind pose of the body that
    plays it.
    """

    skeleton: Skeleton
    runs: list[UnitRun] = field(default_factory=list)
    by_name: dict[str, UnitRun] = field(default_factory=dict)
    length: int = 0

    def add(self, run: UnitRun) -> UnitRun:
        """Append ``run`` at the end of the timeline (sets its ``offset``)."""
        run.offset = self.length
        self.length += run.num_frames
        self.runs.append(run)
        self.by_name[run.name] = run
        return run

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """The whole timeline: (rotations (L, J, 4), translations (L, J, 3)).

        When the runs are consecutive rows of one array each (a planted timeline:
        :func:`usdinteract.compose.planted_runs.plant_characters` stores its runs so), read-only views of those
        rows; otherwise the runs concatenated (the same values either way).
        """
        rot, tr = _rows_of_one(self.runs, "rotations"), _rows_of_one(self.runs, "translations")
        if rot is not None and tr is not None:
            return rot, tr
        return (np.concatenate([r.rotations for r in self.runs]),
                np.concatenate([r.translations for r in self.runs]))

    def store_runs(self, rows: tuple[np.ndarray, np.ndarray], end: int) -> bool:
        """Lay the runs out as consecutive rows of ``rows`` (rotations (N, J, 4), translations (N, J, 3)) ending
        just before row ``end``, so :meth:`arrays` is a view of them: runs already in ``rows`` must be at their
        place (:func:`usdinteract.compose.planted_runs.plant_characters` writes its runs there), the others are
        copied in and their arrays become views of their rows. False (nothing changed) when they do not fit."""
        start = end - self.length
        if start < 0 or end > min(len(rows[0]), len(rows[1])):
            return False
        moves = []
        for r in self.runs:
            at = slice(start + r.offset, start + r.offset + r.num_frames)
            for name, store in zip(("rotations", "translations"), rows, strict=True):
                own, view = getattr(r, name), store[at]
                if np.may_share_memory(own, store):
                    if own.shape != view.shape or _address(own) != _address(view) or own.strides != view.strides:
                        return False
                else:
                    moves.append((r, name, view))
        for r, name, view in moves:
            view[...] = getattr(r, name)
            setattr(r, name, view)
        return True

    def source_frames(self) -> np.ndarray:
        """Per timeline frame (L,), the timeline frame of the unit pose it is made over (its own for units)."""
        return np.concatenate([r.source if r.source is not None else r.offset + np.arange(r.num_frames)
                               for r in self.runs]).astype(np.int64)

    def plant_flags(self) -> np.ndarray:
        """Per timeline frame, the source's foot plants (L, S) bool."""
        return np.concatenate([r.plants for r in self.runs])

    def drop_unused(self, characters: Sequence[CharacterPlayback]) -> None:
        """Remove planner runs no piece of ``characters`` (the ones playing this timeline) shows; pieces follow."""
        pieces = [p for c in characters for p in c.pieces]
        frame = np.fromiter((p.frame for p in pieces), dtype=np.int64, count=len(pieces))
        count = np.fromiter((p.count for p in pieces), dtype=np.int64, count=len(pieces))
        shown = np.zeros(self.length + 1, dtype=np.int64)
        np.add.at(shown, frame, 1)
        np.add.at(shown, frame + count, -1)
        used = np.cumsum(shown)[:-1] > 0
        starts = np.array([r.offset for r in self.runs], dtype=np.int64)
        sizes = np.array([r.num_frames for r in self.runs], dtype=np.int64)
        # a run is shown when any of its frames is: the shown frames counted per run at once
        upto = np.concatenate([[0], np.cumsum(used, dtype=np.int64)])
        hits = upto[starts + sizes] - upto[starts]
        blend = np.fromiter((r.blend for r in self.runs), dtype=bool, count=len(self.runs))
        kept = ~blend | (hits > 0)
        if kept.all():
            return
        keep = [r for r, k in zip(self.runs, kept.tolist(), strict=True) if k]
        # each kept run's shift to its new offset (a dropped run's is never looked up: nothing shows it or is
        # made over it)
        new_start = np.cumsum(np.where(kept, sizes, 0)) - np.where(kept, sizes, 0)
        shift = new_start - starts

        def moved(frames: np.ndarray) -> np.ndarray:
            run = np.searchsorted(starts, frames, side="right") - 1
            if not kept[run].all():
                raise KeyError("a frame of a dropped run is still referenced")
            return shift[run]

        for p, d in zip(pieces, moved(frame).tolist(), strict=True):
            p.frame += d
        self.runs, self.by_name, self.length = [], {}, 0
        for r in keep:
            if r.source is not None:
                r.source = r.source + moved(r.source)
            self.add(r)


@dataclass
class CharacterPlayback:
    """One character's playback: pieces of timeline ``timeline`` covering every scene frame.

    ``key`` is the identifier the planner was given for the character (a
    writer's prim name; blend runs are named after it). The ``segment_*``
    lists describe the segments kept (in time order): unit, first and last
    scene frame shown, patch ("" for none). ``jumps`` holds each junction's
    pose jump (m) before blending, ``jumps_blended`` after. ``scale``: the
    character's size (its stride, ``SceneCharacter.stride``); its pieces and
    runs are at the library's size in a space ``scale`` times smaller than
    the scene's, and a writer scales the character up by it as a whole.
    """

    name: str
    key: str
    timeline: int
    pieces: list[PlaybackPiece] = field(default_factory=list)
    segment_units: list[str] = field(default_factory=list)
    segment_starts: list[int] = field(default_factory=list)
    segment_ends: list[int] = field(default_factory=list)
    segment_patches: list[str] = field(default_factory=list)
    jumps: list[float] = field(default_factory=list)
    jumps_blended: list[float] = field(default_factory=list)
    scale: float = 1.0   # the body's size over the library's: pieces are placed in its own space (the scene's / scale)

    def frame_map(self, frames: int) -> tuple[np.ndarray, np.ndarray]:
        """Timeline frame and piece index shown at each of scene frames 0..frames-1 (holds included)."""
        pieces = self.pieces
        n = len(pieces)
        start = np.fromiter((p.start for p in pieces), dtype=np.int64, count=n)
        until = np.fromiter((p.until for p in pieces), dtype=np.int64, count=n)
        first = int(start[0])
        if (0 <= first and until[-1] == frames - 1 and np.array_equal(start[1:], until[:-1] + 1)
                and bool(np.all(until >= start - 1))):
            # pieces tiling the scene from their first frame on, in order (what the planner makes): every
            # piece's frames in one pass; before the first piece, its first frame held
            frame = np.fromiter((p.frame for p in pieces), dtype=np.int64, count=n)
            count = np.fromiter((p.count for p in pieces), dtype=np.int64, count=n)
            which = np.repeat(np.arange(n, dtype=np.int64), until - start + 1)
            idx = frame[which] + np.minimum(np.arange(first, frames, dtype=np.int64) - start[which], count[which] - 1)
            if first == 0:
                return idx, which
            return (np.concatenate([np.full(first, frame[0], dtype=np.int64), idx]),
                    np.concatenate([np.zeros(first, dtype=np.int64), which]))
        return self._frame_map_loop(frames)

    def _frame_map_loop(self, frames: int) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`frame_map` piece by piece (any pieces: a later one overrides an earlier one's frames)."""
        pieces = self.pieces
        idx = np.empty(frames, dtype=np.int64)
        which = np.empty(frames, dtype=np.int64)
        idx[: pieces[0].start] = pieces[0].frame
        which[: pieces[0].start] = 0
        for i, p in enumerate(pieces):
            t = np.arange(p.start, p.until + 1)
            idx[p.start:p.until + 1] = p.frame + np.minimum(t - p.start, p.count - 1)
            which[p.start:p.until + 1] = i
        return idx, which

    def clip_times(self) -> np.ndarray:
        """(K, 2) (scene frame, timeline frame) keys: linear while playing, flat while holding, jumps at changes.

        Read with linear interpolation, they give the frame map's timeline
        frame at every scene frame; a unit change is a jump (two keys at one
        time: the held pose as left limit, then the next piece's first frame),
        so sub-frame times never pass through other runs of the timeline. The
        jump sits half a frame before the piece's first frame, which is held
        from there: at a jump exactly on a frame Blender's USD importer shows
        the left limit's pose (a one-frame pop of a planted foot, 2.7 cm).
        """
        out: list[tuple[float, float]] = []
        first = self.pieces[0]
        if first.start > 0:
            out.append((0.0, float(first.frame)))
        last = None
        for p in self.pieces:
            if last is not None:
                at = p.start - JUMP_LEAD        # the piece before owns frames up to p.start - 1 at most
                out.append((at, float(last)))          # left limit: the held pose up to the jump
                out.append((at, float(p.frame)))
            out.append((float(p.start), float(p.frame)))
            end = p.start + p.count - 1
            last = p.frame + p.count - 1
            if p.count > 1:
                out.append((float(end), float(last)))
            if p.until > end:
                out.append((float(p.until), float(last)))
        return np.array(out, dtype=np.float64)

    def placement_keys(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Held ground placement: (scene frames (K,), yaw unwrapped in degrees (K,), translations (K, 3)).

        Each run of pieces with one placement (a unit split by its blend run,
        or a composer that keeps placing at the same spot) is keyed at its
        first and last frame only; the first run starts at frame 0.
        """
        runs: list[list] = []
        for i, p in enumerate(self.pieces):
            if runs and runs[-1][2] == p.yaw and np.array_equal(runs[-1][3], p.translation):
                runs[-1][1] = p.until
            else:
                runs.append([0 if i == 0 else p.start, p.until, p.yaw, p.translation])
        times: list[float] = []
        yaws: list[float] = []
        offs: list[np.ndarray] = []
        for start, until, yaw, off in runs:
            for t in (start, until) if until > start else (start,):
                times.append(float(t))
                yaws.append(yaw)
                offs.append(off)
        return np.array(times), np.degrees(np.unwrap(np.array(yaws))), np.array(offs, dtype=np.float64)


@dataclass
class PlaybackPlan:
    """Every character's playback over scene frames 0..frames-1, and the timelines they play."""

    frames: int
    timelines: list[UnitsTimeline]
    characters: list[CharacterPlayback]

    @property
    def unit_count(self) -> int:
        """Library units stored in the timelines."""
        return sum(sum(not r.blend for r in t.runs) for t in self.timelines)

    @property
    def blend_count(self) -> int:
        """Junction blend runs stored in the timelines."""
        return sum(sum(r.blend and not r.feet for r in t.runs) for t in self.timelines)

    @property
    def feet_count(self) -> int:
        """Runs re-solved to keep planted feet fixed, stored in the timelines."""
        return sum(sum(r.feet for r in t.runs) for t in self.timelines)

    @property
    def feet_frames(self) -> int:
        """Frames of those runs."""
        return sum(r.num_frames for t in self.timelines for r in t.runs if r.feet)

    @property
    def segment_count(self) -> int:
        return sum(len(c.segment_units) for c in self.characters)

    def max_jump(self, blended: bool = False) -> float:
        """Largest junction pose jump (m) of any character, before (or after) blending; 0 without junctions."""
        return max((j for c in self.characters for j in (c.jumps_blended if blended else c.jumps)), default=0.0)


def skeleton_key(skeleton: Skeleton) -> tuple:
    """Units share a timeline (and a body) when their skeletons share a topology.

    Rest offsets may differ between the clips of one mocap set (each BVH file
    stores its own root offset and bone lengths): the joint translations are
    animated, so each unit still plays its own clip's offsets exactly; the
    timeline's bind pose (and body mesh) is the first used unit's skeleton.
    """
    return (tuple(skeleton.joint_names), tuple(int(p) for p in skeleton.parents))


def root_joints(skeleton: Skeleton) -> np.ndarray:
    """Indices of the joints without a parent: they carry a piece's ground placement."""
    return np.nonzero(np.asarray(skeleton.parents) < 0)[0]


def placed_frames(skeleton: Skeleton, rot_all: np.ndarray, tr_all: np.ndarray, idx: np.ndarray,
                   yaws: np.ndarray, offs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Timeline frames ``idx`` (F,) placed by turns ``yaws`` (F,) then ``offs`` (F, 3): local arrays, placement
    in the roots."""
    rot, tr = rot_all[idx], tr_all[idx]
    turn = _yaw_quats(yaws)
    for r in root_joints(skeleton):
        rot[:, r] = qmul(turn, rot[:, r])
        tr[:, r] = qrotate(turn, tr[:, r]) + offs
    return rot, tr


def _yaw_quats(yaws: np.ndarray) -> np.ndarray:
    """Quaternions (F, 4) of turns by ``yaws`` (F,) about +Y (as ``motion.clip.yaw_rotation``)."""
    half = 0.5 * np.asarray(yaws, dtype=np.float64)
    zero = np.zeros_like(half)
    return np.stack([zero, np.sin(half), zero, np.cos(half)], axis=-1)


def pieces_placed(pieces: list[PlaybackPiece], skeleton: Skeleton, rot_all: np.ndarray, tr_all: np.ndarray,
                  idx: np.ndarray, which: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Timeline frames ``idx`` (F,) placed by pieces ``which`` (F,): local arrays, placement in the roots."""
    return placed_frames(skeleton, rot_all, tr_all, idx, np.array([p.yaw for p in pieces])[which],
                          np.array([p.translation for p in pieces])[which])


def split_pieces(pieces: list[PlaybackPiece], a: int, b: int, new: list[PlaybackPiece]) -> list[PlaybackPiece]:
    """``pieces`` with scene frames ``a``..``b`` shown by the pieces ``new`` instead."""
    before, after = [], []
    for p in pieces:
        if p.start < a:
            before.append(p if p.until < a else
                          PlaybackPiece(p.start, p.frame, min(p.count, a - p.start), a - 1, p.yaw, p.translation))
        if p.until > b:
            k = b + 1 - p.start
            after.append(p if k <= 0 else PlaybackPiece(b + 1, p.frame + min(k, p.count - 1), max(1, p.count - k),
                                                        p.until, p.yaw, p.translation))
    return [*before, *new, *after]


def split_pieces_many(pieces: list[PlaybackPiece], ranges: Sequence[tuple[int, int, list[PlaybackPiece]]]
                      ) -> list[PlaybackPiece]:
    """:func:`split_pieces` of each (a, b, new) of ``ranges`` one after the other, in one pass when the ranges
    are in order and apart (each range's ``new`` within its frames): the pieces before a range are final then,
    so each split goes over the pieces after the one before only."""
    if any(r[0] <= q[1] for q, r in zip(ranges, ranges[1:], strict=False)) or any(
            p.start < a or p.until > b for a, b, new in ranges for p in new):
        for a, b, new in ranges:
            pieces = split_pieces(pieces, a, b, new)
        return pieces
    out: list[PlaybackPiece] = []
    for a, b, new in ranges:
        # the pieces left after the previous range: those before this one are final, then its new ones
        head = [p for p in pieces if p.start < a]
        pieces = split_pieces(pieces, a, b, [])
        out += pieces[:len(head)]
        out += new
        pieces = pieces[len(head):]
    return out + pieces


__all__ = ["CharacterPlayback", "PlaybackPiece", "PlaybackPlan", "UnitRun", "UnitsTimeline", "pieces_placed",
           "placed_frames", "root_joints", "skeleton_key", "split_pieces", "split_pieces_many"]
