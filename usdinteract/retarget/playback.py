"""A composed scene's playback retargeted once per asset: the units the crowd shares, on each asset's skeleton.

The scene's playback (:func:`usdinteract.compose.playback.plan_playback`)
plays every character from shared units timelines, each piece placed on the
ground, each character at its own size (its stride: the library body scaled
as a whole, :class:`usdinteract.compose.scene.SceneCharacter`). Rotations
transfer through the roles whatever the size, and a character of asset *a*
at height *h* has stride ``leg_scale(a) * h``: in the character's own space
(the scene's divided by its stride) its body is asset *a* at
``1 / leg_scale(a)`` whatever *h*. So each units timeline is retargeted once
per asset, planted feet included (:class:`.transfer.Retargeter`), and every
character of that asset plays it through its own pieces, scaled up by its
stride: value clips shared per asset. What differs per character, the strike
IK that lands its blows on the opponent it has, becomes short runs of its
own appended to its asset's timeline (the pieces of those frames point at
them), as the scene's own planted-feet runs are. Pure numpy.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, fields, replace

import numpy as np

from ..compose.playback_data import (
    CharacterPlayback,
    PlaybackPiece,
    PlaybackPlan,
    UnitRun,
    UnitsTimeline,
    pieces_placed,
    split_pieces,
)
from ..compose.scene import Scene
from ..motion.fk import forward_kinematics
from ..motion.skeleton import Skeleton
from .reach import reach_targets
from .scene import SourceCharacter, StrikeContact
from .strikes import (
    hit_roles,
    limb_of,
    match_opponents,
    patch_space,
    strike_goal,
    strike_keys,
    to_patch_space,
    window_weights,
)
from .transfer import RetargetedMotion, Retargeter


@dataclass
class AssetClip:
    """One units timeline retargeted onto one asset, in the characters' own space: the asset at ``scale`` (its
    leg length over the library's, inverted), local rotations (L, J, 4) / translations (L, J, 3) in metres, Y
    up; ``runs`` (name, offset, frames) what each stretch is (the units timeline's runs, then strike runs)."""

    asset: int
    timeline: int
    skeleton: Skeleton
    scale: float
    rotations: np.ndarray
    translations: np.ndarray
    runs: list[tuple[str, int, int]] = field(default_factory=list)
    _extra: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list, repr=False)

    @property
    def length(self) -> int:
        return int(self.rotations.shape[0]) + sum(int(r.shape[0]) for r, _ in self._extra)

    def take(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Local frames ``idx`` (F,), appended runs included."""
        idx = np.asarray(idx, dtype=np.int64)
        base = int(self.rotations.shape[0])
        if not self._extra or idx.max(initial=-1) < base:
            return self.rotations[idx], self.translations[idx]
        rot = np.concatenate([self.rotations[:0], *[r for r, _ in self._extra]])
        tr = np.concatenate([self.translations[:0], *[t for _, t in self._extra]])
        low = idx < base
        out_r = np.empty((idx.size,) + self.rotations.shape[1:])
        out_t = np.empty((idx.size,) + self.translations.shape[1:])
        out_r[low], out_t[low] = self.rotations[idx[low]], self.translations[idx[low]]
        out_r[~low], out_t[~low] = rot[idx[~low] - base], tr[idx[~low] - base]
        return out_r, out_t

    def append(self, name: str, rot: np.ndarray, tr: np.ndarray) -> int:
        """Add a run at the end (kept aside until :meth:`arrays`); its first frame's index."""
        at = self.length
        self._extra.append((rot, tr))
        self.runs.append((name, at, int(rot.shape[0])))
        return at

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """The whole clip: rotations (L, J, 4), translations (L, J, 3)."""
        if self._extra:
            self.rotations = np.concatenate([self.rotations, *[r for r, _ in self._extra]])
            self.translations = np.concatenate([self.translations, *[t for _, t in self._extra]])
            self._extra = []
        return self.rotations, self.translations


@dataclass
class CharacterClip(CharacterPlayback):
    """One character on its asset's clip: a playback whose ``timeline`` is the clip's index and whose pieces are
    placed in its own space (``scale`` its stride: the root's uniform scale), ``height`` its height factor."""

    height: float = 1.0

    @property
    def clip(self) -> int:
        return self.timeline


@dataclass
class RetargetedPlayback:
    """Every character of a scene on its asset's shared clip, the strikes' contacts, and each character's size
    (standing height over the library skeleton's: asset ratio times height factor)."""

    frames: int
    clips: list[AssetClip]
    characters: list[CharacterClip]
    contacts: list[StrikeContact]
    sizes: dict[str, float]
    _motions: dict[str, RetargetedMotion] | None = field(default=None, repr=False)

    def motion(self, c: CharacterClip) -> RetargetedMotion:
        """``c``'s motion as its stage plays it, baked: the asset at its height, placement in the roots."""
        clip = self.clips[c.clip]
        idx, which = c.frame_map(self.frames)
        rot, tr = _placed(clip.skeleton, *clip.take(idx), c.pieces, which)
        return RetargetedMotion(clip.skeleton.scaled(c.scale), rot, tr * c.scale, c.height)

    @property
    def motions(self) -> dict[str, RetargetedMotion]:
        """Prim key -> :meth:`motion` of every character (computed once, on first use: for checks and measures)."""
        if self._motions is None:
            self._motions = {c.key: self.motion(c) for c in self.characters}
        return self._motions


def _clip_size(height: float, size: float, leg_scale: float) -> float:
    """The asset's size in a character's own space (its height over the size it is played at), exact for every
    character composed for its legs (size = leg scale x height: 1 / leg scale) so that they share one clip."""
    return 1.0 / leg_scale if abs(size - leg_scale * height) < 1e-9 * max(size, 1.0) else round(height / size, 9)


def _placed(skeleton: Skeleton, rot: np.ndarray, tr: np.ndarray, pieces: list[PlaybackPiece], which: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray]:
    """Local frames ``rot``/``tr`` (F, J, ...) placed by ``pieces[which]`` (the placement in the roots)."""
    return pieces_placed(pieces, skeleton, rot, tr, np.arange(len(rot)), which)


def _shown(pieces: list[PlaybackPiece], f: int) -> tuple[int, int]:
    """(timeline frame, piece index) a playback shows at scene frame ``f`` (one entry of its ``frame_map``)."""
    i = next((k for k in range(len(pieces) - 1, -1, -1) if pieces[k].start <= f), 0)
    p = pieces[i]
    return (p.frame if f < p.start else p.frame + min(f - p.start, p.count - 1)), i


def _world_at(skeleton: Skeleton, arrays_of, cp: CharacterPlayback, f: int) -> np.ndarray:
    """World joint positions (J, 3) of ``cp`` at scene frame ``f``: its timeline frame (``arrays_of(idx)``: the
    local frames of timeline indices) placed by its piece, scaled by its size."""
    return _worlds_at(skeleton, arrays_of, cp, [f])[0]


def _worlds_at(skeleton: Skeleton, arrays_of, cp: CharacterPlayback, frames: Sequence[int]) -> np.ndarray:
    """:func:`_world_at` of each of scene ``frames`` (K, J, 3), in one pass (each frame's the same bits)."""
    shown = [_shown(cp.pieces, f) for f in frames]
    rot, tr = _placed(skeleton, *arrays_of(np.array([s[0] for s in shown])), cp.pieces, np.array([s[1] for s in shown]))
    return forward_kinematics(skeleton, rot, tr)[1] * cp.scale


def retarget_playback(plan: PlaybackPlan, records: dict[str, list[tuple[int, int, int, str]]],
                      targets: Sequence[Skeleton], assignment: Sequence[int],
                      heights: Sequence[float], fps: float, attack_units: dict[str, tuple[int, str]] | None = None,
                      events: Sequence[tuple[str, Sequence[str], int, int]] = (), strikes: bool = True,
                      shifts: dict | None = None) -> RetargetedPlayback:
    """``plan``'s characters on ``targets[assignment[i]]`` at ``heights[i]``, each units timeline retargeted once
    per asset (into clips shared by the characters of one asset, units timeline and size in their own space);
    every attack's effector driven onto its opponent at the key frame (``attack_units`` unit -> (key frame,
    effector role), ``events`` (patch, names, start, end), ``shifts`` the Scene's ``meta["body_shifts"]``,
    ``records`` name -> the character's segments (start, first unit frame, until, patch), see
    :func:`segment_records`), unless ``strikes`` is False."""
    frames = plan.frames
    clips: list[AssetClip] = []
    clip_of: dict[tuple[int, int, float], int] = {}
    rts: dict[tuple[int, int], Retargeter] = {}
    # a character of height h played at size s (its stride) is the asset at h / s in its own space: characters
    # sharing asset, units timeline and that size share one clip (compose --character: 1 / leg scale for all)
    mine: dict[tuple[int, int, float], list[CharacterPlayback]] = {}
    for cp, a, h in zip(plan.characters, assignment, heights, strict=True):
        if (int(a), cp.timeline) not in rts:
            rts[(int(a), cp.timeline)] = Retargeter(plan.timelines[cp.timeline].skeleton, targets[int(a)])
        key = (int(a), cp.timeline, _clip_size(float(h), cp.scale, rts[(int(a), cp.timeline)].leg_scale))
        # each character's own copy of its pieces: its clip renumbers them
        mine.setdefault(key, []).append(replace(cp, pieces=[replace(p) for p in cp.pieces]))
    own = {cp.key: (k, cp) for k, cps in mine.items() for cp in cps}
    for (a, ti, size), cps in mine.items():
        tl = plan.timelines[ti]
        part = UnitsTimeline(tl.skeleton)
        for r in tl.runs:
            part.add(replace(r))
        part.drop_unused(cps)      # the planner's runs (blends, planted feet) of other clips' characters go
        sq, sp = forward_kinematics(tl.skeleton, *part.arrays())
        m = rts[(a, ti)].transfer_world(sq, sp, fps, size)
        clip_of[(a, ti, size)] = len(clips)
        clips.append(AssetClip(a, ti, m.skeleton, m.scale, m.rotations, m.translations,
                               [(r.name, r.offset, r.num_frames) for r in part.runs]))
    chars: list[CharacterClip] = []
    sizes: dict[str, float] = {}
    for cp, h in zip(plan.characters, heights, strict=True):
        key, copy = own[cp.key]
        sizes[cp.name] = rts[key[:2]].body_scale * float(h)
        chars.append(CharacterClip(**{f.name: getattr(copy, f.name) for f in fields(CharacterPlayback)}
                                   | {"timeline": clip_of[key]}, height=float(h)))
    contacts: list[StrikeContact] = []
    if strikes and attack_units:
        contacts = _land_strikes(plan, records, clips, chars, sizes, attack_units, events, shifts)
    return RetargetedPlayback(frames, clips, chars, contacts, sizes)


def _land_strikes(plan: PlaybackPlan, records: dict, clips: list[AssetClip], chars: list[CharacterClip],
                  sizes: dict[str, float], attack_units: dict[str, tuple[int, str]], events, shifts) -> list[StrikeContact]:
    """Drive each attack's effector onto its opponent at the key frame: per character runs in its asset's clip."""
    frames = plan.frames
    by_name = {c.name: i for i, c in enumerate(chars)}
    source_arrays = [tl.arrays() for tl in plan.timelines]

    def source_at(i: int, f: int) -> np.ndarray:
        """Character i's library-skeleton world joints at scene frame f (as the plain scene plays them): the
        plain scene does not change, so every frame the strikes ask of i is computed at its first."""
        got = source.get((i, f))
        if got is None:
            cp = plan.characters[i]
            rot, tr = source_arrays[cp.timeline]
            at = sorted(asked[i])
            for g, pos in zip(at, _worlds_at(plan.timelines[cp.timeline].skeleton, lambda idx: (rot[idx], tr[idx]),
                                             cp, at), strict=True):
                source[(i, g)] = pos
            got = source[(i, f)]
        return got

    def target_at(i: int, f: int) -> np.ndarray:
        clip = clips[chars[i].clip]
        return _world_at(clip.skeleton, clip.take, chars[i], f)

    keys = []
    for cp in plan.characters:
        keys += strike_keys(cp.name, records.get(cp.name, []), attack_units, cp.segment_units)
    out: list[StrikeContact] = []
    plans: dict[str, list] = {}
    for k, others in match_opponents(keys, events):
        plans.setdefault(k.character, []).append((k, [o for o in others if o in by_name]))
    source: dict[tuple[int, int], np.ndarray] = {}
    asked: dict[int, set[int]] = {}        # per character, the key frames source_at is asked for
    for name, items in plans.items():
        for k, others in items:
            for who in [name, *others] if others else []:
                asked.setdefault(by_name[who], set()).add(k.frame)
    for name, items in plans.items():
        i = by_name[name]
        c = chars[i]
        clip = clips[c.clip]
        sk = clip.skeleton
        src_sk = plan.timelines[plan.characters[i].timeline].skeleton
        for k, others in items:
            if not others:
                continue
            side, limb = limb_of(k.effector)
            s_eff = to_patch_space(source_at(i, k.frame)[src_sk.roles[k.effector]], *patch_space(k, name, events,
                                                                                               shifts))
            best = None
            for o in others:
                j = by_name[o]
                o_src_sk = plan.timelines[plan.characters[j].timeline].skeleton
                o_sk = clips[chars[j].clip].skeleton
                roles = hit_roles(o_src_sk.roles, o_sk.roles)
                sj = [o_src_sk.roles[r] for r in roles]
                tj = [o_sk.roles[r] for r in roles]
                op = target_at(j, k.frame)
                o_src = to_patch_space(source_at(j, k.frame), *patch_space(k, o, events, shifts))
                goal, dist = strike_goal(s_eff, o_src, op, sj, tj, sizes[o])
                if best is None or dist < best[1]:
                    best = (goal, dist, op, tj, sizes[o])
            goal, dist, op, tj, size = best
            eff = sk.roles[k.effector]
            w_all = window_weights(frames, k.frame)
            span = np.nonzero(w_all > 1e-6)[0]
            a, b = int(span[0]), int(span[-1])
            idx, which = c.frame_map(frames)
            rot, tr = clip.take(idx[a:b + 1])
            # the IK in the character's own space, placed: a goal in the scene is its size smaller there
            pr, pt = _placed(sk, rot, tr, c.pieces, which[a:b + 1])
            world = forward_kinematics(sk, pr, pt)
            before = world[1]
            kf = k.frame - a
            goals = before[:, eff] + (goal / c.scale - before[kf, eff])
            solved = reach_targets(sk, pr, pt, side, limb, goals, w_all[a:b + 1], world)
            new_rot = rot.copy()
            roots = sk.parents < 0
            new_rot[:, ~roots] = solved[:, ~roots]     # the limb's joints; the roots keep the clip's own placement
            after = forward_kinematics(sk, solved[kf:kf + 1], pt[kf:kf + 1])[1][0] * c.scale
            at = clip.append(f"strike_{c.key}_{k.frame}", new_rot, tr)
            pieces = []
            for f in range(a, b + 1):
                p = c.pieces[which[f]]
                if pieces and pieces[-1][0] is p and pieces[-1][2] == f - 1:
                    pieces[-1][2] = f
                else:
                    pieces.append([p, f, f])
            c.pieces = split_pieces(c.pieces, a, b, [
                PlaybackPiece(f0, at + f0 - a, f1 - f0 + 1, f1, p.yaw, p.translation) for p, f0, f1 in pieces])
            out.append(StrikeContact(
                name, k.frame, k.effector, dist, dist * size,
                float(np.linalg.norm(op[tj] - before[kf, eff] * c.scale, axis=-1).min()),
                float(np.linalg.norm(op[tj] - after[eff], axis=-1).min())))
    return out


def segment_records(plan: PlaybackPlan, scene: Scene) -> dict[str, list[tuple[int, int, int, str]]]:
    """Per character of ``plan`` (the playback of ``scene``), its segments as (start, first unit frame shown
    there, until, patch), the first frames from the Scene's segments (as
    the stage records only where segments start)."""
    by_name = {c.name: c for c in scene.characters}
    out = {}
    for cp in plan.characters:
        ch = by_name.get(cp.name)
        rows = []
        for unit, s, e, patch in zip(cp.segment_units, cp.segment_starts, cp.segment_ends, cp.segment_patches,
                                     strict=True):
            sg = None if ch is None else next((g for g in ch.segments if g.unit == unit and
                                               (g.start == s or (g.start < 0 and s == 0))), None)
            rows.append((s, int(sg.first) + (s - int(sg.start)) if sg is not None else 10**9, e, patch))
        out[cp.name] = rows
    return out


def baked_plan(characters: Sequence[SourceCharacter], frames: int) -> PlaybackPlan:
    """A playback plan of characters read back baked (:class:`.scene.SourceCharacter`: local motion, placement in
    the roots, at its ``size``): each character's frames a run of its own (in its own space: the size taken out)
    shown by one piece, characters of one skeleton topology on one timeline."""
    timelines: list[UnitsTimeline] = []
    of: dict[tuple, int] = {}
    chars: list[CharacterPlayback] = []
    for c in characters:
        key = (tuple(c.skeleton.joint_names), tuple(int(p) for p in c.skeleton.parents))
        if key not in of:
            of[key] = len(timelines)
            timelines.append(UnitsTimeline(c.skeleton))
        tl = timelines[of[key]]
        n = int(c.rotations.shape[0])
        run = tl.add(UnitRun(f"baked_{c.key}", np.asarray(c.rotations, dtype=np.float64),
                             np.asarray(c.translations, dtype=np.float64) / c.size, blend=True))
        cp = CharacterPlayback(c.name, c.key, of[key], pieces=[PlaybackPiece(0, run.offset, n, frames - 1, 0.0,
                                                                             np.zeros(3))], scale=float(c.size))
        cp.segment_units = list(c.segment_units)
        cp.segment_starts = [s[0] for s in c.segments]
        cp.segment_ends = [s[2] for s in c.segments]
        cp.segment_patches = [s[3] for s in c.segments]
        chars.append(cp)
    return PlaybackPlan(frames, timelines, chars)


__all__ = ["AssetClip", "CharacterClip", "RetargetedPlayback", "baked_plan", "retarget_playback", "segment_records"]
