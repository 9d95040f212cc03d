"""plan_path's flat, in-place beam step gives what the beam search it replaced gives, walk for walk."""

from __future__ import annotations

import numpy as np
import pytest

from usdinteract.compose.locomotion import (
    BLOCKED_FRAMES,
    CLEARANCE,
    HEADING_TOLERANCE,
    POSITION_TOLERANCE,
    STALL_UNITS,
    locomotion_moves,
    plan_path,
    there,
)
from usdinteract.ground import wrap_angle, wrap_angle_fast


# the search's helpers as they were written with it (a reference of its own: the module's may be sped up too)
def _estimate(dx, dz, d, h, th, turn, moves):
    bearing = np.arctan2(dx, dz)
    w = moves.turn_rate
    walk = (np.abs(wrap_angle_fast(bearing - h)) + np.abs(wrap_angle_fast(th - bearing))) / w + d / moves.speed
    close = d < 0.6
    if not np.any(close):
        return walk
    return np.where(close, np.minimum(walk, turn / w + d / moves.step_speed), walk)


def _least_frames(dist, turn, moves, tol_pos, tol_heading):
    return np.maximum(np.maximum(dist - tol_pos, 0.0) / moves.fastest,
                      np.maximum(turn - tol_heading, 0.0) / moves.fastest_turn) - 1.0


def _expand(x, z, h, moves):
    c, s = np.cos(h)[:, None], np.sin(h)[:, None]
    return (c, s, (x[:, None] + c * moves.dx + s * moves.dz).ravel(), (z[:, None] - s * moves.dx + c * moves.dz).ravel(),
            wrap_angle_fast(h[:, None] + moves.dh).ravel())


def _plan_path_reference(start, target, moves, *, tol_pos=POSITION_TOLERANCE, tol_heading=HEADING_TOLERANCE,
                         beam=24, max_units=24, obstacles=None, clearance=CLEARANCE, max_frames=np.inf):
    """The beam search as it was written before its step was flattened (array by array, np.unique's cells)."""
    sx, sz, sh = (float(v) for v in start)
    tx, tz, th = (float(v) for v in target)
    dist0 = np.hypot(tx - sx, tz - sz)
    if there(start, target, tol_pos, tol_heading):
        return []
    if len(moves) == 0:
        return None
    step = moves.step
    if dist0 > step * max_units:
        return None
    budget = np.isfinite(max_frames)
    if budget and _least_frames(dist0, abs(float(wrap_angle(th - sh))), moves, tol_pos, tol_heading) > max_frames:
        return None
    obs = None
    if obstacles is not None and moves.samples is not None and len(obstacles):
        obs = np.asarray(obstacles, float).reshape(-1, 2)
        ds = np.hypot(obs[:, 0] - sx, obs[:, 1] - sz)
        dt = np.hypot(obs[:, 0] - tx, obs[:, 1] - tz)
        keep = (ds > clearance) & (dt > clearance) & (np.minimum(ds, dt) < dist0 + step)
        obs = obs[keep] if keep.any() else None
    reach = moves.sample_reach + clearance if obs is not None else 0.0
    x, z, h = np.array([sx]), np.array([sz]), np.array([sh])
    frames = np.zeros(1)
    pen = np.zeros(1)
    parents = []
    u = len(moves)
    c2 = clearance * clearance
    best_to_go, stalled = np.inf, 0
    for it in range(max_units):
        c, s, nx, nz, nh = _expand(x, z, h, moves)
        nf = (frames[:, None] + moves.frames).ravel()
        ex, ez = tx - nx, tz - nz
        dist = np.hypot(ex, ez)
        blocked = np.repeat(pen, u)
        arrive = dist <= tol_pos
        turn = np.abs(wrap_angle_fast(th - nh))
        if budget:
            least = nf + _least_frames(dist, turn, moves, tol_pos, tol_heading)
            if least.min() > max_frames:
                return None
        arrive &= turn <= tol_heading
        done = np.nonzero(arrive)[0]
        if dist.min() > step * (max_units - it - 1) + tol_pos:
            return None
        to_go = _estimate(ex, ez, dist, nh, th, turn, moves)
        best = float(to_go.min())
        if best < best_to_go - 0.5:
            best_to_go, stalled = best, 0
        else:
            stalled += 1
            if stalled >= STALL_UNITS:
                return None
        cost = nf + to_go + BLOCKED_FRAMES * blocked
        pre = np.argsort(cost, kind="stable")[:3 * beam]
        resort = False
        if obs is not None:
            test = np.concatenate([pre, done]) if done.size else pre
            par, unit = test // u, test % u
            near = (np.abs(obs[:, 0, None] - x) < reach) & (np.abs(obs[:, 1, None] - z) < reach)
            o = obs[near.any(axis=1)]
            if len(o):
                cp, sp = c[par], s[par]
                px = x[par, None] + cp * moves.samples[unit, :, 0] + sp * moves.samples[unit, :, 1]
                pz = z[par, None] - sp * moves.samples[unit, :, 0] + cp * moves.samples[unit, :, 1]
                d2 = (px[..., None] - o[:, 0]) ** 2 + (pz[..., None] - o[:, 1]) ** 2
                hit = (d2 < c2).any(axis=(1, 2))
                if hit.any():
                    blocked[test] += hit
                    cost[test] += BLOCKED_FRAMES * hit
                    resort = True
        if done.size:
            best = int(done[np.lexsort((nf[done], blocked[done]))[0]])
            seq = [best % u]
            k = best // u
            for back in reversed(parents):
                seq.append(int(back[k] % u))
                k = int(back[k] // u)
            return seq[::-1]
        order = pre[np.argsort(cost[pre], kind="stable")] if resort else pre
        key = (np.rint(nx[order] * 20.0).astype(np.int64) * 100003 + np.rint(nz[order] * 20.0).astype(np.int64)) \
            * 97 + np.rint(nh[order] / 0.09).astype(np.int64)
        _, first = np.unique(key, return_index=True)
        keep = order[np.sort(first)[:beam]]
        x, z, h, frames, pen = nx[keep], nz[keep], nh[keep], nf[keep], blocked[keep]
        parents.append(keep)
    return None


@pytest.fixture(scope="module")
def moves(builtin_tracks):
    return locomotion_moves(builtin_tracks)["pose_0"]


def _walks(rng, n):
    """Walks of every kind the composer asks for: short and long, any headings (some unwrapped), in crowds."""
    for i in range(n):
        start = np.array([*rng.uniform(-20.0, 20.0, 2), rng.uniform(-np.pi, np.pi)])
        d, a = rng.choice([rng.uniform(0.0, 0.4), rng.uniform(0.3, 1.5), rng.uniform(1.0, 5.0)]), rng.uniform(-np.pi, np.pi)
        target = start + np.array([d * np.sin(a), d * np.cos(a), 0.0])
        target[2] = start[2] + rng.uniform(-0.3, 0.3) if i % 9 == 0 else rng.uniform(-np.pi, np.pi)
        if i % 7 == 0:
            start[2] += rng.choice([-2.0, 2.0]) * np.pi      # a heading as given, not wrapped
        if i % 11 == 0:
            target[2] -= 2.0 * np.pi
        # others about the way (float32 as the composer gives them), each listed at a few times, some next to the ends
        k = int(rng.integers(0, 14))
        along = rng.uniform(-0.3, 1.3, k)[:, None] * (target[:2] - start[:2]) + start[:2]
        crowd = (along + rng.normal(0.0, 0.6, (k, 2))).astype(np.float32)
        obstacles = np.repeat(crowd, rng.integers(1, 4, k), axis=0) if k else np.zeros((0, 2), np.float32)
        budget = float(rng.choice([np.inf, rng.uniform(20.0, 90.0), rng.uniform(60.0, 300.0)]))
        yield start, target, (obstacles if i % 5 else None), budget


def test_plans_as_the_reference(moves):
    rng = np.random.default_rng(13)
    kinds = {"none": 0, "empty": 0, "walk": 0, "detour": 0}
    for moves_i in (moves, moves.strided(1.2)):
        for start, target, obstacles, budget in _walks(rng, 300):
            got = plan_path(start, target, moves_i, obstacles=obstacles, max_frames=budget)
            ref = _plan_path_reference(start, target, moves_i, obstacles=obstacles, max_frames=budget)
            assert got == ref, (start, target, obstacles, budget)
            kinds["none" if got is None else "empty" if not got else "walk"] += 1
            if got and obstacles is not None and len(obstacles):
                kinds["detour"] += got != _plan_path_reference(start, target, moves_i, max_frames=budget)
    # every way out of the search is taken, and obstacles change some walks
    assert min(kinds.values()) >= 10, kinds


def test_other_beams_and_tolerances_as_the_reference(moves):
    rng = np.random.default_rng(29)
    for i, (start, target, obstacles, budget) in enumerate(_walks(rng, 80)):
        kw = {"beam": (8, 24, 40)[i % 3], "max_units": (6, 24)[i % 2], "tol_pos": (0.1, 0.15, 0.3)[i % 3],
              "tol_heading": (0.2, 0.3)[i % 2], "clearance": (0.3, 0.45)[i % 2]}
        assert plan_path(start, target, moves, obstacles=obstacles, max_frames=budget, **kw) == \
            _plan_path_reference(start, target, moves, obstacles=obstacles, max_frames=budget, **kw), (i, kw)
