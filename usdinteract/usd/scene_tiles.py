"""A tiled scene's write: each tile's animation (and clip asset) planned and saved in a worker, in parallel.

A scene composed in tiles (:mod:`usdinteract.compose.tiles`) names its
tiles in ``scene.meta["tiles"]``; each tile's characters get their own
``SCENE_anim_tNN.usdc`` (reused: ``SCENE_units_tNN.usdc`` + manifest),
sublayered by the root after the events and layout. Workers plan and save
their tile's layers into the atomic write's temporary folder. With local
workers this process is one of them: it builds and saves the whole-scene
layers that need no tile (events, root, the layout's scene-only part) while
the pool's workers start, then takes tiles as they do (``run_tasks(here=)``);
with Dask it builds those layers on a thread meanwhile. Then it finishes the
layout and the body assets from what the tiles' tasks return. The bytes are
the same whichever executor runs the tiles.

:class:`TiledWrite` holds those steps, so that a scene still being composed
can be written the same way (``api.scene.compose_written``: each tile's
:func:`write_tile` queued on the compose's own workers as soon as the tile is
composed, the whole-scene layers once the last one is in).
"""

from __future__ import annotations

import multiprocessing
import os
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import partial
from pathlib import Path

from ..actions.library import MotionLibrary
from ..atomic import atomic_dir_outputs
from ..compose.playback import plan_playback, skeleton_key
from ..compose.scene import Scene
from ..executors import run_tasks
from ..motion.skeleton import Skeleton
from .scene_layers import (
    TILE_KINDS,
    LayoutDraft,
    PlacedCharacter,
    SceneWriteReport,
    _anim_layer_baked,
    _anim_layer_reused,
    _character_layer,
    _events_layer,
    _placed,
    _root_layer,
    _skeletons,
    _stale_tile_layers,
    _target,
    _tiled,
    _units_layers,
    scene_layer_path,
)
from .stage import (
    save_layer_as,
    unique_names,
)


@dataclass
class TileWriteTask:
    """One tile's share of the write: its characters (a scene of them), prim keys, where its layers go."""

    root: Path
    tile: str
    scene: Scene
    keys: list[str]
    reuse: bool
    blend_frames: int
    blend_tolerance: float
    out: dict[str, Path]
    plant_feet: bool = True


_PRELOAD = ("numpy", "scipy.spatial.transform", "scipy.sparse", "networkx",
            "pxr.Tf", "pxr.Gf", "pxr.Vt", "pxr.Sdf", "pxr.Usd", "pxr.UsdGeom", "pxr.UsdSkel")
"""What the write's forkserver imports once for its workers (none of it starts a thread)."""


@dataclass
class TileWritten:
    """What the whole-scene layers need back from a tile: skeletons, its characters' layout, counts."""

    skeletons: list[Skeleton]
    placed: list[PlacedCharacter]
    units: set[str]
    segments: int
    blends: int
    jump: float
    jump_blended: float
    seconds: float
    plan_seconds: float


def write_tile(task: TileWriteTask, library: MotionLibrary) -> TileWritten:
    """Plan a tile's playback and save its animation layers (and its clip asset) where ``task.out`` says."""
    t0 = time.process_time()
    plan = plan_playback(task.scene, library, task.blend_frames, task.blend_tolerance, keys=task.keys,
                         plant_feet=task.plant_feet)
    planned = time.process_time() - t0
    anim = _tiled("anim", task.tile)
    arrays = [tl.arrays() for tl in plan.timelines]   # each timeline's frames, read-only views shared by all layers
    if task.reuse:
        layers = {anim: _anim_layer_reused(task.root, task.scene, plan, task.tile)}
        layers[_tiled("units", task.tile)], layers[_tiled("units_manifest", task.tile)] = \
            _units_layers(task.root, task.scene, plan, arrays)
    else:
        layers = {anim: _anim_layer_baked(task.root, task.scene, plan, arrays=arrays)}
    for kind, layer in layers.items():
        save_layer_as(layer, task.out[kind.removesuffix(f"_{task.tile}")])
    del layers
    units = {r.name for tl in plan.timelines for r in tl.runs if not r.blend}
    placed = _placed(task.scene, plan, task.reuse, arrays=arrays)
    return TileWritten(_skeletons(plan), placed, units, plan.segment_count, plan.blend_count, plan.max_jump(),
                        plan.max_jump(blended=True), time.process_time() - t0, planned)


def scene_tiles(scene: Scene) -> list[tuple[str, list[str]]] | None:
    """(tile name, its characters' names) of a scene composed in tiles (compose.tiles), None for one tile."""
    tiles = scene.meta.get("tiles") if isinstance(scene.meta, dict) else None
    if not tiles or len(tiles) < 2:
        return None
    return [(str(t["name"]), list(t["characters"])) for t in tiles]


def tile_order(scene: Scene, tiles: list[tuple[str, list[str]]]) -> tuple[dict[str, str], list[tuple[str, str]]]:
    """Each character's prim key (its name made a unique valid identifier), and (key, name) of ``tiles``'
    characters in tile order: the order the tiles' layout comes back in."""
    names = [c.name for c in scene.characters]
    key_of = dict(zip(names, unique_names(names), strict=True))
    return key_of, [(key_of[n], n) for _, who in tiles for n in who]


class TiledWrite:
    """A tiled scene's write at ``root``, atomic (``with``: every layer is committed on leaving, or none): the
    layers' targets, each tile's task (:func:`write_tile`, run by any worker, saves into the temporary
    folder), then the whole-scene layers and the report. ``tiles``: the names of the tiles with characters,
    in the scene's order (their animation layers are sublayered in that order)."""

    def __init__(self, root: Path, tiles: list[str], reuse: bool, lib_file: Path | None, blend_frames: int,
                 blend_tolerance: float, instanceable: bool, plant_feet: bool, t_start: float) -> None:
        self.root, self.tiles, self.reuse, self.lib_file = root, list(tiles), reuse, lib_file
        self.blend_frames, self.blend_tolerance, self.instanceable, self.plant_feet = \
            blend_frames, blend_tolerance, instanceable, plant_feet
        self.t_start = t_start
        self.kinds = ["anim", "units", "units_manifest"] if reuse else ["anim"]
        self.targets = {kind: _target(root, kind) for kind in ("root", "character", "layout", "events")}
        self.targets.update({_tiled(k, t): scene_layer_path(root, _tiled(k, t)) for t in self.tiles
                             for k in self.kinds})
        self.tmp: dict[Path, Path] = {}

    def __enter__(self) -> TiledWrite:
        self._atomic = atomic_dir_outputs(list(self.targets.values()))
        self.tmp = self._atomic.__enter__()
        return self

    def __exit__(self, *exc) -> bool | None:
        return self._atomic.__exit__(*exc)

    def task(self, tile: str, scene: Scene, keys: list[str]) -> TileWriteTask:
        """Tile ``tile``'s share: ``scene`` holds its characters (scene names and coordinates), ``keys`` their
        prim names."""
        return TileWriteTask(self.root, tile, scene, keys, self.reuse, self.blend_frames, self.blend_tolerance,
                         {k: self.tmp[self.targets[_tiled(k, tile)]] for k in self.kinds}, self.plant_feet)

    def whole_scene(self, scene: Scene, key_of: dict[str, str], order: list[tuple[str, str]]) -> LayoutDraft:
        """What needs no tile: the events and root layers saved, the layout's scene-only part authored
        (``order``: (prim key, name) of the tiles' characters, as the tiles come back)."""
        sublayers = ["events", "layout", *(_tiled("anim", t) for t in self.tiles)]
        for kind, layer in (("events", _events_layer(self.root, scene, key_of, self.lib_file)),
                            ("root", _root_layer(self.root, scene, sublayers))):
            save_layer_as(layer, self.tmp[self.targets[kind]])
        return LayoutDraft(self.root, scene, order, self.instanceable)

    def finish(self, scene: Scene, draft: LayoutDraft, done: list[TileWritten]) -> None:
        """The layout and the body assets saved, from the tiles' results (in :attr:`tiles` order)."""
        skeletons: list[Skeleton] = []
        asset_of: dict[tuple, int] = {}
        placed: list[PlacedCharacter] = []
        for w in done:
            local = []
            for sk in w.skeletons:
                local.append(asset_of.setdefault(skeleton_key(sk), len(skeletons)))
                if local[-1] == len(skeletons):
                    skeletons.append(sk)
            for p in w.placed:
                p.asset = local[p.asset]
                placed.append(p)
        for kind, layer in (("layout", draft.finish(placed)),
                            ("character", _character_layer(self.root, scene, skeletons))):
            save_layer_as(layer, self.tmp[self.targets[kind]])

    def report(self, scene: Scene, done: list[TileWritten]) -> SceneWriteReport:
        """After the commit: an earlier write's layers that this one does not list removed, and the report."""
        # single-tile animation, other tiles
        for stale in [scene_layer_path(self.root, k) for k in TILE_KINDS] + \
                _stale_tile_layers(self.root, self.targets.values()):
            if stale.exists():
                os.remove(stale)
        sizes = {kind: p.stat().st_size for kind, p in self.targets.items()}
        units = set().union(*(w.units for w in done))
        reuse = self.reuse
        return SceneWriteReport(
            root=self.root, layers=self.targets, reuse=reuse, characters=sum(len(w.placed) for w in done),
            frames=int(scene.frames),
            segments=sum(w.segments for w in done), units=len(units), blends=sum(w.blends for w in done),
            events=len(scene.events), bytes_reused=sum(sizes.values()) if reuse else None,
            bytes_baked=None if reuse else sum(sizes.values()), baked_size_method=None if reuse else "written",
            max_junction_jump=max(w.jump for w in done), max_junction_jump_blended=max(w.jump_blended for w in done),
            seconds=time.perf_counter() - self.t_start, layer_bytes=sizes, instanceable=self.instanceable,
            tile_seconds={t: w.seconds for t, w in zip(self.tiles, done, strict=True)},
            tile_plan_seconds={t: w.plan_seconds for t, w in zip(self.tiles, done, strict=True)},
        )


def preload_workers() -> str:
    """The start method of a pool whose workers write layers ("forkserver"), its server preloaded with
    numpy, scipy and pxr's modules.

    pxr's thread pool does not survive a fork: the write's workers start from a clean process, forked by a
    server that has imported numpy, scipy and pxr's modules once (fork-safe: importing them starts no
    thread; the schema's plug-ins, which do, are registered in each worker).
    """
    multiprocessing.get_context("forkserver").set_forkserver_preload(list(_PRELOAD))
    return "forkserver"


def _run_big_first(order: list[int], fn, tasks: list, shared, **kw) -> list:
    """:func:`run_tasks` of ``tasks`` taken in ``order`` (indices), the results in the tasks' own order."""
    out = run_tasks(fn, [tasks[k] for k in order], shared, **kw)
    back: list = [None] * len(tasks)
    for k, result in zip(order, out, strict=True):
        back[k] = result
    return back


def write_tiled(root: Path, scene: Scene, library: MotionLibrary, tiles: list[tuple[str, list[str]]],
                reuse: bool, lib_file: Path | None, blend_frames: int, blend_tolerance: float, instanceable: bool,
                workers: int | None, scheduler: str | None, progress: bool,
                t_start: float, plant_feet: bool = True) -> SceneWriteReport:
    """Write ``scene`` in ``tiles`` (:func:`scene_tiles`) at ``root``, atomically: each tile's animation layers
    planned and saved by ``workers`` processes (this one and a pool of one fewer) or the Dask ``scheduler``, the
    whole-scene layers here (those that need no tile first, while the pool starts)
    (:func:`usdinteract.usd.scene_io.write_scene` checks the arguments and calls this)."""
    by_name = {c.name: c for c in scene.characters}
    tiles = [(t, who) for t, who in tiles if who]
    key_of, order = tile_order(scene, tiles)   # order: the tiles' characters, as they come back
    with TiledWrite(root, [t for t, _ in tiles], reuse, lib_file, blend_frames, blend_tolerance, instanceable,
                    plant_feet, t_start) as tw:
        tasks = [tw.task(t, Scene(scene.fps, scene.frames, [by_name[n] for n in who], [], scene.arena, scene.seed,
                                  scene.library), [key_of[n] for n in who]) for t, who in tiles]
        # the biggest tiles first, so that the last task to end is a small one; the results back in tile order
        big_first = sorted(range(len(tasks)), key=lambda k: (-len(tiles[k][1]), k))
        run = partial(_run_big_first, big_first, write_tile, tasks, library, workers=workers, scheduler=scheduler,
                      progress=progress, desc="write tiles", unit="tile", what="the scene",
                      start_method=preload_workers())
        if scheduler is None:
            # this process is one of the workers: the whole-scene layers that need no tile first, while the pool's
            # workers start (a second or two), then tiles as the pool does, whichever is free taking the next
            drafts = []
            done = run(here=True, first_here=lambda: drafts.append(tw.whole_scene(scene, key_of, order)))
            draft = drafts[0]
        else:
            # the tiles run elsewhere: this process's share meanwhile, on a thread, waited for on leaving the
            # pool: it writes in the temporary folder
            with ThreadPoolExecutor(1, thread_name_prefix="usdinteract-write") as pool:
                early = pool.submit(tw.whole_scene, scene, key_of, order)
                done = run()
                draft = early.result()
        tw.finish(scene, draft, done)
        del draft
    return tw.report(scene, done)


__all__ = ["TileWriteTask", "TileWritten", "TiledWrite", "preload_workers", "scene_tiles", "tile_order", "write_tile",
           "write_tiled"]
