"""Rendering a shot's frames: one process, or a pool of spawned worker processes for long shots.

Each frame is rendered, labelled and written (PNG / EXR) where it is
rendered; what the main process still needs comes back small: the per-
character pixel counts, the GIF frame (downscaled, sRGB 8-bit) when the
frame is in the GIF and the contact-sheet thumbnail when it is on the sheet.
The main process encodes the GIF in frame order while the workers render.

Workers are *spawned*, not forked: the parent may hold pxr's and
OpenImageIO's thread pools, which do not survive a fork. A spawned worker
re-imports the main script, so a script that renders at top level (no
``if __name__ == "__main__":``) would run again in every worker: the default
worker count stays 1 for such a script (``spawn_safe``).
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import time
from collections.abc import Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .camera import Camera
from .render import GroundCache, render_frame
from .write import draw_label, resize, to_srgb8, write_image

if TYPE_CHECKING:
    from .shot import ShotGeometry

CHUNK = 12  # frames per worker task: a few seconds of work, keeps the ground cache warm
MIN_PARALLEL_FRAMES = 48  # below this, spawning workers (~1 s each, pxr import) costs more than it saves


@dataclass
class FrameJob:
    """Everything needed to render frames of a shot; sent once to each worker."""

    geometry: ShotGeometry
    cameras: list[Camera]
    colors: np.ndarray
    labels: list[str]
    label_size: int
    fmt: str
    paths: list[Path]  # the frames' file names (format, error messages)
    write_to: list[Path]  # where they are written (temporary names)
    gif_frames: frozenset[int] = frozenset()
    gif_size: tuple[int, int] | None = None
    sheet_frames: frozenset[int] = frozenset()
    thumb_size: tuple[int, int] | None = None


@dataclass
class FrameOut:
    """What one rendered frame sends back."""

    index: int
    pixels: np.ndarray
    capsules: int
    seconds: float
    gif: np.ndarray | None = None
    thumb: np.ndarray | None = None


def render_one(job: FrameJob, i: int, ground: GroundCache) -> FrameOut:
    """Render, label and write frame ``i`` of ``job``."""
    geo = job.geometry
    t0 = time.perf_counter()
    caps = geo.capsules(i)
    buf = render_frame(job.cameras[i], caps, job.colors, geo.shadows(i), ground)
    secs = time.perf_counter() - t0
    img = buf.rgb
    ls = job.label_size
    draw_label(img, job.labels[i], ls // 2, ls // 2, ls)
    write_image(job.paths[i], img, job.fmt, job.write_to[i])
    gif = thumb = None
    if i in job.gif_frames and job.gif_size is not None:
        gw, gh = job.gif_size
        gif = to_srgb8(img if img.shape[1] == gw else resize(img, gw, gh))
    if i in job.sheet_frames and job.thumb_size is not None:
        thumb = resize(img, *job.thumb_size)
    return FrameOut(i, buf.counts, len(caps.radius), secs, gif, thumb)


_JOB: FrameJob | None = None
_GROUND: GroundCache | None = None


def _init_worker(job: FrameJob) -> None:
    global _JOB, _GROUND
    import OpenImageIO as oiio

    oiio.attribute("threads", 1)  # one core per worker: the pool is the parallelism
    _JOB, _GROUND = job, GroundCache()


def _run_chunk(indices: Sequence[int]) -> list[FrameOut]:
    assert _JOB is not None and _GROUND is not None
    return [render_one(_JOB, i, _GROUND) for i in indices]


def available_cpus() -> int:
    """CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0)) or 1
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def spawn_safe() -> bool:
    """True when spawned workers will not re-run the main script's top-level code.

    No main file (interactive, ``python -c``), or one that tests
    ``__name__ == "__main__"`` (console scripts, ``python -m``, pytest).
    """
    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None)
    if not path:
        return True
    try:
        return "__main__" in Path(path).read_text(errors="ignore")
    except OSError:
        return False


def default_workers(n_frames: int) -> int:
    """1 for short shots; for long ones the available CPUs (at most 8, and a chunk of frames each)."""
    if n_frames < MIN_PARALLEL_FRAMES or not spawn_safe():
        return 1
    return max(1, min(available_cpus(), 8, -(-n_frames // CHUNK)))


def render_frames(job: FrameJob, workers: int = 1) -> Iterator[FrameOut]:
    """Yield every frame's ``FrameOut`` in frame order, rendering on ``workers`` processes."""
    n = len(job.cameras)
    if workers <= 1 or n < 2:
        ground = GroundCache()
        for i in range(n):
            yield render_one(job, i, ground)
        return
    ctx = multiprocessing.get_context("spawn")
    chunks = [list(range(a, min(n, a + CHUNK))) for a in range(0, n, CHUNK)]
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker,
                             initargs=(job,)) as pool:
        futures = [pool.submit(_run_chunk, c) for c in chunks]
        try:
            for fut in futures:
                yield from fut.result()
        except BaseException:
            for fut in futures:
                fut.cancel()
            raise
