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
import os
from collections.abc import Sequence
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed

from tqdm import tqdm

from ..actions.library import MotionLibrary
from .patch import InteractionPatch
from .patterns import Pattern
from .search import MAX_PATHS, search_pattern
from .tracks import UnitTrack, library_tracks

CHUNKS_PER_WORKER = 4

# Set once per pool worker by _init_worker; unused in the parent and on Dask.
_WORKER_TRACKS: dict[str, UnitTrack] | None = None


def _search(pattern: Pattern, tracks: dict[str, UnitTrack], fps: float, top_k: int | None) -> list[InteractionPatch]:
    return search_pattern(pattern, tracks, fps, top_k)


def _init_worker(tracks: dict[str, UnitTrack]) -> None:
    global _WORKER_TRACKS
    _WORKER_TRACKS = tracks


def run_chunk(chunk: list[tuple[int, Pattern]], fps: float, top_k: int | None,
              tracks: dict[str, UnitTrack] | None = None) -> list[tuple[int, list[InteractionPatch]]]:
    """Search a chunk of (index, pattern); ``tracks`` None means this pool worker's installed tracks."""
    tr = tracks if tracks is not None else _WORKER_TRACKS
    if tr is None:
        raise RuntimeError("pool worker started without its unit tracks")
    return [(i, _search(p, tr, fps, top_k)) for i, p in chunk]


def cost_estimate(pattern: Pattern, tracks: dict[str, UnitTrack]) -> float:
    """Relative search cost, from label counts alone (no path expansion): path pairs x grid size x frames."""
    by_label: dict[str, list[int]] = {}
    for t in tracks.values():
        by_label.setdefault(t.label, []).append(t.frames)
    pairs, frames = 1.0, 1.0
    for c in (1, 2):
        counts = [by_label.get(lab, [1]) for lab in pattern.labels_of(c)]
        pairs *= min(MAX_PATHS, math.prod(len(n) for n in counts))
        frames = max(frames, sum(sum(n) / len(n) for n in counts))
    return pairs * math.prod(n for _lo, _hi, n in pattern.ranges.values()) * frames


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


def _available_cpus() -> int:
    try:
        return len(os.sched_getaffinity(0)) or 1
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _dask_client(address: str):
    from distributed import Client

    return Client(address, set_as_default=False)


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
    fps = library.fps
    patterns = list(patterns)
    results: dict[int, list[InteractionPatch]] = {}
    n_workers = max(1, workers or _available_cpus())
    if scheduler is None and (n_workers <= 1 or len(patterns) <= 1):
        with tqdm(total=len(patterns), desc="patterns", unit="pattern", disable=not progress) as bar:
            for i, p in enumerate(patterns):
                results[i] = _search(p, tracks, fps, top_k)
                bar.update()
        return [patch for i in range(len(patterns)) for patch in results[i]]

    client = None
    try:
        executor: Executor
        if scheduler is not None:
            client = _dask_client(scheduler)
            n_workers = max(1, sum(client.nthreads().values()))
            # a list, so the whole dict travels as one object: one future, replicated on every worker
            shared = client.scatter([tracks], broadcast=True)[0]
            executor = client.get_executor()
        else:
            n_workers = min(n_workers, len(patterns))
            executor = ProcessPoolExecutor(max_workers=n_workers, initializer=_init_worker, initargs=(tracks,))
            shared = None
        chunks = plan_chunks(patterns, tracks, n_workers)
        with executor:
            futures = [executor.submit(run_chunk, chunk, fps, top_k, shared) for chunk in chunks]
            # the bar (and its monitor thread) only after the pool has forked its workers
            with tqdm(total=len(patterns), desc="patterns", unit="pattern", disable=not progress) as bar:
                for fut in as_completed(futures):
                    done = fut.result()
                    results.update(done)
                    bar.update(len(done))
    finally:
        if client is not None:
            client.close()
    return [patch for i in range(len(patterns)) for patch in results[i]]
