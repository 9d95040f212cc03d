"""The composer alone: N characters x 60 s at 30 fps, and hero mode's opponents.

Run: ``.venv/bin/python benchmarks/bench_compose.py`` (``--quick``, or
``USDINTERACT_BENCH_QUICK=1`` under ``benchmarks/run.py``, for a small run).

For each N (100, 300, 1,000), in a fresh subprocess so that peak RSS is per
size: the built-in library, its patches and connectivity table (``prep_s``,
not counted), then ``compose`` on the default arena (4 m^2 per character, so
the density stays the same as N grows), seed 0. Reported: compose wall and
CPU time, per event (flat per-event cost = linear scaling), peak RSS, the
interaction share (character-time inside an event, from each character's
entry), the events and the composer's own counters. Hero mode: 14 characters
x 30 s on 10 x 10 m, seeds 0-4, the distinct opponents the hero meets.
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SIZES = (100, 300, 1000)
SECONDS = 60.0
QUICK_SIZES = (30, 60)
QUICK_SECONDS = 10.0
SEED = 0
HERO_SEEDS = range(5)


def _rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux


def _prepare():
    from usdinteract.actions.build import library_from_builtin
    from usdinteract.connect.build import build_connectivity
    from usdinteract.patches import generate_patches, read_patterns
    from usdinteract.patches.tracks import library_tracks

    lib = library_from_builtin()
    pats = read_patterns(ROOT / "examples" / "builtin" / "patterns.toml", set(lib.labels()))
    patches = generate_patches(lib, pats, workers=1, progress=False)
    return lib, patches, build_connectivity(lib, patches, progress=False), library_tracks(lib)


def _child(n: int, seconds: float) -> dict:
    from usdinteract.compose.composer import compose

    t0 = time.perf_counter()
    lib, patches, table, tracks = _prepare()
    prep = time.perf_counter() - t0
    rss0 = _rss_mib()
    t0, c0 = time.perf_counter(), time.process_time()
    scene = compose(lib, patches, table, characters=n, seconds=seconds, arena=None, seed=SEED, tracks=tracks)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {"characters": n, "seconds": seconds, "arena": list(scene.arena), "prep_s": round(prep, 2),
            "compose_s": round(wall, 2), "compose_cpu_s": round(cpu, 2),
            "ms_per_event": round(1000 * wall / max(len(scene.events), 1), 3), "events": len(scene.events),
            "share": round(scene.interaction_share(), 4), "rss_before_mib": round(rss0), "peak_rss_mib": round(_rss_mib()),
            "stats": scene.meta["stats"]}


def _hero(seconds: float) -> dict:
    from usdinteract.compose.composer import compose

    lib, patches, table, tracks = _prepare()
    out = {}
    for seed in HERO_SEEDS:
        t0 = time.perf_counter()
        sc = compose(lib, patches, table, characters=14, seconds=seconds, arena=(10.0, 10.0), seed=seed,
                     tracks=tracks, hero=True)
        opp = {x for e in sc.events if "hero" in e.characters for x in e.characters if x != "hero"}
        out[seed] = {"opponents": len(opp), "hero_events": sum("hero" in e.characters for e in sc.events),
                     "compose_s": round(time.perf_counter() - t0, 2)}
    return out


def main(argv: list[str] | None = None) -> dict:
    argv = sys.argv[1:] if argv is None else argv
    quick = "--quick" in argv or os.environ.get("USDINTERACT_BENCH_QUICK") == "1"
    sizes, seconds = (QUICK_SIZES, QUICK_SECONDS) if quick else (SIZES, SECONDS)
    results = {"sizes": [], "hero": None}
    for n in sizes:
        proc = subprocess.run([sys.executable, __file__, "--child", str(n), str(seconds)], capture_output=True,
                              text=True, cwd=ROOT, check=True)
        row = json.loads(proc.stdout.strip().splitlines()[-1])
        results["sizes"].append(row)
        print(f"{n:5d} characters x {seconds:g} s on {row['arena'][0]:g} m: compose {row['compose_s']:.1f} s "
              f"(cpu {row['compose_cpu_s']:.1f} s, {row['ms_per_event']:.2f} ms/event, {row['events']} events), "
              f"peak RSS {row['peak_rss_mib']} MiB, share {row['share']:.3f}", flush=True)
    results["hero"] = _hero(QUICK_SECONDS if quick else 30.0)
    print("hero opponents per seed:", {k: v["opponents"] for k, v in results["hero"].items()})
    return results


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        sys.path.insert(0, str(ROOT))
        print(json.dumps(_child(int(sys.argv[2]), float(sys.argv[3]))))
    else:
        main()
