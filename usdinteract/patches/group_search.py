"""The search for patterns of three or four characters: the game tree expanded for every character.

Character 1 starts at the origin facing +Z; every other character k starts at
its own (r, theta1, theta2, delay) relative to character 1 (character 2's are
the patch's fields, a third or fourth character's its PatchActor's). The grid
of N characters is the product of N - 1 per-actor grids, far too many to
evaluate whole, so the actors are added one at a time (a beam search):

1. actor k's grid is centred on the launch parameters of its first pairing
   (attack and the reaction it meets) with an actor already placed, its
   *partner* (character 1 when it has none), in the partner's frame;
2. every state of the beam times that grid is evaluated at once, vectorised
   over states and frames, against all actors placed so far, on the pattern's
   entries of those actors: torso penetration for every pair, contact per
   attacker and target, timing per reaction, distance and facing per
   interacting pair, room (``SPACING``) between the others, the entries'
   start order;
3. the best ``BEAM`` states go on to the next actor; with the last actor the
   evaluation is the whole pattern's, and each actor's placement of the best
   states is then refined on a finer grid around it, holding the others.

Per-actor grids are the pattern's ranges sampled more coarsely
(``GROUP_COUNTS``). Unit paths are the 2-character search's
(:func:`usdinteract.patches.search.enumerate_paths`), at most
``GROUP_PATHS`` per character.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from ..ground import TORSO_RADIUS, compose_pose, rotate_xz, segment_distance, wrap_angle
from .patch import InteractionPatch, PatchActor, placement_of
from .patterns import Pattern
from .schedule import frame_index, schedule
from .search import (
    BODY_TARGETS,
    DISTANCE_BAND,
    HIT_TARGET,
    MISS_BAND,
    MISS_LABELS,
    SCALE,
    PathTrack,
    enumerate_paths,
)
from .strikes import LAND_DISTANCE, is_hit, point_segment_distance
from .tracks import BONE_POINTS, P, UnitTrack

GROUP_PATHS = 3          # unit paths per character (their product is searched)
BEAM = 6                 # states kept after each actor is added
REFINE = 3               # best final states whose placements are refined
KEEP_PER_COMBO = 16      # candidates per path combination offered to the final choice
GROUP_COUNTS = {"r": 5, "theta1": 5, "theta2": 3, "delay": 7}   # samples per range and actor (at most)
TORSO = [P["hips"], P["neck"], P["root"]]
FLANK = 1.4              # rad each way: bearings from a partner someone else already faces
FLANK_COUNT = 9
SPACING = 0.7            # m between the roots of two characters that do not fight each other (soft)
DUPLICATE_DELAY = 6      # frames: patches closer than this in every launch (and 10 cm, 0.15 rad) are one


@dataclass(frozen=True)
class Pairing:
    """An attack entry and the reaction entry of another character that meets it (-1: none)."""

    attacker: int
    attack_unit: int
    target: int              # the defender's character (0: none)
    reaction_unit: int
    reaction_label: str


def occurrences(entries: tuple[tuple[int, str], ...]) -> list[tuple[int, int]]:
    """(char, index in that char's path) per entry."""
    count: dict[int, int] = {}
    out = []
    for c, _ in entries:
        out.append((c, count.get(c, 0)))
        count[c] = count.get(c, 0) + 1
    return out


def pairings(entries: tuple[tuple[int, str], ...], kinds: dict[int, list[str]]) -> list[Pairing]:
    """Each attack paired with the next unused reaction of another character that follows it.

    The 2-character search's rule, with "the other character" read as any
    other (the attack meets the first of them to react), so two attackers on
    one defender pair with its successive reactions.
    """
    occ = occurrences(entries)
    out, used = [], set()
    for i, (c, k) in enumerate(occ):
        if kinds[c][k] != "attack":
            continue
        target, react, label = 0, -1, ""
        for j in range(i + 1, len(occ)):
            c2, k2 = occ[j]
            if c2 != c and kinds[c2][k2] == "reaction" and (c2, k2) not in used:
                target, react, label = c2, k2, entries[j][1]
                used.add((c2, k2))
                break
            if c2 == c and kinds[c2][k2] == "attack":
                break
        out.append(Pairing(c, k, target, react, label))
    return out


def link_order(chars: tuple[int, ...], pairs: list[Pairing]) -> list[tuple[int, int, Pairing | None]]:
    """(character, partner, their first pairing) in the order the beam adds them, from character 1 on.

    Each next character is the first (by pattern order of its pairings) that
    attacks or is attacked by one already placed; one that meets nobody
    placed is placed against character 1 without a pairing.
    """
    placed = [chars[0]]
    out = []
    while len(placed) < len(chars):
        link = next(((p.target if p.attacker in placed else p.attacker, p) for p in pairs
                     if p.target and (p.attacker in placed) != (p.target in placed)), None)
        if link is None:
            k = next(c for c in chars if c not in placed)
            out.append((k, chars[0], None))
        else:
            k, pr = link
            out.append((k, pr.attacker if pr.attacker != k else pr.target, pr))
        placed.append(out[-1][0])
    return out


def launch_offsets(pair: Pairing | None, partner: int, paths: dict[int, PathTrack]) -> tuple[float, float, float, float]:
    """(r, theta1, theta2, delay frames) of the later character in its partner's frame, from launch data.

    As :func:`usdinteract.patches.search.launch_centre`: the blow's reach
    and bearing from the attacker, the defender facing it, the defender's
    start shifted so that the blow lands as the reaction takes it.
    """
    if pair is None:
        return 1.2, 0.0, 0.0, 0.0
    path_att = paths[pair.attacker]
    att = path_att.units[pair.attack_unit]
    key_pt = path_att.points[path_att.starts[pair.attack_unit] + max(att.key, 0),
                             att.effector if att.effector >= 0 else P["r_hand"]]
    reach = float(np.hypot(key_pt[0], key_pt[2]))
    bearing = float(np.arctan2(key_pt[0], key_pt[2]))
    t_att = path_att.starts[pair.attack_unit] + max(att.key, 0)
    dfd = paths[pair.target]
    rea = dfd.units[pair.reaction_unit]
    d = float(t_att - (dfd.starts[pair.reaction_unit] + max(rea.receive, 0)))   # defender start - attacker start
    if pair.attacker == partner:
        return reach, bearing, 0.0, d
    return reach, 0.0, bearing, -d


def actor_grid(pattern: Pattern, centre: tuple[float, float, float, float], fps: float,
               counts: dict[str, int] = GROUP_COUNTS, flank: bool = False) -> np.ndarray:
    """(G, 4) r, theta1, theta2, delay (frames) around ``centre``: the pattern's ranges, sampled coarsely.

    ``flank``: the partner already faces someone, so the bearing from it
    (theta1) spans +-``FLANK`` instead (the second attacker comes from the side).
    """
    axes = []
    for key, c in zip(("r", "theta1", "theta2", "delay"), centre, strict=True):
        lo, hi, n = pattern.ranges[key]
        offs = np.linspace(lo, hi, min(n, counts[key]))
        if key == "theta1" and flank:
            offs = np.linspace(-FLANK, FLANK, FLANK_COUNT)
        if key == "delay":
            axes.append(np.round(c + offs * fps))
        else:
            axes.append((0.0 if key == "r" and pattern.r_absolute else c) + offs)
    axes[0] = axes[0][axes[0] > 2 * TORSO_RADIUS]
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=1)


@dataclass
class GroupCandidates:
    """Evaluated states: per state every placed actor's pose and delay, hard constraints, terms and score."""

    poses: np.ndarray          # (S, n, 3) start (x, z, heading) in the patch frame, per actor
    delays: np.ndarray         # (S, n) launch frame relative to character 1
    valid: np.ndarray          # (S,)
    terms: dict[str, np.ndarray]
    score: np.ndarray
    starts: dict[int, np.ndarray]   # per character (S, m) global start frame of each unit


def evaluate_group(pattern: Pattern, chars: tuple[int, ...], paths: dict[int, PathTrack], poses: np.ndarray,
                   delays: np.ndarray, fps: float) -> GroupCandidates:
    """Score every state (``poses`` (S, n, 3), ``delays`` (S, n)) of characters ``chars`` on their entries at once."""
    entries = tuple(e for e in pattern.entries if e[0] in chars)
    occ = occurrences(entries)
    kinds = {c: [u.kind for u in paths[c].units] for c in chars}
    pairs = pairings(entries, kinds)
    frames = {c: np.array([u.frames for u in paths[c].units]) for c in chars}
    receive = {(p.target, p.reaction_unit): (p.attacker, p.attack_unit,
                                             max(paths[p.attacker].units[p.attack_unit].key, 0),
                                             max(paths[p.target].units[p.reaction_unit].receive, 0))
               for p in pairs if p.reaction_unit >= 0}
    delays = np.asarray(delays, np.int64)
    first = delays - delays.min(axis=1, keepdims=True)
    starts = schedule(occ, frames, receive, {c: first[:, i] for i, c in enumerate(chars)})
    n_live = np.max([starts[c][:, -1] + frames[c][-1] for c in chars], axis=0)      # (S,)
    total = int(n_live.max())
    S = len(delays)
    rows = np.arange(S)
    live = np.arange(total)[None, :] < n_live[:, None]                                # (S, T)
    idx = {c: frame_index(starts[c], paths[c].starts, frames[c], total) for c in chars}

    def place(c: int, q: np.ndarray) -> np.ndarray:
        """Points (S, ..., 3) of character ``c``'s path frame in the patch frame."""
        pose = poses[:, chars.index(c)]
        shape = (S,) + (1,) * (q.ndim - 2)
        h = pose[:, 2].reshape(shape)
        x, z = rotate_xz(q[..., 0], q[..., 2], h)
        return np.stack([x + pose[:, 0].reshape(shape), q[..., 1], z + pose[:, 1].reshape(shape)], axis=-1)

    body = {c: place(c, paths[c].points[:, TORSO][idx[c]]) for c in chars}             # (S, T, 3, 3)
    heading = {c: wrap_angle(paths[c].heading[idx[c]] + poses[:, i, 2][:, None]) for i, c in enumerate(chars)}
    pen_free = np.ones(S, bool)
    # ground discs first (midpoint, half the projected length): 3-D capsule distance is never below the gap
    # between them, so only frames whose discs come within two radii need the exact distance
    mid = {c: 0.5 * (body[c][:, :, 0, ::2] + body[c][:, :, 1, ::2]) for c in chars}
    half = {c: 0.5 * np.hypot(*(body[c][:, :, 1, ::2] - body[c][:, :, 0, ::2]).transpose(2, 0, 1)) for c in chars}
    for a, b in itertools.combinations(chars, 2):
        gap = np.hypot(*(mid[a] - mid[b]).transpose(2, 0, 1)) - half[a] - half[b]
        s_, t_ = np.nonzero((gap < 2 * TORSO_RADIUS) & live)
        if s_.size:
            d = segment_distance(body[a][s_, t_, 0], body[a][s_, t_, 1], body[b][s_, t_, 0], body[b][s_, t_, 1])
            pen_free[s_[d < 2 * TORSO_RADIUS]] = False
    entry_t = np.stack([starts[c][:, k] for c, k in occ], axis=1)
    order_ok = np.all(np.diff(entry_t, axis=1) >= 0, axis=1)

    contact = np.zeros(S)
    timing = np.zeros(S)
    land = np.zeros(S)
    interacting = set()
    for pr in pairs:
        att = paths[pr.attacker].units[pr.attack_unit]
        if pr.target:
            interacting.add((min(pr.attacker, pr.target), max(pr.attacker, pr.target)))
        if att.effector < 0 or not pr.target:
            continue
        t_key = np.clip(starts[pr.attacker][:, pr.attack_unit] + max(att.key, 0), 0, total - 1)
        eff = place(pr.attacker, paths[pr.attacker].points[idx[pr.attacker][rows, t_key], att.effector][:, None])
        targets = [P[t] for t in HIT_TARGET.get(pr.reaction_label, BODY_TARGETS)]
        tgt = place(pr.target, paths[pr.target].points[idx[pr.target][rows, t_key]][:, targets])
        dd = np.min(np.linalg.norm(eff - tgt, axis=-1), axis=-1)
        if is_hit(pr.reaction_label):
            land = np.maximum(land, _bone_distance(pr, paths, eff, place, idx[pr.target][rows, t_key]))
        if pr.reaction_label in MISS_LABELS:
            contact += np.maximum(0, MISS_BAND[0] - dd) + np.maximum(0, dd - MISS_BAND[1])
        else:
            contact += dd
        rea = paths[pr.target].units[pr.reaction_unit]
        t_rec = starts[pr.target][:, pr.reaction_unit] + max(rea.receive, 0)
        timing += np.abs(t_rec - t_key) / fps
    for k, p, _ in link_order(chars, pairs):
        interacting.add((min(p, k), max(p, k)))
    distance = np.zeros(S)
    orientation = np.zeros(S)
    for a, b in sorted(interacting):
        ra, rb = body[a][:, :, 2], body[b][:, :, 2]
        dx, dz = rb[..., 0] - ra[..., 0], rb[..., 2] - ra[..., 2]
        rd = np.hypot(dx, dz)
        band = np.maximum(0, DISTANCE_BAND[0] - rd) + np.maximum(0, rd - DISTANCE_BAND[1])
        distance += np.sum(band * live, axis=1) / n_live
        bearing = np.arctan2(dx, dz)
        th1 = wrap_angle(bearing - heading[a])
        th2 = wrap_angle(bearing + np.pi - heading[b])
        orientation += np.sum((np.abs(th1) + np.abs(th2)) * live, axis=1) / n_live / 2
    # characters that do not fight each other keep a shoulder's width apart (the torso capsules alone let
    # two attackers stand arm in arm): the shortfall counts as distance cost
    spacing = np.zeros(S)
    for a, b in itertools.combinations(chars, 2):
        if (a, b) in interacting:
            continue
        rd = np.hypot(*(body[b][:, :, 2, ::2] - body[a][:, :, 2, ::2]).transpose(2, 0, 1))
        spacing += np.sum(np.maximum(0, SPACING - rd) * live, axis=1) / n_live
    n_pairs = max(1, len(interacting))
    w = pattern.weights
    costs = {"contact": contact, "distance": distance / n_pairs + spacing, "orientation": orientation / n_pairs,
             "timing": timing}
    terms = {k: -w[k] * v / SCALE[k] for k, v in costs.items()}
    # hits that land: every hit's blow reaches the struck region's bones (as the 2-character search)
    return GroupCandidates(poses=poses, delays=delays, valid=pen_free & order_ok & (land <= LAND_DISTANCE),
                           terms=terms, score=sum(terms.values()), starts=starts)


def _bone_distance(pr: Pairing, paths: dict[int, PathTrack], eff: np.ndarray, place, frame: np.ndarray) -> np.ndarray:
    """(S,) distance of the attacking joint ``eff`` (S, 1, 3) at the key frame to the struck region's bones.

    Only bones real in every unit of the defender's path count (as
    :func:`usdinteract.patches.search.evaluate_pair` has it); ``frame`` (S,)
    is the defender's path frame shown at the key frame.
    """
    dfd = paths[pr.target]
    region = dfd.units[pr.reaction_unit].region
    mask = np.logical_and.reduce([u.head_bones if region == "head" else u.body_bones for u in dfd.units])
    bones = BONE_POINTS[mask]
    if len(bones) == 0:
        return np.full(len(frame), np.inf)
    seg = place(pr.target, dfd.points[frame][:, bones.ravel()]).reshape(len(frame), len(bones), 2, 3)
    return np.min(point_segment_distance(eff, seg[..., 0, :], seg[..., 1, :]), axis=-1)


def _grow(poses: np.ndarray, delays: np.ndarray, partner_index: int, grid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every state (B, n, 3)/(B, n) times ``grid`` (G, 4, in the partner's frame): (B*G, n+1, 3), (B*G, n+1)."""
    b, g = len(poses), len(grid)
    local = np.stack(placement_of(grid[:, 0], grid[:, 1], grid[:, 2]), axis=-1)                 # (G, 3)
    world = compose_pose(poses[:, partner_index][:, None, :], local[None])                       # (B, G, 3)
    new_d = delays[:, partner_index][:, None] + grid[None, :, 3]                                 # (B, G)
    out_p = np.concatenate([np.repeat(poses, g, axis=0), world.reshape(b * g, 1, 3)], axis=1)
    out_d = np.concatenate([np.repeat(delays, g, axis=0), new_d.reshape(b * g, 1)], axis=1)
    return out_p, out_d.astype(np.int64)


def _top(cand: GroupCandidates, n: int) -> np.ndarray:
    """The ``n`` best states, valid ones first (a beam never empties before the whole pattern is judged)."""
    key = np.where(cand.valid, cand.score, cand.score - 1e6)
    return np.argsort(-key, kind="stable")[:n]


def _take(cand: GroupCandidates, i: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return cand.poses[i], cand.delays[i]


def search_group(pattern: Pattern, paths: dict[int, PathTrack], fps: float) -> GroupCandidates:
    """The beam search over one combination of unit paths: its best states, refined (module doc).

    Columns of the result's ``poses``/``delays`` are characters 1..N in order.
    """
    chars = pattern.characters
    kinds = {c: [u.kind for u in paths[c].units] for c in chars}
    links = link_order(chars, pairings(pattern.entries, kinds))
    order = (chars[0], *(k for k, _, _ in links))
    poses, delays = np.zeros((1, 1, 3)), np.zeros((1, 1), np.int64)
    grids = {}
    cand = None
    for n, (k, partner, pair) in enumerate(links, start=1):
        engaged = any(p == partner or q == partner for q, p, _ in links[:n - 1])
        grids[k] = actor_grid(pattern, launch_offsets(pair, partner, paths), fps, flank=engaged)
        poses, delays = _grow(poses, delays, order.index(partner), grids[k])
        cand = evaluate_group(pattern, order[:n + 1], paths, poses, delays, fps)
        poses, delays = _take(cand, _top(cand, BEAM))
    assert cand is not None
    pool = [cand]
    for i in _top(cand, REFINE):
        if not cand.valid[i]:
            continue
        for k, partner, _ in links:
            pool.append(evaluate_group(pattern, order, paths,
                                       *_refined(cand, int(i), k, partner, order, grids[k]), fps))
    back = [order.index(c) for c in chars]
    return GroupCandidates(
        poses=np.concatenate([c.poses for c in pool])[:, back], delays=np.concatenate([c.delays for c in pool])[:, back],
        valid=np.concatenate([c.valid for c in pool]), score=np.concatenate([c.score for c in pool]),
        terms={t: np.concatenate([c.terms[t] for c in pool]) for t in pool[0].terms},
        starts={c: np.concatenate([p.starts[c] for p in pool]) for c in chars},
    )


def _refined(cand: GroupCandidates, i: int, k: int, partner: int, chars: tuple[int, ...],
             grid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """States around state ``i`` moving only actor ``k``: half a coarse step each way, in its partner's frame."""
    ki, pi = chars.index(k), chars.index(partner)
    pose_p, pose_k = cand.poses[i, pi], cand.poses[i, ki]
    # actor k in its partner's frame: (r, theta1, theta2) of the state
    dx, dz = rotate_xz(pose_k[0] - pose_p[0], pose_k[1] - pose_p[1], -pose_p[2])
    r = float(np.hypot(dx, dz))
    t1 = float(np.arctan2(dx, dz))
    t2 = float(wrap_angle(t1 + np.pi - (pose_k[2] - pose_p[2])))
    step = [float(np.min(np.diff(u))) if u.size > 1 else 0.1 for u in (np.unique(grid[:, j]) for j in range(3))]
    axes = [r + np.linspace(-step[0] / 2, step[0] / 2, 3), t1 + np.linspace(-step[1] / 2, step[1] / 2, 3),
            t2 + np.linspace(-step[2] / 2, step[2] / 2, 3), np.arange(-2, 3, dtype=float)]
    axes[0] = axes[0][axes[0] > 2 * TORSO_RADIUS]
    mesh = np.stack([m.ravel() for m in np.meshgrid(*axes, indexing="ij")], axis=1)
    local = np.stack(placement_of(mesh[:, 0], mesh[:, 1], mesh[:, 2]), axis=-1)
    poses = np.repeat(cand.poses[i][None], len(mesh), axis=0)
    poses[:, ki] = compose_pose(pose_p[None], local)
    delays = np.repeat(cand.delays[i][None], len(mesh), axis=0)
    delays[:, ki] = cand.delays[i, ki] + mesh[:, 3].astype(np.int64)
    return poses, delays


def initial_of(pose: np.ndarray, delay_frames: float, fps: float) -> tuple[float, float, float, float]:
    """(r, theta1, theta2, delay s) of a start pose (x, z, heading) relative to character 1 at the origin."""
    r = float(np.hypot(pose[0], pose[1]))
    t1 = float(np.arctan2(pose[0], pose[1]))
    t2 = float(wrap_angle(t1 + np.pi - pose[2]))
    return r, t1, t2, float(delay_frames) / fps


def search_group_pattern(pattern: Pattern, tracks: dict[str, UnitTrack], fps: float,
                         top_k: int | None = None) -> list[InteractionPatch]:
    """The best ``top_k`` distinct patches of a pattern of three or four characters."""
    k = top_k or pattern.top_k
    chars = pattern.characters
    per_char = [enumerate_paths(pattern.labels_of(c), tracks, GROUP_PATHS) for c in chars]
    pool = []
    for combo in itertools.product(*per_char):
        paths = dict(zip(chars, combo, strict=True))
        cand = search_group(pattern, paths, fps)
        ok = np.nonzero(cand.valid)[0]
        for i in ok[np.argsort(-cand.score[ok], kind="stable")[:KEEP_PER_COMBO]]:
            pool.append((float(cand.score[i]), tuple(p.names for p in combo), paths, cand, int(i)))
    pool.sort(key=lambda x: (-x[0], x[1], x[4]))
    kept: list[tuple] = []
    out: list[InteractionPatch] = []
    for _score, names, paths, cand, i in pool:
        sig = (names, cand.poses[i], cand.delays[i])
        if any(s[0] == names and np.all(np.abs(s[1][:, :2] - sig[1][:, :2]) < 0.1)
               and np.all(np.abs(wrap_angle(s[1][:, 2] - sig[1][:, 2])) < 0.15)
               and np.all(np.abs(s[2] - sig[2]) < DUPLICATE_DELAY) for s in kept):
            continue
        kept.append(sig)
        out.append(_make_patch(pattern, paths, cand, i, len(out), fps))
        if len(out) == k:
            break
    return out


def _config(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(r, theta1, theta2) of root poses ``a``, ``b`` (x, z, heading)."""
    dx, dz = b[0] - a[0], b[1] - a[1]
    bearing = np.arctan2(dx, dz)
    return np.array([np.hypot(dx, dz), wrap_angle(bearing - a[2]), wrap_angle(bearing + np.pi - b[2])], np.float64)


def _make_patch(pattern: Pattern, paths: dict[int, PathTrack], cand: GroupCandidates, i: int, rank: int,
                fps: float) -> InteractionPatch:
    chars = pattern.characters
    starts = {c: cand.starts[c][i] for c in chars}
    frames = {c: np.array([u.frames for u in paths[c].units]) for c in chars}
    total = int(max(starts[c][-1] + frames[c][-1] for c in chars))
    delays = cand.delays[i] - cand.delays[i, 0]

    def root_at(c: int, t: int) -> np.ndarray:
        j = int(frame_index(starts[c], paths[c].starts, frames[c], total)[t])
        q = paths[c].points[j, P["root"]]
        pose = cand.poses[i, chars.index(c)]
        x, z = rotate_xz(q[0], q[2], pose[2])
        return np.array([x + pose[0], z + pose[1], wrap_angle(paths[c].heading[j] + pose[2])])

    initials = {c: initial_of(cand.poses[i, chars.index(c)], delays[chars.index(c)], fps) for c in chars[1:]}
    actors = tuple(
        PatchActor(char=c, units=list(paths[c].names), start_times=[float(st / fps) for st in starts[c]],
                   start_pose=paths[c].units[0].start_pose, end_pose=paths[c].units[-1].end_pose,
                   initial=initials[c] if c > 2 else None)
        for c in chars
    )
    r, t1, t2, d = initials[2]
    return InteractionPatch(
        name=f"{pattern.name}_{rank}", pattern=pattern.name, entries=list(pattern.entries), actors=actors,
        r=r, theta1=t1, theta2=t2, delay=d,
        start_config=_config(root_at(1, 0), root_at(2, 0)), end_config=_config(root_at(1, total - 1),
                                                                             root_at(2, total - 1)),
        duration=(total - 1) / fps, score=float(cand.score[i]), terms={t: float(v[i]) for t, v in cand.terms.items()},
        fps=fps,
    )
