"""Battle scale (issue 13): 10,000 characters x 60 s composed in tiles and written, on this machine's workers.

Run: ``.venv/bin/python benchmarks/bench_battle.py`` (one command, unattended, about 10 minutes on an idle
2-core machine); ``--compose-only`` for the compose alone (below); ``--quick`` (or ``USDINTERACT_BENCH_QUICK=1`` under ``benchmarks/run.py``) for a small run;
``--characters N``, ``--seconds S``, ``--workers W`` (default 2), ``--out FILE`` (default
``benchmarks/results/bench_battle.json``; the report is printed too).

Every measurement runs in a fresh subprocess (peak memory per run), from the built-in library, its patches
and connectivity table (as ``bench_scene_write``), seed 0, the default arena (4 m² per character) and the
default tile size (``compose.tiles.DEFAULT_TILE``):

- **battle**: N characters composed and written as ``usdinteract compose`` does it: one run on W worker
  processes (``api.scene.compose_written``), each tile's layers written by the pool as soon as the tile is
  composed, while the last tiles still compose, the whole-scene layers once the last tile is in. The run's
  wall seconds, each tile's compose and write CPU seconds (measured in the worker), how busy the workers were
  (their CPU over W x the wall), peak memory of the whole process tree (the parent and its workers, PSS,
  sampled every 0.25 s with psutil) per character-minute, and the bare-Sdf floor: the same characters' baked
  joint samples written with bare Sdf calls (``bench_scene_write.floor_seconds``, on up to 100 characters,
  scaled to N; the median of 3 fresh processes, since 9c685c1: in the battle's parent after the run it cost
  about 1.7 times as much). Targets: 5 min wall, 8 GiB peak, write <= 1.0 x floor, CPU seconds against CPU
  seconds (the tiles' write, planning included, against the floor's; until 7722223 this compared the
  parallel write's wall with the floor's one-process seconds, which flattered the write by its speed-up).
- **scale**: compose CPU seconds per character-minute (the tiles' seconds summed) at 100, 1,000 characters
  (one process, one tile each) and at N (the battle run's): flat within 20 %.
- **speed-up**: the same scene of 1,000 characters in 2 x 2 tiles (30 m) composed and written with one worker
  and with W; the compose and write wall ratios (target >= 1.7 for W = 2).
- **compose only** (``--compose-only [--sizes 100,1000,10000] [--tiles K] [--before REV]``): compose CPU
  milliseconds per character-minute at each size, one process, no write: each size's default grid, its ``K``
  largest tiles composed one after another (default all; ``--tiles 1`` measures one tile of 10,000's grid in
  a minute or two instead of the whole crowd), each tile's CPU seconds, events and interaction share, and the
  100,000-character / 32-worker compose makespan projected from the per-tile rate (as below, compose only).
  With ``--before REV`` the code at git revision REV (a worktree, as ``bench_crowd --before``) is measured
  too, size by size alternately with this tree's, and the ratios printed: both from one run. Measured
  (``--compose-only --sizes 100,1000,10000 --tiles 1 --before 5e364a6``, the 2-core machine loaded by other
  work, load average 4-5): 142 -> 88 ms per character-minute at 100 characters, 143 -> 91 at 1,000, 143 -> 90
  on one of 10,000's 25 tiles (435 characters, 39.2 s CPU); the same events and interaction share; spread
  over the sizes 4 %; 100,000 on 32 workers: compose 504 -> 318 s. Then the candidate search and ranking
  batched (at 52a02a8, against 6de423a; the machine shared with other work, so each size's old and new
  ``--one compose N 60 0 0 1`` were run side by side on the two cores, under the same load): 121 -> 98 ms
  per character-minute at 100 characters (x1.23), 142 -> 123 at 1,000 (x1.15), 131 -> 107 on one of
  10,000's tiles (x1.22); the same events (1,213 / 11,824 / 5,065) and interaction share, the scenes
  byte-identical. ``--compose-only --sizes 100,1000,10000 --tiles 1 --before 6de423a`` (old then new, one
  after the other) gave x1.28 / x1.31 / x1.17 as the load fell and x1.14 / x1.11 / x1.01 under a test run
  (load average 5-7): the ratios move with the load. Most of what is left is walk planning
  (Movers.plan_arrival, about 38 % of the compose), which this change does not touch. Then walk planning's
  chain bound (Moves.arrives_within), chains placed at once and the candidates' bookkeeping in fewer numpy
  calls (at 4db1b44, ``--compose-only --sizes 100,1000,10000 --tiles 1 --before c086756``, old and new size by
  size, load average 2.7-3.4 from other work): 107.6 -> 83.7 ms per character-minute at 100 characters
  (x1.29), 107.8 -> 85.1 at 1,000 (x1.27), 126.5 -> 94.3 on one of 10,000's tiles (x1.34); the same events
  (1,213 / 11,824 / 5,065) and interaction share; spread over the sizes 18 -> 13 %; 100,000 on 32 workers:
  compose 446 -> 332 s. Walk planning is now about 37 % of a tile's compose (plan_path's beam steps, a
  hundred small numpy calls each), the candidates' search and ranking about 40 %.
- **projection**: 100,000 characters on a 32-worker Dask cluster: the default grid of that crowd, each tile's
  compose + write CPU seconds from the battle run's per-character rates as one task (as the battle runs
  them), tiles longest first on 32 workers (LPT), plus the parent's serial share (its main thread's CPU
  seconds: merging, the whole-scene layers, sending the tasks) scaled linearly from the battle run; no network
  or scatter time.

Measured on the idle 2-core machine (load average 0.8), the whole run (17 min), at 03c1161: 10,000 x 60 s
in 25 tiles on 2 workers, compose 423 s wall (78.3 ms CPU per character-minute) + write 262 s = 685 s (target
300: not met); peak 4.62 GiB over the process tree, 484 KiB per character-minute (target 8 GiB: met); write
x1.14 the bare-Sdf floor (not met; x0.61 without playback planning, 47 % of the tiles' write); compose per
character-minute 70.7 / 83.0 / 78.3 ms at 100 / 1,000 / 10,000 (spread 17 %: met); 2 workers against 1 on
1,000 characters in 4 tiles: compose x2.15, write x1.84 (met); 100,000 on 32 Dask workers projected at
611 s (compose 276 + write 156 + the parent's serial 180).

The whole run again at 854507f (this stop's faster compose and write; 28 min, load average 1.5: this
session's machine measures the same code about 1.6x slower per CPU second than the one above, e.g. 115 against
70.7 ms per character-minute at 100 characters, so compare the ratios): compose 753 s wall (138 ms CPU per
character-minute) + write 255 s = 1,008 s (target 300: not met); peak 4.56 GiB, 478 KiB per character-minute
(met); write x0.85 the bare-Sdf floor (met, was x1.14; x0.49 without playback planning, 43 % of the tiles'
write); compose per character-minute 115 / 123 / 138 ms at 100 / 1,000 / 10,000 (spread 20 %: met, at the
limit); 2 workers against 1 on 1,000 characters in 4 tiles: compose x1.81 (met), write x1.53 (not met, was
x1.84: the tiles' share shrank against the parent's serial part); 100,000 on 32 workers projected at 910 s.

The whole run again at 3b54b2c (the compose x1.27-1.34 cheaper, above; the whole-scene layers built on a
thread while the tiles' workers write; 18 min, idle machine, load average 0.7): compose 448 s wall (83.0 ms CPU
per character-minute, 116,554 events, 69 % in interactions) + write 207 s = 655 s (target 300: not met; was
1,008 s on the same machine at 854507f); peak 4.69 GiB, 492 KiB per character-minute (met); write x0.83 the
bare-Sdf floor (met; x0.47 without playback planning, 44 % of the tiles' write); compose per character-minute
76.5 / 80.2 / 83.0 ms at 100 / 1,000 / 10,000 (spread 9 %: met); 2 workers against 1 on 1,000 characters in 4
tiles: compose x2.03, write x1.71 (both met; the write's ratio swings x1.53-1.79 run to run under load);
100,000 on 32 workers projected at 480 s (compose 292 + write 122 + the parent's serial 66: its main thread's
CPU, the whole-scene layers' thread runs beside the workers).
The whole run again at 7722223 (a character whose last decision found nothing plans only its best
``retry_checks`` = 2 candidates; walk planning, the ground helpers, ranking and playback planning cheaper to the
bit; the joints' constant scales one default value, and the floor likewise; 15 min, load average 1.9 falling
after a test run): compose 376 s wall (69.4 ms CPU per character-minute, 116,448 events, 68.9 % in
interactions) + write 181 s = 556 s (target 300: not met; was 655 s); peak 4.72 GiB, 495 KiB per
character-minute (met); write x0.90 the bare-Sdf floor (met; x0.57 without playback planning, 36 % of the
tiles' write); compose per character-minute 63.6 / 71.5 / 69.4 ms at 100 / 1,000 / 10,000 (spread 12 %: met);
2 workers against 1 on 1,000 characters in 4 tiles: compose x1.96 (met), write x1.38 (not met: 28.0 against
20.4 s; the same write in one process after its compose gave x1.64-1.75, 25.6-29.6 s against 14.7-17.1 s, and
the bench's own ``run_one`` in one process 16.0-22.0 s for the 2-worker write: this machine's speed swings by a
third between runs, and the tiles' share shrank against the workers' start and the parent's part); 100,000 on
32 workers projected at 415 s (compose 244 + write 103 + the parent's serial 67).

Composing and writing as one run (each tile's write queued on the compose's workers as soon as it is composed;
``--one battle 10000 60 0 2 0`` at cfe298c, then the same at fa4541a, the two-step route, one after the other on
the idle machine, load average about 1): 10,000 x 60 s in 734.8 s (compose 492.5 s wall, 903.5 CPU s in the
tiles, + write 242.3 s, 385.7 CPU s) -> 651.7 s in one run (compose 864.2 CPU s, write 306.0 CPU s, the workers
busy 90 % of the wall), the same layers byte for byte (checked on 400 x 20 s and 1,000 x 60 s with 1 and 2
workers). Most of that difference is the machine, not the route: the same tiles cost the two-step run 4.5 %
more compose CPU and 26 % more write CPU. Scheduling the measured tile times of either run both ways (LPT per
phase against one FIFO run) gives the one run 17-19 s (3 %) less: the compose's last tile no longer leaves a
worker idle. This session's machine is much slower than the last one's and drifts by a fifth within the hour
(the floor's 100 characters cost 201 CPU s scaled last time, 287 s at 04:29 and 348 s at 05:45), so compare
ratios from one run only.

The whole run again at 0f5d728 (the one run; the write's playback planning 14-16 % and its extents 25-35 %
cheaper, byte-identical; 19 min, idle machine, load average 0.6, at the slowest this session measured):
764.8 s wall (target 300: not met) for 990.8 CPU s of compose (99.1 ms per character-minute) and 369.7 CPU s of
write, the workers busy 89 % of the wall; peak 4.81 GiB (met); the write 1.06 x the floor in CPU seconds (not
met; planning 32 % of the tiles' write, without it x0.72); compose per character-minute 95.4 / 95.4 / 99.1 ms
at 100 / 1,000 / 10,000 (spread 4 %: met); 2 workers against 1 on 1,000 characters in 4 tiles: compose x1.81
(met), write x1.62 (not met); 100,000 on 32 workers projected at 616 s.

The whole run again at 9c685c1 (the composer's repeat term, which breaks fixed duels: 111,673 events, 66.0 % in
interactions, was 68.9 %; the write's timelines as views, samples handed to Vt as they are, planning without
the cycle collector; a tiled write_scene's parent one of its workers; 17 min, idle machine, load average 1.6;
the machine about a fifth faster than at 0f5d728 by the compose's own rate): 567.8 s wall (target 300: not met)
for 798.6 CPU s of compose (79.9 ms per character-minute) and 228.5 CPU s of write (was 369.7), busy 90 %; peak
3.51 GiB (met); compose per character-minute 80.9 / 78.4 / 79.9 ms at 100 / 1,000 / 10,000 (spread 3 %: met); 2
workers against 1 on 1,000 characters in 4 tiles: compose x1.92 (met), write x1.60 (not met); 100,000 on 32
workers projected at 464 s. Its floor, measured in the battle's parent, came out 416.6 CPU s (x0.55): far above
the 2.1-2.7 s per 100 characters the same floor costs in a fresh process, so the floor now runs in fresh
processes. ``--one battle 10000 60 0 2 0`` right after, with that floor: 533.0 s wall, compose 741.5 CPU s (74.2
ms per character-minute), write 230.1 CPU s against a floor of 254.9 (median of 2.38 / 2.55 / 2.56 s per 100
characters): **x0.90 (met)**, x0.59 without playback planning (35 % of the tiles' write); peak 3.51 GiB.
"""

from __future__ import annotations

import heapq
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

SEED = 0
# the speed-up scene: 2 x 2 tiles (an even share for 2 workers)
FULL = {"characters": 10_000, "seconds": 60.0, "tile": None, "scale": (100, 1000), "speedup": 1000,
        "speedup_tile": 30.0}
QUICK = {"characters": 400, "seconds": 20.0, "tile": 16.0, "scale": (50, 100), "speedup": 400, "speedup_tile": 16.0}
FLOOR_CHARS = 100
PROJECT_CHARACTERS = 100_000
PROJECT_WORKERS = 32
TARGET_WALL_S, TARGET_PEAK_GIB, TARGET_FLOOR, TARGET_SPEEDUP, TARGET_FLAT = 300.0, 8.0, 1.0, 1.7, 0.20


class TreeMemory:
    """Peak memory of this process and all its descendants (PSS: pages forked workers share count once),
    sampled in a thread; ``baseline`` is the tree's at the start, ``parent_peak`` this process's own."""

    def __init__(self, every: float = 0.25) -> None:
        import psutil

        self._me = psutil.Process()
        self._every = every
        self.peak = self.parent_peak = 0
        self.baseline, self.parent_baseline = self._sample()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    @staticmethod
    def _size(p) -> int:
        try:
            info = p.memory_full_info()
            return int(getattr(info, "pss", info.rss))
        except Exception:  # noqa: BLE001 - a worker that just ended
            return 0

    def _sample(self) -> tuple[int, int]:
        mine = self._size(self._me)
        return mine + sum(self._size(p) for p in self._me.children(recursive=True)), mine

    def sample(self) -> None:
        """Take a sample now (the peaks so far, before what comes next)."""
        self._update()

    def _update(self) -> None:
        tree, mine = self._sample()
        self.peak, self.parent_peak = max(self.peak, tree), max(self.parent_peak, mine)

    def _run(self) -> None:
        while not self._stop.is_set():
            self._update()
            self._stop.wait(self._every)

    def __enter__(self) -> TreeMemory:
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop sampling: this process's CPU seconds from here on are not the sampler's too."""
        self._stop.set()
        self._thread.join()

    def __exit__(self, *exc) -> None:
        self.stop()
        self._update()


def compose_timed(lib, patches, table, n: int, seconds: float, tile: float | None, workers: int):
    """(scene, grid, wall s, {tile: compose CPU s}): ``n`` characters' tiles composed by ``workers`` processes
    (``compose_tiles_then``: each tile's CPU seconds measured where it ran, on its thread)."""
    from usdinteract.compose.settings import default_arena
    from usdinteract.compose.tiles import compose_tiles_then, interaction_width, plan_tiles
    from usdinteract.patches.tracks import library_tracks

    t0 = time.perf_counter()
    tracks = library_tracks(lib)
    grid = plan_tiles(n, default_arena(n), SEED, tile, interaction_width(patches, tracks))
    run = compose_tiles_then(lib, patches, table, grid, seconds=seconds, seed=SEED, tracks=tracks, workers=workers)
    return run.scene, grid, time.perf_counter() - t0, run.seconds


def run_battle(n: int, seconds: float, tile: float | None, workers: int) -> dict:
    """The battle as ``usdinteract compose`` runs it: every tile composed and written on ``workers`` processes in
    one run (``api.scene.compose_written``: a tile's layers written as soon as it is composed), then the
    bare-Sdf floor of the same characters' baked samples (CPU seconds, :func:`fresh_floor`)."""
    from bench_scene_write import prepare

    from usdinteract.api.scene import compose_written
    from usdinteract.compose.settings import default_arena
    from usdinteract.compose.tiles import interaction_width, plan_tiles
    from usdinteract.patches.tracks import library_tracks

    lib, patches, table = prepare()
    minutes = n * seconds / 60.0
    out: dict = {"kind": "battle", "characters": n, "seconds": seconds, "workers": workers}
    with TreeMemory() as mem, tempfile.TemporaryDirectory(dir=os.environ.get("USDINTERACT_BENCH_TMP")) as d:
        t0, cpu0 = time.perf_counter(), time.thread_time()
        tracks = library_tracks(lib)
        grid = plan_tiles(n, default_arena(n), SEED, tile, interaction_width(patches, tracks))
        res = compose_written(lib, patches, table, grid, Path(d) / "SCENE.usda", seconds=seconds, seed=SEED,
                              tracks=tracks, workers=workers)
        wall = time.perf_counter() - t0
        mem.sample()
        peak, parent_peak = mem.peak, mem.parent_peak   # before the floor bakes its characters here
        mem.stop()
        scene, rep = res.scene, res.report
        per_tile, per_write = res.tile_compose_seconds, rep.tile_seconds
        compose_cpu, write_cpu = sum(per_tile.values()), sum(per_write.values())
        out.update(parent_cpu_s=round(time.thread_time() - cpu0, 2), tiles=len(grid.tiles),
                   grid=[grid.columns, grid.rows], arena_m=list(grid.arena), lane_m=round(grid.lane, 2),
                   wall_s=round(wall, 2), compose_cpu_s=round(compose_cpu, 2),
                   compose_ms_per_char_min=round(1000 * compose_cpu / minutes, 2),
                   tile_characters={t.name: t.characters for t in grid.tiles},
                   tile_compose_s={k: round(v, 3) for k, v in per_tile.items()},
                   events=len(scene.events), interaction_share=round(scene.interaction_share(), 3),
                   write_cpu_s=round(write_cpu, 2), bytes=rep.bytes_written, layers=len(rep.layers),
                   tile_write_s={k: round(v, 3) for k, v in per_write.items()},
                   plan_share=round(sum(rep.tile_plan_seconds.values()) / max(write_cpu, 1e-9), 3),
                   # how well the workers were kept busy: their CPU over what the wall allowed
                   busy_share=round((compose_cpu + write_cpu) / (wall * workers), 3))
        k = min(len(scene.characters), FLOOR_CHARS)
        f_cpu, f_runs = fresh_floor(scene, k, Path(d))
        floor = f_cpu * len(scene.characters) / k
        out.update(floor_cpu_s=round(floor, 2), floor_measured_on=k, floor_runs_s=f_runs,
                   write_cpu_over_floor=round(write_cpu / floor, 3),
                   # what the writer's own authoring costs beside the playback planning it calls
                   write_cpu_without_planning_over_floor=round(write_cpu * (1 - out["plan_share"]) / floor, 3))
    out.update(peak_mib=round(peak / 2**20, 1), baseline_mib=round(mem.baseline / 2**20, 1),
               kib_per_char_min=round(peak / 1024 / minutes, 1),
               growth_kib_per_char_min=round((peak - mem.baseline) / 1024 / minutes, 1),
               parent_peak_mib=round(parent_peak / 2**20, 1),
               parent_baseline_mib=round(mem.parent_baseline / 2**20, 1))
    return out


FLOOR_RUNS = 3     # fresh processes the floor is measured in (the median counts)


def fresh_floor(scene, k: int, folder: Path) -> tuple[float, list[float]]:
    """(median, each) CPU seconds of the bare-Sdf floor of ``scene``'s first ``k`` characters, each measured in a
    fresh process of its own (``--floor``). Measured in the battle's parent after the run, the same floor took
    about 1.7 times as long as in a fresh process (4.17 against 2.1-2.7 s per 100 characters, at 9c685c1) and
    flattered the write's ratio."""
    import pickle

    sub = type(scene)(fps=scene.fps, frames=scene.frames, characters=scene.characters[:k], events=[])
    path = folder / "floor_scene.pkl"
    path.write_bytes(pickle.dumps(sub))
    runs = []
    for _ in range(FLOOR_RUNS):
        res = subprocess.run([sys.executable, __file__, "--floor", str(path)], capture_output=True, text=True,
                             cwd=ROOT)
        if res.returncode:
            raise RuntimeError(f"floor failed:\n{res.stderr[-3000:]}")
        runs.append(round(float(res.stdout.strip().splitlines()[-1]), 3))
    return float(statistics.median(runs)), runs


def _floor_here(path: str) -> float:
    """The floor's CPU seconds of the pickled scene at ``path``, in this process."""
    import pickle
    import tempfile

    from bench_scene_write import floor_seconds, prepare

    lib = prepare()[0]
    sub = pickle.loads(Path(path).read_bytes())
    with tempfile.TemporaryDirectory(dir=os.environ.get("USDINTERACT_BENCH_TMP")) as d:
        *_, cpu = floor_seconds(lib, sub, len(sub.characters), Path(d), with_cpu=True)
    return cpu


def run_one(kind: str, n: int, seconds: float, tile: float | None, workers: int) -> dict:
    from bench_scene_write import prepare

    from usdinteract.usd.scene_io import write_scene

    if kind == "battle":
        return run_battle(n, seconds, tile, workers)
    lib, patches, table = prepare()
    minutes = n * seconds / 60.0
    out: dict = {"kind": kind, "characters": n, "seconds": seconds, "workers": workers}
    with TreeMemory() as mem:
        cpu0 = time.thread_time()
        scene, grid, t_compose, per_tile = compose_timed(lib, patches, table, n, seconds, tile, workers)
        out["parent_cpu_compose_s"] = round(time.thread_time() - cpu0, 2)
        out.update(tiles=len(grid.tiles), grid=[grid.columns, grid.rows], arena_m=list(grid.arena),
                   lane_m=round(grid.lane, 2), compose_s=round(t_compose, 2),
                   compose_cpu_s=round(sum(per_tile.values()), 2),
                   compose_ms_per_char_min=round(1000 * sum(per_tile.values()) / minutes, 2),
                   tile_characters={t.name: t.characters for t in grid.tiles},
                   tile_compose_s={k: round(v, 3) for k, v in per_tile.items()},
                   events=len(scene.events), interaction_share=round(scene.interaction_share(), 3))
        peak_compose = mem.peak
        if kind == "scale":
            out["peak_mib"] = round(mem.peak / 2**20, 1)
            return out
        mem.parent_peak = 0   # the parent's own peak while writing (the merged scene, the whole-scene layers)
        with tempfile.TemporaryDirectory(dir=os.environ.get("USDINTERACT_BENCH_TMP")) as d:
            t0, cpu0 = time.perf_counter(), time.thread_time()
            rep = write_scene(scene, lib, Path(d) / "SCENE.usda", workers=workers)
            t_write = time.perf_counter() - t0
            out["parent_cpu_write_s"] = round(time.thread_time() - cpu0, 2)
            out.update(write_s=round(t_write, 2), bytes=rep.bytes_written, layers=len(rep.layers),
                       tile_write_s={k: round(v, 3) for k, v in rep.tile_seconds.items()},
                       plan_share=round(sum(rep.tile_plan_seconds.values()) / max(sum(rep.tile_seconds.values()),
                                                                                   1e-9), 3))
            peak_write = mem.peak
    out.update(wall_s=round(t_compose + t_write, 2), peak_mib=round(peak_write / 2**20, 1),
               peak_compose_mib=round(peak_compose / 2**20, 1), baseline_mib=round(mem.baseline / 2**20, 1),
               kib_per_char_min=round(peak_write / 1024 / minutes, 1),
               growth_kib_per_char_min=round((peak_write - mem.baseline) / 1024 / minutes, 1),
               parent_write_peak_mib=round(mem.parent_peak / 2**20, 1),
               parent_baseline_mib=round(mem.parent_baseline / 2**20, 1))
    return out


def compose_only(n: int, seconds: float, tile: float | None, tiles: int | None) -> dict:
    """Compose CPU of ``n`` characters' ``tiles`` largest tiles (None: all), one after another in this process."""
    from bench_scene_write import prepare

    from usdinteract.compose.settings import default_arena
    from usdinteract.compose.tiles import TileTask, compose_tile_timed, interaction_width, plan_tiles
    from usdinteract.patches.tracks import library_tracks

    lib, patches, table = prepare()
    tracks = library_tracks(lib)
    grid = plan_tiles(n, default_arena(n), SEED, tile, interaction_width(patches, tracks))
    busy = sorted((t for t in grid.tiles if t.characters), key=lambda t: (-t.characters, t.index))[:tiles]
    per_tile, events, inside = {}, 0, 0.0
    for t in busy:
        done = compose_tile_timed(TileTask(t, seconds, {}), (lib, patches, table, tracks))
        scene = done.scene
        per_tile[t.name] = round(done.seconds, 3)
        events += len(scene.events)
        inside += scene.interaction_share() * t.characters
    chars = sum(t.characters for t in busy)
    return {"characters": n, "seconds": seconds, "tiles": len(grid.tiles), "grid": [grid.columns, grid.rows],
            "lane_m": round(grid.lane, 2), "composed_tiles": len(busy), "composed_characters": chars,
            "tile_characters": {t.name: t.characters for t in busy}, "tile_compose_s": per_tile,
            "compose_cpu_s": round(sum(per_tile.values()), 2),
            "compose_ms_per_char_min": round(1000 * sum(per_tile.values()) / (chars * seconds / 60.0), 2),
            "events": events, "interaction_share": round(inside / max(chars, 1), 3)}


def project_compose(run: dict, characters: int = PROJECT_CHARACTERS, workers: int = PROJECT_WORKERS) -> dict:
    """Compose makespan of ``characters`` on ``workers`` (LPT over the default grid's tiles) from ``run``'s
    per-tile rate (CPU s per character-minute of the tiles it composed); no write, no parent share."""
    from usdinteract.compose.settings import default_arena
    from usdinteract.compose.tiles import plan_tiles

    rate = run["compose_cpu_s"] / (run["composed_characters"] * run["seconds"] / 60.0)
    grid = plan_tiles(characters, default_arena(characters), SEED, None, run["lane_m"])
    tiles = [t.characters * run["seconds"] / 60.0 * rate for t in grid.tiles]
    return {"characters": characters, "workers": workers, "tiles": len(grid.tiles),
            "largest_tile_s": round(max(tiles), 1), "compose_s": round(lpt_makespan(tiles, workers), 1)}


def main_compose(sizes: list[int], seconds: float, tiles: int | None, before: str | None,
                 out_file: Path | None) -> dict:
    """The compose-only measurement (module docstring), this tree and optionally ``before``, printed and saved."""
    from worktree import git_worktree

    report: dict = {"mode": "compose_only", "seconds": seconds, "machine_cpus": os.cpu_count(),
                    "load_average": list(os.getloadavg()), "before": before, "sizes": {}}

    def run(tree: Path | None, n: int) -> dict:
        return _subprocess("compose", n, seconds, None, 0, tiles=tiles, tree=tree)

    def measure(tree: Path | None) -> None:
        for n in sizes:
            row = report["sizes"].setdefault(str(n), {})
            if tree is not None:
                row["before"] = run(tree, n)
            row["after"] = run(None, n)
            line = _compose_line(n, row)
            print(line, flush=True)

    if before is not None:
        with git_worktree(before, "bench_battle_tree_") as tree:
            measure(tree)
    else:
        measure(None)
    for k in ("before", "after"):
        rates = [row[k]["compose_ms_per_char_min"] for row in report["sizes"].values() if k in row]
        if rates:
            report[f"{k}_spread"] = round(max(rates) / min(rates) - 1.0, 3)
    largest = report["sizes"][str(max(sizes))]
    report["projection"] = {k: project_compose(largest[k]) for k in ("before", "after") if k in largest}
    for k, p in report["projection"].items():
        print(f"  {k}: spread over sizes {report[f'{k}_spread']:.0%} (target <= {TARGET_FLAT:.0%}); projection "
              f"{p['characters']:,} characters on {p['workers']} workers, {p['tiles']} tiles: compose "
              f"{p['compose_s']:.0f} s (largest tile {p['largest_tile_s']:.0f} s)", flush=True)
    out_file = out_file or HERE / "results" / "bench_battle_compose.json"
    out_file.parent.mkdir(parents=True, exist_ok=True)
    out_file.write_text(json.dumps(report, indent=2))
    print(f"wrote {out_file}", flush=True)
    return report


def _compose_line(n: int, row: dict) -> str:
    a = row["after"]
    text = (f"{n:6d} characters x {a['seconds']:g} s ({a['composed_tiles']} of {a['tiles']} tiles, "
            f"{a['composed_characters']} characters): compose {a['compose_ms_per_char_min']:.1f} ms CPU per "
            f"character-minute, tiles {a['tile_compose_s']}, interaction {a['interaction_share']:.1%}")
    if "before" in row:
        b = row["before"]
        text += (f"; before {b['compose_ms_per_char_min']:.1f} ms, interaction {b['interaction_share']:.1%}: "
                 f"x{b['compose_ms_per_char_min'] / a['compose_ms_per_char_min']:.2f} faster")
    return text


def _subprocess(kind: str, n: int, seconds: float, tile: float | None, workers: int, tiles: int | None = None,
                tree: Path | None = None) -> dict:
    cmd = [sys.executable, __file__, "--one", kind, str(n), str(seconds), str(tile or 0), str(workers), str(tiles or 0)]
    # another revision's package first on the path (this file's helpers still come from beside it)
    env = dict(os.environ, PYTHONPATH=str(tree)) if tree is not None else None
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=tree or ROOT, env=env)
    if res.returncode:
        raise RuntimeError(f"{kind} {n} failed:\n{res.stderr[-3000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def lpt_makespan(times: list[float], workers: int) -> float:
    """Longest-processing-time-first schedule of ``times`` on ``workers``: when the last one ends."""
    ends = [0.0] * workers
    for t in sorted(times, reverse=True):
        heapq.heapreplace(ends, ends[0] + t)
    return max(ends)


def project(battle: dict, characters: int = PROJECT_CHARACTERS, workers: int = PROJECT_WORKERS) -> dict:
    """Wall seconds of ``characters`` on a ``workers`` Dask cluster, from the battle run's per-tile rates: each
    tile's compose + write as one task (as the battle runs them), longest first, then the parent's share."""
    from usdinteract.compose.settings import default_arena
    from usdinteract.compose.tiles import plan_tiles

    counts = battle["tile_characters"]
    c_rate = sum(battle["tile_compose_s"].values()) / sum(counts[k] for k in battle["tile_compose_s"])
    w_rate = sum(battle["tile_write_s"].values()) / sum(counts[k] for k in battle["tile_write_s"])
    # the parent's serial share (merging, the whole-scene layers, sending the tasks): its own CPU seconds
    serial_per_char = battle["parent_cpu_s"] / battle["characters"]
    grid = plan_tiles(characters, default_arena(characters), SEED, None, battle["lane_m"])
    # the same seconds as the battle run: the rates are CPU seconds per character
    compose = lpt_makespan([t.characters * c_rate for t in grid.tiles], workers)
    both = lpt_makespan([t.characters * (c_rate + w_rate) for t in grid.tiles], workers)
    serial = serial_per_char * characters
    # CPU seconds throughout: what a loaded machine's walls would blur
    return {"characters": characters, "workers": workers, "tiles": len(grid.tiles), "grid": [grid.columns, grid.rows],
            "compose_s": round(compose, 1), "write_s": round(both - compose, 1), "serial_s": round(serial, 1),
            "wall_s": round(both + serial, 1),
            # the parent holds the merged scene and the whole-scene layers: it grows with the crowd
            "peak_parent_gib_estimate": round((battle["parent_baseline_mib"] + (
                battle["parent_peak_mib"] - battle["parent_baseline_mib"]) / battle["characters"] * characters)
                / 1024, 2)}


def main(quick: bool | None = None, characters: int | None = None, seconds: float | None = None,
         workers: int = 2, out_file: Path | None = None) -> dict:
    if quick is None:
        quick = os.environ.get("USDINTERACT_BENCH_QUICK", "") not in ("", "0")
    cfg = dict(QUICK if quick else FULL)
    n = characters or cfg["characters"]
    s = seconds or cfg["seconds"]
    tile = cfg["tile"]
    report: dict = {"quick": quick, "machine_cpus": os.cpu_count(), "load_average": list(os.getloadavg())}
    battle = _subprocess("battle", n, s, tile, workers)
    report["battle"] = battle
    report["scale"] = {str(m): _subprocess("scale", m, s, tile, 1) for m in cfg["scale"] if m < n}
    report["scale"][str(n)] = {"compose_ms_per_char_min": battle["compose_ms_per_char_min"], "tiles": battle["tiles"]}
    rates = [v["compose_ms_per_char_min"] for v in report["scale"].values()]
    report["scale_spread"] = round(max(rates) / min(rates) - 1.0, 3)
    m = min(cfg["speedup"], n)
    st = cfg["speedup_tile"]
    one, many = _subprocess("speedup", m, s, st, 1), _subprocess("speedup", m, s, st, workers)
    report["speedup"] = {"characters": m, "tiles": one["tiles"], "workers": workers,
                         "compose": round(one["compose_s"] / many["compose_s"], 2),
                         "write": round(one["write_s"] / many["write_s"], 2),
                         "one": {k: one[k] for k in ("compose_s", "write_s", "peak_mib")},
                         "many": {k: many[k] for k in ("compose_s", "write_s", "peak_mib")}}
    report["projection"] = project(battle)
    report["targets"] = {
        "wall_s": [battle["wall_s"], TARGET_WALL_S, battle["wall_s"] <= TARGET_WALL_S],
        "peak_gib": [round(battle["peak_mib"] / 1024, 2), TARGET_PEAK_GIB, battle["peak_mib"] / 1024 <= TARGET_PEAK_GIB],
        "write_over_floor": [battle["write_cpu_over_floor"], TARGET_FLOOR,
                             battle["write_cpu_over_floor"] <= TARGET_FLOOR],
        "compose_flat": [report["scale_spread"], TARGET_FLAT, report["scale_spread"] <= TARGET_FLAT],
        "speedup_compose": [report["speedup"]["compose"], TARGET_SPEEDUP, report["speedup"]["compose"] >= TARGET_SPEEDUP],
        "speedup_write": [report["speedup"]["write"], TARGET_SPEEDUP, report["speedup"]["write"] >= TARGET_SPEEDUP],
    }
    print(format_report(report), flush=True)
    out_file = out_file or HERE / "results" / "bench_battle.json"
    out_file.parent.mkdir(parents=True, exist_ok=True)
    out_file.write_text(json.dumps(report, indent=2))
    print(f"wrote {out_file}", flush=True)
    return report


def format_report(r: dict) -> str:
    b, p, sp = r["battle"], r["projection"], r["speedup"]
    lines = [
        f"battle{' (quick)' if r['quick'] else ''}: {b['characters']} characters x {b['seconds']:g} s on "
        f"{b['arena_m'][0]:g} m square, {b['tiles']} tiles ({b['grid'][0]}x{b['grid'][1]}, lanes {b['lane_m']} m), "
        f"{b['workers']} workers; load average {r['load_average'][0]:.1f} on {r['machine_cpus']} CPUs",
        f"  composed and written in one run: {b['wall_s']:.1f} s wall (target {TARGET_WALL_S:g}); in the workers "
        f"compose {b['compose_cpu_s']:.1f} CPU s ({b['compose_ms_per_char_min']:.1f} ms per character-minute), "
        f"write {b['write_cpu_s']:.1f} CPU s, busy {b['busy_share']:.0%} of the wall; {b['events']:,} events, "
        f"{b['interaction_share']:.1%} in interactions",
        f"  peak memory {b['peak_mib'] / 1024:.2f} GiB over the process tree (PSS; target {TARGET_PEAK_GIB:g} GiB): "
        f"{b['kib_per_char_min']:.0f} KiB per character-minute, {b['growth_kib_per_char_min']:.0f} KiB above the "
        f"{b['baseline_mib']:.0f} MiB before composing (issue 13 measured ~1,000 before); the parent "
        f"{b['parent_peak_mib']:.0f} MiB at most",
        f"  write {b['write_cpu_s']:.1f} CPU s vs bare-Sdf floor {b['floor_cpu_s']:.1f} CPU s (median of "
        f"{len(b.get('floor_runs_s', [0]))} fresh processes) "
        f"(x{b['write_cpu_over_floor']:.2f}, target <= {TARGET_FLOOR:g}); {b['plan_share']:.0%} of the tiles' "
        f"write is playback planning (compose.playback), without it x{b['write_cpu_without_planning_over_floor']:.2f}; "
        f"{b['bytes'] / 2**20:.1f} MiB in {b['layers']} layers",
        "  compose per character-minute: " + ", ".join(f"{k}: {v['compose_ms_per_char_min']:.1f} ms"
                                                      for k, v in r["scale"].items())
        + f" (spread {r['scale_spread']:.0%}, target <= {TARGET_FLAT:.0%})",
        f"  {sp['workers']} workers vs 1 on {sp['characters']} characters ({sp['tiles']} tiles): compose "
        f"x{sp['compose']:.2f}, write x{sp['write']:.2f} (target >= {TARGET_SPEEDUP:g})",
        f"  projection: {p['characters']:,} characters on {p['workers']} Dask workers, {p['tiles']} tiles: compose "
        f"{p['compose_s']:.0f} s + the writes after it {p['write_s']:.0f} s + parent {p['serial_s']:.0f} s = "
        f"{p['wall_s']:.0f} s; "
        f"parent memory at most ~{p['peak_parent_gib_estimate']:.1f} GiB (this run's growth, fixed costs included, "
        "scaled with the crowd)",
        "  targets met: " + ", ".join(f"{k} {'yes' if v[2] else 'NO'}" for k, v in r["targets"].items()),
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    argv = sys.argv[1:]
    if argv[:1] == ["--floor"]:
        print(_floor_here(argv[1]))
    elif argv[:1] == ["--one"]:
        kind, n, s, tile, w, k = argv[1:7]
        if kind == "compose":
            print(json.dumps(compose_only(int(n), float(s), float(tile) or None, int(k) or None)))
        else:
            print(json.dumps(run_one(kind, int(n), float(s), float(tile) or None, int(w))))
    else:
        def opt(name: str, cast):
            return cast(argv[argv.index(name) + 1]) if name in argv else None

        if "--compose-only" in argv:
            main_compose([int(v) for v in (opt("--sizes", str) or "100,1000,10000").split(",")],
                         opt("--seconds", float) or FULL["seconds"], opt("--tiles", int), opt("--before", str),
                         opt("--out", Path))
        else:
            main(quick="--quick" in argv or None, characters=opt("--characters", int),
                 seconds=opt("--seconds", float), workers=opt("--workers", int) or 2, out_file=opt("--out", Path))
