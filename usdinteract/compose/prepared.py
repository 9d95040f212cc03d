"""Patches and table rows precomputed once per composer, in each patch's own frame.

Every patch's per-frame root poses, torso capsules and their ground discs,
its units' local placements (the chaining of ``patches.schedule``), and per
connectivity-table row the fixed transform from the previous patch's
placement to the next one's (and to the newcomer's slot): the composer only
ever composes these with a placement.

Patches of three or four characters (``PreparedPatches.groups``): the
table's rows into a two-character patch (from any patch: one carries on, a
newcomer comes; or a spatial join) are ``TableRows`` like any; the rows into
a group patch (one carries on, the others are newcomers brought over) are
``GroupRows``; a group is also launched afresh (:meth:`CandidateSearch.new_group`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from ..connect.table import NEWCOMER, SPATIAL, TEMPORAL, ConnectivityTable
from ..ground import (
    align_pose,
    compose_pose,
    fit_pose_pair,
    place_points,
    rotate_xz,
    segment_distance,
    wrap_angle,
)
from ..patches.patch import InteractionPatch
from ..patches.tracks import P, UnitTrack
from ..patches.trajectory import patch_points
from .spatial import COLLISION_MARGIN, TORSO, BodyScales, torso_discs

UnitPlacement = tuple[str, int, np.ndarray, int]   # (unit, frame offset, local (x, z, yaw), frames used)


@dataclass
class PreparedPatch:
    """A patch precomputed in its own frame."""

    root: np.ndarray                 # (T, n, 3) x, z, heading of each of its n characters
    torso: np.ndarray                # (T, n, 2, 3)
    segments: tuple[list[UnitPlacement], ...]   # per actor, its units in order
    actions: frozenset[str]
    start_pose: tuple[str, ...]
    end_pose: tuple[str, ...]
    disc: np.ndarray                 # (T, n, 3) torso ground discs
    centre: np.ndarray               # (3,) middle of the start configuration (density is counted around it)
    segment_placements: tuple[np.ndarray, ...]   # per actor, its units' local placements stacked (k, 3)
    lead: tuple[int, ...] = (0, 0)   # per actor, the frame its first unit starts at (it holds that unit's first pose)

    @property
    def frames(self) -> int:
        return int(self.root.shape[0])

    @property
    def characters(self) -> int:
        return int(self.root.shape[1])


def actor_segments(patch: InteractionPatch, tracks: dict[str, UnitTrack], total: int) -> list[list[UnitPlacement]]:
    """Per actor, per unit (name, frame offset, local placement, count): the chaining of patches.schedule.frame_index.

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


def prepare_patch(patch: InteractionPatch, tracks: dict[str, UnitTrack]) -> PreparedPatch:
    """``patch``'s roots, torsos, discs and unit placements in its own frame."""
    pts, heads = patch_points(patch, tracks)
    root = np.stack([pts[:, :, P["root"], 0], pts[:, :, P["root"], 2], heads], axis=-1)
    total = pts.shape[0]
    acts = frozenset(tracks[u].label for a in patch.actors for u in a.units)
    torso = pts[:, :, TORSO].astype(np.float32)
    segments = tuple(actor_segments(patch, tracks, total))
    placements = tuple(np.array([s[2] for s in segs]).reshape(-1, 3) for segs in segments)
    lead = tuple(int(round(a.start_times[0] * patch.fps)) if a.start_times else 0 for a in patch.actors)
    return PreparedPatch(root, torso, segments, acts, tuple(a.start_pose for a in patch.actors),
                         tuple(a.end_pose for a in patch.actors), torso_discs(torso),
                         root[0].mean(axis=0), placements, lead)


def patch_shifts(data: PreparedPatch, body: BodyScales, chars: Sequence[int]) -> np.ndarray:
    """(n, 2) ground shift (x, z, patch frame) of each actor of ``data`` played by characters ``chars`` (role
    order) of bodies ``body``: each actor's start distance from the first one scaled by the smaller size of
    the two (larger fighters stand further apart, as far as the shorter arms still reach; their own steps are
    unchanged), then, where the resized torso capsules would still come closer than touching plus
    ``COLLISION_MARGIN`` at some frame (partners of different sizes, a patch that turns them), moved further
    out along that start line until they do not. (The mean size of the two instead: hits within 0.15 m read
    from the stage 84 % against 91 %, 100 characters x 60 s, bench_retarget.)"""
    chars = list(chars)
    s = body.sizes(chars)
    start = data.root[0, :, :2]
    shift = (np.minimum(s[0], s) - 1.0)[:, None] * (start - start[0])
    if not np.any(shift):
        return shift
    torsos = [body.torsos(data.torso[:, k], c) for k, c in enumerate(chars)]
    for k in range(1, len(chars)):
        away = start[k] - start[0]
        away = away / max(float(np.hypot(*away)), 1e-9)
        for _ in range(4):
            q = torsos[k].copy()
            q[..., 0] += shift[k, 0]
            q[..., 2] += shift[k, 1]
            gap = min(float(np.min(segment_distance(q[:, 0], q[:, 1], torsos[j][:, 0] + _ground(shift[j]),
                                                    torsos[j][:, 1] + _ground(shift[j]))
                                   - body.radius(chars[j]) - body.radius(chars[k]) - COLLISION_MARGIN))
                      for j in range(k))
            if gap >= 0.0:
                break
            shift[k] += (0.005 - gap) * away
    return shift


def _ground(shift: np.ndarray) -> np.ndarray:
    """A ground shift (x, z) as a 3-D offset."""
    return np.array([shift[0], 0.0, shift[1]], np.float32)


def strided_patch(data: PreparedPatch, strides: np.ndarray) -> PreparedPatch:
    """``data`` with each actor's ground motion scaled by its ``strides`` (n,) about where it starts (bodies with
    longer legs take longer steps: the actor's units chained with their displacements scaled, its torso
    carried along). All 1 gives ``data`` itself."""
    k = np.asarray(strides, float).reshape(-1)
    if np.all(k == 1.0):
        return data
    origin = np.stack([p[0, :2] for p in data.segment_placements])                  # (n, 2)
    root = data.root.copy()
    step = (k[:, None] - 1.0) * (root[:, :, :2] - origin)                            # (T, n, 2)
    root[:, :, :2] += step
    torso = data.torso.copy()
    torso[..., 0] += step[:, :, None, 0].astype(np.float32)
    torso[..., 2] += step[:, :, None, 1].astype(np.float32)
    disc = data.disc.copy()
    disc[..., :2] += step.astype(np.float32)
    placements = tuple(np.concatenate([o + k[a] * (p[:, :2] - o), p[:, 2:]], axis=1)
                       for a, (p, o) in enumerate(zip(data.segment_placements, origin, strict=True)))
    segments = tuple([(u, off, np.concatenate([origin[a] + k[a] * (local[:2] - origin[a]), local[2:]]), cnt)
                      for u, off, local, cnt in segs] for a, segs in enumerate(data.segments))
    return replace(data, root=root, torso=torso, disc=disc, segments=segments, segment_placements=placements)


def sized_patch(data: PreparedPatch, body: BodyScales, chars: Sequence[int]) -> tuple[PreparedPatch, np.ndarray]:
    """``data`` for characters ``chars`` of bodies ``body``, and the actors' shifts (n, 2).

    Each actor steps ``body.legs`` times as far (:func:`strided_patch`), then
    moves by :func:`patch_shifts`; roots, torsos, discs and unit placements
    move together, so what the composer tests is what the scene plays. Sizes
    all 1 give ``data`` itself.
    """
    data = strided_patch(data, body.strides(list(chars)))
    shift = patch_shifts(data, body, chars)
    if not np.any(shift):
        return data, shift
    root = data.root.copy()
    root[:, :, :2] += shift
    torso = data.torso.copy()
    torso[..., 0] += shift[:, 0, None].astype(np.float32)
    torso[..., 2] += shift[:, 1, None].astype(np.float32)
    disc = data.disc.copy()
    disc[..., :2] += shift.astype(np.float32)
    segments = tuple([(u, off, np.concatenate([local[:2] + shift[k], local[2:]]), cnt)
                      for u, off, local, cnt in segs] for k, segs in enumerate(data.segments))
    placements = tuple(np.concatenate([p[:, :2] + shift[k], p[:, 2:]], axis=1)
                       for k, p in enumerate(data.segment_placements))
    centre = data.centre.copy()
    centre[:2] += shift.mean(axis=0)
    return replace(data, root=root, torso=torso, disc=disc, segments=segments, centre=centre,
                   segment_placements=placements), shift


class TableRows:
    """Per connectivity-table row: launch offset, B's placement and its newcomer's slot in A's frame; successors.

    The one who carries on continues exactly from where A left it (temporal:
    A's end; spatial: the frame it switches to B at), so each row's placement is a
    fixed transform of A's placement, computed here once for all rows.
    """

    def __init__(self, table: ConnectivityTable, data: Sequence[PreparedPatch], fps: float, max_rows: int) -> None:
        n = len(table)
        self.target = table.target
        self.character_map = table.character_map
        self.start = np.round(np.asarray(table.time_offset, float) * fps).astype(np.int64)  # frames after A's start
        cmap = np.asarray(table.character_map, np.int64).reshape(-1, 2)
        src = np.asarray(table.source, np.int64)
        kind = np.asarray(table.kind, np.int64)
        new = np.where(cmap[:, 0] == NEWCOMER, 1, np.where(cmap[:, 1] == NEWCOMER, 2, 0))
        self.newcomer_role = new                                       # B's role of the newcomer (0: both carry on)
        self.stay_role = np.where(new == 1, cmap[:, 1], cmap[:, 0])  # A's role of the (first) one who carries on
        rows = np.arange(n)
        both = rows[(new == 0) & (kind == TEMPORAL)]
        self.placement = np.full((n, 3), np.nan)       # B's placement in A's frame
        self.newcomer_slot = np.full((n, 3), np.nan)   # the newcomer's start pose in A's frame
        # spatial: the one carried through plays A until its first unit of B starts (the same unit at the same
        # frame: END ACTION = START ACTION), then B; frames after A's start
        self.switch = self.start.copy()
        spatial = rows[kind == SPATIAL]
        if spatial.size:
            tgt = np.asarray(table.target, np.int64)
            lead = np.array([data[b].lead[s - 1] for b, s in zip(tgt[spatial], (3 - new[spatial]), strict=True)],
                            np.int64)
            self.switch[spatial] = self.start[spatial] + lead
        self._place(table, data, both, rows[new > 0])
        self._successors = self._successor_lists(src, kind, rows, both, new)
        self._none = np.zeros(0, np.int64)
        reach = [np.hypot(*(data[a].root[:, :, :2] - self.newcomer_slot[r, :2]).reshape(-1, 2).T).max()
                 for a, r in zip(src[spatial], spatial, strict=True)]
        self.slot_reach = float(max(reach, default=0.0)) + 0.1      # m: newcomer slot to its patch's characters
        # per patch, its first max_rows spatial rows (padded with -1): for looking at many candidates at once
        self.spatial_rows = np.full((len(data), max(1, max_rows)), -1, np.int64)
        for i in range(len(data)):
            r = self.spatial(i)[:max_rows]
            self.spatial_rows[i, :r.size] = r
        # per patch, the latest frame (after its start) a spatial join onto it can launch at
        self.last_spatial_start = np.array(
            [int(self.start[self.spatial(i)[:max_rows]].max(initial=-10**9)) for i in range(len(data))], np.int64)

    def _place(self, table: ConnectivityTable, data: Sequence[PreparedPatch], both: np.ndarray,
               one: np.ndarray) -> None:
        """B's placement (and newcomer slot) in A's frame for rows ``both`` (both carry on) and ``one`` (newcomer)."""
        cmap = np.asarray(table.character_map, np.int64).reshape(-1, 2)
        src = np.asarray(table.source, np.int64)
        tgt = np.asarray(table.target, np.int64)
        kind = np.asarray(table.kind, np.int64)
        width = max([2, *(d.characters for d in data)])
        a_end = padded_roots(data, -1, width)
        b_start = padded_roots(data, 0, width)
        t_len = np.array([d.root.shape[0] for d in data], np.int64)
        # both carry on: B's role k is A's role cmap[k]
        if both.size:
            world = a_end[src[both][:, None], cmap[both] - 1]              # (R, 2, 3)
            self.placement[both] = fit_pose_pair(world, b_start[tgt[both], :2])
        if one.size:
            newcomer = self.newcomer_role[one]
            stay_b = 3 - newcomer
            stay_a = self.stay_role[one]
            # spatial: aligned where the one carried through switches (A's frame and B's of that shared unit)
            spatial = kind[one] == SPATIAL
            b_frame = np.where(spatial, self.switch[one] - self.start[one], 0)
            frame = np.where(spatial, np.clip(self.switch[one], 0, t_len[src[one]] - 1), t_len[src[one]] - 1)
            flat = np.concatenate([_pad(d.root, width) for d in data])         # all patches' frames
            offset = np.concatenate([[0], np.cumsum(t_len)[:-1]])
            carried = flat[offset[src[one]] + frame, stay_a - 1]
            b_frame = np.minimum(b_frame, t_len[tgt[one]] - 1)
            m = align_pose(carried, flat[offset[tgt[one]] + b_frame, stay_b - 1])
            self.placement[one] = m
            self.newcomer_slot[one] = compose_pose(m, b_start[tgt[one], newcomer - 1])

    def _successor_lists(self, src, kind, rows, both, new) -> dict[tuple[int, int, int], np.ndarray]:
        """Rows keyed (A, kind, who carries on), in table order.

        -1/-2 both carry on (listed for either of A's characters), 1/2 that
        character of A with a newcomer, 0 spatial.
        """
        temporal = kind == TEMPORAL
        parts = [(both, -1), (both, -2), (rows[temporal & (new > 0)], None), (rows[~temporal], 0)]
        r_all = np.concatenate([r for r, _ in parts])
        key = np.concatenate([np.full(r.size, k) if k is not None else self.stay_role[r] for r, k in parts])
        out: dict[tuple[int, int, int], np.ndarray] = {}
        if r_all.size:
            order = np.lexsort((r_all, key, kind[r_all], src[r_all]))
            r_all, key = r_all[order], key[order]
            group = np.stack([src[r_all], kind[r_all], key], axis=1)
            cuts = np.nonzero(np.any(np.diff(group, axis=0) != 0, axis=1))[0] + 1
            for chunk, g in zip(np.split(r_all, cuts), group[np.concatenate([[0], cuts])], strict=True):
                out[(int(g[0]), int(g[1]), int(g[2]))] = chunk
        return out

    def both_continue(self, patch: int, role: int) -> np.ndarray:
        """Temporal rows after ``patch`` in which both its characters carry on (listed for either ``role``)."""
        return self._successors.get((patch, TEMPORAL, -role), self._none)

    def with_newcomer(self, patch: int, role: int) -> np.ndarray:
        """Temporal rows after ``patch`` in which its character of ``role`` carries on with a newcomer."""
        return self._successors.get((patch, TEMPORAL, role), self._none)

    def spatial(self, patch: int) -> np.ndarray:
        """Spatial rows onto ``patch`` (a newcomer joins through one of its characters)."""
        return self._successors.get((patch, SPATIAL, 0), self._none)


def _pad(root: np.ndarray, width: int) -> np.ndarray:
    """Root poses (T, n, 3) padded with NaN to (T, width, 3)."""
    out = np.full((root.shape[0], width, 3), np.nan)
    out[:, :root.shape[1]] = root
    return out


def padded_roots(data: Sequence[PreparedPatch], frame: int, width: int) -> np.ndarray:
    """(N, width, 3) every patch's root poses at ``frame`` (0 first, -1 last), NaN past its characters."""
    return np.array([_pad(d.root[frame][None], width)[0] for d in data]).reshape(-1, width, 3)


def pair_rows(table: ConnectivityTable, characters: np.ndarray) -> ConnectivityTable:
    """The table's rows into two-character patches (``characters`` per patch, table order), maps of width 2."""
    if np.all(characters == 2) and table.character_map.reshape(len(table), -1).shape[1] == 2:
        return table
    keep = np.nonzero(characters[table.target] == 2)[0] if len(table) else np.zeros(0, np.int64)
    cmap = table.character_map.reshape(len(table), -1)[keep, :2]
    return replace(table, kind=table.kind[keep], source=table.source[keep], target=table.target[keep],
                   case=table.case[keep], character_map=cmap, time_offset=table.time_offset[keep],
                   placement=table.placement[keep])


class GroupRows:
    """Temporal rows into patches of three or four characters: A's character ``stay_role`` carries on as B's
    ``carried`` role, B's other roles are newcomers; B's placement in A's frame, the launch after A's start."""

    def __init__(self, table: ConnectivityTable, data: Sequence[PreparedPatch], characters: np.ndarray,
                 fps: float) -> None:
        rows = np.nonzero((characters[table.target] > 2) & (table.kind == TEMPORAL))[0] if len(table) else \
            np.zeros(0, np.int64)
        cmap = table.character_map.reshape(len(table), -1)[rows]
        self.source = np.asarray(table.source, np.int64)[rows]
        self.target = np.asarray(table.target, np.int64)[rows]
        self.start = np.round(np.asarray(table.time_offset, float)[rows] * fps).astype(np.int64)
        self.carried = np.argmax(cmap > 0, axis=1).astype(np.int64) + 1 if rows.size else np.zeros(0, np.int64)
        self.stay_role = cmap[np.arange(rows.size), self.carried - 1].astype(np.int64) if rows.size else \
            np.zeros(0, np.int64)
        width = max([2, *(d.characters for d in data)])
        a_end = padded_roots(data, -1, width)
        b_start = padded_roots(data, 0, width)
        self.placement = align_pose(a_end[self.source, self.stay_role - 1], b_start[self.target, self.carried - 1]) \
            if rows.size else np.zeros((0, 3))
        order = np.lexsort((np.arange(rows.size), self.stay_role, self.source))
        self._by: dict[tuple[int, int], np.ndarray] = {}
        for i in order:
            self._by.setdefault((int(self.source[i]), int(self.stay_role[i])), []).append(int(i))
        self._by = {k: np.array(v, np.int64) for k, v in self._by.items()}

    def after(self, patch: int, role: int) -> np.ndarray:
        """Rows after ``patch`` in which its character of ``role`` carries on into a group."""
        return self._by.get((patch, role), np.zeros(0, np.int64))


class PreparedPatches:
    """The composer's patches (in table order) precomputed, with the table's rows."""

    def __init__(self, patches: Sequence[InteractionPatch], table: ConnectivityTable, tracks: dict[str, UnitTrack],
                 fps: float, max_rows: int) -> None:
        self.patches = list(patches)
        if [p.name for p in self.patches] != list(table.patches):
            have = {q.name: q for q in patches}
            self.patches = [have[n] for n in table.patches if n in have]
        self.names = [p.name for p in self.patches]
        self.data = [prepare_patch(p, tracks) for p in self.patches]
        self.characters = np.array([d.characters for d in self.data], np.int64)
        self.pairs = self.characters == 2                  # the patches new pairs and the table's rows use
        self.groups = np.nonzero(self.characters > 2)[0]   # patches of three or four characters
        self.start_configs = np.array([p.start_config for p in self.patches], float).reshape(-1, 3)
        # characters 1 and 2 of every patch (new pairs mask the groups out with ``pairs``)
        self.start_poses = np.array([d.start_pose[:2] for d in self.data], object).reshape(-1, 2)
        self.centres = np.array([d.centre for d in self.data]).reshape(-1, 3)
        self.start_roots = np.array([d.root[0, :2] for d in self.data]).reshape(-1, 2, 3)
        self.rows = TableRows(pair_rows(table, self.characters), self.data, fps, max_rows)
        self.group_rows = GroupRows(table, self.data, self.characters, fps)
        # every role's start pose (ground and standard), padded to four roles: for filling a group's roles at once
        self.role_roots = padded_roots(self.data, 0, 4)
        self.role_poses = np.array([tuple(d.start_pose) + ("",) * (4 - d.characters) for d in self.data],
                                   object).reshape(-1, 4)
        self._standing: dict[str, np.ndarray] = {}

    def __len__(self) -> int:
        return len(self.data)

    def role_slot(self, patch: int, placement: np.ndarray, role: int) -> np.ndarray:
        """Where the character of ``role`` (1, 2) starts ``patch`` placed by ``placement``: its ground pose."""
        return compose_pose(placement, self.data[patch].root[0, role - 1])

    def standing_torso(self, pose3: np.ndarray, pose: str) -> np.ndarray:
        """Torso points (2, 3) of a character standing in ``pose`` at ground pose ``pose3``."""
        local = self._standing.get(pose)
        if local is None:
            local = np.array([[0.0, 0.95, 0.0], [0.0, 1.45, 0.0]])
            for d in self.data:
                k = 0 if d.start_pose[0] == pose else 1 if d.start_pose[1] == pose else -1
                if k >= 0:
                    m = align_pose(np.zeros(3), d.root[0, k])
                    local = place_points(m, d.torso[0, k].astype(np.float64))
                    break
            self._standing[pose] = local
        return place_points(np.asarray(pose3, float), local).astype(np.float32)

    def opening_pair(self) -> tuple[tuple[str, str], list[int]]:
        """The commonest pair of start poses and the patches that start in it (scenes open with those)."""
        pairs = [d.start_pose for d in self.data if d.characters == 2]
        opening = max(sorted(set(pairs)), key=pairs.count) if pairs else ("", "")
        return opening, [i for i, d in enumerate(self.data) if d.start_pose == opening]

    def walk_pose(self, walkable: Sequence[str] | dict) -> str:
        """The commonest patch start pose among ``walkable`` poses (else the commonest start pose)."""
        starts = [p for d in self.data for p in d.start_pose]
        walk = [p for p in starts if p in walkable]
        if walk:
            return max(sorted(set(walk)), key=walk.count)
        starts = [d.start_pose[0] for d in self.data] + [d.start_pose[1] for d in self.data]
        return max(sorted(set(starts)), key=starts.count) if starts else ""
