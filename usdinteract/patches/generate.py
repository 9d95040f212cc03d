"""Run the pattern search over many patterns: in process, on a local process pool, or on Dask."""

from __future__ import annotations

import os
from collections.abc import Sequence
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed

from tqdm import tqdm

from ..actions.library import MotionLibrary
from .patch import InteractionPatch
from .patterns import Pattern
from .search import search_pattern
from .tracks import UnitTrack, library_tracks


def _search(pattern: Pattern, tracks: dict[str, UnitTrack], fps: float, top_k: int | None) -> list[InteractionPatch]:
    return search_pattern(pattern, tracks, fps, top_k)


def _dask_executor(address: str) -> tuple[Executor, object]:
    from distributed import Client

    client = Client(address, set_as_default=False)
    return client.get_executor(), client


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

    ``workers`` = 1 runs in this process; more uses a local process pool;
    ``scheduler`` (a Dask scheduler address, e.g. ``tcp://host:8786``) runs
    the patterns on a Dask distributed cluster through its
    ``concurrent.futures`` executor.
    """
    tracks = library_tracks(library)
    fps = library.fps
    results: dict[int, list[InteractionPatch]] = {}
    bar = tqdm(total=len(patterns), desc="patterns", unit="pattern", disable=not progress)
    client = None
    try:
        n_workers = workers or os.cpu_count() or 1
        if scheduler is None and (n_workers <= 1 or len(patterns) <= 1):
            for i, p in enumerate(patterns):
                results[i] = _search(p, tracks, fps, top_k)
                bar.update()
        else:
            if scheduler is not None:
                executor, client = _dask_executor(scheduler)
                # a list, so the whole dict travels as one object
                shared = client.scatter([tracks], broadcast=True)[0]
            else:
                executor = ProcessPoolExecutor(max_workers=n_workers)
                shared = tracks
            with executor:
                futures = {executor.submit(_search, p, shared, fps, top_k): i for i, p in enumerate(patterns)}
                for fut in as_completed(futures):
                    results[futures[fut]] = fut.result()
                    bar.update()
    finally:
        bar.close()
        if client is not None:
            client.close()
    return [patch for i in range(len(patterns)) for patch in results[i]]
