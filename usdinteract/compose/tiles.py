"""Battle scale: the arena split into tiles composed independently (in parallel), merged into one Scene.

The design, and its trade-off: tiles are separated by empty lanes one
interaction wide (:func:`interaction_width`: the widest patch's footprint
plus a walking margin), and each tile is an ordinary composition
(:class:`~.composer.Composer`, through its public API only) on its own
sub-arena, which every root of its characters stays on (the composer's arena
test) but for newcomers' first and leavers' last steps, under a metre out.
Nothing reaches across a lane, so nothing crosses a tile border: the
invariants inside a tile (no torso penetration, no teleports, interactions
whole) hold across the scene, and tiles need no exchange while they run — the
simplest design that parallelises without limit. The price is the lanes:
the crowd is a little denser in its tiles than over the whole arena, fights
never span two tiles and nobody walks from one tile to another.

The tiling is part of the algorithm: the grid comes from the arena and the
tile size alone, characters are shared out by sub-arena area, and each
tile's seed comes from the run seed and the tile index
(``SeedSequence([seed, index])``), so the same inputs and seed give the same
scene whatever runs the tiles (:mod:`.executors`). A grid of one tile is
today's composition, unchanged: same arena, same seed, same names.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..errors import UsdInteractError
from ..executors import run_tasks
from ..ground import place_points
from ..patches.patch import InteractionPatch
from ..patches.tracks import UnitTrack
from .scene import Scene, SceneCharacter, SceneEvent

DEFAULT_TILE = 40.0
"""m: default tile size. An arena under two tiles across (80 m, about 1,600 characters at the default
density) stays one tile, so small scenes compose as they always did."""
WALKING_MARGIN = 2.0
"""m added to the widest patch: newcomers appear 0.4 m and leavers walk 0.8 m beyond their arena's edge,
limbs reach past the root."""
TILE_NAME = "t{index:0{width}d}"


@dataclass(frozen=True)
class Tile:
    """One tile: its sub-arena (``origin`` corner (x, z) and ``size`` (w, d) in scene metres), characters, seed.

    ``first`` is the scene index of its first character (the tile's
    characters are ``first .. first + characters - 1``).
    """

    index: int
    name: str
    origin: tuple[float, float]
    size: tuple[float, float]
    characters: int
    first: int
    seed: int


@dataclass(frozen=True)
class TileGrid:
    """The tiling of an ``arena``: ``columns`` x ``rows`` tiles (row-major), ``lane`` m of empty ground between."""

    arena: tuple[float, float]
    tile: float
    lane: float
    columns: int
    rows: int
    tiles: tuple[Tile, ...]

    @property
    def single(self) -> bool:
        """One tile: the scene is composed as one arena (today's composition)."""
        return len(self.tiles) == 1


def interaction_width(patches: Sequence[InteractionPatch], tracks: dict[str, UnitTrack],
                      margin: float = WALKING_MARGIN) -> float:
    """m across one interaction: the widest patch's footprint (both characters' body points over the whole
    patch, chained unit after unit from their start placements; the diagonal of their ground box) + ``margin``."""
    widest = 0.0
    for p in patches:
        lo, hi = np.full(2, np.inf), np.full(2, -np.inf)
        for actor in p.actors:
            pose = np.array(p.placement(actor.char), float)
            for name in actor.units:
                tr = tracks.get(name)
                if tr is None:
                    continue
                pts = place_points(pose, tr.points)[..., [0, 2]].reshape(-1, 2)
                lo, hi = np.minimum(lo, pts.min(0)), np.maximum(hi, pts.max(0))
                end = place_points(pose, np.array([tr.end[0], 0.0, tr.end[1]]))
                pose = np.array([end[0], end[2], pose[2] + tr.end[2]])
        if np.all(np.isfinite(lo)):
            widest = max(widest, float(np.linalg.norm(hi - lo)))
    return widest + margin


def tile_seed(seed: int, index: int) -> int:
    """Tile ``index``'s seed (0 .. 2**31 - 1) from the run's ``seed``: the same whoever composes the tile."""
    return int(np.random.SeedSequence([int(seed), int(index)]).generate_state(1)[0] >> 1)


def _shares(total: int, weights: np.ndarray) -> np.ndarray:
    """``total`` split in proportion to ``weights`` (largest remainders, ties to the lower index)."""
    quota = total * weights / weights.sum()
    out = np.floor(quota).astype(np.int64)
    rest = total - int(out.sum())
    order = sorted(range(len(weights)), key=lambda i: (-(quota[i] - out[i]), i))
    out[order[:rest]] += 1
    return out


def plan_tiles(characters: int, arena: tuple[float, float], seed: int, tile: float | None = None,
               lane: float = 0.0) -> TileGrid:
    """The grid of ``tile`` m tiles (None: :data:`DEFAULT_TILE`) over ``arena``, ``lane`` m between tiles.

    As many tiles fit across each side as ``tile`` goes into it (at least
    one), stretched to fill it; a tile's sub-arena is its cell less half a
    lane on each side it shares with another tile. Raises ValueError (naming
    --tile) when a tile cannot hold one interaction beside its lane
    (``tile < 2 * lane``).
    """
    size = DEFAULT_TILE if tile is None else float(tile)
    if not math.isfinite(size) or size <= 0:
        raise ValueError(f"--tile must be a positive size in metres, got {tile!r}")
    if lane > 0 and size < 2 * lane:
        raise ValueError(f"--tile {size:g}: smaller than one interaction and its lane ({2 * lane:.1f} m: the widest "
                         f"patch and walking margin, {lane:.1f} m, twice)")
    w, d = float(arena[0]), float(arena[1])
    cols, rows = max(1, int(w // size)), max(1, int(d // size))
    if cols * rows == 1:
        t = Tile(0, TILE_NAME.format(index=0, width=2), (0.0, 0.0), (w, d), int(characters), 0, int(seed))
        return TileGrid((w, d), size, lane, 1, 1, (t,))
    pw, pd = w / cols, d / rows
    cells = []
    for j in range(rows):
        for i in range(cols):
            x0 = i * pw + (lane / 2 if i > 0 else 0.0)
            x1 = (i + 1) * pw - (lane / 2 if i < cols - 1 else 0.0)
            z0 = j * pd + (lane / 2 if j > 0 else 0.0)
            z1 = (j + 1) * pd - (lane / 2 if j < rows - 1 else 0.0)
            cells.append((x0, z0, x1 - x0, z1 - z0))
    counts = _shares(int(characters), np.array([c[2] * c[3] for c in cells]))
    width = max(2, len(str(len(cells) - 1)))
    tiles, first = [], 0
    for k, (x0, z0, cw, cd) in enumerate(cells):
        tiles.append(Tile(k, TILE_NAME.format(index=k, width=width), (x0, z0), (cw, cd), int(counts[k]), first,
                          tile_seed(seed, k)))
        first += int(counts[k])
    return TileGrid((w, d), size, lane, cols, rows, tuple(tiles))


@dataclass(frozen=True)
class TileTask:
    """What a worker needs to compose one tile beside the shared (library, patches, table, tracks)."""

    tile: Tile
    seconds: float
    controls: dict


def compose_tile(task: TileTask, shared: tuple) -> Scene:
    """Tile ``task``'s scene, in its sub-arena's own coordinates and with the composer's names."""
    from .composer import Composer  # the composer loads in the worker that runs it

    library, patches, table, tracks = shared
    t = task.tile
    comp = Composer(library, patches, table, characters=t.characters, seconds=task.seconds, arena=t.size,
                    seed=t.seed, tracks=tracks, **task.controls)
    return comp.run(progress=False)


_LOCAL = re.compile(r"char_(\d+)$")


def _add_stats(into: dict, more: dict) -> None:
    for k, v in more.items():
        if isinstance(v, dict):
            _add_stats(into.setdefault(k, {}), v)
        elif isinstance(v, int | float) and not isinstance(v, bool):
            into[k] = into.get(k, 0) + v


def _name_width(grid: TileGrid) -> int:
    return max(4, len(str(max(sum(t.characters for t in grid.tiles) - 1, 0))))


def _scene_names(t: Tile, sc: Scene, width: int) -> dict[str, str]:
    """Tile ``t``'s composer names -> scene names (``char_<scene index>``, else prefixed with the tile's name)."""
    rename = {}
    for c in sc.characters:
        m = _LOCAL.match(c.name)
        rename[c.name] = f"char_{t.first + int(m.group(1)):0{width}d}" if m else f"{t.name}_{c.name}"
    return rename


def _in_scene(t: Tile, sc: Scene, rename: dict[str, str]) -> list[SceneCharacter]:
    ox, oz = t.origin
    return [SceneCharacter(rename[c.name], [replace(s, x=s.x + ox, z=s.z + oz) for s in c.segments], c.enter,
                           c.exit, c.eliminated, c.stride) for c in sc.characters]


def tile_in_scene(grid: TileGrid, t: Tile, sc: Scene, seed: int) -> Scene:
    """Tile ``t``'s composed characters as :func:`merge_tiles` puts them in the scene (scene names and
    coordinates, the scene's arena and seed), without events: what a tile's layers are written from before
    every tile is merged."""
    return Scene(sc.fps, sc.frames, _in_scene(t, sc, _scene_names(t, sc, _name_width(grid))), [], grid.arena,
                 int(seed), sc.library)


def merge_tiles(grid: TileGrid, scenes: Sequence[Scene], seed: int) -> Scene:
    """One scene from the tiles' (``grid`` order): segments moved to scene coordinates, names made unique.

    A character's scene name is ``char_<scene index>`` (zero-padded to the
    crowd's digits, at least 4); events keep their tile's order and are
    ordered by start (ties: tile order). ``meta["tiles"]`` lists each tile's
    name, sub-arena, seed and characters (the writer's layer per tile);
    ``meta["stats"]`` sums the tiles'.
    """
    if grid.single:
        return scenes[0]
    width = _name_width(grid)
    chars: list[SceneCharacter] = []
    events: list[tuple[int, int, int, SceneEvent]] = []
    stats: dict = {}
    tiles_meta = []
    shifts: dict = {}
    first = next((s for s in scenes if s is not None), None)
    for t, sc in zip(grid.tiles, scenes, strict=True):
        names: list[str] = []
        if sc is not None:
            rename = _scene_names(t, sc, width)
            ox, oz = t.origin
            moved = _in_scene(t, sc, rename)
            chars.extend(moved)
            names.extend(c.name for c in moved)
            for k, e in enumerate(sc.events):
                events.append((e.start, t.index, k, SceneEvent(e.patch, tuple(rename[n] for n in e.characters),
                                                               e.start, e.end, e.join)))
            _add_stats(stats, sc.meta.get("stats", {}))
            for (who, start), per in sc.meta.get("body_shifts", {}).items():
                # scene names, and starts on the scene's ground (shift and stride stay as they are)
                shifts[(tuple(rename[n] for n in who), start)] = {
                    rename[n]: (v[0], v[1], v[2] + ox, v[3] + oz, *v[4:]) if len(v) >= 4 else tuple(v)
                    for n, v in per.items()}
        tiles_meta.append({"name": t.name, "index": t.index, "origin": list(t.origin), "size": list(t.size),
                           "seed": t.seed, "characters": names})
    events.sort(key=lambda e: e[:3])
    meta = dict(first.meta) if first is not None else {}
    meta["stats"] = stats
    if shifts:
        meta["body_shifts"] = shifts
    else:
        meta.pop("body_shifts", None)
    meta["tiles"] = tiles_meta
    meta["tiling"] = {"tile": grid.tile, "lane": grid.lane, "columns": grid.columns, "rows": grid.rows}
    fps = first.fps if first is not None else 30.0
    frames = first.frames if first is not None else 0
    library = first.library if first is not None else ""
    return Scene(fps, frames, chars, [e[3] for e in events], grid.arena, int(seed), library, meta)


def _tile_controls(controls: dict, t: Tile) -> dict:
    """``controls`` for tile ``t``: per-character body sizes cut to its characters (scene indices first..)."""
    body = controls.get("body_scale")
    return {**controls, "body_scale": body.part(t.first, t.characters)} if body is not None else dict(controls)


@dataclass
class ComposedTile:
    """A tile's scene (its own coordinates and names) and the CPU seconds its worker took to compose it."""

    scene: Scene
    seconds: float


def compose_tile_timed(task: TileTask, shared: tuple) -> ComposedTile:
    """:func:`compose_tile`, with its CPU seconds (a tile's cost, for reports and projections): this thread's,
    so that a tile composed in this process does not count the threads beside it (a progress bar, the
    whole-scene layers, a memory sampler); the composer runs on one thread."""
    t0 = time.thread_time()
    scene = compose_tile(task, shared)
    return ComposedTile(scene, time.thread_time() - t0)


@dataclass
class TiledCompose:
    """:func:`compose_tiles_then`'s result: the merged scene, each tile's compose CPU seconds and what each
    tile's follow-up returned (by tile name)."""

    scene: Scene
    seconds: dict[str, float]
    followed: dict[str, Any]


def compose_tiles(library: Any, patches: Sequence[InteractionPatch], table: Any, grid: TileGrid, *,
                  seconds: float, seed: int, tracks: dict[str, UnitTrack] | None = None,
                  workers: int | None = 1, scheduler: str | None = None, progress: bool = False,
                  **controls) -> Scene:
    """Compose every tile of ``grid`` (``controls`` as for :class:`~.composer.Composer`) and merge them.

    ``workers`` local processes (None: the machine's cores) or the Dask
    ``scheduler`` run the tiles; the scene is the same whichever does. A
    single-tile grid is composed in this process, with a progress bar over
    scene time when ``progress``.
    """
    from ..patches.tracks import library_tracks
    from .composer import Composer

    tracks = tracks if tracks is not None else library_tracks(library)
    if grid.single:
        t = grid.tiles[0]
        comp = Composer(library, patches, table, characters=t.characters, seconds=seconds, arena=t.size,
                        seed=t.seed, tracks=tracks, **controls)
        return comp.run(progress=progress)
    return compose_tiles_then(library, patches, table, grid, seconds=seconds, seed=seed, tracks=tracks,
                              workers=workers, scheduler=scheduler, progress=progress, **controls).scene


def compose_tiles_then(library: Any, patches: Sequence[InteractionPatch], table: Any, grid: TileGrid, *,
                       seconds: float, seed: int, tracks: dict[str, UnitTrack] | None = None,
                       workers: int | None = 1, scheduler: str | None = None, progress: bool = False,
                       then: Callable[[Tile, Scene], tuple[Callable, Any] | None] | None = None,
                       start_method: str | None = None, composed: Callable[[Scene], None] | None = None,
                       **controls) -> TiledCompose:
    """:func:`compose_tiles` of a grid of several tiles, and for each tile as it is composed, ``then(tile, its
    characters in the scene)`` (:func:`tile_in_scene`): a follow-up ``(fn, task)`` that the same workers run
    as ``fn(task, (library, patches, table, tracks))`` after the tiles already queued (its tile's layers
    written while the last tiles compose), or None. ``start_method``: the local pool's (None: the platform's;
    "forkserver" where the follow-ups need pxr, whose threads do not survive a fork). ``composed(scene)`` is
    called with the merged scene as soon as the last tile is composed, while follow-ups may still run."""
    from ..patches.tracks import library_tracks

    tracks = tracks if tracks is not None else library_tracks(library)
    busy = [t for t in grid.tiles if t.characters > 0]
    # big tiles first: the pool's last task is a short one
    order = sorted(busy, key=lambda t: (-t.characters, t.index))
    tasks = [TileTask(t, float(seconds), _tile_controls(controls, t)) for t in order]

    by_index: dict[int, Scene | None] = {t.index: None for t in grid.tiles}
    timed: dict[str, float] = {}
    merged: list[Scene] = []

    def merge() -> Scene:
        merged.append(merge_tiles(grid, [by_index[t.index] for t in grid.tiles], seed))
        if composed is not None:
            composed(merged[0])
        return merged[0]

    def follow(i: int, done: ComposedTile):
        t = tasks[i].tile
        by_index[t.index] = done.scene
        timed[t.name] = done.seconds
        if len(timed) == len(tasks):
            merge()
        return then(t, tile_in_scene(grid, t, done.scene, seed)) if then is not None else None

    done = run_tasks(compose_tile_timed, tasks, (library, patches, table, tracks), workers=workers,
                     scheduler=scheduler, progress=progress,
                     desc="compose tiles" if then is None else "compose + write tiles",
                     unit="tile" if then is None else "step", what="the scene", start_method=start_method,
                     then=follow)
    followed = {task.tile.name: out[1] if isinstance(out, tuple) else None for task, out in zip(tasks, done,
                                                                                                 strict=True)}
    return TiledCompose(merged[0] if merged else merge(), dict(timed), followed)


def check_tile(tile: float | None, lane: float) -> None:
    """A one-line error (naming --tile) when ``tile`` cannot hold one interaction beside its lane."""
    try:
        plan_tiles(2, (1.0, 1.0), 0, tile, lane)
    except ValueError as err:
        raise UsdInteractError(str(err)) from None


__all__ = ["DEFAULT_TILE", "WALKING_MARGIN", "ComposedTile", "Tile", "TileGrid", "TileTask", "TiledCompose",
           "check_tile", "compose_tile", "compose_tile_timed", "compose_tiles", "compose_tiles_then",
           "interaction_width", "merge_tiles", "plan_tiles", "tile_in_scene", "tile_seed"]
