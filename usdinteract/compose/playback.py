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
  (the crossfade of :func:`usdinteract.actions.blend.offset_crossfade`,
  every junction of a timeline in one pass);
- feet planted in the source stay put through those blends and placement
  changes (:mod:`usdinteract.compose.planted_runs`: re-solved legs stored as
  runs of the timeline).

:func:`bake_character` / :func:`bake_scene` give the fully baked local
motion (placement folded into the roots) that the pieces describe. The data
(runs, pieces, timelines, plans) is :mod:`usdinteract.compose.playback_data`'s,
re-exported here. Every step runs over all characters of a timeline at once.
"""

from __future__ import annotations

import gc
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, replace

import numpy as np

from ..actions.blend import smoothstep
from ..actions.library import MotionLibrary
from ..errors import UsdInteractError
from ..ground import turn_and_move
from ..motion.clip import yaw_rotation
from ..motion.fk import forward_kinematics
from ..motion.ik import leg_chains
from ..motion.plants import foot_sides, plant_mask
from ..motion.quat import qconj, qmul, qrotate, quat_of, qunit, qyaw, rotvec_of, vnorm
from ..motion.skeleton import Skeleton
from ..patches.bake import place_clip
from .planted_runs import plant_characters
from .playback_data import (
    CharacterPlayback,
    PlaybackPiece,
    PlaybackPlan,
    UnitRun,
    UnitsTimeline,
    pieces_placed,
    root_joints,
    skeleton_key,
)
from .scene import Scene, SceneCharacter
from .strikes import strike_key_frames

BLEND_CHUNK = 32_768  # blend frames x joints computed at once (see _add_blends): temporaries of about 1 MB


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
    prev: int                       # the timeline frame of the previous local pose (a unit's)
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
    # the previous poses' rows of the units' frames, gathered at once (the same rows as the units' own arrays)
    prev = np.fromiter((a.prev for a in asks), dtype=np.int64, count=len(asks))
    pq, pt = np.take(rot_all, prev, axis=0), np.take(tr_all, prev, axis=0)
    p_yaw = np.array([a.prev_place[0] for a in asks])
    yaw = np.array([a.place[0] for a in asks])
    p_off = np.array([a.prev_place[1] for a in asks], dtype=np.float64)
    off = np.array([a.place[1] for a in asks], dtype=np.float64)
    # raw quaternion arithmetic (motion.quat): scipy Rotation objects cost a tenth of a tile's write here
    ry_rel, ry_inv, ry_prev = qyaw(p_yaw - yaw), qyaw(-yaw), qyaw(p_yaw)
    for r in root_joints(sk):
        pq[:, r] = qmul(ry_rel, qunit(pq[:, r]))
        pt[:, r] = qrotate(ry_inv, qrotate(ry_prev, pt[:, r]) + p_off - off)
    m = np.array([a.m for a in asks])
    ask = np.repeat(np.arange(len(asks)), m)
    pos = np.arange(int(m.sum())) - np.repeat(np.cumsum(m) - m, m)
    src = (np.array([a.run.offset + a.first for a in asks])[ask]
           + np.minimum(pos, np.array([a.count for a in asks])[ask] - 1))
    # Weight just below 1 on the first frame: the previous pose is not repeated.
    fade = 1.0 - smoothstep((pos + 1.0) / (m[ask] + 1.0))
    first = src[pos == 0]
    delta = rotvec_of(qmul(qunit(pq), qconj(qunit(np.take(rot_all, first, axis=0)))))
    dt = pt - np.take(tr_all, first, axis=0)
    # in chunks of blend frames (elementwise, the same values): temporaries of about 1 MB, reused, instead
    # of a dozen passes over arrays of every blend frame's every joint
    rot, tr = np.empty((len(src), *rot_all.shape[1:])), np.empty((len(src), *tr_all.shape[1:]))
    step = max(1, BLEND_CHUNK // max(rot_all.shape[1], 1))
    for c in range(0, len(src), step):
        at = slice(c, c + step)
        fc, ac, sc = fade[at, None, None], ask[at], src[at]
        rot[at] = qmul(quat_of(fc * np.take(delta, ac, axis=0)), qunit(np.take(rot_all, sc, axis=0)))
        tr[at] = np.take(tr_all, sc, axis=0) + fc * np.take(dt, ac, axis=0)
    bounds = np.append(np.cumsum(m) - m, len(src))
    plants = np.take(flags, src, axis=0)
    at = bounds.tolist()
    for k, a in enumerate(asks):
        fr = slice(at[k], at[k + 1])
        # copies: a blend no character shows once feet are planted is dropped, and frees its frames
        run = tl.add(UnitRun(a.name, rot[fr].copy(), tr[fr].copy(), blend=True, plants=plants[fr], source=src[fr]))
        a.plan.pieces[a.piece].frame = run.offset
    # the jump left after blending: every blend's first frame in one FK pass
    _, bw = forward_kinematics(sk, np.take(rot, bounds[:-1], axis=0), np.take(tr, bounds[:-1], axis=0))
    p_world = turn_and_move(np.stack([world[u][f] for u, f in (a.prev_frame for a in asks)]), p_yaw[:, None],
                            p_off[:, None])
    left = vnorm(turn_and_move(bw, yaw[:, None], off[:, None]) - p_world).max(axis=-1)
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
    with _gc_paused():
        return _plan_playback(scene, library, blend_frames, tolerance, keys, plant_feet)


@contextmanager
def _gc_paused() -> Iterator[None]:
    """Python's cycle collector paused (then as it was): the planner makes tens of thousands of small objects
    (pieces, runs, rows) that form no cycles, and the full collections they set off, over every object of the
    process, cost a tenth of a busy tile's planning."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def _plan_playback(scene: Scene, library: MotionLibrary, blend_frames: int, tolerance: float,
                   keys: Sequence[str] | None, plant_feet: bool) -> PlaybackPlan:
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
    # a character of stride s is the library body scaled by s (compose.scene.SceneCharacter): planned in its own
    # space, the scene's ground divided by s, where its units play at the library's size; writers scale it back
    rows = [_segment_rows(_own_space(ch), frames, timelines, unit_timeline) for ch in scene.characters]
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
            stored = plant_characters(mine, tl, frames, float(scene.fps), *shown, strikes=strikes)
            tl.drop_unused(mine)
            if stored is not None:
                tl.store_runs(*stored)   # the timeline's arrays one view of its runs' rows, for the writers
    return PlaybackPlan(frames, timelines, chars)


def _own_space(ch: SceneCharacter) -> SceneCharacter:
    """``ch`` with its segments' ground placements divided by its stride (itself at stride 1)."""
    k = float(ch.stride)
    if k == 1.0:
        return ch
    return replace(ch, segments=[replace(sg, x=sg.x / k, z=sg.z / k) for sg in ch.segments])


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
        jump[at] = vnorm(n_world - p_world).max(axis=-1)
    ys = yaws.tolist()
    places = [list(zip(ys[e - c:e], offs[e - c:e], strict=True)) for c, e in zip(counts, ends, strict=True)]
    return places, [jump[e - c:e] for c, e in zip(counts, ends, strict=True)]


def _plan_character(ch: SceneCharacter, key: str, ti: int, tl: UnitsTimeline, rows: list[tuple],
                    places: list[tuple[float, np.ndarray]], jumps: np.ndarray, blend_frames: int, tol: float,
                    asks: list[_BlendAsk]) -> CharacterPlayback:
    plan = CharacterPlayback(ch.name, key, ti, scale=float(ch.stride))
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
                                      p_run.offset + p_local, (p_yaw, p_off),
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
    return pieces_placed(character.pieces, timeline.skeleton, rot_all, tr_all, idx, which)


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
