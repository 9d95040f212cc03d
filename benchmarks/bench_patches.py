"""Patch search speed: candidates evaluated per second, vectorized vs a straightforward evaluator.

Baseline, measured in the same run: :func:`naive_evaluate`, which scores one
candidate (one path pair and one initial condition) at a time with plain
Python loops over frames, as one would first write the method. The
vectorized ``evaluate_pair`` scores a whole grid of initial conditions at
once; the ratio is what vectorization buys (aim: >= 50x). Also: wall time of
the whole built-in patterns file with workers=1 and workers=2, and of a larger
workload (the file twice over with a wider sampling grid: ~3x the work).
Beside the 2-character rate, the candidates/s of patterns of three and four
characters (``examples/builtin/group_patterns.toml``): every state the beam
search of :mod:`usdinteract.patches.group_search` scores, per second of its
``search_group`` (``--rates`` measures only these rates, in a few seconds).

Wall times are the best of ``REPS`` interleaved runs (1, 2, 1, 2, ...): on a
shared machine other jobs steal cores at random, and the minimum is the least
disturbed run. The CPU seconds of the parent plus its pool workers are
reported next to the wall times, with the CPU other processes used meanwhile
(from /proc/stat), so a contended measurement shows itself. Contention matters
more than it seems: with the kernel's autogroup scheduling each session gets
an equal share of the CPUs, so while another session keeps a core busy a
second worker process gets no core of its own and workers=2 only adds the
pool's overhead. The pool's own cost is measured alone: start the workers
(each receives the unit tracks once, through the pool initializer), run one
empty task per worker, shut down.

    .venv/bin/python benchmarks/bench_patches.py [--rates]
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

import usdinteract  # noqa: F401
from usdinteract.ground import wrap_angle
from usdinteract.patches import generate as G
from usdinteract.patches import search as S
from usdinteract.patches.patterns import Pattern
from usdinteract.patches.search import PathTrack
from usdinteract.patches.strikes import LAND_DISTANCE, is_hit
from usdinteract.patches.tracks import BONE_POINTS, P

ROOT = Path(__file__).resolve().parents[1]
BUILTIN_PATTERNS = ROOT / "examples" / "builtin" / "patterns.toml"
GROUP_PATTERNS = ROOT / "examples" / "builtin" / "group_patterns.toml"
REPS = 3
# the larger workload: every pattern twice, on a grid of 7 x 7 x 7 x 13 = 4,459 coarse candidates (default 2,275)
WIDE = {"r": (-0.4, 0.4, 7), "theta1": (-0.5, 0.5, 7), "theta2": (-0.5, 0.5, 7), "delay": (-0.4, 0.4, 13)}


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
    lands = True
    for c, k, kr, label in pairs:
        att = paths[c].units[k]
        if att.effector < 0:
            continue
        t_key = min(max(starts[c][k] + max(att.key, 0), 0), total - 1)
        eff = pt(c, t_key, att.effector)
        if kr >= 0 and is_hit(label):
            # the blow must reach a bone of the struck region that is real in every unit of the defender's path
            region = paths[3 - c].units[kr].region
            near = math.inf
            for b, (pa, pb) in enumerate(BONE_POINTS):
                if all((u.head_bones if region == "head" else u.body_bones)[b] for u in paths[3 - c].units):
                    near = min(near, _closest_segments(eff, eff, pt(3 - c, t_key, int(pa)), pt(3 - c, t_key, int(pb))))
            lands = lands and near <= LAND_DISTANCE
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
    return {"valid": pen_free and order_ok and lands, "order_ok": order_ok, "penetration_free": pen_free,
            "lands": lands,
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


def group_rates(library, tracks, reps: int = 3) -> dict[int, float]:
    """Candidates (beam states scored) per second of the 3-4 character search, by character count."""
    from usdinteract.patches import group_search as GS
    from usdinteract.patches import read_patterns

    counted = [0]
    evaluate = GS.evaluate_group

    def counting(pattern, chars, paths, poses, delays, fps):
        counted[0] += len(delays)
        return evaluate(pattern, chars, paths, poses, delays, fps)

    done: dict[int, list[float]] = {}
    GS.evaluate_group = counting
    try:
        for pat in read_patterns(GROUP_PATTERNS, set(library.labels())):
            per_char = [GS.enumerate_paths(pat.labels_of(c), tracks, 1) for c in pat.characters]
            for combo in itertools.islice(itertools.product(*per_char), 1):
                paths = dict(zip(pat.characters, combo, strict=True))
                counted[0] = 0
                t0 = time.perf_counter()
                for _ in range(reps):
                    GS.search_group(pat, paths, library.fps)
                n, t = counted[0], time.perf_counter() - t0
                done.setdefault(len(pat.characters), [0.0, 0.0])
                done[len(pat.characters)][0] += n
                done[len(pat.characters)][1] += t
    finally:
        GS.evaluate_group = evaluate
    return {k: n / t for k, (n, t) in sorted(done.items())}


def pair_rate(library, tracks, reps: int = 3) -> float:
    """Candidates per second of the 2-character vectorized evaluation (whole default grids)."""
    from usdinteract.patches import read_patterns

    pairs = _pairs(library, read_patterns(BUILTIN_PATTERNS, set(library.labels())), tracks, 6)
    n_vec = 0
    t0 = time.perf_counter()
    for _ in range(reps):
        for pat, p1, p2 in pairs:
            n_vec += evaluate_count(pat, p1, p2, library.fps)
    return n_vec / (time.perf_counter() - t0)


def rates() -> dict:
    """Only the candidates/s of 2-, 3- and 4-character patterns, measured back to back."""
    from usdinteract.actions.build import library_from_builtin
    from usdinteract.patches.tracks import library_tracks

    library = library_from_builtin()
    tracks = library_tracks(library)
    two = pair_rate(library, tracks)
    groups = group_rates(library, tracks)
    print(f"{'characters':<12}{'candidates/s':>14}{'vs 2':>8}")
    print(f"{2:<12}{two:>14,.0f}{1.0:>8.2f}")
    for k, v in groups.items():
        print(f"{k:<12}{v:>14,.0f}{v / two:>8.2f}")
    print(f"(load average {os.getloadavg()[0]:.2f})")
    return {"candidates_per_s_2": two, **{f"candidates_per_s_{k}": v for k, v in groups.items()}}


def main() -> dict:
    from usdinteract.actions.build import library_from_builtin
    from usdinteract.patches import read_patterns
    from usdinteract.patches.tracks import library_tracks

    load0 = os.getloadavg()[0]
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
    group = group_rates(library, tracks)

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

    walls, cpu, other, found = _walls(library, patterns)
    pool_s = _pool_start(tracks, 2)
    wide = [dataclasses.replace(p, name=f"{p.name}_{k}", ranges=WIDE) for k in range(2) for p in patterns]
    wide_walls, wide_cpu, wide_other, wide_found = _walls(library, wide)
    per_pattern = cpu[1] / len(patterns)
    result = {
        "vectorized_candidates_per_s": vec_rate,
        "naive_candidates_per_s": naive_rate,
        "speedup": vec_rate / naive_rate,
        **{f"group_candidates_per_s_{k}": v for k, v in group.items()},
        "load_average_1min": os.getloadavg()[0],
        "patterns": len(patterns),
        "patches": len(found),
        "wall_s_workers_1": walls[1],
        "wall_s_workers_2": walls[2],
        "cpu_s_workers_1": cpu[1],
        "cpu_s_workers_2": cpu[2],
        "other_jobs_cpu_s_workers_1": other[1],
        "other_jobs_cpu_s_workers_2": other[2],
        "parallel_ratio": walls[1] / walls[2],
        "cpu_s_per_pattern": per_pattern,
        "pool_start_s": pool_s,
        "wide_patterns": len(wide),
        "wide_wall_s_workers_1": wide_walls[1],
        "wide_wall_s_workers_2": wide_walls[2],
        "wide_cpu_s_workers_1": wide_cpu[1],
        "wide_cpu_s_workers_2": wide_cpu[2],
        "wide_other_jobs_cpu_s_workers_1": wide_other[1],
        "wide_other_jobs_cpu_s_workers_2": wide_other[2],
        "wide_parallel_ratio": wide_walls[1] / wide_walls[2],
    }
    print(f"{'measure':<34}{'value':>14}")
    print(f"{'vectorized candidates/s':<34}{vec_rate:>14,.0f}")
    print(f"{'naive candidates/s (baseline)':<34}{naive_rate:>14,.0f}")
    print(f"{'speedup (vectorized / naive)':<34}{vec_rate / naive_rate:>13.0f}x")
    for k, v in group.items():
        print(f"{f'{k}-character candidates/s':<34}{v:>14,.0f}   {v / vec_rate:.2f}x the 2-character rate")
    print(f"{'load average before the runs':<34}{load0:>14.2f}")
    print(f"{'builtin patterns, workers=1 (s)':<34}{walls[1]:>14.2f}   cpu {cpu[1]:.2f} s, other jobs {other[1]:.2f} s")
    print(f"{'builtin patterns, workers=2 (s)':<34}{walls[2]:>14.2f}   cpu {cpu[2]:.2f} s, other jobs {other[2]:.2f} s")
    print(f"{'workers=1 / workers=2':<34}{walls[1] / walls[2]:>13.2f}x")
    print(f"{'cpu per pattern (s)':<34}{per_pattern:>14.3f}")
    print(f"{'pool start + 1 task/worker + stop':<34}{pool_s:>14.3f}")
    print(f"({len(patterns)} patterns -> {len(found)} patches)")
    print(f"{'wide workload, workers=1 (s)':<34}{wide_walls[1]:>14.2f}   cpu {wide_cpu[1]:.2f} s, "
          f"other jobs {wide_other[1]:.2f} s")
    print(f"{'wide workload, workers=2 (s)':<34}{wide_walls[2]:>14.2f}   cpu {wide_cpu[2]:.2f} s, "
          f"other jobs {wide_other[2]:.2f} s")
    print(f"{'workers=1 / workers=2':<34}{wide_walls[1] / wide_walls[2]:>13.2f}x")
    print(f"({len(wide)} patterns -> {len(wide_found)} patches)")
    n_cpu = os.cpu_count() or 1
    if n_cpu < 2 or other[2] > 0.25 * walls[2] or wide_other[2] > 0.25 * wide_walls[2]:
        print(f"note: other jobs used CPU during the workers=2 runs ({n_cpu} CPUs): the second worker had no free "
              "core, so workers=2 cannot beat workers=1 here; re-run on an idle machine")
    return result


def _cpu() -> float:
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def _machine_busy() -> float:
    """CPU seconds all processes on the machine have used since boot (Linux /proc/stat; 0 elsewhere)."""
    try:
        with open("/proc/stat") as f:
            v = [int(x) for x in f.readline().split()[1:9]]
    except (OSError, ValueError):
        return 0.0
    return (sum(v) - v[3] - v[4]) / os.sysconf("SC_CLK_TCK")


def _walls(library, patterns) -> tuple[dict[int, float], dict[int, float], dict[int, float], list]:
    """Per worker count, over REPS interleaved runs: the best wall time, that run's CPU seconds (workers
    included) and the CPU seconds other processes on the machine used meanwhile."""
    from usdinteract.patches import generate_patches

    runs: dict[int, list[tuple[float, float, float]]] = {1: [], 2: []}
    found: list = []
    for _ in range(REPS):
        for w in (1, 2):
            c0, b0, t0 = _cpu(), _machine_busy(), time.perf_counter()
            found = generate_patches(library, patterns, workers=w, progress=False)
            wall, cpu = time.perf_counter() - t0, _cpu() - c0
            runs[w].append((wall, cpu, max(0.0, _machine_busy() - b0 - cpu)))
    best = {w: min(r) for w, r in runs.items()}
    return ({w: b[0] for w, b in best.items()}, {w: b[1] for w, b in best.items()},
            {w: b[2] for w, b in best.items()}, found)


def _pool_start(tracks, n: int) -> float:
    """Seconds to start an n-worker pool with the tracks installed, run one task per worker and stop it."""
    best = math.inf
    for _ in range(REPS):
        t0 = time.perf_counter()
        with ProcessPoolExecutor(max_workers=n, initializer=G._init_worker, initargs=(tracks,)) as ex:
            [f.result() for f in [ex.submit(os.getpid) for _ in range(n)]]
        best = min(best, time.perf_counter() - t0)
    return best


def evaluate_count(pattern: Pattern, p1: PathTrack, p2: PathTrack, fps: float) -> int:
    return int(S.evaluate_pair(pattern, p1, p2, fps).score.size)


if __name__ == "__main__":
    rates() if "--rates" in sys.argv[1:] else main()
