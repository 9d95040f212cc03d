"""Run the pattern search over many patterns: in process, on a local process pool, or on Dask.

The unit tracks (every unit's body-point trajectories) are the only large
input and are the same for every pattern, so they travel to each worker once:
the local pool installs them with its ``initializer`` (inherited for free
under ``fork``, pickled once per worker under ``spawn``/``forkserver``), and
on Dask they are scattered to every worker with ``broadcast=True`` and tasks
carry only a reference. Tasks are chunks of patterns, about
``CHUNKS_PER_WORKER`` per worker, handed out longest-estimate first so the
last chunk to finish is a short one.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from ..actions.library import MotionLibrary
from ..errors import require_memory
from ..executors import (
    available_cpus,
    die_with_parent,
    run_tasks,
)
from .group_search import BEAM, GROUP_COUNTS, GROUP_PATHS
from .patch import InteractionPatch
from .patterns import Pattern
from .search import MAX_PATHS, search_pattern
from .tracks import UnitTrack, library_tracks

CHUNKS_PER_WORKER = 4

# Set once per pool worker by _init_worker; unused in the parent and on Dask.
_WORKER_TRACKS: dict[str, UnitTrack] | None = None


def _search(pattern: Pattern, tracks: dict[str, UnitTrack], fps: float, top_k: int | None) -> list[InteractionPatch]:
    return search_pattern(pattern, tracks, fps, top_k)


def _init_worker(tracks: dict[str, UnitTrack], parent: int | None = None) -> None:
    global _WORKER_TRACKS
    if parent is not None:
        die_with_parent(parent)
    _WORKER_TRACKS = tracks


def run_chunk(chunk: list[tuple[int, Pattern]], fps: float, top_k: int | None,
              tracks: dict[str, UnitTrack] | None = None) -> list[tuple[int, list[InteractionPatch]]]:
    """Search a chunk of (index, pattern); ``tracks`` None means this pool worker's installed tracks."""
    tr = tracks if tracks is not None else _WORKER_TRACKS
    if tr is None:
        raise RuntimeError("pool worker started without its unit tracks")
    return [(i, _search(p, tr, fps, top_k)) for i, p in chunk]


def _chunk_task(task: tuple[list[tuple[int, Pattern]], float, int | None],
                tracks: dict[str, UnitTrack]) -> list[tuple[int, list[InteractionPatch]]]:
    """:func:`run_chunk` as a :func:`~usdinteract.executors.run_tasks` task: (chunk, fps, top_k), the tracks."""
    chunk, fps, top_k = task
    return run_chunk(chunk, fps, top_k, tracks)


def cost_estimate(pattern: Pattern, tracks: dict[str, UnitTrack]) -> float:
    """Relative search cost, from label counts alone (no path expansion): path pairs x grid size x frames."""
    by_label: dict[str, list[int]] = {}
    for t in tracks.values():
        by_label.setdefault(t.label, []).append(t.frames)
    pairs, frames = 1.0, 1.0
    group = len(pattern.characters) > 2
    for c in pattern.characters:
        counts = [by_label.get(lab, [1]) for lab in pattern.labels_of(c)]
        pairs *= min(GROUP_PATHS if group else MAX_PATHS, math.prod(len(n) for n in counts))
        frames = max(frames, sum(sum(n) / len(n) for n in counts))
    return pairs * _grid_size(pattern) * frames


def _grid_size(pattern: Pattern) -> int:
    """Initial conditions evaluated at once: the pattern's grid, or a beam step of a 3-4 character search."""
    if len(pattern.characters) > 2:
        return BEAM * math.prod(min(n, GROUP_COUNTS[k]) for k, (_lo, _hi, n) in pattern.ranges.items())
    return math.prod(n for _lo, _hi, n in pattern.ranges.values())


SEARCH_BYTES_PER_SAMPLE = 256
"""Peak search state per (grid point x timeline frame) of one path pair (patches.search.evaluate_pair)."""


def search_memory(pattern: Pattern, tracks: dict[str, UnitTrack]) -> float:
    """Estimated peak bytes of one pair's grid evaluation: grid points x timeline frames x state per sample."""
    by_label: dict[str, list[int]] = {}
    for t in tracks.values():
        by_label.setdefault(t.label, []).append(t.frames)
    frames = max(sum(max(by_label.get(lab, [1])) for lab in pattern.labels_of(c)) for c in pattern.characters)
    return float(_grid_size(pattern)) * frames * SEARCH_BYTES_PER_SAMPLE


def check_search_memory(patterns: Sequence[Pattern], tracks: dict[str, UnitTrack], n_workers: int = 1) -> None:
    """A one-line error naming the pattern (file and line) whose sampling grid would not fit in memory."""
    for p in patterns:
        counts = " x ".join(f"{k} {n}" for k, (_lo, _hi, n) in p.ranges.items())
        require_memory(search_memory(p, tracks) * n_workers, f"pattern {p.name!r}: the sampling grid ({counts})",
                       where=p.source or None, line=p.line)


def plan_chunks(patterns: Sequence[Pattern], tracks: dict[str, UnitTrack],
                n_workers: int) -> list[list[tuple[int, Pattern]]]:
    """About CHUNKS_PER_WORKER chunks per worker of similar estimated cost, most expensive chunk first."""
    n_chunks = max(1, min(len(patterns), n_workers * CHUNKS_PER_WORKER))
    order = sorted(range(len(patterns)), key=lambda i: -cost_estimate(patterns[i], tracks))
    # greedy: each pattern (largest first) goes to the currently cheapest chunk
    chunks: list[list[tuple[int, Pattern]]] = [[] for _ in range(n_chunks)]
    load = [0.0] * n_chunks
    for i in order:
        k = min(range(n_chunks), key=lambda j: (load[j], j))
        chunks[k].append((i, patterns[i]))
        load[k] += cost_estimate(patterns[i], tracks)
    ranked = sorted(range(n_chunks), key=lambda j: -load[j])
    return [chunks[j] for j in ranked if chunks[j]]


def generate_patches(
    library: MotionLibrary,
    patterns: Sequence[Pattern],
    *,
    top_k: int | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
) -> list[InteractionPatch]:
    """Best patches for every pattern, in pattern order (deterministic whatever runs them).

    ``workers`` = 1 runs in this process; more uses a local process pool
    (default: the CPUs this process may use); ``scheduler`` (a Dask scheduler
    address, e.g. ``tcp://host:8786``) runs the patterns on a Dask
    distributed cluster through its ``concurrent.futures`` executor.
    """
    tracks = library_tracks(library)
    patterns = list(patterns)
    n_workers = max(1, workers or available_cpus())
    check_search_memory(patterns, tracks, 1 if scheduler else min(n_workers, max(1, len(patterns))))

    def plan(n: int) -> list[tuple[list[tuple[int, Pattern]], float, int | None]]:
        # one pattern a task in this process (the bar counts each), balanced chunks for a pool or a cluster
        chunks = [[(i, p)] for i, p in enumerate(patterns)] if n <= 1 else plan_chunks(patterns, tracks, n)
        return [(chunk, library.fps, top_k) for chunk in chunks]

    done = run_tasks(_chunk_task, plan, tracks, workers=n_workers, scheduler=scheduler, progress=progress,
                     desc="patterns", unit="pattern", what="the library", weight=lambda task: len(task[0]))
    results = dict(pair for got in done for pair in got)
    return [patch for i in range(len(patterns)) for patch in results[i]]
