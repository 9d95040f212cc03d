"""``compose``: a crowd (or a hero and challengers) composed from a connected library and written as a layered scene."""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import UsdInteractError
from .assets import _cast, _read_assets, _retarget_played, parse_height_range
from .library import library_outputs, require_library_valid


def parse_preferences(items: Sequence[str], labels: Sequence[str]) -> dict[str, float] | list:
    """``ACTION=W`` (from the start) or ``T:ACTION=W`` (from T seconds on) -> a composer preference schedule."""
    steps: dict[float, dict[str, float]] = {}
    known = set(labels)
    for item in items:
        text = item
        t = 0.0
        if ":" in text.split("=", 1)[0]:
            ts, text = text.split(":", 1)
            try:
                t = float(ts)
            except ValueError:
                raise UsdInteractError(f"--prefer {item!r}: time {ts!r} is not a number of seconds") from None
        if "=" not in text:
            raise UsdInteractError(f"--prefer {item!r}: expected ACTION=WEIGHT or T:ACTION=WEIGHT")
        action, w = text.split("=", 1)
        if action not in known:
            raise UsdInteractError(f"--prefer {item!r}: unknown action {action!r}; the library has: "
                                   + ", ".join(sorted(known)))
        try:
            weight = float(w)
        except ValueError:
            raise UsdInteractError(f"--prefer {item!r}: weight {w!r} is not a number") from None
        steps.setdefault(t, {})[action] = weight
    if not steps:
        return {}
    if list(steps) == [0.0]:
        return steps[0.0]
    return sorted(steps.items())


MIN_ARENA_SIDE = 2.0
"""m: newcomers walk in from 1 m inside each edge."""


def _finite_preferences(items) -> None:
    for action, w in items:
        if not math.isfinite(float(w)):
            raise UsdInteractError(f"--prefer {action}={w}: the weight must be a finite number")


SCENE_BYTES_PER_CHARACTER_SECOND = 750.0  # memory of a composed Scene held whole by the composing process


@dataclass
class ComposeResult:
    """What :func:`compose` made: the scene (characters, events, composer stats) and the writer's report (with
    characters, the retargeted scene's: ``retarget.report``)."""

    scene: Any
    report: Any
    retarget: Any = None  # a RetargetResult when characters were given
    tile_compose_seconds: dict | None = None  # a tiled scene's: each tile's compose CPU seconds


def compose(
    library_path: str | Path,
    output: str | Path,
    *,
    characters: int = 50,
    seconds: float = 20.0,
    seed: int = 0,
    prefer: dict[str, float] | list | Sequence[str] | None = None,
    hero: bool = False,
    arena: tuple[float, float] | None = None,
    weights: Sequence[float] | None = None,
    reuse: bool = True,
    progress: bool = True,
    instanceable: bool = False,
    arrivals: float | None = None,
    departures: float | None = None,
    switching: float | None = None,
    eliminate: float | None = None,
    remove_after: float | None = None,
    density: float | None = None,
    tile: float | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    character: Sequence[str] | None = None,
    roles: str | Path | None = None,
    height_range: str | Sequence[float] | None = None,
    plant_feet: bool = True,
):
    """Compose a scene from a library's patches and connectivity table and write it as a layered stage.

    The crowd's controls (None: the composer's default): ``arrivals`` the
    share of characters that walk in from an arena edge after the start
    (0.2), ``departures`` the share that walk off once a fight is over (0),
    ``switching`` how much characters change partners and join others'
    fights (0..1, 0.5), ``eliminate`` the chance a knocked-down character
    stays down (0; in hero mode any defeated challenger), ``remove_after``
    the seconds it lies before it is removed (None: it stays), ``density``
    characters per m² of the default arena (0.25).

    ``prefer`` is {action: weight}, a [(time_s, {action: weight})] schedule,
    or CLI-style strings ("high_kick=2", "10:jab=1"). ``instanceable`` marks
    the characters instanceable: one instanced prototype in Hydra viewers,
    lighter for big crowds, but Blender (and other tools that drop
    per-instance skeleton bindings) shows one static figure; by default
    every character is its own SkelRoot that every UsdSkel consumer plays. Returns the scene and the writer's
    report (layers, sizes reused against baked).

    Battle scale (:mod:`usdinteract.compose.tiles`): an arena at least two
    ``tile`` m across (None: 40 m) is composed as tiles separated by empty
    lanes one interaction wide, each tile's animation in its own layer;
    ``workers`` local processes (None: the machine's cores) or the Dask
    ``scheduler`` compose and write the tiles, with the same bytes whichever
    runs them. Hero mode composes one arena.

    ``character`` (``ASSET.usd[:/Prim][=WEIGHT]`` specs, ``roles``,
    ``height_range``): the characters are retargeted onto those assets, as
    :func:`retarget` does, and the scene written with them; the composer
    knows each one's body beforehand (torso collisions, patch distances,
    strides as long as its legs; in a tiled scene too, each tile its own
    characters'). With ``reuse`` each asset's units are retargeted once and
    shared by value clips (:mod:`usdinteract.retarget.playback`), else every
    character's animation is baked.

    ``plant_feet`` (default) keeps the feet planted in the source fixed through
    junction blends and placement changes; False writes smaller clip files
    whose feet skate more (``write_scene(plant_feet=)``).
    """
    from ..atomic import refuse_overwrite, stage_files
    from ..compose.composer import default_arena
    from ..compose.scoring import DEFAULT_WEIGHTS
    from ..compose.tiles import DEFAULT_TILE, check_tile, compose_tiles, interaction_width, plan_tiles
    from ..errors import require_memory
    from ..executors import check_workers, dask_client
    from ..patches.tracks import library_tracks
    from ..usd.connectivity_io import read_current_connectivity
    from ..usd.library_io import read_library
    from ..usd.patches_io import read_patches
    from ..usd.scene_io import LAYER_KINDS as SCENE_LAYERS
    from ..usd.scene_io import scene_layer_path, tile_layer_paths, write_scene

    library_path, output = Path(library_path), Path(output)
    if output.suffix != ".usda":
        raise UsdInteractError("the scene root layer must be a .usda file", where=output)
    if isinstance(characters, bool) or not isinstance(characters, int) or characters < 2:
        raise UsdInteractError(f"--characters: a scene needs at least 2 characters, got {characters!r}")
    if not isinstance(seconds, int | float) or not math.isfinite(seconds) or seconds <= 0:
        raise UsdInteractError(f"--seconds must be a positive finite number, got {seconds!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**31:
        raise UsdInteractError(f"--seed must be an integer in 0..{2**31 - 1}, got {seed!r}")
    if weights is not None and (len(weights) != 3 or not all(math.isfinite(float(w)) and w >= 0 for w in weights)):
        raise UsdInteractError(f"--weights needs three finite non-negative numbers, got {tuple(weights)}")
    _crowd_controls(arrivals=arrivals, departures=departures, switching=switching, eliminate=eliminate,
                    remove_after=remove_after, density=density)
    n_workers = check_workers(workers)
    check_tile(tile, 0.0)
    hr = parse_height_range(height_range)
    assets = _read_assets(character, roles) if character else []  # bad assets: an error before anything is written
    refuse_overwrite([*stage_files(library_path), *library_outputs(library_path),
                      *(f for a in assets for f in stage_files(a.file))],
                     [output, *(scene_layer_path(output, k) for k in SCENE_LAYERS)])
    if scheduler is not None:
        dask_client(scheduler).close()   # unreachable, or no workers: a one-line error before anything is read
    library = read_library(library_path)
    require_library_valid(library_path)
    found = read_patches(library_path)
    if not found:
        raise UsdInteractError("library has no interaction patches (run `usdinteract patches build`)",
                               where=library_path)
    table = read_current_connectivity(library_path)
    if prefer and not isinstance(prefer, dict) and all(isinstance(p, str) for p in prefer):
        prefer = parse_preferences(list(prefer), library.labels())
    arena = tuple(float(v) for v in arena) if arena is not None else \
        default_arena(characters, *(() if density is None else (1.0 / density,)))
    if len(arena) != 2 or not all(math.isfinite(v) and v >= MIN_ARENA_SIDE for v in arena):
        raise UsdInteractError(f"--arena needs two sizes W,D of at least {MIN_ARENA_SIDE:g} m (characters enter "
                               f"1 m from the edges), got {','.join(f'{v:g}' for v in arena)}")
    if isinstance(prefer, dict):
        _finite_preferences(prefer.items())
    elif prefer:
        for _t, step in prefer:
            _finite_preferences(step.items())
    tracks = library_tracks(library)
    lane = interaction_width(found, tracks)
    try:   # the hero's ring is one arena; the default tile grows to hold a library's widest interaction
        grid = plan_tiles(characters, arena, seed, max(arena) + 1.0, 0.0) if hero else \
            plan_tiles(characters, arena, seed, tile if tile is not None else max(DEFAULT_TILE, 2 * lane), lane)
    except ValueError as err:
        raise UsdInteractError(str(err)) from None
    refuse_overwrite([*stage_files(library_path), *library_outputs(library_path)],
                     tile_layer_paths(output, [t.name for t in grid.tiles]))
    joints = max((c.skeleton.num_joints for c in library.clips.values()), default=1)
    # the playback plan and the baked layer hold a rotation and a translation per joint and frame (float64),
    # for as many tiles at once as there are workers
    busy = sorted((t.characters for t in grid.tiles), reverse=True)[:1 if grid.single else n_workers]
    # and this process holds the merged Scene of every tile: 374 B per character-second measured (tracemalloc,
    # built-in library), doubled for the merge's copies and the writer's per-character metadata
    require_memory(float(sum(busy)) * seconds * library.fps * joints * 7 * 8 * 2
                   + float(characters) * seconds * SCENE_BYTES_PER_CHARACTER_SECOND,
                   f"--characters {characters} x --seconds {seconds:g} ({joints} joints)")
    # each character's asset and height are known before composing: the composer sizes its collisions and
    # patch distances to them (each tile composes with its own characters' slice)
    cast = _cast(library, assets, characters, seed, hr) if assets else None
    controls = dict(weights=tuple(weights) if weights is not None else DEFAULT_WEIGHTS, prefer=prefer or None,
                    hero=hero, arrivals=arrivals, departures=departures, switching=switching, eliminate=eliminate,
                    remove_after=remove_after, density=density,
                    **({"body_scale": cast[2]} if cast is not None else {}))
    if not assets and not grid.single:
        return compose_written(library, found, table, grid, output, seconds=seconds, seed=seed, tracks=tracks,
                               workers=n_workers, scheduler=scheduler, progress=progress, reuse=reuse,
                               library_path=library_path, instanceable=instanceable, plant_feet=plant_feet,
                               **controls)
    scene = compose_tiles(library, found, table, grid, seconds=seconds, seed=seed, tracks=tracks,
                          workers=n_workers, scheduler=scheduler, progress=progress, **controls)
    if not assets:
        report = write_scene(scene, library, output, reuse=reuse, library_path=library_path,
                             instanceable=instanceable, workers=n_workers, scheduler=scheduler,
                             plant_feet=plant_feet)
        return ComposeResult(scene, report)
    # the characters are the assets': the scene's own layers are not written, its events layer is saved with
    # the retargeted ones in one commit, and whatever an earlier write left there goes
    from ..usd.retarget_io import retarget_layers, reused_layers
    from ..usd.scene_io import layer_files

    layers = reused_layers(output) if reuse else retarget_layers(output)
    keep = {*layers.values(), scene_layer_path(output, "events")}
    stale = tuple(p for p in layer_files(output) if p not in keep)
    done = _retarget_composed(scene, library, library_path, assets, output, seed, hr, cast, stale, plant_feet,
                              reuse)
    return ComposeResult(scene, done.report, done)


def compose_written(library, patches, table, grid, output: str | Path, *, seconds: float, seed: int,
                    tracks=None, workers: int | None = None, scheduler: str | None = None, progress: bool = False,
                    reuse: bool = True, library_path: str | Path | None = None, instanceable: bool = False,
                    plant_feet: bool = True, **controls):
    """A grid of several tiles (:func:`usdinteract.compose.tiles.plan_tiles`)
    composed and written at ``output`` as one run on the same workers, each tile's layers written as soon as
    it is composed (while the last tiles compose), the whole-scene layers once every tile is in.

    The scene and the layers are those of ``compose_tiles`` then ``write_scene`` with the same arguments
    (byte for byte); the result's ``tile_compose_seconds`` holds each tile's compose CPU seconds. A grid of
    one tile is exactly that: composed here, then written (there is nothing to overlap).
    """
    from ..compose.tiles import compose_tiles, compose_tiles_then
    from ..usd.scene_io import scene_tiles, tiled_write, write_scene
    from ..usd.scene_tiles import preload_workers, tile_order
    from ..usd.stage import unique_names

    if grid.single:
        t0 = time.thread_time()   # as compose.tiles measures a tile: this thread's CPU seconds
        scene = compose_tiles(library, patches, table, grid, seconds=seconds, seed=seed, tracks=tracks,
                              progress=progress, **controls)
        took = {grid.tiles[0].name: time.thread_time() - t0}
        report = write_scene(scene, library, output, reuse=reuse, library_path=library_path,
                             instanceable=instanceable, workers=workers, scheduler=scheduler, plant_feet=plant_feet)
        return ComposeResult(scene, report, tile_compose_seconds=took)

    names = [t.name for t in grid.tiles if t.characters > 0]
    # the pool on leaving waits for its thread, which saves into the write's temporary folder
    with tiled_write(output, names, reuse=reuse, library_path=library_path, instanceable=instanceable,
                     plant_feet=plant_feet) as tw, ThreadPoolExecutor(1, thread_name_prefix="usdinteract-write") as pool:
        def then(tile, in_scene):
            keys = unique_names([c.name for c in in_scene.characters])
            return write_composed_tile, tw.task(tile.name, in_scene, keys)

        early = []

        def composed(scene):
            # the whole-scene layers (events, root, the layout's scene-only part) on a thread while the
            # workers write the last tiles
            tiles = [(t, who) for t, who in scene_tiles(scene) or [] if who]
            if [t for t, _ in tiles] != names:
                raise UsdInteractError(f"composed tiles {[t for t, _ in tiles]} differ from the grid's {names}",
                                       where=Path(output))
            key_of, order = tile_order(scene, tiles)
            early.append((order, pool.submit(tw.whole_scene, scene, key_of, order)))

        run = compose_tiles_then(library, patches, table, grid, seconds=seconds, seed=seed, tracks=tracks,
                                 workers=workers, scheduler=scheduler, progress=progress, then=then,
                                 start_method=preload_workers(), composed=composed, **controls)
        order, draft = early[0]
        done = [run.followed[t] for t in names]
        if [k for k, _ in order] != [p.key for w in done for p in w.placed]:
            raise UsdInteractError("the tiles' prim names differ from the scene's", where=Path(output))
        tw.finish(run.scene, draft.result(), done)
    return ComposeResult(run.scene, tw.report(run.scene, done), tile_compose_seconds=dict(run.seconds))


def write_composed_tile(task, shared):
    """A pool worker's follow-up of a tile it composed: the tile's layers (``shared``: the compose's tuple,
    library first)."""
    from ..usd.scene_tiles import write_tile

    return write_tile(task, shared[0])


def _retarget_composed(scene, library, library_path: Path, assets, output: Path, seed: int, height_range, cast,
                       stale: tuple[Path, ...], plant_feet: bool, reuse: bool):
    """``compose --character``: the scene's playback retargeted onto the assets each character was composed
    for, each asset's units shared by value clips (``reuse``) or baked, written with the scene's events."""
    from ..compose.playback import plan_playback
    from ..retarget.playback import segment_records
    from ..retarget.strikes import library_attack_units
    from ..usd.retarget_io import ScenePlayback, scene_visibility
    from ..usd.scene_io import events_layer, scene_keys, scene_layer_path

    keys = scene_keys(scene)
    plan = plan_playback(scene, library, keys=list(keys.values()), plant_feet=plant_feet)
    events = scene_layer_path(output, "events")
    played = ScenePlayback(plan, segment_records(plan, scene), scene_visibility(scene, keys), scene.fps,
                           [(e.patch, e.characters, e.start, e.end) for e in scene.events],
                           library_attack_units(library), events, scene.seed, scene.arena)
    return _retarget_played(played, assets, output, seed, height_range, True, reuse=reuse, remove_stale=stale,
                            cast=cast, shifts=scene.meta.get("body_shifts"), where=output,
                            extra={"events": (events, events_layer(scene, output, library_path))})


def _crowd_controls(**controls: float | None) -> None:
    """The composer's crowd controls that are given are in range (one-line errors naming the option)."""
    for name, value in controls.items():
        if value is None:
            continue
        option = "--" + name.replace("_", "-")
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise UsdInteractError(f"{option} must be a finite number, got {value!r}")
        if name in ("arrivals", "departures", "switching", "eliminate") and not 0.0 <= value <= 1.0:
            raise UsdInteractError(f"{option} must be a share between 0 and 1, got {value:g}")
        if name == "remove_after" and value < 0.0:
            raise UsdInteractError(f"{option} must be zero or more seconds, got {value:g}")
        if name == "density" and value <= 0.0:
            raise UsdInteractError(f"{option} must be a positive number of characters per m², got {value:g}")
