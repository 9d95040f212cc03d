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
from collections.abc import Sequence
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
    total = sum(t.characters for t in grid.tiles)
    width = max(4, len(str(max(total - 1, 0))))
    chars: list[SceneCharacter] = []
    events: list[tuple[int, int, int, SceneEvent]] = []
    stats: dict = {}
    tiles_meta = []
    shifts: dict = {}
    first = next((s for s in scenes if s is not None), None)
    for t, sc in zip(grid.tiles, scenes, strict=True):
        names: list[str] = []
        if sc is not None:
            rename = {}
            for c in sc.characters:
                m = _LOCAL.match(c.name)
                rename[c.name] = (f"char_{t.first + int(m.group(1)):0{width}d}" if m
                                  else f"{t.name}_{c.name}")
            ox, oz = t.origin
            for c in sc.characters:
                segs = [replace(s, x=s.x + ox, z=s.z + oz) for s in c.segments]
                chars.append(SceneCharacter(rename[c.name], segs, c.enter, c.exit, c.eliminated, c.stride))
                names.append(rename[c.name])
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
    busy = [t for t in grid.tiles if t.characters > 0]
    # big tiles first: the pool's last task is a short one
    order = sorted(busy, key=lambda t: (-t.characters, t.index))
    tasks = [TileTask(t, float(seconds), _tile_controls(controls, t)) for t in order]
    done = run_tasks(compose_tile, tasks, (library, patches, table, tracks), workers=workers, scheduler=scheduler,
                     progress=progress, desc="compose tiles", unit="tile", what="the scene")
    by_index: dict[int, Scene | None] = {t.index: None for t in grid.tiles}
    for task, sc in zip(tasks, done, strict=True):
        by_index[task.tile.index] = sc
    return merge_tiles(grid, [by_index[t.index] for t in grid.tiles], seed)


def check_tile(tile: float | None, lane: float) -> None:
    """A one-line error (naming --tile) when ``tile`` cannot hold one interaction beside its lane."""
    try:
        plan_tiles(2, (1.0, 1.0), 0, tile, lane)
    except ValueError as err:
        raise UsdInteractError(str(err)) from None


__all__ = ["DEFAULT_TILE", "WALKING_MARGIN", "Tile", "TileGrid", "TileTask", "check_tile", "compose_tile",
           "compose_tiles", "interaction_width", "merge_tiles", "plan_tiles", "tile_seed"]
