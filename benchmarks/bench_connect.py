"""Connectivity build time and peak memory at 1k/3k/10k patches, and the speedup over a naive pair loop.

Run: ``.venv/bin/python benchmarks/bench_connect.py``. Each size runs in its
own subprocess (peak RSS via resource.ru_maxrss is per process). Patches are
synthetic (usdinteract.connect.synthetic: builtin patches jittered, units and
poses split into n/25 variants). The naive baseline is build_naive (a Python
double loop over pairs); at 1,000 patches its full run takes many minutes,
so it is timed on a fixed random sample of source patches and scaled by
n / sample (its cost is uniform per source row); the fast build is run in full.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time

SIZES = (1000, 3000, 10000)
NAIVE_SOURCES = 25


def _setup(n: int):
    import usdinteract  # noqa: F401
    from usdinteract.actions.build import library_from_builtin
    from usdinteract.connect.synthetic import synthetic_patches
    from usdinteract.patches import generate_patches, read_patterns
    from usdinteract.patches.tracks import library_tracks

    lib = library_from_builtin()
    pats = read_patterns("examples/builtin/patterns.toml", set(lib.labels()))
    base = generate_patches(lib, pats, workers=1, progress=False)
    patches, tracks = synthetic_patches(base, library_tracks(lib), n, seed=1)
    return lib, patches, tracks


def _child(n: int, naive: bool) -> dict:
    import resource

    import numpy as np

    from usdinteract.connect.build import build_connectivity, build_naive
    from usdinteract.connect.geometry import patch_geometry

    lib, patches, tracks = _setup(n)
    t0 = time.perf_counter()
    table = build_connectivity(lib, patches, progress=False, tracks=tracks)
    out = {"n": n, "seconds": time.perf_counter() - t0, "entries": len(table),
           "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}
    if naive:
        rng = np.random.default_rng(0)
        sources = np.sort(rng.choice(n, NAIVE_SOURCES, replace=False))
        g = patch_geometry(patches, tracks, lib.fps)
        t0 = time.perf_counter()
        slow = build_naive(g, sources=sources)
        out["naive_seconds_est"] = (time.perf_counter() - t0) * n / NAIVE_SOURCES
        m = np.isin(table.source, sources)
        out["naive_agrees"] = bool(len(slow) == int(m.sum()) and np.array_equal(slow.target, table.target[m])
                                   and np.array_equal(slow.case, table.case[m]))
    return out


def main() -> dict:
    results = {}
    for n in SIZES:
        cmd = [sys.executable, __file__, "--child", str(n), "1" if n == SIZES[0] else "0"]
        res = subprocess.run(cmd, check=True, capture_output=True, text=True)
        results[n] = json.loads(res.stdout.strip().splitlines()[-1])
    print(f"{'patches':>8} {'build s':>8} {'entries':>9} {'peak MB':>8}")
    for n, r in results.items():
        print(f"{n:>8} {r['seconds']:>8.2f} {r['entries']:>9} {r['peak_rss_mb']:>8.0f}")
    r = results[SIZES[0]]
    r["speedup_vs_naive"] = r["naive_seconds_est"] / r["seconds"]
    print(f"naive at {SIZES[0]}: ~{r['naive_seconds_est']:.0f} s (from {NAIVE_SOURCES} source rows), "
          f"speedup {r['speedup_vs_naive']:.0f}x, sample agrees: {r['naive_agrees']}")
    return results


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        print(json.dumps(_child(int(sys.argv[2]), sys.argv[3] == "1")))
    else:
        main()
