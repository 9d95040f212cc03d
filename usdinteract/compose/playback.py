"""Scene playback: which frames of which unit each character shows, junction blends, and baking.

A composed :class:`~usdinteract.compose.scene.Scene` lists, per character,
placed unit segments. :func:`plan_playback` turns that into what a writer or
a renderer plays, without USD:

- each used unit's motion, normalized (placed at the origin facing +Z), is
  stored once in the :class:`UnitsTimeline` of its skeleton topology (all
  runs concatenated along time);
- each character becomes a :class:`CharacterPlayback`: a list of
  :class:`PlaybackPiece` (scene frames ``start``..``until`` play timeline
  frames ``frame``..``frame+count-1``, then hold the last one), each placed
  rigidly on the ground by (yaw, translation) applied to the root joints;
- a junction whose pose jump (largest joint world displacement) exceeds the
  tolerance gets a blend run appended to the same timeline: the next unit's
  first frames plus an offset to the previous pose decaying by smoothstep
  (:func:`usdinteract.actions.blend.offset_crossfade`, the crossfade
  :func:`~usdinteract.actions.blend.blend_clips` uses too).

:func:`bake_character` / :func:`bake_scene` give the fully baked local
motion (placement folded into the roots) that the pieces describe.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from ..actions.blend import smoothstep
from ..actions.library import MotionLibrary
from ..errors import UsdInteractError
from ..ground import turn_and_move
from ..motion.clip import yaw_rotation
from ..motion.fk import forward_kinematics
from ..motion.ik import drop_for_targets, leg_chains, leg_reach, limb_kinematics, place_feet, smooth_drop
from ..motion.plants import CONTACT_HEIGHT, SKATE_SPEED, contact_points, foot_sides, plant_mask
from ..motion.quat import qmul, qrotate
from ..motion.skeleton import Skeleton
from ..patches.bake import place_clip
from .footplants import MERGE_GAP, TOLERANCE, planted_targets
from .scene import Scene, SceneCharacter
from .strikes import release_strikes, strike_key_frames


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
        """The whole timeline: (rotations (L, J, 4), translations (L, J, 3))."""
        return (np.concatenate([r.rotations for r in self.runs]),
                np.concatenate([r.translations for r in self.runs]))

    def source_frames(self) -> np.ndarray:
        """Per timeline frame (L,), the timeline frame of the unit pose it is made over (its own for units)."""
        return np.concatenate([r.source if r.source is not None else r.offset + np.arange(r.num_frames)
                               for r in self.runs]).astype(np.int64)

    def plant_flags(self) -> np.ndarray:
        """Per timeline frame, the source's foot plants (L, S) bool."""
        return np.concatenate([r.plants for r in self.runs])

    def drop_unused(self, characters: Sequence[CharacterPlayback]) -> None:
        """Remove planner runs no piece of ``characters`` (the ones playing this timeline) shows; pieces follow."""
        shown = np.zeros(self.length + 1, dtype=np.int64)
        for c in characters:
            for p in c.pieces:
                shown[p.frame] += 1
                shown[p.frame + p.count] -= 1
        used = np.cumsum(shown)[:-1] > 0
        keep = [r for r in self.runs if not r.blend or used[r.offset:r.offset + r.num_frames].any()]
        if len(keep) == len(self.runs):
            return
        starts = np.array([r.offset for r in self.runs])
        shift = {}
        at = 0
        for r in keep:
            shift[r.offset] = at - r.offset
            at += r.num_frames
        for c in characters:
            for p in c.pieces:
                p.frame += shift[int(starts[np.searchsorted(starts, p.frame, side="right") - 1])]
        self.runs, self.by_name, self.length = [], {}, 0
        for r in keep:
            if r.source is not None:
                r.source = r.source + np.array([shift[int(starts[i])] for i in
                                                np.searchsorted(starts, r.source, side="right") - 1])
            self.add(r)


@dataclass
class CharacterPlayback:
    """One character's playback: pieces of timeline ``timeline`` covering every scene frame.

    ``key`` is the identifier the planner was given for the character (a
    writer's prim name; blend runs are named after it). The ``segment_*``
    lists describe the segments kept (in time order): unit, first and last
    scene frame shown, patch ("" for none). ``jumps`` holds each junction's
    pose jump (m) before blending, ``jumps_blended`` after.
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

    def frame_map(self, frames: int) -> tuple[np.ndarray, np.ndarray]:
        """Timeline frame and piece index shown at each of scene frames 0..frames-1 (holds included)."""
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
        scene frame: the held pose as left limit, then the next piece), so
        sub-frame times never pass through other runs of the timeline.
        """
        out: list[tuple[float, float]] = []
        first = self.pieces[0]
        if first.start > 0:
            out.append((0.0, float(first.frame)))
        last = None
        for p in self.pieces:
            if last is not None:
                out.append((float(p.start), float(last)))  # left limit: the held pose up to the jump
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


@dataclass
class _BlendAsk:
    """A junction to blend: ``m`` frames of what a segment shows (``count`` frames of ``run`` from ``first``,
    then its last one held) plus the offset to the previous local pose ``prev`` decaying to zero; the blend
    run becomes the timeline frames of ``plan.pieces[piece]``."""

    plan: CharacterPlayback
    piece: int
    jump: int
    run: UnitRun
    first: int
    count: int
    m: int
    prev: tuple[np.ndarray, np.ndarray]
    prev_place: tuple[float, np.ndarray]
    place: tuple[float, np.ndarray]
    name: str
    prev_frame: tuple[str, int]     # (unit, frame) of the previous pose, for the jump left after blending


def _add_blends(tl: UnitsTimeline, asks: list[_BlendAsk], world: dict[str, np.ndarray]) -> None:
    """Append the blend runs of ``asks`` (junctions of characters playing ``tl``, in order) to ``tl``, all at once.

    Each previous pose is re-expressed in its segment's normalized frame first
    (only root joints carry the placement), so the offset is a pure pose delta
    (:func:`usdinteract.actions.blend.offset_crossfade`, over every blend's
    frames together). A segment shorter than the blend (a unit cut to a few
    frames, then held) still gets the whole blend: the offset decays over the
    held frames too. Sets each blend's piece's timeline frame and the
    junction's jump left after blending.
    """
    if not asks:
        return
    sk = tl.skeleton
    rot_all, tr_all = tl.arrays()
    flags = tl.plant_flags()
    pq = np.stack([a.prev[0] for a in asks])
    pt = np.stack([a.prev[1] for a in asks])
    p_yaw = np.array([a.prev_place[0] for a in asks])
    yaw = np.array([a.place[0] for a in asks])
    p_off = np.array([a.prev_place[1] for a in asks], dtype=np.float64)
    off = np.array([a.place[1] for a in asks], dtype=np.float64)
    ry_rel, ry_inv, ry_prev = yaw_rotation(p_yaw - yaw), yaw_rotation(-yaw), yaw_rotation(p_yaw)
    for r in root_joints(sk):
        pq[:, r] = (ry_rel * Rotation.from_quat(pq[:, r])).as_quat()
        pt[:, r] = ry_inv.apply(ry_prev.apply(pt[:, r]) + p_off - off)
    m = np.array([a.m for a in asks])
    ask = np.repeat(np.arange(len(asks)), m)
    pos = np.arange(int(m.sum())) - np.repeat(np.cumsum(m) - m, m)
    src = (np.array([a.run.offset + a.first for a in asks])[ask]
           + np.minimum(pos, np.array([a.count for a in asks])[ask] - 1))
    # Weight just below 1 on the first frame: the previous pose is not repeated.
    fade = 1.0 - smoothstep((pos + 1.0) / (m[ask] + 1.0))
    first = src[pos == 0]
    delta = (Rotation.from_quat(pq.reshape(-1, 4)) * Rotation.from_quat(rot_all[first].reshape(-1, 4)).inv()
             ).as_rotvec().reshape(pt.shape)
    dt = pt - tr_all[first]
    turn = Rotation.from_rotvec((fade[:, None, None] * delta[ask]).reshape(-1, 3))
    rot = (turn * Rotation.from_quat(rot_all[src].reshape(-1, 4))).as_quat().reshape(len(src), *rot_all.shape[1:])
    tr = tr_all[src] + fade[:, None, None] * dt[ask]
    bounds = np.append(np.cumsum(m) - m, len(src))
    for k, a in enumerate(asks):
        fr = slice(bounds[k], bounds[k + 1])
        # copies: a blend no character shows once feet are planted is dropped, and frees its frames
        run = tl.add(UnitRun(a.name, rot[fr].copy(), tr[fr].copy(), blend=True, plants=flags[src[fr]],
                             source=src[fr]))
        a.plan.pieces[a.piece].frame = run.offset
    # the jump left after blending: every blend's first frame in one FK pass
    _, bw = forward_kinematics(sk, rot[bounds[:-1]], tr[bounds[:-1]])
    p_world = turn_and_move(np.stack([world[u][f] for u, f in (a.prev_frame for a in asks)]), p_yaw[:, None],
                            p_off[:, None])
    left = np.linalg.norm(turn_and_move(bw, yaw[:, None], off[:, None]) - p_world, axis=-1).max(axis=-1)
    for a, j in zip(asks, left.tolist(), strict=True):
        a.plan.jumps_blended[a.jump] = j


def plan_playback(scene: Scene, library: MotionLibrary, blend_frames: int = 6, tolerance: float = 0.01, *,
                  keys: Sequence[str] | None = None, plant_feet: bool = True) -> PlaybackPlan:
    """The playback of every character of ``scene``, from ``library``'s units.

    Junctions whose pose jump exceeds ``tolerance`` (m) get a blend run of up
    to ``blend_frames`` frames (0: never blend). With ``plant_feet`` a foot
    planted in the source stays fixed in the world through blends and
    placement changes (:mod:`usdinteract.compose.footplants`): the frames
    whose legs that re-solves become runs of their own (``feet``) and the
    blend runs no longer shown are dropped. ``keys`` (default the
    character names) name each character's blend runs. Raises
    :class:`UsdInteractError` on units missing from the library, duplicate
    character names, mixed skeletons in one character and segments outside
    their unit or the scene.
    """
    used = sorted({sg.unit for c in scene.characters for sg in c.segments})
    timelines: list[UnitsTimeline] = []
    timeline_of_key: dict[tuple, int] = {}
    unit_timeline: dict[str, int] = {}
    ground: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    world: dict[str, np.ndarray] = {}
    for name in used:
        try:
            u = library.unit(name)
        except KeyError:
            raise UsdInteractError(f"scene uses unit {name!r}, not in library {library.name!r}") from None
        clip = place_clip(library.unit_motion(u), 0.0, 0.0, 0.0)
        key = skeleton_key(clip.skeleton)
        if key not in timeline_of_key:
            timeline_of_key[key] = len(timelines)
            timelines.append(UnitsTimeline(clip.skeleton))
        unit_timeline[name] = timeline_of_key[key]
        plants = plant_mask(clip.positions, clip.fps, foot_sides(timelines[unit_timeline[name]].skeleton))
        timelines[unit_timeline[name]].add(UnitRun(name, clip.rotations, clip.translations, plants=plants))
        ground[name] = (clip.root_positions(), clip.headings())
        world[name] = clip.positions

    keys = [c.name for c in scene.characters] if keys is None else list(keys)
    if len(keys) != len(scene.characters):
        raise UsdInteractError(f"{len(keys)} keys for {len(scene.characters)} characters")
    if len(set(c.name for c in scene.characters)) != len(scene.characters):
        raise UsdInteractError("scene character names must be unique")
    frames = int(scene.frames)
    asks: list[_BlendAsk] = []
    rows = [_segment_rows(ch, frames, timelines, unit_timeline) for ch in scene.characters]
    places, jumps = _placements_and_jumps(rows, timelines, ground, world)
    chars = [_plan_character(ch, key, ti, timelines[ti], r, p, j, blend_frames, tolerance, asks)
             for ch, key, (ti, r), p, j in zip(scene.characters, keys, rows, places, jumps, strict=True)]
    for ti, tl in enumerate(timelines):
        _add_blends(tl, [a for a in asks if a.plan.timeline == ti], world)
    if plant_feet:
        for ti, tl in enumerate(timelines):
            mine = [c for c in chars if c.timeline == ti]
            shown = (tl.arrays(), tl.source_frames(), tl.plant_flags())
            # kicks strike where their patch put them (compose.strikes)
            strikes = strike_key_frames(tl.runs, tl.skeleton, library, sorted(leg_chains(tl.skeleton)))
            _plant_characters(mine, tl, frames, float(scene.fps), *shown, strikes=strikes)
            tl.drop_unused(mine)
    return PlaybackPlan(frames, timelines, chars)


def _placed_frames(skeleton: Skeleton, rot_all: np.ndarray, tr_all: np.ndarray, idx: np.ndarray,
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


def _frames_baked(pieces: list[PlaybackPiece], skeleton: Skeleton, rot_all: np.ndarray, tr_all: np.ndarray,
                  idx: np.ndarray, which: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Timeline frames ``idx`` (F,) placed by pieces ``which`` (F,): local arrays, placement in the roots."""
    return _placed_frames(skeleton, rot_all, tr_all, idx, np.array([p.yaw for p in pieces])[which],
                          np.array([p.translation for p in pieces])[which])


def _split_pieces(pieces: list[PlaybackPiece], a: int, b: int, new: list[PlaybackPiece]) -> list[PlaybackPiece]:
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


HIPS_RATE = 0.01  # m a frame the hips may go down or up to let a leg reach a planted foot
PLANT_CHUNK = 8_192  # frames whose legs are re-solved at once: the IK's temporaries stay tens of MB
PLANT_GROUP = 32_768  # scene frames (characters x frames) planned at once: about 2 kB each while they are


def _row_ranges(mask: np.ndarray, gap: int = MERGE_GAP) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(row, first, last) of the runs of True in each row of ``mask`` (N, F), runs of a row this close merged."""
    n, f = mask.shape
    flat = np.concatenate([mask, np.zeros((n, 1), dtype=bool)], axis=1).ravel()
    d = np.diff(np.concatenate([[False], flat]).astype(np.int8))
    a, b = np.nonzero(d == 1)[0], np.nonzero(d == -1)[0] - 1
    row = a // (f + 1)
    new = np.concatenate([[True], (row[1:] != row[:-1]) | (a[1:] - b[:-1] > gap)])[:len(a)]
    ends = np.append(np.nonzero(new)[0][1:] - 1, len(b) - 1)[:int(new.sum())]
    row = row[new]
    return row, a[new] - row * (f + 1), b[ends] - row * (f + 1)


def _plant_characters(chars: list[CharacterPlayback], tl: UnitsTimeline, frames: int, fps: float,
                      arrays: tuple[np.ndarray, np.ndarray], source: np.ndarray, flags: np.ndarray,
                      strikes: np.ndarray | None = None) -> None:
    """Re-solve the legs of ``chars`` (all playing ``tl``) where junction blends and placement changes move a
    planted foot, many characters at once (``PLANT_GROUP`` scene frames of them; their legs re-solved
    ``PLANT_CHUNK`` frames at a time)."""
    sk = tl.skeleton
    chains = leg_chains(sk)
    todo = [c for c in chars if len(c.pieces) >= 2]
    if not chains or not todo:
        return
    toes = [j for side, js in foot_sides(sk).items() if side in chains for j in js]
    # the feet as played and as the source units place them, and the legs' reach: the timeline's own frames'
    # kinematics once, each scene frame's the rigid placement of its timeline frame's
    kin = limb_kinematics(sk, *arrays, [*(j for c in chains.values() for j in c), *toes])
    rows = max(1, PLANT_GROUP // max(int(frames), 1))
    for g in range(0, len(todo), rows):
        _plant_group(todo[g:g + rows], tl, int(frames), fps, arrays, source, flags, strikes, kin)


def _plant_group(todo: list[CharacterPlayback], tl: UnitsTimeline, nf: int, fps: float,
                 arrays: tuple[np.ndarray, np.ndarray], source: np.ndarray, flags: np.ndarray,
                 strikes: np.ndarray | None, kin: tuple[np.ndarray, np.ndarray]) -> None:
    """:func:`_plant_characters` for the characters ``todo``, all at once; ``kin`` is the timeline's
    :func:`limb_kinematics` (world rotations, positions) of the legs."""
    sk = tl.skeleton
    chains = leg_chains(sk)
    cols = [k for k, side in enumerate(foot_sides(sk)) if side in chains]
    sides = [side for side in foot_sides(sk) if side in chains]
    n, ns = len(todo), len(sides)
    feet = [chains[side][2] for side in sides]
    toes = [j for side, js in foot_sides(sk).items() if side in chains for j in js]
    maps = [c.frame_map(nf) for c in todo]
    idx, which = np.stack([m[0] for m in maps]), np.stack([m[1] for m in maps])
    counts = np.array([len(c.pieces) for c in todo])
    own = which + (np.cumsum(counts) - counts)[:, None]          # each frame's piece among all characters'
    yaw_all = np.array([p.yaw for c in todo for p in c.pieces])
    off_all = np.array([p.translation for c in todo for p in c.pieces], dtype=np.float64)
    yaws, offs = yaw_all[own], off_all[own]
    src = source[idx]
    step = np.diff(src, axis=1)
    continuous = np.concatenate([np.zeros((n, 1), dtype=bool), (step >= 0) & (step <= 1)
                                 & (np.diff(yaws, axis=1) == 0) & np.all(np.diff(offs, axis=1) == 0, axis=2)],
                                axis=1)
    tq_all, tp_all = kin
    reach = leg_reach(sk, tp_all, arrays[1])
    o = offs.reshape(-1, 3)
    turn = _yaw_quats(yaws.ravel())

    def placed(frames_idx: np.ndarray, joints: list[int]) -> tuple[np.ndarray, np.ndarray]:
        q, p = tq_all[frames_idx[:, None], joints], tp_all[frames_idx[:, None], joints]
        return qmul(turn[:, None], q), qrotate(turn[:, None], p) + o[:, None]

    foot_q, foot_p = placed(idx.ravel(), feet)
    src_q, src_p = placed(src.ravel(), feet)
    legs = {side: (qrotate(turn, hip[idx.ravel()]) + o, length[idx.ravel()], stretch[idx.ravel()])
            for side, (hip, length, stretch) in reach.items()}
    _, spos = placed(src.ravel(), toes)
    low, slow = zip(*(contact_points(spos, [toes.index(j) for j in foot_sides(sk)[side]]) for side in sides),
                    strict=True)
    # a row's first frame has no frame before it: its speed is its second frame's (contact_points' rule)
    low, slow = np.stack(low, axis=-1).reshape(n, nf, ns), np.stack(slow, axis=-1).reshape(n, nf, ns)
    slow[:, 0] = slow[:, 1] if nf > 1 else 0.0
    shape = (n, nf, ns)
    foot_p, foot_q, src_p, src_q = (a.reshape(*shape, -1) for a in (foot_p, foot_q, src_p, src_q))
    # a foot on the ground and slow (planted, or slow and low in the source) moves as the source moves it;
    # a correction fades only where the source foot is in the air or fast already, so it adds no skating
    grounded = flags[src][..., cols] | ((low < CONTACT_HEIGHT) & (slow * fps < SKATE_SPEED))
    grounded &= (np.arange(nf)[None] >= np.array([c.pieces[0].start for c in todo])[:, None])[..., None]
    tp, tq, corrected = planted_targets((foot_p, foot_q), (src_p, src_q), grounded, continuous)
    # the hips go down where a leg cannot reach, and come up again, at most HIPS_RATE a frame
    need = drop_for_targets(legs, {side: tp[:, :, k].reshape(-1, 3) for k, side in enumerate(sides)})
    drop = smooth_drop(np.where(corrected.any(axis=2), need.reshape(n, nf), 0.0), HIPS_RATE)
    corrected = corrected | (drop < -TOLERANCE)[..., None]
    if strikes is not None:
        keys = strikes[src][..., [sorted(chains).index(side) for side in sides]]
        tp, tq, corrected = release_strikes((tp, tq), (foot_p, foot_q), corrected, keys, grounded)
    # a held frame with the same targets solves the same: such frames are held, not stored
    same = np.concatenate([np.zeros((n, 1), dtype=bool),
                           (np.diff(idx, axis=1) == 0) & (np.diff(which, axis=1) == 0) & (np.diff(drop, axis=1) == 0)
                           & np.all(np.diff(tp, axis=1) == 0, axis=(2, 3))
                           & np.all(np.diff(tq, axis=1) == 0, axis=(2, 3))], axis=1)
    row, first, last = _row_ranges(corrected.any(axis=2))
    if not len(row):
        return
    cover = np.zeros((n, nf + 1), dtype=np.int64)
    np.add.at(cover, (row, first), 1)
    np.add.at(cover, (row, last + 1), -1)
    starts = np.zeros((n, nf), dtype=bool)
    starts[row, first] = True
    kept = np.nonzero(((np.cumsum(cover, axis=1)[:, :nf] > 0) & (~same | starts)).ravel())[0]
    rng = np.searchsorted(row * nf + first, kept, side="right") - 1      # the range of each stored frame
    kr, kt = kept // nf, kept % nf
    # frames of a range share its bones' mean lengths, as one solve of the range would take them
    bones = {}
    for side in sides:
        _, knee, foot = chains[side]
        bone = [np.bincount(rng, weights=np.linalg.norm(arrays[1][idx[kr, kt], j], axis=-1)) / np.bincount(rng)
                for j in (knee, foot)]
        bones[side] = (bone[0][rng], bone[1][rng])
    home = own[row, first]
    rot = np.empty((len(kept), *arrays[0].shape[1:]))
    tr = np.empty((len(kept), *arrays[1].shape[1:]))
    for c0 in range(0, len(kept), PLANT_CHUNK):
        ks = slice(c0, c0 + PLANT_CHUNK)
        r_, t_ = kr[ks], kt[ks]
        played = _placed_frames(sk, *arrays, idx[r_, t_], yaws[r_, t_], offs[r_, t_])
        rot[ks], tr[ks] = place_feet(sk, *played, {side: (tp[r_, t_, k], tq[r_, t_, k]) for k, side in enumerate(sides)},
                                     drop=drop[r_, t_], bones={s: (u[ks], w[ks]) for s, (u, w) in bones.items()})
    # stored in the placement of the piece each range starts in
    back = _yaw_quats(-yaw_all[home][rng])
    for r in root_joints(sk):
        rot[:, r] = qmul(back, rot[:, r])
        tr[:, r] = qrotate(back, tr[:, r] - off_all[home][rng])
    bounds = np.searchsorted(rng, np.arange(len(row) + 1))
    number = np.arange(len(row)) - np.searchsorted(row, row)
    for g, (ci, a, b) in enumerate(zip(row.tolist(), first.tolist(), last.tolist(), strict=True)):
        cp = todo[ci]
        lo, hi = bounds[g], bounds[g + 1]
        keep = kt[lo:hi]
        yaw, off = float(yaw_all[home[g]]), off_all[home[g]]
        run = tl.add(UnitRun(f"feet_{cp.key}_{number[g] + 1}", rot[lo:hi], tr[lo:hi], blend=True,
                             plants=flags[src[ci, keep]], source=src[ci, keep], feet=True))
        # a piece plays stored frames then holds its last one: one starts at each stored frame after a hold
        begin = keep[np.concatenate([[True], np.diff(keep) > 1])]
        stops = np.append(begin[1:] - 1, b)
        stored = np.searchsorted(keep, begin)
        counts = np.diff(np.append(stored, len(keep)))
        new = [PlaybackPiece(int(f), run.offset + int(k), int(c), int(e), yaw, off)
               for f, k, c, e in zip(begin, stored, counts, stops, strict=True)]
        cp.pieces[:] = _split_pieces(cp.pieces, a, b, new)


def _segment_rows(ch: SceneCharacter, frames: int, timelines: list[UnitsTimeline], unit_timeline: dict[str, int]
                  ) -> tuple[int, list[tuple]]:
    """A character's timeline and its segments kept, in time order: (segment, unit run, first scene frame,
    first unit frame, frames played, last scene frame shown); segments checked."""
    if not ch.segments:
        raise UsdInteractError(f"character {ch.name!r} has no segments")
    segs = sorted(ch.segments, key=lambda s: s.start)  # stable: equal starts keep their order
    tidx = {unit_timeline[s.unit] for s in segs}
    if len(tidx) != 1:
        raise UsdInteractError(f"character {ch.name!r} plays units of different skeletons")
    ti = tidx.pop()
    tl = timelines[ti]
    rows = []
    for k, sg in enumerate(segs):
        run = tl.by_name[sg.unit]
        n_unit = run.num_frames
        s, f = int(sg.start), int(sg.first)
        if not 0 <= f < n_unit:
            raise UsdInteractError(f"character {ch.name!r}: segment {sg.unit!r} first frame {f} outside 0..{n_unit - 1}")
        c = n_unit - f if sg.count is None else int(sg.count)
        if c < 1 or f + c > n_unit:
            raise UsdInteractError(f"character {ch.name!r}: segment {sg.unit!r} uses frames {f}..{f + c - 1} "
                                   f"of 0..{n_unit - 1}")
        if s < 0:  # already in progress at frame 0
            skip = min(-s, c - 1)
            f, c, s = f + skip, c - skip, s + skip
        until = (int(segs[k + 1].start) - 1) if k + 1 < len(segs) else frames - 1
        until = min(until, frames - 1)
        if until < s or s > frames - 1:
            continue  # fully overridden by the next segment, or after the end
        rows.append((sg, run, s, f, min(c, until - s + 1), until))
    if not rows:
        raise UsdInteractError(f"character {ch.name!r} has no segment inside frames 0..{frames - 1}")
    return ti, rows


def _placements_and_jumps(rows: list[tuple[int, list[tuple]]], timelines: list[UnitsTimeline], ground: dict,
                          world: dict) -> tuple[list[list[tuple[float, np.ndarray]]], list[np.ndarray]]:
    """Per character, each kept segment's ground placement (yaw, translation (3,)) and each junction's pose
    jump (the largest joint world displacement from the last frame shown to the next segment's first), every
    character's at once."""
    flat = [(ti, r) for ti, rs in rows for r in rs]
    if not flat:
        return [], []
    heading = np.array([float(ground[r[0].unit][1][r[3]]) for _, r in flat])
    start = np.array([ground[r[0].unit][0][r[3]] for _, r in flat])
    yaws = np.array([float(r[0].yaw) for _, r in flat]) - heading
    offs = np.array([[r[0].x, 0.0, r[0].z] for _, r in flat], dtype=np.float64) - yaw_rotation(yaws).apply(start)
    counts = np.array([len(rs) for _, rs in rows])
    ends = np.cumsum(counts)
    nxt = np.ones(len(flat), dtype=bool)
    nxt[ends - counts] = False                      # a character's first segment has no junction before it
    jump = np.zeros(len(flat))
    for ti, tl in enumerate(timelines):
        at = np.nonzero(nxt & np.array([t == ti for t, _ in flat]))[0]
        if not len(at):
            continue
        units = [r for r in tl.runs if not r.blend]
        poses = np.concatenate([world[r.name] for r in units])
        base = {r.name: i for r, i in zip(units, np.cumsum([0] + [r.num_frames for r in units[:-1]]), strict=True)}
        before = np.array([base[flat[i - 1][1][1].name] + flat[i - 1][1][3] + flat[i - 1][1][4] - 1 for i in at])
        after = np.array([base[flat[i][1][1].name] + flat[i][1][3] for i in at])
        p_world = turn_and_move(poses[before], yaws[at - 1][:, None], offs[at - 1][:, None])
        n_world = turn_and_move(poses[after], yaws[at][:, None], offs[at][:, None])
        jump[at] = np.linalg.norm(n_world - p_world, axis=-1).max(axis=-1)
    places = [[(float(y), o) for y, o in zip(yaws[e - c:e], offs[e - c:e], strict=True)]
              for c, e in zip(counts, ends, strict=True)]
    return places, [jump[e - c:e] for c, e in zip(counts, ends, strict=True)]


def _plan_character(ch: SceneCharacter, key: str, ti: int, tl: UnitsTimeline, rows: list[tuple],
                    places: list[tuple[float, np.ndarray]], jumps: np.ndarray, blend_frames: int, tol: float,
                    asks: list[_BlendAsk]) -> CharacterPlayback:
    plan = CharacterPlayback(ch.name, key, ti)
    pieces = plan.pieces
    prev = None
    for (sg, run, s, f, n, until), (yaw, off), jump in zip(rows, places, jumps.tolist(), strict=True):
        t0 = run.offset + f
        if prev is not None:
            p_run, p_local, p_yaw, p_off = prev
            plan.jumps.append(jump)
            plan.jumps_blended.append(jump)
            if blend_frames > 0 and jump > tol:
                m = min(int(blend_frames), until - s + 1)  # over the frames shown: played, then held
                asks.append(_BlendAsk(plan, len(pieces), len(plan.jumps) - 1, run, f, n, m,
                                      (p_run.rotations[p_local], p_run.translations[p_local]), (p_yaw, p_off),
                                      (yaw, off), f"blend_{key}_{len(plan.jumps)}", (p_run.name, p_local)))
                pieces.append(PlaybackPiece(s, -1, m, until if m >= n else s + m - 1, yaw, off))
                if n > m:
                    pieces.append(PlaybackPiece(s + m, t0 + m, n - m, until, yaw, off))
            else:
                pieces.append(PlaybackPiece(s, t0, n, until, yaw, off))
        else:
            pieces.append(PlaybackPiece(s, t0, n, until, yaw, off))
        prev = (run, f + n - 1, yaw, off)
        plan.segment_units.append(sg.unit)
        plan.segment_starts.append(s)
        plan.segment_ends.append(until)
        plan.segment_patches.append(sg.patch or "")
    return plan


def bake_character(character: CharacterPlayback, timeline: UnitsTimeline, frames: int,
                   arrays: tuple[np.ndarray, np.ndarray] | None = None, *, unblended: bool = False
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Local (rotations (F, J, 4), translations (F, J, 3)) a character shows, its placement in the roots.

    ``arrays`` is ``timeline.arrays()`` when the caller already has it (baking
    many characters of one timeline). ``unblended`` shows, for the frames of
    blend and planted-feet runs, the unit frames they are made over: the
    source motion as placed, without what composition adds (a baseline for
    measures such as skating).
    """
    rot_all, tr_all = arrays if arrays is not None else timeline.arrays()
    idx, which = character.frame_map(frames)
    if unblended:
        idx = timeline.source_frames()[idx]
    return _frames_baked(character.pieces, timeline.skeleton, rot_all, tr_all, idx, which)


def bake_scene(scene: Scene, library: MotionLibrary, blend_frames: int = 6, blend_tolerance: float = 0.01, *,
               plant_feet: bool = True) -> dict[str, tuple[Skeleton, np.ndarray, np.ndarray]]:
    """Every character's fully baked local motion: name -> (skeleton, rotations, translations)."""
    plan = plan_playback(scene, library, blend_frames, blend_tolerance, plant_feet=plant_feet)
    arrays = [t.arrays() for t in plan.timelines]
    return {c.name: (plan.timelines[c.timeline].skeleton,
                     *bake_character(c, plan.timelines[c.timeline], plan.frames, arrays[c.timeline]))
            for c in plan.characters}


__all__ = ["CharacterPlayback", "PlaybackPiece", "PlaybackPlan", "UnitRun", "UnitsTimeline", "bake_character",
           "bake_scene", "plan_playback", "root_joints", "skeleton_key"]
