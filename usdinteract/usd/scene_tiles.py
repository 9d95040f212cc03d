"""A tiled scene's write: each tile's animation (and clip asset) planned and saved in a worker, in parallel.

A scene composed in tiles (:mod:`usdinteract.compose.tiles`) names its
tiles in ``scene.meta["tiles"]``; each tile's characters get their own
``SCENE_anim_tNN.usdc`` (reused: ``SCENE_units_tNN.usdc`` + manifest),
sublayered by the root after the events and layout. Workers plan and save
their tile's layers into the atomic write's temporary folder; meanwhile this
process builds and saves the whole-scene layers that need no tile (events,
root, the layout's scene-only part, on a thread), then finishes the layout and
the body assets from what the workers send back. The bytes are the same
whichever executor runs the tiles.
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
from ..executors import check_workers, run_tasks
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
class _TileTask:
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
class _TileWritten:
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


def _write_tile(task: _TileTask, library: MotionLibrary) -> _TileWritten:
    """Plan a tile's playback and save its animation layers (and its clip asset) where ``task.out`` says."""
    t0 = time.process_time()
    plan = plan_playback(task.scene, library, task.blend_frames, task.blend_tolerance, keys=task.keys,
                         plant_feet=task.plant_feet)
    planned = time.process_time() - t0
    anim = _tiled("anim", task.tile)
    arrays = [tl.arrays() for tl in plan.timelines]   # each timeline's frames concatenated once for all layers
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
    return _TileWritten(_skeletons(plan), placed, units, plan.segment_count, plan.blend_count, plan.max_jump(),
                        plan.max_jump(blended=True), time.process_time() - t0, planned)


def scene_tiles(scene: Scene) -> list[tuple[str, list[str]]] | None:
    """(tile name, its characters' names) of a scene composed in tiles (compose.tiles), None for one tile."""
    tiles = scene.meta.get("tiles") if isinstance(scene.meta, dict) else None
    if not tiles or len(tiles) < 2:
        return None
    return [(str(t["name"]), list(t["characters"])) for t in tiles]


def write_tiled(root: Path, scene: Scene, library: MotionLibrary, tiles: list[tuple[str, list[str]]],
                reuse: bool, lib_file: Path | None, blend_frames: int, blend_tolerance: float, instanceable: bool,
                workers: int | None, scheduler: str | None, progress: bool,
                t_start: float, plant_feet: bool = True) -> SceneWriteReport:
    """Write ``scene`` in ``tiles`` (:func:`scene_tiles`) at ``root``, atomically: each tile's animation layers
    planned and saved by ``workers`` processes or the Dask ``scheduler``, the whole-scene layers here (those
    that need no tile while the workers run) (:func:`usdinteract.usd.scene_io.write_scene` checks the arguments
    and calls this)."""
    names = [c.name for c in scene.characters]
    key_of = dict(zip(names, unique_names(names), strict=True))
    by_name = {c.name: c for c in scene.characters}
    tiles = [(t, who) for t, who in tiles if who]
    kinds = ["anim", "units", "units_manifest"] if reuse else ["anim"]
    targets = {kind: _target(root, kind) for kind in ("root", "character", "layout", "events")}
    targets.update({_tiled(k, t): scene_layer_path(root, _tiled(k, t)) for t, _ in tiles for k in kinds})
    with atomic_dir_outputs(list(targets.values())) as tmp:
        tasks = [_TileTask(root, t, Scene(scene.fps, scene.frames, [by_name[n] for n in who], [], scene.arena,
                                          scene.seed, scene.library), [key_of[n] for n in who], reuse, blend_frames,
                           blend_tolerance, {k: tmp[targets[_tiled(k, t)]] for k in kinds}, plant_feet)
                 for t, who in tiles]
        sublayers = ["events", "layout", *(_tiled("anim", t) for t, _ in tiles)]
        order = [(key_of[n], n) for _, who in tiles for n in who]   # the tiles' characters, as they come back

        def first() -> LayoutDraft:
            # what needs no tile: the events and root layers saved, the layout's scene-only part authored
            for kind, layer in (("events", _events_layer(root, scene, key_of, lib_file)),
                                ("root", _root_layer(root, scene, sublayers))):
                save_layer_as(layer, tmp[targets[kind]])
            return LayoutDraft(root, scene, order, instanceable)

        # pxr's thread pool does not survive a fork: the write's workers start from a clean process, forked by
        # a server that has imported numpy, scipy and pxr's modules once (fork-safe: importing them starts no
        # thread; the schema's plug-ins, which do, are registered in each worker)
        multiprocessing.get_context("forkserver").set_forkserver_preload(list(_PRELOAD))
        run = partial(run_tasks, _write_tile, tasks, library, workers=workers, scheduler=scheduler,
                      progress=progress, desc="write tiles", unit="tile", what="the scene", start_method="forkserver")
        if scheduler is None and (check_workers(workers) <= 1 or len(tasks) <= 1):
            draft, done = first(), run()   # the tiles run here: one after the other
        else:
            # the tiles run elsewhere: this process's share meanwhile, on a thread (the workers' start leaves a
            # core idle; after them only the layers that need their results are left), waited for on leaving the
            # pool: it writes in the temporary folder
            with ThreadPoolExecutor(1, thread_name_prefix="usdinteract-write") as pool:
                early = pool.submit(first)
                done = run()
                draft = early.result()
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
        for kind, layer in (("layout", draft.finish(placed)), ("character", _character_layer(root, scene, skeletons))):
            save_layer_as(layer, tmp[targets[kind]])
        del draft
    # an earlier write's layers that this one does not list: single-tile animation, other tiles
    for stale in [scene_layer_path(root, k) for k in TILE_KINDS] + _stale_tile_layers(root, targets.values()):
        if stale.exists():
            os.remove(stale)
    sizes = {kind: p.stat().st_size for kind, p in targets.items()}
    units = set().union(*(w.units for w in done))
    return SceneWriteReport(
        root=root, layers=targets, reuse=reuse, characters=len(placed), frames=int(scene.frames),
        segments=sum(w.segments for w in done), units=len(units), blends=sum(w.blends for w in done),
        events=len(scene.events), bytes_reused=sum(sizes.values()) if reuse else None,
        bytes_baked=None if reuse else sum(sizes.values()), baked_size_method=None if reuse else "written",
        max_junction_jump=max(w.jump for w in done), max_junction_jump_blended=max(w.jump_blended for w in done),
        seconds=time.perf_counter() - t_start, layer_bytes=sizes, instanceable=instanceable,
        tile_seconds={t: w.seconds for (t, _), w in zip(tiles, done, strict=True)},
        tile_plan_seconds={t: w.plan_seconds for (t, _), w in zip(tiles, done, strict=True)},
    )




__all__ = ["scene_tiles", "write_tiled"]
