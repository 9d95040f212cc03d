"""Crowds that change partners: 60 characters x 60 s on the built-in library, over 5 seeds, before and after.

Run: ``.venv/bin/python benchmarks/bench_crowd.py`` (``--quick``, or
``USDINTERACT_BENCH_QUICK=1`` under ``benchmarks/run.py``: 2 seeds x 20 s).
``--before REV`` also measures the code at git revision REV (default: none),
checked out in a ``git worktree`` under the system temp folder and run in a
subprocess with that tree first on ``sys.path``; the library is the
built-in one, built by that code the way ``make demo`` does
(``api.build_library(builtin=True)``, that tree's ``examples/builtin/patterns.toml``,
``api.connect``), read back from its stage; the metrics are this file's.

Reported per version and seed, then averaged: distinct opponents per
character (over the characters that take part in an event at all, and over
every character), the share of spatial (one-against-two) joins among events,
the interaction share (character-time inside an event from entry on, the
composer's ``Scene.interaction_share``), torso penetrations between any two
present characters (0 wanted) and the composer's wall seconds.

Measured on the 2-core shared machine (issue 10), ``--before c9904e0``:
before 1.60 distinct opponents per character, spatial joins 0.9 %,
interaction 66.6 %, 0 penetrations, compose 2.3 s; after 3.95, 13.6 %
(10.9-18.4 % per seed), 64.2 % (61.7-67.3 %), 0, 9.1 s.

Since hits land (issue 11) the spatial share had fallen to 9.9 % (7.2-13.0 % per seed; 4.41 opponents, 67.7 %,
``--before 5e364a6``); with the flank patterns and join_weight 10,000: 4.77 distinct opponents (4.33-5.13),
spatial joins 11.9 % (11.3-12.6 %), interaction 70.4 % (69.6-71.3 %), 0 penetrations, compose 4.5 s (idle).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from worktree import git_worktree  # noqa: E402 - beside this file

CHARACTERS = 60
SECONDS = 60.0
SEEDS = range(5)
QUICK_SECONDS = 20.0
QUICK_SEEDS = range(2)


def scene_metrics(scene, tracks) -> dict:
    """Distinct opponents, joins by kind, interaction share and torso penetrations of a composed scene."""
    import numpy as np

    from usdinteract.compose.composer import segment_points
    from usdinteract.ground import TORSO_RADIUS, segment_distance
    from usdinteract.patches.tracks import P

    opponents: dict[str, set[str]] = {c.name: set() for c in scene.characters}
    joins: dict[str, int] = {}
    for e in scene.events:
        joins[e.join] = joins.get(e.join, 0) + 1
        for a in e.characters:
            opponents.setdefault(a, set()).update(b for b in e.characters if b != a)
    counts = [len(v) for v in opponents.values()]
    active = [n for n in counts if n]
    # torso capsules of every character, NaN while it is not in the scene
    pts = []
    for c in scene.characters:
        p = segment_points(tracks, c, scene.frames)[:, [P["hips"], P["neck"]]]
        p[: max(c.enter, 0)] = np.nan
        if c.exit is not None:
            p[c.exit + 1:] = np.nan
        pts.append(p)
    torso = np.stack(pts, axis=1)                                            # (F, N, 2, 3)
    n = torso.shape[1]
    i, j = np.triu_indices(n, 1)
    worst = np.inf
    hits = 0
    for f0 in range(0, scene.frames, 60):
        t = torso[f0:f0 + 60]
        mid = 0.5 * (t[..., 0, :] + t[..., 1, :])
        near = np.hypot(mid[:, i, 0] - mid[:, j, 0], mid[:, i, 2] - mid[:, j, 2]) < 1.2
        fr, k = np.nonzero(near)
        if not fr.size:
            continue
        a, b = t[fr, i[k]], t[fr, j[k]]
        d = segment_distance(a[:, 0], a[:, 1], b[:, 0], b[:, 1])
        ok = ~np.isnan(d)
        if ok.any():
            worst = min(worst, float(d[ok].min()))
        hits += int(np.sum(d[ok] < 2 * TORSO_RADIUS - 0.01))
    events = max(len(scene.events), 1)
    return {"opponents": float(np.mean(active)) if active else 0.0,
            "opponents_all": float(np.mean(counts)) if counts else 0.0,
            "spatial_share": joins.get("spatial", 0) / events, "joins": joins, "events": len(scene.events),
            "share": float(scene.interaction_share()), "penetrations": hits,
            "closest_torsos_m": None if worst == np.inf else round(worst, 4)}


def measure(seeds, seconds: float, workdir: Path, examples: Path = ROOT / "examples") -> list[dict]:
    """This code's numbers: build the built-in library in ``workdir`` (patterns from ``examples``), compose every
    seed."""
    from usdinteract import api
    from usdinteract.compose.composer import Composer
    from usdinteract.patches.tracks import library_tracks
    from usdinteract.usd.connectivity_io import read_connectivity
    from usdinteract.usd.library_io import read_library
    from usdinteract.usd.patches_io import read_patches

    lib_path = workdir / "LIB.usda"
    api.build_library(lib_path, builtin=True)
    api.build_patches(lib_path, examples / "builtin" / "patterns.toml", workers=1, progress=False)
    api.connect(lib_path, progress=False)
    library, patches, table = read_library(lib_path), read_patches(lib_path), read_connectivity(lib_path)
    tracks = library_tracks(library)
    rows = []
    for seed in seeds:
        t0 = time.perf_counter()
        comp = Composer(library, patches, table, characters=CHARACTERS, seconds=seconds, seed=seed, tracks=tracks)
        scene = comp.run()
        wall = time.perf_counter() - t0
        rows.append({"seed": seed, "compose_s": round(wall, 2), **scene_metrics(scene, tracks)})
    return rows


def summary(rows: list[dict]) -> dict:
    keys = ("opponents", "opponents_all", "spatial_share", "share", "penetrations", "compose_s")
    return {k: round(sum(r[k] for r in rows) / len(rows), 4) for k in keys}


def _run_tree(tree: Path, seeds, seconds: float) -> list[dict]:
    """Measure the code in ``tree`` in a subprocess (its package first on sys.path)."""
    code = (f"import sys, json; sys.path.insert(0, {str(tree)!r}); sys.path.insert(1, {str(ROOT / 'benchmarks')!r})\n"
            "import bench_crowd as b, pathlib, tempfile\n"
            f"d = pathlib.Path(tempfile.mkdtemp(prefix='bench_crowd_'))\n"
            f"print(json.dumps(b.measure({list(seeds)!r}, {seconds!r}, d, pathlib.Path({str(tree / 'examples')!r}))))")
    env = dict(os.environ, PYTHONPATH=str(tree))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tree, env=env, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _print(label: str, rows: list[dict]) -> None:
    for r in rows:
        print(f"  {label} seed {r['seed']}: {r['opponents']:.2f} opponents/character ({r['opponents_all']:.2f} over "
              f"all), spatial {100 * r['spatial_share']:.1f} % of {r['events']} events, interaction "
              f"{100 * r['share']:.1f} %, {r['penetrations']} penetrations, compose {r['compose_s']:.1f} s",
              flush=True)
    s = summary(rows)
    print(f"{label}: {s['opponents']:.2f} distinct opponents per character, spatial joins "
          f"{100 * s['spatial_share']:.1f} %, interaction {100 * s['share']:.1f} %, penetrations "
          f"{s['penetrations']:g}, compose {s['compose_s']:.1f} s", flush=True)


def main(argv: list[str] | None = None) -> dict:
    argv = sys.argv[1:] if argv is None else argv
    quick = "--quick" in argv or os.environ.get("USDINTERACT_BENCH_QUICK") == "1"
    seeds, seconds = (QUICK_SEEDS, QUICK_SECONDS) if quick else (SEEDS, SECONDS)
    before = argv[argv.index("--before") + 1] if "--before" in argv else None
    print(f"{CHARACTERS} characters x {seconds:g} s, seeds {list(seeds)}", flush=True)
    results: dict = {}
    if before is not None:
        with git_worktree(before, "bench_crowd_tree_") as tree:
            rows = _run_tree(tree, seeds, seconds)
        _print(f"before ({before})", rows)
        results["before"] = {"rev": before, "seeds": rows, "mean": summary(rows)}
    with tempfile.TemporaryDirectory(prefix="bench_crowd_") as d:
        rows = measure(seeds, seconds, Path(d))
    _print("after", rows)
    results["after"] = {"seeds": rows, "mean": summary(rows)}
    return results


if __name__ == "__main__":
    main()
