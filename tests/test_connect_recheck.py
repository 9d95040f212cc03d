"""Independent re-check of the connectivity table against a library written to USD and read back.

The library, its patches and its connectivity layer are written with the
project's writers and read back (``read_library``, ``read_patches``,
``read_connectivity``); then, for a seeded sample of 500 table entries and
500 non-entries, both patches are re-placed from the stored data and the
seed's TEMPORAL CONCATENATION / SPATIAL COMBINATION are re-tested.

Two libraries: the built-in one with every pattern of its example file (the
suite's shared ``builtin_connected`` stage: its table is ``build_connectivity``
of the in-memory patches), and (when the mocap is present) a Bandai one with a
few patterns at coarse sampling (its table built from the stage by
``api.connect``), both checked on all six temporal and five spatial disjuncts.

``usdinteract.connect`` only builds the table under test; the re-check uses
nothing from it (nor the patch search's chaining, scheduling or capsule
code): the trajectories are rebuilt from
the read-back clips' joint positions and headings, ground points are
complex numbers ``z + i x`` (a heading ``h`` faces ``exp(i h)``, so turning
by ``yaw`` is multiplying by ``exp(i yaw)``), and the capsule distance is
the minimum over the interior critical point and the four endpoint-to-segment
distances rather than the clamped closed form the builder uses.

Non-entries are sampled so that most of them are *near misses* - every pose
key of the disjunct matches (or the unit runs align) and only the
configuration tolerance, the "not both continue" clause or a collision rules
them out - so a builder that skipped a test would be caught; a smaller share
are pruned by pose or action keys alone.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from helpers import BANDAI_PATTERNS_FILE

from usdinteract import api
from usdinteract.patches import generate_patches, read_patterns
from usdinteract.usd.connectivity_io import read_connectivity
from usdinteract.usd.library_io import read_library, write_library
from usdinteract.usd.patches_io import read_patches, write_patches

THR = 2 * 0.11 + 0.02      # two torso radii + the collision margin (DESIGN: torso capsules, COLLISION)
N_ENTRIES = N_NON = 500
MIN_PER_CASE = 25          # every (kind, case) present gets at least this many sampled entries (or all it has)
NEAR_SHARE = 0.8           # share of non-entries that pass every pose / action key
SLACK = 1e-6               # tolerances are inclusive up to the float32 the library stores configurations in


# --- geometry, from scratch --------------------------------------------------------------------
def wrap(a):
    return np.angle(np.exp(1j * np.asarray(a, float)))


def point_seg(p, a, b):
    """Distance from points p to segments ab, (..., 3)."""
    d = b - a
    dd = np.maximum(np.einsum("...k,...k", d, d), 1e-18)
    t = np.clip(np.einsum("...k,...k", p - a, d) / dd, 0.0, 1.0)
    return np.linalg.norm(p - (a + t[..., None] * d), axis=-1)


def capsule_axis_distance(a0, a1, b0, b1):
    """Closest distance between segments a0a1 and b0b1 (..., 3): interior critical point or an endpoint case."""
    u, v, w = a1 - a0, b1 - b0, a0 - b0
    uu, vv, uv = (np.einsum("...k,...k", x, y) for x, y in ((u, u), (v, v), (u, v)))
    uw, vw = np.einsum("...k,...k", u, w), np.einsum("...k,...k", v, w)
    det = uu * vv - uv * uv
    ok = det > 1e-12
    safe = np.where(ok, det, 1.0)
    s = (uv * vw - vv * uw) / safe
    t = (uu * vw - uv * uw) / safe
    inside = ok & (s >= 0) & (s <= 1) & (t >= 0) & (t <= 1)
    interior = np.linalg.norm(w + s[..., None] * u - t[..., None] * v, axis=-1)
    ends = np.stack([point_seg(a0, b0, b1), point_seg(a1, b0, b1), point_seg(b0, a0, a1), point_seg(b1, a0, a1)])
    return np.where(inside, np.minimum(interior, ends.min(0)), ends.min(0))


def to_c(x, z):
    return np.asarray(z) + 1j * np.asarray(x)


def turn(points, pos: complex, yaw: float):
    """Points (..., 3) of a frame placed at ground position ``pos`` with heading ``yaw``."""
    c = to_c(points[..., 0], points[..., 2]) * np.exp(1j * yaw) + pos
    return np.stack([c.imag, points[..., 1], c.real], axis=-1)


# --- a patch re-placed from the stored data --------------------------------------------------
@dataclasses.dataclass
class Placed:
    torso: np.ndarray    # (T, 2 chars, 2 (hips, neck), 3) in the patch frame
    ground: np.ndarray   # (T, 2) complex root positions
    heading: np.ndarray  # (T, 2)
    frames: int


def unit_motion(lib, unit):
    """Hips/neck (F, 2, 3) and root (F complex, F heading) of a unit, root at 0 facing +Z at its first frame."""
    clip = lib.clips[unit.clip]
    roles = clip.skeleton.roles
    hips = roles["hips"]
    neck = roles.get("neck", roles.get("head", hips))
    pos = clip.positions[unit.start: unit.end + 1]
    head = clip.headings()[unit.start: unit.end + 1]
    g = to_c(pos[:, hips, 0], pos[:, hips, 2])
    yaw = -head[0]
    torso = turn(pos[:, [hips, neck]] - np.array([g[0].imag, 0.0, g[0].real]), 0j, yaw)
    return torso, (g - g[0]) * np.exp(1j * yaw), head - head[0]


def place_patch(lib, units, patch) -> Placed:
    """Both actors over the patch: units chained end to start (junction frame shared), poses held while waiting."""
    fps = patch.fps
    total = int(round(patch.duration * fps)) + 1
    torso = np.zeros((total, 2, 2, 3))
    ground = np.zeros((total, 2), complex)
    heading = np.zeros((total, 2))
    for actor in patch.actors:
        seq_t, seq_g, seq_h, first = [], [], [], []
        pos, yaw, n = 0j, 0.0, 0
        for k, name in enumerate(actor.units):
            t, g, h = unit_motion(lib, units[name])
            pt, pg, ph = turn(t, pos, yaw), g * np.exp(1j * yaw) + pos, h + yaw
            first.append(n - 1 if k else 0)
            if k:
                pt, pg, ph = pt[1:], pg[1:], ph[1:]
            seq_t.append(pt)
            seq_g.append(pg)
            seq_h.append(ph)
            n += len(pg)
            pos, yaw = pg[-1], ph[-1]
        path_t, path_g, path_h = np.concatenate(seq_t), np.concatenate(seq_g), np.concatenate(seq_h)
        lengths = [len(unit_motion(lib, units[u])[1]) for u in actor.units]
        starts = [int(round(s * fps)) for s in actor.start_times]
        idx = np.zeros(total, int)
        for f in range(total):
            k = max(0, min(sum(s <= f for s in starts) - 1, len(starts) - 1))
            idx[f] = first[k] + min(max(f - starts[k], 0), lengths[k] - 1)
        if actor.char == 1:
            at, ah = 0j, 0.0
        else:
            at = patch.r * np.exp(1j * patch.theta1)
            ah = patch.theta1 + np.pi - patch.theta2
        c = actor.char - 1
        torso[:, c] = turn(path_t[idx], at, ah)
        ground[:, c] = path_g[idx] * np.exp(1j * ah) + at
        heading[:, c] = wrap(path_h[idx] + ah)
    return Placed(torso, ground, heading, total)


def relation(pl: Placed, f: int) -> np.ndarray:
    """(r, theta1, theta2) at frame f (DESIGN Eq. 2)."""
    d = pl.ground[f, 1] - pl.ground[f, 0]
    bearing = np.angle(d)
    return np.array([abs(d), wrap(bearing - pl.heading[f, 0]), wrap(bearing + np.pi - pl.heading[f, 1])])


def alignment(pa: Placed, fa: int, ca: int, pb: Placed, fb: int, cb: int):
    """(offset complex, yaw) putting B's character cb at frame fb onto A's ca at frame fa."""
    yaw = float(wrap(pa.heading[fa, ca - 1] - pb.heading[fb, cb - 1]))
    return pa.ground[fa, ca - 1] - pb.ground[fb, cb - 1] * np.exp(1j * yaw), yaw


def min_gap(xa: np.ndarray, xb: np.ndarray, off: complex, yaw: float) -> float:
    """Smallest torso axis distance between frames xa (M, 2, 3) and xb (M, 2, 3) of B placed by (off, yaw)."""
    yb = turn(xb, off, yaw)
    return float(capsule_axis_distance(xa[:, 0], xa[:, 1], yb[:, 0], yb[:, 1]).min())


# --- the seed's rules, re-read --------------------------------------------------------------
# temporal case -> the (A char, B char) pairs that carry on; cases 2-5: one carries on,
# the other of A leaves and the other of B is a newcomer.
CARRY = {0: ((1, 1), (2, 2)), 1: ((1, 2), (2, 1)), 2: ((1, 1),), 3: ((1, 2),), 4: ((2, 1),), 5: ((2, 2),)}
SPATIAL_CASE = {(1, 1): 0, (2, 1): 1, (1, 2): 2, (2, 2): 3}


class World:
    """Read-back library, patches and table, with the re-check rules over them."""

    def __init__(self, lib, patches, table):
        self.lib, self.table = lib, table
        by_name = {p.name: p for p in patches}
        self.patches = [by_name[n] for n in table.patches]
        self.units = {u.name: u for u in lib.units}
        self.placed = [place_patch(lib, self.units, p) for p in self.patches]
        self.fps = lib.fps
        self.r_tol, self.a_tol = table.r_tolerance, table.angle_tolerance
        self.gaps: list[float] = []   # every torso gap a decision rested on, to report how close to THR
        self.entries = {}
        for e in range(len(table)):
            self.entries[self._key(int(table.kind[e]), int(table.source[e]), int(table.target[e]),
                                   int(table.case[e]), tuple(int(x) for x in table.character_map[e]),
                                   float(table.time_offset[e]))] = e

    def _key(self, kind, a, b, case, cmap, offset_s):
        return (kind, a, b, case, cmap, int(round(offset_s * self.fps)) if kind == 1 else 0)

    # temporal -------------------------------------------------------------------------------
    def pose_ok(self, a, b, i, j) -> bool:
        return self.patches[a].actor(i).end_pose == self.patches[b].actor(j).start_pose

    def relation_ok(self, a, b, crossed) -> bool:
        e = relation(self.placed[a], self.placed[a].frames - 1)
        s = relation(self.placed[b], 0)
        if crossed:
            s = s[[0, 2, 1]]
        r_tol, a_tol = self.r_tol + SLACK, self.a_tol + SLACK
        return bool(abs(e[0] - s[0]) <= r_tol and abs(wrap(e[1] - s[1])) <= a_tol and abs(wrap(e[2] - s[2])) <= a_tol)

    def both_carry(self, a, b, crossed) -> bool:
        pairs = CARRY[1] if crossed else CARRY[0]
        return all(self.pose_ok(a, b, i, j) for i, j in pairs) and self.relation_ok(a, b, crossed)

    def temporal_keys_pass(self, a, b, case) -> bool:
        """Every pose key the disjunct needs matches (what pruning by pose keys tests)."""
        return all(self.pose_ok(a, b, i, j) for i, j in CARRY[case])

    def temporal(self, a, b, case):
        """(holds, why, entry tuple, placement) for A -> B under temporal disjunct ``case``."""
        A, B = self.placed[a], self.placed[b]
        i, j = CARRY[case][0]
        cmap = [0, 0]
        for ci, cj in CARRY[case]:
            cmap[cj - 1] = ci
        key = self._key(0, a, b, case, tuple(cmap), 0.0)
        place = alignment(A, A.frames - 1, i, B, 0, j)
        if not self.temporal_keys_pass(a, b, case):
            return False, "pose", key, place
        if case < 2:
            return (True, "ok", key, place) if self.relation_ok(a, b, case == 1) else (False, "relation", key, place)
        if self.both_carry(a, b, i != j):
            return False, "both carry on", key, place
        # the leaver holds its last pose while B plays; the newcomer must not touch it
        leaver = np.broadcast_to(A.torso[-1, 2 - i], (B.frames, 2, 3))
        gap = min_gap(leaver, B.torso[:, 2 - j], *place)
        self.gaps.append(gap)
        return (gap >= THR, "ok" if gap >= THR else "collision", key, place)

    # spatial --------------------------------------------------------------------------------
    def _run(self, p, c, lo, hi):
        actor = self.patches[p].actor(c)
        f = [int(round(t * self.fps)) for t in actor.start_times[lo:hi]]
        return [(u, x - f[0]) for u, x in zip(actor.units[lo:hi], f, strict=True)], f[0]

    def alignments(self, a, b):
        """Every candidate spatial alignment of A and B by unit runs: (case, cmap, offset frames, fa, fb, i, j, longest)."""
        out = []
        A, B = self.placed[a], self.placed[b]
        for i in (1, 2):
            la = len(self.patches[a].actor(i).units)
            for j in (1, 2):
                lb = len(self.patches[b].actor(j).units)
                cmap = (i, 0) if j == 1 else (0, i)
                longest = True
                for k in range(min(la, lb), 0, -1):      # END ACTION[A(i)] = START ACTION[B(j)]
                    ra, fa = self._run(a, i, la - k, la)
                    rb, fb = self._run(b, j, 0, k)
                    if ra == rb:
                        out.append((SPATIAL_CASE[i, j], cmap, fa - fb, fa, fb, i, j, longest))
                        longest = False
                rb, fb = self._run(b, j, 0, lb)
                for p0 in range(la - lb + 1):             # SUBSET[B, A]
                    ra, fa = self._run(a, i, p0, p0 + lb)
                    if ra == rb and fa - fb >= 0 and fa - fb + B.frames <= A.frames:
                        out.append((4, cmap, fa - fb, fa, fb, i, j, True))
        return out

    def spatial_collides(self, a, b, al) -> tuple[bool, tuple]:
        _case, _cmap, off, fa, fb, i, j, _ = al
        A, B = self.placed[a], self.placed[b]
        place = alignment(A, fa, i, B, fb, j)
        t = np.arange(max(0, off), min(A.frames - 1, off + B.frames - 1) + 1)
        gap = min_gap(A.torso[t, 2 - i], B.torso[t - off, 2 - j], *place) if t.size else np.inf
        self.gaps.append(gap)
        return gap < THR, place

    def spatial(self, a, b, case, cmap, off):
        """(holds, why, placement) of the spatial entry (a, b, case, cmap, offset frames)."""
        why, place = "no aligned run", None
        for al in self.alignments(a, b):
            if (al[0], al[1], al[2]) != (case, cmap, off):
                continue
            if not al[7]:
                why = "shorter overlap"
                continue
            hit, place = self.spatial_collides(a, b, al)
            if not hit:
                return True, "ok", place
            why = "collision"
        return False, why, place


# --- sampling ------------------------------------------------------------------------------------
def sample_entries(world: World, rng) -> np.ndarray:
    t = world.table
    strata = {}
    for e in range(len(t)):
        strata.setdefault((int(t.kind[e]), int(t.case[e])), []).append(e)
    chosen = []
    for k in sorted(strata):
        rows = strata[k]
        chosen += list(rng.choice(rows, min(len(rows), MIN_PER_CASE), replace=False))
    rest = np.setdiff1d(np.arange(len(t)), chosen)
    n = min(N_ENTRIES, len(t)) - len(chosen)
    chosen += list(rng.choice(rest, max(n, 0), replace=False))
    return np.array(sorted(int(e) for e in chosen))


def sample_non_entries(world: World, rng, n_total: int = N_NON):
    """(kind, a, b, case, cmap, offset frames, pool) tuples not in the table, mostly near misses."""
    n = len(world.patches)
    temporal_near, temporal_pruned = [], []
    for a in range(n):
        for b in range(n):
            for case in range(6):
                (temporal_near if world.temporal_keys_pass(a, b, case) else temporal_pruned).append((a, b, case))
    stored_t = {(k[1], k[2], k[3]) for k in world.entries if k[0] == 0}
    temporal_near = [x for x in temporal_near if x not in stored_t]
    temporal_pruned = [x for x in temporal_pruned if x not in stored_t]
    stored_s = {(k[1], k[2], k[3], k[4], k[5]) for k in world.entries if k[0] == 1}
    spatial_near = sorted({(a, b, al[0], al[1], al[2]) for a in range(n) for b in range(n)
                           for al in world.alignments(a, b)} - stored_s)
    n_near = int(round(n_total * NEAR_SHARE))
    # near misses: temporal and spatial in proportion to their pools, at least a quarter each when available
    n_sn = min(len(spatial_near), max(n_near // 4, int(n_near * len(spatial_near)
                                                       / max(1, len(spatial_near) + len(temporal_near)))))
    n_tn = min(len(temporal_near), n_near - n_sn)
    picks = [("temporal near", temporal_near, n_tn), ("spatial near", spatial_near, n_sn)]
    out = []
    for pool, rows, k in picks:
        for r in rng.choice(len(rows), k, replace=False):
            x = rows[int(r)]
            out.append((0, *x, None, 0, pool) if len(x) == 3 else (1, *x, pool))
    # pruned by keys: temporal pairs whose poses do not chain, spatial tuples whose runs do not align
    n_rest = n_total - len(out)
    n_tp = min(len(temporal_pruned), n_rest - n_rest // 3)
    for r in rng.choice(len(temporal_pruned), n_tp, replace=False):
        out.append((0, *temporal_pruned[int(r)], None, 0, "temporal pruned"))
    while len(out) < n_total:
        a, b = (int(x) for x in rng.integers(n, size=2))
        case = int(rng.integers(5))
        i, j = ((1, 1), (2, 1), (1, 2), (2, 2))[case] if case < 4 else (int(rng.integers(1, 3)), int(rng.integers(1, 3)))
        cmap = (i, 0) if j == 1 else (0, i)
        off = int(rng.integers(-world.placed[b].frames, world.placed[a].frames))
        x = (a, b, case, cmap, off)
        if x in stored_s or x in spatial_near:
            continue
        out.append((1, *x, "spatial pruned"))
    return out


# --- fixtures ------------------------------------------------------------------------------------
def read_back_world(root: Path) -> tuple[World, dict]:
    """Read library, patches and connectivity layer back from the stage; re-place the patches."""
    timings = {}
    t0 = time.perf_counter()
    back_lib = read_library(root)
    back_patches = read_patches(root)
    table = read_connectivity(root)
    timings["read back"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    w = World(back_lib, back_patches, table)
    timings["re-place"] = time.perf_counter() - t0
    return w, timings


# Bandai: four patterns of the example file plus side-by-side variants of the two greetings
# (partner at +-90 degrees instead of in front), so that spatial combinations - a third
# character joining at the side - exist; coarse sampling keeps the search to about a second.
BANDAI_PATTERNS = ("jab_step_back", "high_kick_step_back", "bow_greeting", "call_respond")
BANDAI_RANGES = {"r": (-0.2, 0.2, 3), "theta1": (-0.3, 0.3, 3), "theta2": (-0.3, 0.3, 3), "delay": (-0.2, 0.2, 3)}


def write_bandai_library(lib, root: Path) -> dict:
    """Write the library and the patches of the patterns above; build the table from the stage
    (``api.connect``). Returns the timings."""
    by_name = {p.name: p for p in read_patterns(BANDAI_PATTERNS_FILE, set(lib.labels()))}
    pats = [dataclasses.replace(by_name[n], ranges=BANDAI_RANGES, top_k=4) for n in BANDAI_PATTERNS]
    for n in ("bow_greeting", "call_respond"):
        for side, bearing in (("left", -np.pi / 2), ("right", np.pi / 2)):
            pats.append(dataclasses.replace(by_name[n], name=f"{n}_{side}", top_k=4,
                                            ranges={**BANDAI_RANGES, "theta1": (bearing - 0.2, bearing + 0.2, 3)}))
    t0 = time.perf_counter()
    patches = generate_patches(lib, pats, workers=2, progress=False)
    took = {"patches": time.perf_counter() - t0}
    t0 = time.perf_counter()
    write_library(lib, root)
    write_patches(root, lib, patches)
    api.connect(root, progress=False)
    took["write + connect"] = time.perf_counter() - t0
    return took


@pytest.fixture(scope="module", params=["builtin", "bandai"])
def world(request):
    took = {}
    if request.param == "bandai":
        lib = request.getfixturevalue("bandai_lib")

        def build(d: Path) -> None:
            (d / "timings.json").write_text(json.dumps(write_bandai_library(lib, d / "LIB.usda")))

        folder = request.getfixturevalue("build_once")("recheck-bandai", build)   # once per run
        root, took = folder / "LIB.usda", json.loads((folder / "timings.json").read_text())
    else:
        # the shared built-in stage: every pattern's patches, the table build_connectivity made of them
        root = request.getfixturevalue("builtin_connected")
    w, timings = read_back_world(root)
    print(f"{request.param}: {len(w.patches)} patches, {len(w.table)} entries;",
          ", ".join(f"{k} {v:.2f} s" for k, v in {**took, **timings}.items()))
    return request.param, w


# --- the checks ----------------------------------------------------------------------------------
def check_replacement(world: World) -> None:
    """The re-placed patches reproduce their stored start/end configurations."""
    for p, pl in zip(world.patches, world.placed, strict=True):
        for got, want in ((relation(pl, 0), p.start_config), (relation(pl, pl.frames - 1), p.end_config)):
            assert abs(got[0] - want[0]) < 1e-6 and np.all(np.abs(wrap(got[1:] - want[1:])) < 1e-6), p.name


def check_entries(world: World, rows: np.ndarray) -> Counter:
    t = world.table
    seen = Counter()
    for e in rows:
        a, b, case = int(t.source[e]), int(t.target[e]), int(t.case[e])
        cmap = tuple(int(x) for x in t.character_map[e])
        where = (int(e), world.patches[a].name, world.patches[b].name, case)
        if t.kind[e] == 0:
            holds, why, key, place = world.temporal(a, b, case)
            assert holds, (*where, why)
            assert key[4] == cmap, where
            assert float(t.time_offset[e]) == pytest.approx(world.patches[a].duration, abs=1e-5), where
            seen["temporal", case] += 1
        else:
            off = int(round(float(t.time_offset[e]) * world.fps))
            assert abs(off / world.fps - float(t.time_offset[e])) < 1e-4, where
            holds, why, place = world.spatial(a, b, case, cmap, off)
            assert holds, (*where, why)
            seen["spatial", case] += 1
        dx, dz, yaw = (float(v) for v in t.placement[e])
        assert abs(complex(dz, dx) - place[0]) < 1e-4 and abs(wrap(yaw - place[1])) < 1e-4, (*where, place)
    return seen


def check_non_entries(world: World, rows) -> Counter:
    seen = Counter()
    for kind, a, b, case, cmap, off, pool in rows:
        where = (world.patches[a].name, world.patches[b].name, kind, case, cmap, off)
        if kind == 0:
            holds, why, _key, _ = world.temporal(a, b, case)
        else:
            holds, why, _ = world.spatial(a, b, case, cmap, off)
        assert not holds, where
        seen[pool, why] += 1
    return seen


def test_replaced_patches_match_stored_configurations(world):
    check_replacement(world[1])


def test_500_entries_recheck(world):
    name, w = world
    rows = sample_entries(w, np.random.default_rng(7))
    assert len(rows) == N_ENTRIES
    seen = check_entries(w, rows)
    present = {(("temporal", "spatial")[int(k)], int(c)) for k, c in zip(w.table.kind, w.table.case, strict=True)}
    assert set(seen) == present
    # both kinds, every one of the seed's six temporal and five spatial disjuncts
    assert len(present) == 11, present
    print(f"{name} entries re-checked per (kind, case):", dict(sorted(seen.items())))


def test_500_non_entries_recheck(world):
    name, w = world
    rows = sample_non_entries(w, np.random.default_rng(11))
    assert len(rows) == N_NON
    seen = check_non_entries(w, rows)
    near = sum(v for (pool, _), v in seen.items() if pool.endswith("near"))
    assert near >= 0.75 * N_NON
    # the rules only geometry or tolerance can decide were each exercised, on both kinds
    whys = Counter()
    for (_, why), v in seen.items():
        whys[why] += v
    assert whys["collision"] >= 50 and whys["relation"] >= 25 and whys["both carry on"] >= 25, whys
    assert seen["spatial near", "collision"] >= 25 and seen["temporal near", "collision"] >= 25, seen
    print(f"{name} non-entries re-checked per (pool, reason):", dict(sorted(seen.items())))
    closest = float(np.min(np.abs(np.array(w.gaps) - THR)))
    print(f"{name}: {len(w.gaps)} collision decisions, closest torso gap {closest * 1000:.2f} mm from the threshold")
