"""Patch search speed: candidates evaluated per second, vectorized vs a straightforward evaluator.

Baseline, measured in the same run: :func:`naive_evaluate`, which scores one
candidate (one path pair and one initial condition) at a time with plain
Python loops over frames, as one would first write the method. The
vectorized ``evaluate_pair`` scores a whole grid of initial conditions at
once; the ratio is what vectorization buys (aim: >= 50x). Also: wall time of
the whole built-in patterns file with workers=1 and workers=2.

    .venv/bin/python benchmarks/bench_patches.py
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

import usdinteract  # noqa: F401
from usdinteract.motion.clip import wrap_angle
from usdinteract.patches import search as S
from usdinteract.patches.patterns import Pattern
from usdinteract.patches.search import PathTrack
from usdinteract.patches.tracks import P

ROOT = Path(__file__).resolve().parents[1]
BUILTIN_PATTERNS = ROOT / "examples" / "builtin" / "patterns.toml"


# --- the straightforward evaluator (baseline and test oracle) ---------------------
def _closest_segments(p1, q1, p2, q2) -> float:
    """Distance between segments p1q1 and p2q2 (Ericson, Real-Time Collision Detection 5.1.9)."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e, f = float(d1 @ d1), float(d2 @ d2), float(d2 @ r)
    eps = 1e-12
    if a <= eps and e <= eps:
        return float(np.linalg.norm(p1 - p2))
    if a <= eps:
        s, t = 0.0, min(max(f / e, 0.0), 1.0)
    else:
        c = float(d1 @ r)
        if e <= eps:
            t, s = 0.0, min(max(-c / a, 0.0), 1.0)
        else:
            b = float(d1 @ d2)
            denom = a * e - b * b
            s = min(max((b * f - c * e) / denom, 0.0), 1.0) if denom > eps else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                t, s = 0.0, min(max(-c / a, 0.0), 1.0)
            elif t > 1.0:
                t, s = 1.0, min(max((b - c) / a, 0.0), 1.0)
    return float(np.linalg.norm((p1 + d1 * s) - (p2 + d2 * t)))


def naive_evaluate(pattern: Pattern, path1: PathTrack, path2: PathTrack, fps: float,
                   r: float, theta1: float, theta2: float, delay: int) -> dict:
    """valid / order_ok / penetration_free / terms / score of ONE candidate, frame by frame."""
    paths = {1: path1, 2: path2}
    frames = {c: [u.frames for u in paths[c].units] for c in (1, 2)}
    first = {1: max(0, -delay), 2: max(0, delay)}
    occ, count = [], {1: 0, 2: 0}
    for c, _ in pattern.entries:
        occ.append((c, count[c]))
        count[c] += 1
    # attacks paired with the next reaction of the other character
    pairs, used = [], set()
    for i, (c, k) in enumerate(occ):
        if paths[c].units[k].kind != "attack":
            continue
        react, label = -1, ""
        for j in range(i + 1, len(occ)):
            c2, k2 = occ[j]
            if c2 != c and paths[c2].units[k2].kind == "reaction" and (c2, k2) not in used:
                react, label = k2, pattern.entries[j][1]
                used.add((c2, k2))
                break
            if c2 == c and paths[c2].units[k2].kind == "attack":
                break
        pairs.append((c, k, react, label))
    receive = {}
    for c, k, kr, _ in pairs:
        if kr >= 0:
            receive[(3 - c, kr)] = (c, k, max(paths[c].units[k].key, 0), max(paths[3 - c].units[kr].receive, 0))
    starts = {c: [0] * len(frames[c]) for c in (1, 2)}
    free, prev = dict(first), None
    for c, k in occ:
        st = first[c] if k == 0 else max(free[c], prev if prev is not None else -(10**9))
        if k and (c, k) in receive:
            ca, ka, key, recv = receive[(c, k)]
            st = max(st, starts[ca][ka] + key - recv)
        starts[c][k] = st
        free[c] = st + frames[c][k] - 1
        prev = st
    total = max(starts[c][-1] + frames[c][-1] for c in (1, 2))

    def path_frame(c: int, t: int) -> int:
        k = max(0, min(sum(1 for s in starts[c] if t >= s) - 1, len(frames[c]) - 1))
        return int(paths[c].starts[k]) + min(max(t - starts[c][k], 0), frames[c][k] - 1)

    x2, z2 = r * math.sin(theta1), r * math.cos(theta1)
    h2 = float(wrap_angle(theta1 + math.pi - theta2))
    ch, sh = math.cos(h2), math.sin(h2)

    def pt(c: int, t: int, p: int) -> np.ndarray:
        q = paths[c].points[path_frame(c, t), p]
        if c == 1:
            return np.array(q, dtype=float)
        return np.array([ch * q[0] + sh * q[2] + x2, q[1], -sh * q[0] + ch * q[2] + z2])

    pen_free = True
    dist_cost = orient_cost = 0.0
    for t in range(total):
        d = _closest_segments(pt(1, t, P["hips"]), pt(1, t, P["neck"]), pt(2, t, P["hips"]), pt(2, t, P["neck"]))
        if d < 2 * S.TORSO_RADIUS:
            pen_free = False
        a, b = pt(1, t, P["root"]), pt(2, t, P["root"])
        dx, dz = b[0] - a[0], b[2] - a[2]
        rd = math.hypot(dx, dz)
        dist_cost += max(0.0, S.DISTANCE_BAND[0] - rd) + max(0.0, rd - S.DISTANCE_BAND[1])
        bearing = math.atan2(dx, dz)
        ha = float(path1.heading[path_frame(1, t)])
        hb = float(path2.heading[path_frame(2, t)]) + h2
        orient_cost += (abs(float(wrap_angle(bearing - ha))) + abs(float(wrap_angle(bearing + math.pi - hb)))) / 2
    entry_t = [starts[c][k] for c, k in occ]
    order_ok = all(b >= a for a, b in zip(entry_t, entry_t[1:], strict=False))

    contact = timing = 0.0
    for c, k, kr, label in pairs:
        att = paths[c].units[k]
        if att.effector < 0:
            continue
        t_key = min(max(starts[c][k] + max(att.key, 0), 0), total - 1)
        eff = pt(c, t_key, att.effector)
        dd = min(float(np.linalg.norm(eff - pt(3 - c, t_key, P[n])))
                 for n in S.HIT_TARGET.get(label, S.BODY_TARGETS))
        if label in S.MISS_LABELS:
            contact += max(0.0, S.MISS_BAND[0] - dd) + max(0.0, dd - S.MISS_BAND[1])
        else:
            contact += dd
        if kr >= 0:
            t_rec = starts[3 - c][kr] + max(paths[3 - c].units[kr].receive, 0)
            timing += abs(t_rec - t_key) / fps
    costs = {"contact": contact, "distance": dist_cost / total, "orientation": orient_cost / total,
             "timing": timing}
    terms = {k: -pattern.weights[k] * v / S.SCALE[k] for k, v in costs.items()}
    return {"valid": pen_free and order_ok, "order_ok": order_ok, "penetration_free": pen_free,
            "terms": terms, "score": sum(terms.values())}


# --- the benchmark ------------------------------------------------------------------
def _pairs(library, patterns, tracks, n: int):
    out = []
    for pat in patterns:
        p1 = S.enumerate_paths(pat.labels_of(1), tracks)
        p2 = S.enumerate_paths(pat.labels_of(2), tracks)
        if p1 and p2:
            out.append((pat, p1[0], p2[0]))
        if len(out) == n:
            break
    return out


def main() -> dict:
    from usdinteract.actions.build import library_from_builtin
    from usdinteract.patches import generate_patches, read_patterns
    from usdinteract.patches.tracks import library_tracks

    library = library_from_builtin()
    tracks = library_tracks(library)
    fps = library.fps
    patterns = read_patterns(BUILTIN_PATTERNS, set(library.labels()))
    pairs = _pairs(library, patterns, tracks, 6)

    # vectorized: whole default grids
    n_vec = 0
    t0 = time.perf_counter()
    reps = 3
    for _ in range(reps):
        for pat, p1, p2 in pairs:
            n_vec += evaluate_count(pat, p1, p2, fps)
    t_vec = time.perf_counter() - t0

    # naive: a fixed sample of the same grids' candidates
    rng = np.random.default_rng(0)
    n_naive = 0
    t0 = time.perf_counter()
    for pat, p1, p2 in pairs:
        cand = S.evaluate_pair(pat, p1, p2, fps)
        for i in rng.choice(len(cand.score), size=20, replace=False):
            naive_evaluate(pat, p1, p2, fps, float(cand.r[i]), float(cand.theta1[i]), float(cand.theta2[i]),
                           int(cand.delay[i]))
            n_naive += 1
    t_naive = time.perf_counter() - t0
    # the naive loop includes one evaluate_pair per pair for sampling: subtract its share
    t_naive -= t_vec / reps
    vec_rate, naive_rate = n_vec / t_vec, n_naive / max(t_naive, 1e-9)

    walls = {}
    for w in (1, 2):
        t0 = time.perf_counter()
        found = generate_patches(library, patterns, workers=w, progress=False)
        walls[w] = time.perf_counter() - t0
    result = {
        "vectorized_candidates_per_s": vec_rate,
        "naive_candidates_per_s": naive_rate,
        "speedup": vec_rate / naive_rate,
        "patterns": len(patterns),
        "patches": len(found),
        "wall_s_workers_1": walls[1],
        "wall_s_workers_2": walls[2],
        "parallel_ratio": walls[1] / walls[2],
    }
    print(f"{'measure':<34}{'value':>14}")
    print(f"{'vectorized candidates/s':<34}{vec_rate:>14,.0f}")
    print(f"{'naive candidates/s (baseline)':<34}{naive_rate:>14,.0f}")
    print(f"{'speedup (vectorized / naive)':<34}{vec_rate / naive_rate:>13.0f}x")
    print(f"{'builtin patterns, workers=1 (s)':<34}{walls[1]:>14.2f}")
    print(f"{'builtin patterns, workers=2 (s)':<34}{walls[2]:>14.2f}")
    print(f"{'workers=1 / workers=2':<34}{walls[1] / walls[2]:>13.2f}x")
    print(f"({len(patterns)} patterns -> {len(found)} patches)")
    return result


def evaluate_count(pattern: Pattern, p1: PathTrack, p2: PathTrack, fps: float) -> int:
    return int(S.evaluate_pair(pattern, p1, p2, fps).score.size)


if __name__ == "__main__":
    main()
