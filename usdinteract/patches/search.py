"""Search-tree expansion and vectorized evaluation of candidate interactions for one pattern.

For each character the action graph is expanded into the unit paths whose
labels follow its entries (patterns of three or four characters:
:mod:`usdinteract.patches.group_search`); candidates are the product of both characters'
paths with a grid of initial conditions (r, theta1, theta2, delay) centred on
the launch parameters. All candidates of a path pair are evaluated at once by
broadcasting over (delay, placement, frame): no per-frame Python loop.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from ..ground import TORSO_RADIUS, rotate_xz, segment_distance, wrap_angle
from .patch import InteractionPatch, PatchActor
from .patterns import Pattern
from .schedule import frame_index, schedule
from .strikes import LAND_DISTANCE, is_hit, point_segment_distance
from .tracks import BONE_POINTS, P, UnitTrack

DISTANCE_BAND = (0.55, 1.9)  # m; root distance that still reads as an interaction
MISS_BAND = (0.15, 0.40)     # m; an avoided strike passes this close to the target
MAX_PATHS = 48               # per character, to bound the tree on large libraries
KEEP_PER_PAIR = 64
HIT_TARGET = {"hit_head": ("head",), "knockdown": ("head",), "hit_body": ("chest",), "fall": ("chest",)}
# Where a strike may land (or must narrowly miss) when the reaction does not say.
BODY_TARGETS = ("head", "chest", "hips", "l_knee", "r_knee")
REFINE_SEEDS = 3
# One unit of each cost is an error a viewer notices: 10 cm off target, 3 frames
# off the beat, 10 cm outside the distance band, 30 degrees off facing.
SCALE = {"contact": 0.10, "distance": 0.10, "orientation": np.pi / 6, "timing": 0.10}
MISS_LABELS = {"avoid", "dodge", "block"}


@dataclass
class PathTrack:
    """Units of one character chained end to start, in that character's start frame."""

    units: list[UnitTrack]
    starts: np.ndarray     # (m,) frame offset of each unit in the path
    points: np.ndarray     # (L, P, 3)
    heading: np.ndarray    # (L,)

    @property
    def frames(self) -> int:
        return self.points.shape[0]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(u.name for u in self.units)


def chain(units: list[UnitTrack]) -> PathTrack:
    """Concatenate units; each starts where (and as) the previous one ended, sharing that frame."""
    starts, pts, heads = [], [], []
    tx = tz = th = 0.0
    offset = 0
    for k, u in enumerate(units):
        x, z = rotate_xz(u.points[..., 0], u.points[..., 2], th)
        placed = np.stack([x + tx, u.points[..., 1], z + tz], axis=-1)
        h = u.heading + th
        if k:
            placed, h = placed[1:], h[1:]
        starts.append(offset if k == 0 else offset - 1)
        pts.append(placed)
        heads.append(h)
        ex, ez = rotate_xz(np.float64(u.end[0]), np.float64(u.end[1]), th)
        tx, tz, th = tx + float(ex), tz + float(ez), th + float(u.end[2])
        offset += u.frames - (1 if k else 0)
    return PathTrack(list(units), np.array(starts), np.concatenate(pts), wrap_angle(np.concatenate(heads)))


def enumerate_paths(labels: list[str], tracks: dict[str, UnitTrack], limit: int = MAX_PATHS) -> list[PathTrack]:
    """All unit sequences whose labels follow ``labels`` and that are continuous in the graph."""
    by_label: dict[str, list[UnitTrack]] = {}
    for t in sorted(tracks.values(), key=lambda t: t.name):
        by_label.setdefault(t.label, []).append(t)
    out: list[list[UnitTrack]] = []

    def grow(prefix: list[UnitTrack]) -> None:
        if len(out) >= limit:
            return
        if len(prefix) == len(labels):
            out.append(list(prefix))
            return
        for t in by_label.get(labels[len(prefix)], []):
            if not prefix or prefix[-1].end_pose == t.start_pose:
                grow([*prefix, t])

    grow([])
    return [chain(p) for p in out]


def _grid(center: float, spec: tuple[float, float, int], absolute: bool = False) -> np.ndarray:
    lo, hi, n = spec
    base = 0.0 if absolute else center
    return base + np.linspace(lo, hi, n)


@dataclass
class _Pairing:
    attacker: int          # 1 or 2
    attack_unit: int       # index in the attacker's path
    reaction_unit: int     # index in the defender's path, or -1
    reaction_label: str


def _occurrence_index(pattern: Pattern) -> list[tuple[int, int]]:
    """(char, index in that char's path) per pattern entry."""
    count = {1: 0, 2: 0}
    out = []
    for c, _ in pattern.entries:
        out.append((c, count[c]))
        count[c] += 1
    return out


def _pairings(pattern: Pattern, kinds: dict[int, list[str]]) -> list[_Pairing]:
    """Each attack paired with the next reaction of the other character that follows it."""
    occ = _occurrence_index(pattern)
    out = []
    used = set()
    for i, (c, k) in enumerate(occ):
        if kinds[c][k] != "attack":
            continue
        react = -1
        label = ""
        for j in range(i + 1, len(occ)):
            c2, k2 = occ[j]
            if c2 != c and kinds[c2][k2] == "reaction" and (c2, k2) not in used:
                react, label = k2, pattern.entries[j][1]
                used.add((c2, k2))
                break
            if c2 == c and kinds[c2][k2] == "attack":
                break
        out.append(_Pairing(c, k, react, label))
    return out


@dataclass
class Candidates:
    """Scores and terms of every candidate of one path pair (flattened delay x r x theta1 x theta2)."""

    path1: PathTrack
    path2: PathTrack
    delay: np.ndarray      # (N,) frames
    r: np.ndarray
    theta1: np.ndarray
    theta2: np.ndarray
    valid: np.ndarray      # hard constraints
    order_ok: np.ndarray
    penetration_free: np.ndarray
    terms: dict[str, np.ndarray]
    score: np.ndarray
    unit_starts: dict[int, np.ndarray]   # (N, m) global start frame of each unit, per character
    # (N,) the largest distance (m) of a hit's blow to the struck region's bones (0: no hit to land)
    land_distance: np.ndarray | None = None
    lands: np.ndarray | None = None       # (N,) every hit lands within LAND_DISTANCE (a hard constraint)


def _receive_map(pattern: Pattern, paths: dict[int, PathTrack]) -> dict:
    kinds = {c: [u.kind for u in paths[c].units] for c in (1, 2)}
    out = {}
    for pr in _pairings(pattern, kinds):
        if pr.reaction_unit >= 0:
            att = paths[pr.attacker].units[pr.attack_unit]
            rea = paths[3 - pr.attacker].units[pr.reaction_unit]
            out[(3 - pr.attacker, pr.reaction_unit)] = (pr.attacker, pr.attack_unit, max(att.key, 0),
                                                        max(rea.receive, 0))
    return out


def _timeline(pattern: Pattern, path1: PathTrack, path2: PathTrack, delays: np.ndarray):
    """Unit starts per character (D, m), total frames, and the frame index of each path (D, T)."""
    paths = {1: path1, 2: path2}
    frames = {c: np.array([u.frames for u in paths[c].units]) for c in (1, 2)}
    first = {1: np.maximum(0, -delays), 2: np.maximum(0, delays)}
    starts = schedule(_occurrence_index(pattern), frames, _receive_map(pattern, paths), first)
    total = int(max(np.max(starts[c][:, -1] + frames[c][-1]) for c in (1, 2)))
    idx = {c: frame_index(starts[c], paths[c].starts, frames[c], total) for c in (1, 2)}
    return starts, total, idx


def launch_centre(pattern: Pattern, path1: PathTrack, path2: PathTrack) -> tuple[float, float, float, float]:
    """(r, theta1, theta2, delay in frames) that make the first attack effective, from launch data."""
    paths = {1: path1, 2: path2}
    kinds = {c: [u.kind for u in paths[c].units] for c in (1, 2)}
    pairs = _pairings(pattern, kinds)
    if not pairs:
        return 1.2, 0.0, 0.0, 0.0
    pr = pairs[0]
    att = paths[pr.attacker].units[pr.attack_unit]
    # the blow's point in the attacker's path frame: walk-ins and earlier units move it
    path_att = paths[pr.attacker]
    key_pt = path_att.points[path_att.starts[pr.attack_unit] + max(att.key, 0),
                             att.effector if att.effector >= 0 else P["r_hand"]]
    reach = float(np.hypot(key_pt[0], key_pt[2]))
    bearing = float(np.arctan2(key_pt[0], key_pt[2]))
    th_att, th_def = bearing, 0.0
    t_att = paths[pr.attacker].starts[pr.attack_unit] + max(att.key, 0)
    d = 0.0
    if pr.reaction_unit >= 0:
        dfd = paths[3 - pr.attacker]
        rea = dfd.units[pr.reaction_unit]
        t_def = dfd.starts[pr.reaction_unit] + max(rea.receive, 0)
        # defender start - attacker start so that the blow lands as the reaction takes it
        d = float(t_att - t_def)
    if pr.attacker == 1:
        return reach, th_att, th_def, d
    return reach, th_def, th_att, -d


def pattern_grid(pattern: Pattern, path1: PathTrack, path2: PathTrack, fps: float):
    """(r, theta1, theta2, delay frames) axes of the sampling grid centred on the launch parameters."""
    r0, t10, t20, d0 = launch_centre(pattern, path1, path2)
    rg = pattern.ranges
    rs = _grid(r0, rg["r"], pattern.r_absolute)
    t1s = _grid(t10, rg["theta1"])
    t2s = _grid(t20, rg["theta2"])
    lo, hi, n = rg["delay"]
    delays = np.round(d0 + np.linspace(lo, hi, n) * fps)
    return rs, t1s, t2s, delays


def evaluate_pair(pattern: Pattern, path1: PathTrack, path2: PathTrack, fps: float, grid=None) -> Candidates:
    """Evaluate every initial condition of the grid (default: ``pattern_grid``) for one pair of paths at once."""
    rs, t1s, t2s, delays = grid if grid is not None else pattern_grid(pattern, path1, path2, fps)
    rs = np.unique(np.asarray(rs, dtype=np.float64))
    rs = rs[rs > 2 * TORSO_RADIUS]
    t1s = np.unique(np.asarray(t1s, dtype=np.float64))
    t2s = np.unique(np.asarray(t2s, dtype=np.float64))
    delays = np.unique(np.round(np.asarray(delays)).astype(np.int64))

    R, T1, T2 = np.meshgrid(rs, t1s, t2s, indexing="ij")
    R, T1, T2 = R.ravel(), T1.ravel(), T2.ravel()
    x2, z2 = R * np.sin(T1), R * np.cos(T1)
    h2 = wrap_angle(T1 + np.pi - T2)                                 # (G,)

    starts_g, total, idx = _timeline(pattern, path1, path2, delays)
    paths_len = {1: path1.units[-1].frames, 2: path2.units[-1].frames}
    i1, i2 = idx[1], idx[2]
    a = path1.points[i1]                                             # (D, T, P, 3)
    b_loc = path2.points[i2]                                         # (D, T, P, 3)
    ha = path1.heading[i1]                                           # (D, T)
    hb = path2.heading[i2][:, None, :] + h2[None, :, None]           # (D, G, T)

    def place_b(idx: list[int]) -> np.ndarray:
        """Character 2's points ``idx`` in the patch frame: (D, G, T, len(idx), 3)."""
        q = b_loc[:, :, idx]                                          # (D, T, k, 3)
        c = np.cos(h2)[None, :, None, None]
        s = np.sin(h2)[None, :, None, None]
        qx, qy, qz = q[..., 0][:, None], q[..., 1][:, None], q[..., 2][:, None]
        x = c * qx + s * qz + x2[None, :, None, None]
        z = -s * qx + c * qz + z2[None, :, None, None]
        return np.stack([x, np.broadcast_to(qy, x.shape), z], axis=-1)

    D, G = len(delays), len(R)
    # hard: torso penetration at any frame (hips-neck capsules)
    ta = a[:, None, :, [P["hips"], P["neck"]]]                       # (D, 1, T, 2, 3)
    tb = place_b([P["hips"], P["neck"]])                             # (D, G, T, 2, 3)
    dist = segment_distance(ta[..., 0, :], ta[..., 1, :], tb[..., 0, :], tb[..., 1, :])
    # the timeline spans the longest delay: frames past a candidate's own end are not part of it
    n_live = np.maximum(*(starts_g[c][:, -1] + paths_len[c] for c in (1, 2)))   # (D,)
    live = (np.arange(total)[None, :] < n_live[:, None])[:, None, :]            # (D, 1, T)
    pen_free = np.all((dist >= 2 * TORSO_RADIUS) | ~live, axis=-1)             # (D, G)

    # hard: start order of the pattern's entries
    occ = _occurrence_index(pattern)
    entry_t = np.stack([starts_g[c][:, k] for c, k in occ], axis=1)  # (D, n)
    order_ok = np.all(np.diff(entry_t, axis=1) >= 0, axis=1)        # (D,)

    # soft terms (costs; lower is better)
    paths = {1: path1, 2: path2}
    kinds = {c: [u.kind for u in paths[c].units] for c in (1, 2)}
    contact = np.zeros((D, G))
    timing = np.zeros((D, 1))
    land = np.zeros((D, G))
    for pr in _pairings(pattern, kinds):
        att = paths[pr.attacker].units[pr.attack_unit]
        if att.effector < 0:
            continue
        t_key = np.clip(starts_g[pr.attacker][:, pr.attack_unit] + max(att.key, 0), 0, total - 1)
        targets = [P[t] for t in HIT_TARGET.get(pr.reaction_label, BODY_TARGETS)]
        rows = np.arange(D)
        if pr.attacker == 1:
            eff = a[rows, t_key, att.effector][:, None, None, :]                  # (D, 1, 1, 3)
            tgt = place_b(targets)[rows, :, t_key]                                # (D, G, k, 3)
        else:
            eff = place_b([att.effector])[rows, :, t_key]                         # (D, G, 1, 3)
            tgt = a[rows, t_key][:, targets][:, None]                             # (D, 1, k, 3)
        dd = np.min(np.linalg.norm(eff - tgt, axis=-1), axis=-1)                  # (D, G)
        if pr.reaction_unit >= 0 and is_hit(pr.reaction_label):
            land = np.maximum(land, _bone_distance(pr, paths, eff, a, place_b, rows, t_key))
        if pr.reaction_label in MISS_LABELS:
            contact += np.maximum(0, MISS_BAND[0] - dd) + np.maximum(0, dd - MISS_BAND[1])
        else:
            contact += dd
        if pr.reaction_unit >= 0:
            dfd = 3 - pr.attacker
            rea = paths[dfd].units[pr.reaction_unit]
            t_rec = starts_g[dfd][:, pr.reaction_unit] + max(rea.receive, 0)
            timing += (np.abs(t_rec - t_key) / fps)[:, None]

    ra = a[:, None, :, P["root"]]                                    # (D, 1, T, 3)
    rb = place_b([P["root"]])[..., 0, :]                             # (D, G, T, 3)
    dx, dz = rb[..., 0] - ra[..., 0], rb[..., 2] - ra[..., 2]
    rd = np.hypot(dx, dz)
    n_frames = n_live[:, None]
    band = np.maximum(0, DISTANCE_BAND[0] - rd) + np.maximum(0, rd - DISTANCE_BAND[1])
    distance = np.sum(band * live, axis=-1) / n_frames
    bearing12 = np.arctan2(dx, dz)
    th1 = wrap_angle(bearing12 - ha[:, None, :])
    th2 = wrap_angle(bearing12 + np.pi - hb)
    orientation = np.sum((np.abs(th1) + np.abs(th2)) * live, axis=-1) / n_frames / 2

    w = pattern.weights
    costs = {"contact": contact, "distance": distance, "orientation": orientation,
             "timing": np.broadcast_to(timing, (D, G))}
    terms = {k: -w[k] * v / SCALE[k] for k, v in costs.items()}
    score = sum(terms.values())
    lands = land <= LAND_DISTANCE
    valid = pen_free & order_ok[:, None] & lands
    dd_, gg = np.meshgrid(delays, np.arange(G), indexing="ij")
    flat = lambda v: np.ascontiguousarray(np.broadcast_to(v, (D, G))).ravel()  # noqa: E731
    return Candidates(
        path1=path1, path2=path2, delay=dd_.ravel(), r=R[gg.ravel()], theta1=T1[gg.ravel()], theta2=T2[gg.ravel()],
        valid=flat(valid), order_ok=flat(order_ok[:, None]), penetration_free=flat(pen_free),
        terms={k: flat(v) for k, v in terms.items()}, score=flat(score),
        unit_starts={c: np.repeat(starts_g[c], G, axis=0) for c in (1, 2)},
        land_distance=flat(land), lands=flat(lands),
    )


def _bone_distance(pr: _Pairing, paths: dict[int, PathTrack], eff: np.ndarray, a: np.ndarray, place_b,
                   rows: np.ndarray, t_key: np.ndarray) -> np.ndarray:
    """(D, G) distance of the attacking joint ``eff`` at the key frame to the struck region's bones.

    Only bones real in every unit of the defender's path count, so this is never
    below the distance to the skeleton's own bones of that region (the stage measure).
    """
    dfd = 3 - pr.attacker
    region = paths[dfd].units[pr.reaction_unit].region
    mask = np.logical_and.reduce([u.head_bones if region == "head" else u.body_bones for u in paths[dfd].units])
    bones = BONE_POINTS[mask]
    if len(bones) == 0:
        return np.full(eff.shape[:2] if pr.attacker == 2 else (len(rows), 1), np.inf)
    ends = [int(i) for i in bones.ravel()]
    if pr.attacker == 1:
        seg = place_b(ends)[rows, :, t_key]                                       # (D, G, 2B, 3)
    else:
        seg = a[rows, t_key][:, ends][:, None]                                    # (D, 1, 2B, 3)
    seg = seg.reshape(*seg.shape[:-2], len(bones), 2, 3)
    return np.min(point_segment_distance(eff, seg[..., 0, :], seg[..., 1, :]), axis=-1)


def _config(p1: np.ndarray, h1: float, p2: np.ndarray, h2: float) -> np.ndarray:
    dx, dz = p2[0] - p1[0], p2[2] - p1[2]
    b = np.arctan2(dx, dz)
    return np.array([np.hypot(dx, dz), wrap_angle(b - h1), wrap_angle(b + np.pi - h2)], dtype=np.float64)


def _is_duplicate(c: tuple, kept: list[tuple]) -> bool:
    for k in kept:
        if (c[0], c[1]) == (k[0], k[1]) and abs(c[2] - k[2]) < 0.1 and abs(c[3] - k[3]) < 0.15 \
                and abs(c[4] - k[4]) < 0.15 and abs(c[5] - k[5]) < 3:
            return True
    return False


def search_pattern(pattern: Pattern, tracks: dict[str, UnitTrack], fps: float,
                   top_k: int | None = None) -> list[InteractionPatch]:
    """The best ``top_k`` distinct patches for one pattern (fewer when few candidates survive).

    Patterns of three or four characters go to
    :func:`usdinteract.patches.group_search.search_group_pattern`.
    """
    if len(pattern.characters) > 2:
        from .group_search import search_group_pattern  # it builds on this module's paths and terms

        return search_group_pattern(pattern, tracks, fps, top_k)
    k = top_k or pattern.top_k
    paths1 = enumerate_paths(pattern.labels_of(1), tracks)
    paths2 = enumerate_paths(pattern.labels_of(2), tracks)
    pool = []
    for p1, p2 in itertools.product(paths1, paths2):
        grid = pattern_grid(pattern, p1, p2, fps)
        coarse = evaluate_pair(pattern, p1, p2, fps, grid)
        batches = [coarse]
        for i in _refine_seeds(coarse, REFINE_SEEDS):
            batches.append(evaluate_pair(pattern, p1, p2, fps, _local_grid(coarse, i, grid)))
        for cand in batches:
            for i in _best(cand, KEEP_PER_PAIR):
                pool.append((float(cand.score[i]), cand, int(i)))
    pool.sort(key=lambda x: (-x[0], x[1].path1.names, x[1].path2.names, x[2]))
    kept: list[tuple] = []
    patches: list[InteractionPatch] = []
    for _score, cand, i in pool:
        sig = (cand.path1.names, cand.path2.names, cand.r[i], cand.theta1[i], cand.theta2[i], cand.delay[i])
        if _is_duplicate(sig, kept):
            continue
        kept.append(sig)
        patches.append(_make_patch(pattern, cand, i, len(patches), fps))
        if len(patches) == k:
            break
    return patches


def _best(cand: Candidates, n: int) -> np.ndarray:
    idx = np.nonzero(cand.valid)[0]
    return idx[np.argsort(-cand.score[idx], kind="stable")[:n]]


def _refine_seeds(cand: Candidates, n: int) -> np.ndarray:
    """The best valid candidates, then those whose only fault is a blow that misses, nearest first."""
    best = _best(cand, n)
    if len(best) >= n or cand.land_distance is None:
        return best
    near = np.nonzero(cand.penetration_free & cand.order_ok & ~cand.lands)[0]
    near = near[np.argsort(cand.land_distance[near], kind="stable")[: n - len(best)]]
    return np.concatenate([best, near])


def _step(axis: np.ndarray, default: float) -> float:
    u = np.unique(axis)
    return float(np.min(np.diff(u))) if u.size > 1 else default


def _local_grid(cand: Candidates, i: int, grid) -> tuple:
    """A finer grid spanning one coarse step around candidate ``i``."""
    rs, t1s, t2s, _ = grid
    dr, d1, d2 = _step(rs, 0.1), _step(t1s, 0.1), _step(t2s, 0.1)
    return (
        cand.r[i] + np.linspace(-dr / 2, dr / 2, 5),
        cand.theta1[i] + np.linspace(-d1 / 2, d1 / 2, 5),
        cand.theta2[i] + np.linspace(-d2 / 2, d2 / 2, 3),
        cand.delay[i] + np.arange(-2, 3),
    )


def _make_patch(pattern: Pattern, cand: Candidates, i: int, rank: int, fps: float) -> InteractionPatch:
    r, t1, t2 = float(cand.r[i]), float(cand.theta1[i]), float(cand.theta2[i])
    paths = {1: cand.path1, 2: cand.path2}
    starts = {c: cand.unit_starts[c][i] for c in (1, 2)}
    frames = {c: np.array([u.frames for u in paths[c].units]) for c in (1, 2)}
    total = int(max(starts[c][-1] + frames[c][-1] for c in (1, 2)))
    x2, z2 = r * np.sin(t1), r * np.cos(t1)
    h2 = float(wrap_angle(t1 + np.pi - t2))

    def placed_root(c: int, t: int):
        j = int(frame_index(starts[c], paths[c].starts, frames[c], total)[t])
        q = paths[c].points[j, P["root"]]
        h = float(paths[c].heading[j])
        if c == 1:
            return q, h
        x, z = rotate_xz(q[0], q[2], h2)
        return np.array([x + x2, 0.0, z + z2]), h + h2

    def config_at(t: int) -> np.ndarray:
        a, ha = placed_root(1, t)
        b, hb = placed_root(2, t)
        return _config(a, ha, b, hb)

    actors = tuple(
        PatchActor(
            char=c,
            units=list(paths[c].names),
            start_times=[float(st / fps) for st in starts[c]],
            start_pose=paths[c].units[0].start_pose,
            end_pose=paths[c].units[-1].end_pose,
        )
        for c in (1, 2)
    )
    terms = {k: float(v[i]) for k, v in cand.terms.items()}
    return InteractionPatch(
        name=f"{pattern.name}_{rank}", pattern=pattern.name, entries=list(pattern.entries), actors=actors,
        r=r, theta1=t1, theta2=t2, delay=float(cand.delay[i]) / fps, start_config=config_at(0),
        end_config=config_at(total - 1), duration=(total - 1) / fps, score=float(cand.score[i]), terms=terms,
        fps=fps,
    )
