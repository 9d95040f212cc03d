"""The seed's locomotion planner: nearest standard configuration (Eq. 2, 3) and unit-by-unit travel.

Travel is an A*-ranked beam search over chains of the library's locomotion
units (walk, step back, sidestep, turns, each also with a small junction
trim), vectorized over beam x units, that keeps clear of given obstacle
points and merges states that come within a few cm and degrees of each other.
:class:`Locomotion` is what a library offers for getting around: the units per
standard pose, the shortest way to get up from a pose nothing walks from, and
unit chains placed on the ground.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import numpy as np

from ..actions.unit import LOCOMOTION_LABELS
from ..ground import rotate_xz, wrap_angle, wrap_angle_fast
from ..patches.tracks import P, UnitTrack
from .spatial import TORSO

POSITION_TOLERANCE = 0.15          # m
HEADING_TOLERANCE = np.radians(15.0)


def configuration_distance(current: np.ndarray, standard: np.ndarray) -> np.ndarray:
    """Eq. 2: F = (r_c - r_s)^2 + (theta1_c - theta1_s)^2 + (theta2_c - theta2_s)^2 (angles wrapped)."""
    c = np.asarray(current, float)
    s = np.asarray(standard, float)
    d = c - s
    d[..., 1:] = wrap_angle(d[..., 1:])
    return np.sum(d * d, axis=-1)


def nearest_configuration(current: np.ndarray, standards: np.ndarray) -> int:
    """Eq. 3: argmin_j F(P_c, P_j) over the (N, 3) standard configurations."""
    return int(np.argmin(configuration_distance(current, standards)))


def relative_configuration(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(r, theta1, theta2) of two ground poses (x, z, heading), as the patches define it; broadcasts over (..., 3)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    dx, dz = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]
    line = np.arctan2(dx, dz)
    return np.stack([np.hypot(dx, dz), wrap_angle(line - a[..., 2]), wrap_angle(line + np.pi - b[..., 2])], axis=-1)


_min = np.minimum.reduce          # ndarray.min and .any without their Python wrappers
_any = np.logical_or.reduce


class Chains(NamedTuple):
    """Chains of locomotion units from the origin facing +z, fewest frames first (float32: a bound, with margins)."""

    frames: list[float]
    x: np.ndarray
    z: np.ndarray
    h: np.ndarray             # end heading, in (-pi, pi]
    speed_used: np.ndarray    # frames times the fastest speed
    turn_used: np.ndarray     # frames times the fastest turn rate


@dataclass
class Moves:
    """The locomotion units a character can chain from a standard pose: end displacement and length."""

    names: list[str]
    dx: np.ndarray
    dz: np.ndarray
    dh: np.ndarray
    frames: np.ndarray   # frames each unit adds to the timeline (junction frame shared)
    yaw: np.ndarray      # extra yaw the unit is placed with (a small snap at its junction)
    samples: np.ndarray | None = None   # (U, S, 2) root x, z at a few frames along each unit (for clearance)
    speed: float = 0.02        # m per frame walking forward (the search's estimate of what is left)
    step_speed: float = 0.015  # m per frame stepping sideways or back
    turn_rate: float = 0.035   # rad per frame turning in place

    def __len__(self) -> int:
        return len(self.names)

    @cached_property
    def step(self) -> float:
        """m the longest unit goes."""
        return float(np.max(np.hypot(self.dx, self.dz)))

    @cached_property
    def sample_reach(self) -> float:
        """m from a unit's start to the farthest of its clearance samples."""
        return float(np.max(np.hypot(self.samples[..., 0], self.samples[..., 1]))) if self.samples is not None \
            else 0.0

    @cached_property
    def fastest(self) -> float:
        """m per frame no unit beats (end to end: what a chain's progress adds up from)."""
        return float(max(np.max(np.hypot(self.dx, self.dz) / self.frames), 1e-6))

    @cached_property
    def fastest_turn(self) -> float:
        """rad per frame no unit beats."""
        return float(max(np.max(np.abs(self.dh) / self.frames), 1e-6))

    @cached_property
    def chains(self) -> tuple[Chains, Chains]:
        """Every chain of fewer than ``LOOKAHEAD`` units from the origin facing +z, and every chain of
        ``LOOKAHEAD``, each fewest frames first (for :meth:`arrives_within`)."""
        xs, zs, hs, fs = [np.zeros(1)], [np.zeros(1)], [np.zeros(1)], [np.zeros(1)]
        for _ in range(LOOKAHEAD):
            _c, _s, x, z, h = _expand(xs[-1], zs[-1], hs[-1], self)
            xs.append(x)
            zs.append(z)
            hs.append(h)
            fs.append((fs[-1][:, None] + self.frames).ravel())
        out = []
        for depths in (slice(1, LOOKAHEAD), slice(LOOKAHEAD, None)):
            x, z, h, f = (np.concatenate(v[depths]) for v in (xs, zs, hs, fs))
            # chains that end within a millimetre and a tenth of a degree of another as long count once (the
            # margins of arrives_within cover the difference): trims and turns commute, so about half do
            order = np.argsort(f, kind="stable")
            cell = np.stack([f, np.round(x / 1e-3), np.round(z / 1e-3), np.round(h / np.radians(0.1))], axis=1)
            _, first = np.unique(cell[order], axis=0, return_index=True)
            order = order[np.sort(first)]
            x, z, h, f = x[order], z[order], h[order], f[order].astype(np.float64)
            out.append(Chains([float(v) for v in f], *(v.astype(np.float32) for v in
                                                        (x, z, h, f * self.fastest, f * self.fastest_turn))))
        return out[0], out[1]

    def arrives_within(self, start: Sequence[float], target: Sequence[float], max_frames: float,
                       tol_pos: float = POSITION_TOLERANCE, tol_heading: float = HEADING_TOLERANCE) -> bool:
        """Can a chain of these units take ground pose ``start`` to ``target`` in ``max_frames`` (obstacles aside)?

        Every walk is one of the chains of fewer than ``LOOKAHEAD`` units
        that arrives, or goes on from a chain of ``LOOKAHEAD``, which leaves
        at least the planner's bound (the fastest speed and turn rate) to go:
        a much closer bound than the one from the start alone, so most walks
        a candidate has no time for are ruled out here instead of a few beam
        steps into the search. Margins (2 mm, 0.23 degrees) keep rounding and
        the merged chains from ruling out a walk that just fits.
        """
        short, deep = self.chains
        c, s = math.cos(start[2]), math.sin(start[2])
        dx, dz = target[0] - start[0], target[1] - start[1]
        lx, lz = c * dx - s * dz, s * dx + c * dz            # the target in the start's frame
        dh = float(wrap_angle(float(target[2]) - float(start[2])))   # in (-pi, pi], as every chain's heading
        k = bisect_right(short.frames, max_frames + 1e-6)
        if k:
            ex, ez = lx - short.x[:k], lz - short.z[:k]
            left = np.pi - np.abs(np.pi - np.abs(dh - short.h[:k]))   # the heading left to turn, wrapped
            if _any((ex * ex + ez * ez <= (tol_pos + 2e-3) ** 2) & (left <= tol_heading + 4e-3), None):
                return True
        k = bisect_right(deep.frames, max_frames + 1.0 + 1e-6)
        # what is left after a chain of LOOKAHEAD is walked at the fastest speed and turned at the fastest rate
        speed = (max_frames + 1.0) * self.fastest + tol_pos + 2e-3
        rate = (max_frames + 1.0) * self.fastest_turn + tol_heading + 4e-3
        for b in (slice(0, min(k, FIRST_CHAINS)), slice(FIRST_CHAINS, k)):   # most walks that fit are told early
            if b.start >= b.stop:
                break
            ex, ez = lx - deep.x[b], lz - deep.z[b]
            reach = speed - deep.speed_used[b]
            left = np.pi - np.abs(np.pi - np.abs(dh - deep.h[b]))
            if _any((ex * ex + ez * ez <= reach * reach) & (left <= rate - deep.turn_used[b]), None):
                return True
        return False

    def strided(self, stride: float) -> Moves:
        """These moves for a body whose strides are ``stride`` times the library's (longer legs): every ground
        displacement scaled, turns and frames unchanged."""
        if stride == 1.0:
            return self
        k = float(stride)
        return Moves(self.names, self.dx * k, self.dz * k, self.dh, self.frames, self.yaw,
                     None if self.samples is None else self.samples * k, self.speed * k, self.step_speed * k,
                     self.turn_rate)


TRIM_YAW = np.radians(10.0)   # per-junction heading trim: turns come in fixed steps, targets do not
SAMPLES = 3                   # root samples per unit tested for clearance
LOOKAHEAD = 3                 # units deep Moves.arrives_within looks at every chain (15 units: 3,615 chains, 1,880 apart)
FIRST_CHAINS = 256            # ... the fewest-frames of the longest it looks at first
STALL_UNITS = 8               # the search gives up after this many units without getting closer
BLOCKED_FRAMES = 300.0        # the search's price (in frames) of a unit that comes too close to an obstacle
CLEARANCE = 0.45              # m a walking root keeps from obstacles (two torso radii and sway)
LOW_ESTIMATE = 0.7            # of the search's estimate: about the shortest planned walks take (10th percentile)


def locomotion_moves(tracks: dict[str, UnitTrack], trim: float = TRIM_YAW) -> dict[str, Moves]:
    """Per standard pose, the locomotion units that start and end in it (one per label: the first by name).

    Each unit also comes placed with +-``trim`` extra yaw, so a chain can reach
    headings between the library's fixed turn steps by small snaps at junctions.
    """
    by_pose: dict[str, dict[str, UnitTrack]] = {}
    for t in sorted(tracks.values(), key=lambda t: t.name):
        if t.label in LOCOMOTION_LABELS and t.start_pose == t.end_pose and t.frames > 1:
            by_pose.setdefault(t.start_pose, {}).setdefault(t.label, t)
    out = {}
    for pose, units in by_pose.items():
        us = [u for u in units.values() for _ in range(3)]
        yaw = np.tile([0.0, trim, -trim], len(units))
        ex, ez = rotate_xz(np.array([u.end[0] for u in us]), np.array([u.end[1] for u in us]), yaw)
        at = [np.round(np.linspace(0, u.frames - 1, SAMPLES + 1)[1:]).astype(int) for u in us]
        sx = np.array([u.points[k, 0, 0] for u, k in zip(us, at, strict=True)])     # point 0 is the root
        sz = np.array([u.points[k, 0, 2] for u, k in zip(us, at, strict=True)])
        sx, sz = rotate_xz(sx, sz, yaw[:, None])
        frames = np.array([u.frames - 1 for u in us], np.int64)
        dh = np.array([u.end[2] for u in us])
        # rates for the heuristic: the best forward, sideways/back and turning progress per frame
        fwd = np.where(ez > 0, ez, 0.0) / frames
        lateral = np.hypot(ex, ez) / frames
        turn = np.abs(dh) / frames
        out[pose] = Moves([u.name for u in us], ex, ez, dh + yaw, frames, yaw, np.stack([sx, sz], axis=-1),
                          float(max(fwd.max(), 1e-3)), float(max(lateral[fwd < 0.5 * fwd.max()].max(initial=0.0),
                                                                   1e-3)),
                          float(max(turn.max(), 1e-3)))
    return out


def _to_go(x, z, h, tx, tz, th, moves: Moves) -> np.ndarray:
    """Estimated frames from states (x, z, h) to the target: turn to it, walk, turn to its heading;
    close to it, a side or back step and a turn in place may do instead (the search's A* heuristic)."""
    dx, dz = tx - x, tz - z
    return _estimate(dx, dz, np.hypot(dx, dz), h, th, np.abs(wrap_angle_fast(th - h)), moves)


def _estimate(dx, dz, d, h, th, turn, moves: Moves) -> np.ndarray:
    """:func:`_to_go` from the states' offsets to the target ``dx, dz``, their length ``d`` and the turn left to
    its heading ``turn`` (absolute): what the planner's own tests have computed already."""
    bearing = np.arctan2(dx, dz)
    w = moves.turn_rate
    walk = (np.abs(wrap_angle_fast(bearing - h)) + np.abs(wrap_angle_fast(th - bearing))) / w + d / moves.speed
    close = d < 0.6
    if not np.any(close):
        return walk
    return np.where(close, np.minimum(walk, turn / w + d / moves.step_speed), walk)


def _least_frames(dist, turn, moves: Moves, tol_pos: float, tol_heading: float):
    """Frames no chain of ``moves`` can beat from ``dist`` m and ``turn`` rad (absolute) off its target, its
    tolerances allowed for (+ a frame's margin: a bound the caller may compare with frame counts)."""
    return np.maximum(np.maximum(dist - tol_pos, 0.0) / moves.fastest,
                      np.maximum(turn - tol_heading, 0.0) / moves.fastest_turn) - 1.0


def _expand(x: np.ndarray, z: np.ndarray, h: np.ndarray, moves: Moves) -> tuple[np.ndarray, ...]:
    """Every unit of ``moves`` placed after each state (x, z, heading): cos and sin of the states' headings
    (B, 1), and the (B * U) end x, z and heading, state by state."""
    c, s = np.cos(h)[:, None], np.sin(h)[:, None]
    return (c, s, (x[:, None] + c * moves.dx + s * moves.dz).ravel(), (z[:, None] - s * moves.dx + c * moves.dz).ravel(),
            wrap_angle_fast(h[:, None] + moves.dh).ravel())


def there(start: Sequence[float], target: Sequence[float], tol_pos: float = POSITION_TOLERANCE,
          tol_heading: float = HEADING_TOLERANCE) -> bool:
    """Is ground pose ``start`` within the planner's tolerance of ``target`` (no walk needed)?"""
    return bool(np.hypot(float(target[0]) - float(start[0]), float(target[1]) - float(start[1])) <= tol_pos
                and abs(float(wrap_angle(float(target[2]) - float(start[2])))) <= tol_heading)


class _Beam(NamedTuple):
    """A Moves' constants as :func:`plan_path` steps with them, every unit once per state of a full beam (float64:
    the same bits as the originals' in the same operations), so that each step works on flat contiguous arrays."""

    steps: np.ndarray    # (6, beam * U): dx, -dx, dz, dz, dh, frames, the units over and over
    units: np.ndarray    # (beam * U,) the unit of each
    sx: np.ndarray       # (2, S, U) clearance samples' x and -x (None without samples)
    sz: np.ndarray       # (2, S, U) their z, twice


def _beam_constants(moves: Moves, beam: int) -> _Beam:
    """The moves' :class:`_Beam` for a beam of ``beam`` states, cached on them."""
    cache = moves.__dict__.setdefault("_plan_beam", {})
    got = cache.get(beam)
    if got is None:
        dx, dz = np.asarray(moves.dx, np.float64), np.asarray(moves.dz, np.float64)
        steps = np.array([dx, -dx, dz, dz, moves.dh, moves.frames], np.float64)
        sx = sz = None
        if moves.samples is not None:
            x, z = (np.asarray(moves.samples[..., i].T, np.float64) for i in (0, 1))
            sx, sz = np.array([x, -x]), np.array([z, z])
        got = cache[beam] = _Beam(np.tile(steps, (1, beam)), np.tile(np.arange(len(moves)), beam), sx, sz)
    return got


_CELL_KEY = np.array([100003 * 97, 97, 1], np.int64)   # (x * 100003 + z) * 97 + h, as one product (int64 wraps alike)


def _nan_max(a: float, b: float) -> float:
    """np.maximum of two floats (NaN propagates), in Python."""
    return a if a >= b or a != a else b


def _least_frames_float(dist: float, turn: float, fastest: float, fastest_turn: float, tol_pos: float,
                        tol_heading: float) -> float:
    """:func:`_least_frames` of one state, in Python floats (the same operations; NaN propagates)."""
    return _nan_max(_nan_max(dist - tol_pos, 0.0) / fastest, _nan_max(turn - tol_heading, 0.0) / fastest_turn) - 1.0


def plan_path(start: np.ndarray, target: np.ndarray, moves: Moves, *, tol_pos: float = POSITION_TOLERANCE,
              tol_heading: float = HEADING_TOLERANCE, beam: int = 24, max_units: int = 24,
              obstacles: np.ndarray | None = None, clearance: float = CLEARANCE,
              max_frames: float = np.inf) -> list[int] | None:
    """Unit indices of ``moves`` taking ground pose ``start`` (x, z, h) to within tolerance of ``target``.

    A beam search over unit sequences (vectorized over beam x units), ranked
    A*-style by frames so far plus estimated frames to go; states that come
    within a few cm and degrees of one another are merged, and the fewest
    frames win among states that arrive. ``obstacles`` (K, 2) are ground
    points the walk keeps ``clearance`` from (sampled along each unit); paths
    that do not are kept only when nothing else is left. None when no
    sequence arrives in ``max_units`` or the target is out of reach, and
    as soon as every state the beam holds needs more than ``max_frames`` to
    arrive (a lower bound: the fastest unit's speed and turning rate), so a
    walk too long for its caller costs a unit or two, not a whole search.
    """
    sx, sz, sh = map(float, start)
    tx, tz, th = map(float, target)
    dist0 = np.hypot(tx - sx, tz - sz)
    turn0 = abs(float(wrap_angle(th - sh)))
    if dist0 <= tol_pos and turn0 <= tol_heading:          # there()
        return []
    u = len(moves)
    if u == 0:
        return None
    step = moves.step
    if dist0 > step * max_units:
        return None
    budget = math.isfinite(max_frames)
    fastest, fastest_turn = moves.fastest, moves.fastest_turn
    if budget and _least_frames_float(dist0, turn0, fastest, fastest_turn, tol_pos, tol_heading) > max_frames:
        return None
    k = _beam_constants(moves, max(beam, 1))
    w, speed, step_speed = moves.turn_rate, moves.speed, moves.step_speed
    ob = None
    if obstacles is not None and k.sx is not None and len(obstacles):
        obs = np.asarray(obstacles, float).reshape(-1, 2)
        # obstacles the walk starts next to (or the target is next to) cannot be kept clear of; those off
        # the way (further from both ends than the two are apart) never come into play
        off = obs - np.array([[[sx, sz]], [[tx, tz]]])
        ends = np.hypot(off[..., 0], off[..., 1])                   # (2, K): from the start, from the target
        ends = np.minimum(ends[0], ends[1])
        keep = (ends > clearance) & (ends < dist0 + step)
        if _any(keep, None):
            obs = obs[keep]
            if len(obs) > 1:
                # an obstacle listed again right after itself (the same point at several times) tests the same
                v = obs.view(np.complex128)[:, 0]
                again = v[1:] == v[:-1]
                if _any(again, None):
                    obs = obs[np.concatenate(([True], ~again))]
            ob = np.ascontiguousarray(obs.T)[:, :, None]   # (2, K, 1)
            reach = moves.sample_reach + clearance
    target_xz = np.array([[tx], [tz]])
    # the beam's states (7, B): x, z, heading, bearing (scratch), frames so far, cos and sin of the heading
    state = np.array([[sx], [sz], [sh], [0.0], [0.0], [0.0], [0.0]])
    pen = None                     # units of the path so far that came too close to an obstacle (None: none)
    parents: list[np.ndarray] = []  # per depth, the (beam index, unit) each kept state came from
    c2 = clearance * clearance
    width = 3 * beam
    best_to_go, stalled = np.inf, 0
    for it in range(max_units):
        # every unit after every state, flat (B * U), as _expand places them: x + c dx + s dz, z + s (-dx) + c dz
        # (s (-dx) is -(s dx) to the bit), wrap(h + dh), and the frames so far
        m = state.shape[1] * u
        np.cos(state[2], out=state[5])
        np.sin(state[2], out=state[6])
        rep = state.repeat(u, axis=1)
        steps = k.steps[:, :m]
        new = np.empty((7, m))
        xz, nh, bearing, nf = new[:2], new[2], new[3], new[4]
        np.multiply(rep[5:7], steps[:2], out=xz)
        xz += rep[:2]
        xz += rep[6:4:-1] * steps[2:4]
        np.add(rep[2], steps[4], out=nh)
        wrap_angle_fast(nh, out=nh)
        np.add(rep[4], steps[5], out=nf)
        e = target_xz - xz
        dist = np.hypot(e[0], e[1])
        near_i = int(dist.argmin())
        dmin = dist.item(near_i)
        if dmin > step * (max_units - it - 1) + tol_pos:
            return None
        # the turn left to the target's heading, and _estimate's two (to the target, then to its heading)
        np.arctan2(e[0], e[1], out=bearing)
        turns = np.empty((3, m))
        np.subtract(th, new[2:4], out=turns[::2])
        np.subtract(bearing, nh, out=turns[1])
        wrap_angle_fast(turns, out=turns)
        np.abs(turns, out=turns)
        turn = turns[0]
        if budget:
            # the closest state's bound (_least_frames in Python floats) mostly tells the beam goes on
            least = nf.item(near_i) + _least_frames_float(dmin, turn.item(near_i), fastest, fastest_turn, tol_pos,
                                                          tol_heading)
            if not least <= max_frames:
                least = _least_frames(dist, turn, moves, tol_pos, tol_heading)
                least += nf
                if _min(least) > max_frames:
                    return None        # (the beam's paths only grow longer)
        done = None
        if not dmin > tol_pos:
            done = ((dist <= tol_pos) & (turn <= tol_heading)).nonzero()[0]
            if not done.size:
                done = None
        # _estimate, in place
        walk = np.add(turns[1], turns[2], out=turns[1])
        walk /= w
        walk += dist / speed
        if not dmin >= 0.6:
            alt = turn / w
            alt += dist / step_speed
            np.minimum(walk, alt, out=walk, where=dist < 0.6)
        # no unit brings the target any closer for a while: it is out of this unit set's reach
        best = float(_min(walk))
        if best < best_to_go - 0.5:
            best_to_go, stalled = best, 0
        else:
            stalled += 1
            if stalled >= STALL_UNITS:
                return None
        cost = nf + walk
        blocked = None
        if pen is not None:
            blocked = pen.repeat(u)
            cost += BLOCKED_FRAMES * blocked
        # clearance is only tested on the states that could make the beam (and those that arrive)
        pre = cost.argsort(kind="stable")[:width]
        resort = False             # (pre is in cost order until a clearance test adds to some)
        if ob is not None:
            test = np.concatenate([pre, done]) if done is not None else pre
            # obstacles out of reach of every state of the beam cannot come within clearance of a unit from one
            off = np.abs(ob - state[:2, None, :])                                          # (2, K, B)
            o = ob[:, _any(np.maximum(off[0], off[1]) < reach, 1)]                          # (2, K', 1)
            if o.shape[1]:
                # the units' clearance samples placed after their states (2, S, P), as _expand places the ends
                at = rep.take(test, axis=1)
                unit = k.units[test]
                pos = at[:2, None, :] + at[5:7, None, :] * k.sx.take(unit, axis=2)
                pos += at[6:4:-1, None, :] * k.sz.take(unit, axis=2)
                gap = pos.reshape(2, 1, -1) - o                                             # (2, K', S * P)
                np.square(gap, out=gap)
                d2 = np.add(gap[0], gap[1], out=gap[0])
                hit = _any(d2.reshape(-1, len(test)) < c2, 0)
                if _any(hit):
                    if blocked is None:
                        blocked = np.zeros(m)
                        blocked[test] = hit          # (+= on zeros; a state tested twice has one hit)
                    else:
                        blocked[test] += hit
                    cost[test] += BLOCKED_FRAMES * hit
                    resort = True
        if done is not None:
            nfd = nf[done]
            if blocked is None:
                best = int(done[int(nfd.argmin())])
            else:
                best = int(done[np.lexsort((nfd, blocked[done]))[0]])
            seq = [best % u]
            j = best // u
            for link in reversed(parents):
                seq.append(int(link[j] % u))
                j = int(link[j] // u)
            return seq[::-1]
        order = pre[cost[pre].argsort(kind="stable")] if resort else pre
        # one state per cell (a few cm, a few degrees): the cheapest path there
        got = new.take(order, axis=1)
        cell = np.empty((3, len(order)))
        np.multiply(got[:2], 20.0, out=cell[:2])
        np.divide(got[2], 0.09, out=cell[2])
        np.rint(cell, out=cell)
        seen: set[int] = set()
        first: list[int] = []
        for i, c in enumerate((_CELL_KEY @ cell.astype(np.int64)).tolist()):
            if c not in seen:
                seen.add(c)
                first.append(i)
                if len(first) == beam:
                    break
        state = got.take(first, axis=1)
        keep = order[first]
        if blocked is not None:
            pen = blocked[keep]
            if not _any(pen):
                pen = None
        parents.append(keep)
    return None


def travel_estimate(start: np.ndarray, target: np.ndarray, speed: float = 0.6, turn_rate: float = 1.0) -> np.ndarray:
    """Rough seconds to walk from ground pose(s) ``start`` to ``target`` (..., 3), for ranking before planning."""
    s, g = np.asarray(start, float), np.asarray(target, float)
    if s.ndim == 1 and g.ndim == 1:
        # one walk: Python floats (the same IEEE operations; numpy's scalar hypot and arctan2)
        (sx, sz, sh), (gx, gz, gh) = s.tolist(), g.tolist()
        dx, dz = gx - sx, gz - sz
        d = float(np.hypot(dx, dz))
        turn = abs(float(wrap_angle_fast(float(np.arctan2(dx, dz)) - sh))) if d > 0.3 else 0.0
        return np.float64(d / speed + (turn + abs(float(wrap_angle_fast(gh - sh)))) / turn_rate)
    dx, dz = g[..., 0] - s[..., 0], g[..., 1] - s[..., 1]
    d = np.hypot(dx, dz)
    turn = np.where(d > 0.3, np.abs(wrap_angle_fast(np.arctan2(dx, dz) - s[..., 2])), 0.0)   # (float64 already)
    return d / speed + (turn + np.abs(wrap_angle_fast(g[..., 2] - s[..., 2]))) / turn_rate


class Readiness(NamedTuple):
    """What a character left in a standard pose can do about moving."""

    walkable: bool   # the pose has locomotion units
    movable: bool    # ... or a chain of units gets it (up) into one that has
    pose: str        # the pose it walks in ("" when it cannot move)
    frames: int      # frames getting there takes


class Locomotion:
    """A library's ways of getting around: locomotion units per pose, getting up, unit chains placed on the ground."""

    def __init__(self, tracks: dict[str, UnitTrack], fps: float) -> None:
        self.tracks = tracks
        self.fps = float(fps)
        self.moves: dict[str, Moves] = locomotion_moves(tracks)
        unit_frames = [int(f) for mv in self.moves.values() for f in mv.frames]
        self.unit_seconds = float(np.median(unit_frames)) / self.fps if unit_frames else 1.0
        self.shortest_unit = float(min(unit_frames, default=self.fps)) / self.fps
        self.fastest = max([float(mv.speed) * self.fps for mv in self.moves.values()] + [1e-3])   # m/s forward
        self.turn_rate = max([float(mv.turn_rate) * self.fps for mv in self.moves.values()] + [1e-3])   # rad/s
        self._recovery: dict[str, list[str] | None] = {}
        self._readiness: dict[str, Readiness] = {}
        self._unit_local: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self._strided: dict[tuple[str, float], Moves] = {}
        self._unit_strided_cache: dict[tuple[str, float], tuple[np.ndarray, np.ndarray]] = {}

    def moves_for(self, pose: str, stride: float = 1.0) -> Moves | None:
        """The locomotion units of ``pose`` for a body of strides ``stride`` times the library's (None: none)."""
        moves = self.moves.get(pose)
        if moves is None or stride == 1.0:
            return moves
        key = (pose, float(stride))
        got = self._strided.get(key)
        if got is None:
            got = self._strided[key] = moves.strided(stride)
        return got

    def recovery_units(self, pose: str) -> list[str] | None:
        """Shortest unit chain (breadth first, by name) from ``pose`` to a pose the planner can walk from."""
        if pose in self._recovery:
            return self._recovery[pose]
        by_start: dict[str, list] = {}
        for tr in sorted(self.tracks.values(), key=lambda u: u.name):
            if tr.start_pose != tr.end_pose and tr.frames > 1:
                by_start.setdefault(tr.start_pose, []).append(tr)
        frontier, seen, found = [(pose, [])], {pose}, None
        while frontier and found is None:
            nxt = []
            for at, chain in frontier:
                for tr in by_start.get(at, ()):
                    if tr.end_pose in seen:
                        continue
                    if tr.end_pose in self.moves:
                        found = chain + [tr.name]
                        break
                    seen.add(tr.end_pose)
                    nxt.append((tr.end_pose, chain + [tr.name]))
                if found is not None:
                    break
            frontier = nxt
        self._recovery[pose] = found
        return found

    def readiness(self, pose: str) -> Readiness:
        """Whether (and after how long getting up, into which pose) a character in ``pose`` can walk."""
        got = self._readiness.get(pose)
        if got is None:
            walkable = pose in self.moves
            rec = [] if walkable else self.recovery_units(pose)
            ready = self.tracks[rec[-1]].end_pose if rec else pose if rec is not None else ""
            frames = sum(self.tracks[u].frames - 1 for u in rec) if rec else 0
            got = self._readiness[pose] = Readiness(walkable, rec is not None, ready, frames)
        return got

    def unit_local(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """A unit's root (F, 3: x, z, heading) and torso points (F, 2, 3) in its start frame, cached."""
        got = self._unit_local.get(name)
        if got is None:
            tr = self.tracks[name]
            root = np.stack([tr.points[:, P["root"], 0], tr.points[:, P["root"], 2], tr.heading], -1)
            got = self._unit_local[name] = (root, tr.points[:, TORSO].astype(np.float64))
        return got

    def chain_points(self, names: list[str], start3: np.ndarray, yaws: list[float] | None = None,
                     stride: float = 1.0) -> tuple[np.ndarray, np.ndarray, list]:
        """Root (n, 3) and torso (n, 2, 3) of a chain of units from ground pose ``start3``, and its placed units.

        Unit k is placed where unit k-1 ended, turned by ``yaws[k]`` (the
        planner's junction trim); consecutive units share their junction frame.
        The placed units are (name, frame offset, placement (x, z, yaw), frames).
        ``stride``: the body's strides over the library's; each unit's ground
        displacement is scaled by it (the torso goes with the root), so the
        chain is the library's scaled about its start on the ground.
        """
        yaws = yaws or [0.0] * len(names)
        # Python floats: the same IEEE operations as numpy's scalars, without their per-operation cost
        px, pz, ph = np.asarray(start3, float).tolist()
        rs, qs, placed, at = [], [], [], []
        offset = 0
        for k, (name, trim) in enumerate(zip(names, yaws, strict=True)):
            r, q = self._unit_strided(name, stride)
            ph = float(wrap_angle(float(ph + trim)))
            c, s = float(np.cos(ph)), float(np.sin(ph))
            placed.append((name, offset, np.array([px, pz, ph]), r.shape[0]))
            if k:
                r, q = r[1:], q[1:]        # consecutive units share their junction frame
            rs.append(r)
            qs.append(q)
            at.append((c, s, px, pz, ph))
            offset += placed[-1][3] - 1
            # where the unit ends, as the placed frames below compute it (the same operations, so the same bits)
            ex, ez, eh = r[-1].tolist()
            px, pz, ph = c * ex + s * ez + px, -s * ex + c * ez + pz, float(wrap_angle_fast(eh + ph))
        # every unit's frames placed at once: each frame's placement repeated from its unit's
        c, s, x0, z0, h0 = np.array(at).T.repeat([r.shape[0] for r in rs], axis=1)
        r, q = np.concatenate(rs), np.concatenate(qs)
        rx, rz = r[:, 0], r[:, 1]
        root = np.empty(r.shape)
        np.add(c * rx + s * rz, x0, out=root[:, 0])
        np.add(-s * rx + c * rz, z0, out=root[:, 1])
        np.add(r[:, 2], h0, out=root[:, 2])
        wrap_angle_fast(root[:, 2], out=root[:, 2])
        cq, sq = c[:, None], s[:, None]
        qx, qz = q[..., 0], q[..., 2]
        torso = np.empty(q.shape, np.float32)      # (assigned float64: rounded as astype rounds)
        torso[..., 0] = cq * qx + sq * qz + x0[:, None]
        torso[..., 1] = q[..., 1]
        torso[..., 2] = -sq * qx + cq * qz + z0[:, None]
        return root, torso, placed

    def _unit_strided(self, name: str, stride: float) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`unit_local` for a body of strides ``stride``: every ground displacement scaled about the start."""
        if stride == 1.0:
            return self.unit_local(name)
        key = (name, float(stride))
        got = self._unit_strided_cache.get(key)
        if got is None:
            r, q = self.unit_local(name)
            step = (stride - 1.0) * r[:, :2]
            r = np.concatenate([r[:, :2] + step, r[:, 2:]], axis=1)
            q = q.copy()
            q[..., 0] += step[:, None, 0]
            q[..., 2] += step[:, None, 1]
            got = self._unit_strided_cache[key] = (r, q)
        return got

    def walk_lower_bound(self, start: np.ndarray, target: np.ndarray, pose: str | None = None,
                         stride: float = 1.0) -> np.ndarray:
        """Seconds a walk from ``start`` to ``target`` (..., 3) takes at the least, about (0 when it is there).

        Straight there at the library's fastest walking speed, turning at its
        fastest rate, one unit at least; with ``pose``, at least
        ``LOW_ESTIMATE`` of the planner's own estimate for that pose's units
        (most planned walks take longer): for ranking before planning, where
        travel_time (fitted on longer walks) would leave short ones out.
        ``stride``: the walker's strides over the library's (it walks that much faster).
        """
        s, g = np.asarray(start, float), np.asarray(target, float)
        if pose is None and s.ndim == 1 and g.ndim == 1:
            # one walk (the composer's movers): Python floats, the same IEEE operations without numpy's per-call cost
            (sx, sz, sh), (gx, gz, gh) = s.tolist(), g.tolist()
            d = float(np.hypot(gx - sx, gz - sz))
            turn = abs(float(wrap_angle_fast(gh - sh)))
            if d <= POSITION_TOLERANCE and turn <= HEADING_TOLERANCE:
                return np.float64(0.0)
            return np.float64(max(d / (self.fastest * stride), (turn - HEADING_TOLERANCE) / self.turn_rate,
                                  self.shortest_unit))
        d = np.hypot(g[..., 0] - s[..., 0], g[..., 1] - s[..., 1])
        turn = np.abs(wrap_angle_fast(g[..., 2] - s[..., 2]))
        arrived = (d <= POSITION_TOLERANCE) & (turn <= HEADING_TOLERANCE)
        least = np.maximum(np.maximum(d / (self.fastest * stride), (turn - HEADING_TOLERANCE) / self.turn_rate),
                           self.shortest_unit)
        moves = self.moves_for(pose, stride) if pose is not None else None
        if moves is not None:
            est = _to_go(s[..., 0], s[..., 1], s[..., 2], g[..., 0], g[..., 1], g[..., 2], moves) / self.fps
            least = np.maximum(least, LOW_ESTIMATE * est)
        return np.where(arrived, 0.0, least)

    def travel_time(self, start: np.ndarray, target: np.ndarray, stride: float = 1.0) -> np.ndarray:
        """Seconds a planned walk from ``start`` to ``target`` (..., 3) takes, about.

        The rough turn-walk-turn estimate, corrected for walks coming in whole
        units (fitted on the planner's walks: about two units more, and the
        trims make turns a little cheaper); ``stride`` as for :meth:`walk_lower_bound`.
        """
        est = travel_estimate(start, target, 0.6 * stride)
        if est.ndim == 0:
            e = float(est)
            return np.float64(0.8 * e + 2.0 * self.unit_seconds if e > 0.3 else e)
        return np.where(est > 0.3, 0.8 * est + 2.0 * self.unit_seconds, est)
