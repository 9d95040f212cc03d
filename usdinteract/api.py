"""The Python API: the same verbs as the CLI (``library build``, ``info``, ``check``, ``patches build/export``,
``connect``, ``compose``, ``preview``, ``demo``)."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .actions.library import MotionLibrary
from .errors import UsdInteractError


def build_library(
    output: str | Path,
    *,
    bvh: Sequence[str | Path] = (),
    annotations: str | Path | None = None,
    auto: bool = False,
    builtin: bool = False,
    fps: float | None = None,
    units: str | float = "auto",
    write_annotations: str | Path | None = None,
    progress: bool = True,
    roles: str | Path | None = None,
    complete: bool = True,
) -> MotionLibrary:
    """Build a motion library stage at ``output`` from BVH files or the built-in fighter.

    Exactly one source: ``builtin=True``, or BVH files segmented by an
    ``annotations`` file or by the automatic segmenter (``auto=True``; its
    proposal can be written to ``write_annotations`` for a person to correct).
    ``roles``: a TOML role map (``role = "joint name"``) overriding the joint
    roles inferred from names and topology. ``fps`` defaults to the annotation
    file's ``[library] fps``, else 30. ``complete`` (default) synthesises
    transitions and in-place locomotion where the action graph has holes
    (actions.complete); the added units are flagged ``usdinteract:synthesized``.
    """
    from .actions import build
    from .atomic import refuse_overwrite
    from .usd.library_io import write_library

    output = Path(output)
    if output.suffix not in (".usda", ".usd", ".usdc"):
        raise UsdInteractError("the library root must be a .usda/.usd file", where=output)
    annotated: list[Path] = []
    if annotations is not None and not builtin:
        from .actions.annotations import read_annotations

        ann = read_annotations(annotations, bvh_files=list(bvh) or None)
        annotated = [c.file for c in ann.clips]
        fps = ann.fps if fps is None else fps
    fps = 30.0 if fps is None else fps
    if not isinstance(fps, int | float) or not math.isfinite(fps) or fps <= 0 or fps > 10000:
        raise UsdInteractError(f"--fps must be a positive frame rate (at most 10000), got {fps!r}")
    if isinstance(units, float) and (not math.isfinite(units) or units <= 0):
        raise UsdInteractError(f"--units must be a positive number of metres per unit, got {units!r}")
    inputs = [*bvh, *annotated, *([annotations] if annotations else []), *([roles] if roles else [])]
    refuse_overwrite(inputs, library_outputs(output), option="-o")
    if write_annotations is not None:
        refuse_overwrite([*inputs, *library_outputs(output)], [Path(write_annotations)],
                         option="--write-annotations")
    if builtin:
        if bvh or annotations or auto or roles:
            raise UsdInteractError("--builtin takes no --bvh, --annotations, --auto or --roles")
        library = build.library_from_builtin(fps=fps, complete=complete)
    else:
        if not bvh and annotations is None:
            raise UsdInteractError("give --builtin, or --bvh files and/or --annotations")
        if annotations is None and not auto:
            raise UsdInteractError("BVH input needs --annotations FILE or --auto to cut it into action units")
        library = build.library_from_bvh(
            [Path(p) for p in bvh], annotations=annotations, auto=auto, fps=fps, units=units, progress=progress,
            roles=roles, complete=complete,
        )
        if write_annotations is not None:
            _write_proposal(library, Path(write_annotations), fps)
    output.parent.mkdir(parents=True, exist_ok=True)
    write_library(library, output)
    return library


def library_outputs(root: str | Path) -> list[Path]:
    """Every file a library stage rooted at ``root`` may hold: the root and each of its layers."""
    from .usd.library_io import LAYER_KINDS, layer_path

    root = Path(root)
    return [root, *(layer_path(root, k) for k in LAYER_KINDS), root.with_name(f"{root.stem}_patches_anim.usdc")]


def _write_proposal(library: MotionLibrary, path: Path, fps: float) -> None:
    """The library's units as an annotation file a person can correct and feed back."""
    from .actions.annotations import write_annotations
    from .actions.segment import annotations_from_proposals

    # synthesised units have no BVH take to annotate
    clips = {name: c for name, c in library.clips.items() if name not in library.synthesized}
    units = [u for u in library.units if u.name not in library.synthesized]
    files = {name: c.source for name, c in clips.items()}
    src = {name: float(c.meta.get("source_fps", fps)) for name, c in clips.items()}
    write_annotations(annotations_from_proposals(files, units, fps=fps, source_fps=src), path)


def library_info(library: MotionLibrary) -> dict[str, Any]:
    """A JSON-ready summary: clips, frames, units by label, standard poses, graph edges."""
    import networkx as nx

    g = library.graph()
    made = {library.unit(k).clip for k in library.synthesized}
    return {
        "kind": "library",
        "name": library.name,
        "fps": library.fps,
        # the source takes; synthesised units' clips are listed under "synthesized"
        "clips": [
            {"name": c.name, "frames": c.num_frames, "joints": c.skeleton.num_joints, "source": c.source}
            for c in library.clips.values() if c.name not in made
        ],
        "frames": int(sum(c.num_frames for c in library.clips.values() if c.name not in made)),
        "units": len(library.units),
        "units_by_label": {k: len(v) for k, v in library.units_by_label().items()},
        "standard_poses": [
            {"name": p.name, "boundary_frames": len(p.members)} for p in library.poses.values()
        ],
        "graph": {
            "nodes": g.number_of_nodes(),
            "edges": [
                {"from": a, "to": b, "unit": k, "label": d["label"]} for a, b, k, d in g.edges(keys=True, data=True)
            ],
            "strongly_connected_components": [sorted(c) for c in nx.strongly_connected_components(g)],
        },
        # only when there are any: a library without synthesised units reads as before
        **({"synthesized": [{"unit": k, "from": v, "frames": library.unit(k).num_frames}
                             for k, v in library.synthesized.items()]}
           if library.synthesized else {}),
    }


def _library_findings(library: MotionLibrary) -> list[dict[str, str]]:
    """Why the library cannot compose (actions.diagnose), JSON-ready."""
    from .actions.diagnose import library_findings

    return [{"severity": f.severity, "code": f.code, "message": f.message} for f in library_findings(library)]


def info(path: str | Path) -> dict[str, Any]:
    """What a library stage (with its patches and connectivity) or a composed scene stage holds."""
    from .usd.library_io import read_library
    from .usd.names import CHARACTERS
    from .usd.stage import open_stage

    path = Path(path)
    stage = open_stage(path)
    if stage.GetPrimAtPath(CHARACTERS):
        return {**scene_info(stage, path), "hits": _hits_info(stage)}
    library = read_library(path)
    data = library_info(library)
    findings = _library_findings(library)
    if findings:
        data["warnings"] = findings
    data["patches"] = _patches_info(path)
    data["hits"] = _hits_info(stage) if data["patches"] else None
    data["connectivity"] = _connectivity_info(path)
    return data


def _hits_info(stage) -> dict[str, Any] | None:
    """Hit reactions and the share whose blow lands within HIT_REACH of the struck bones (None: no hits)."""
    from .patches.strikes import HIT_REACH
    from .usd.names import CHARACTERS
    from .usd.strikes import landing_share, patch_strikes, scene_strikes

    strikes = scene_strikes(stage) if stage.GetPrimAtPath(CHARACTERS) else patch_strikes(stage)
    if not strikes:
        return None
    worst = max(strikes, key=lambda s: s.distance)
    return {"count": len(strikes), "landing": sum(s.lands for s in strikes), "share": landing_share(strikes),
            "within_m": HIT_REACH, "worst": {"where": worst.where, "attack": worst.attack,
                                                 "reaction": worst.reaction, "distance_m": worst.distance}}


def _patches_info(path: Path) -> dict[str, Any] | None:
    from .usd.patches_io import read_patches

    found = read_patches(path)
    if not found:
        return None
    by_pattern: dict[str, int] = {}
    by_characters: dict[int, int] = {}
    for p in found:
        by_pattern[p.pattern] = by_pattern.get(p.pattern, 0) + 1
        by_characters[p.characters] = by_characters.get(p.characters, 0) + 1
    return {"count": len(found), "by_pattern": by_pattern, "by_characters": dict(sorted(by_characters.items()))}


def _connectivity_info(path: Path) -> dict[str, Any] | None:
    from pxr import Usd

    from .connect import analyze
    from .usd.connectivity_io import read_connectivity
    from .usd.names import CONNECTIVITY

    stage = Usd.Stage.Open(str(path))
    if not stage.GetPrimAtPath(CONNECTIVITY):
        return None
    return analyze(read_connectivity(path))


def _skating_info(stage) -> dict[str, Any] | None:
    """Foot skating of the scene against its library's own clips (usd.scene_quality; None without a library)."""
    from .usd.scene_quality import scene_skating

    m = scene_skating(stage)
    return None if m is None else {"scene": m.scene_share, "library": m.library_share, "ratio": m.ratio,
                                   "scene_frames": list(m.scene), "library_frames": list(m.library)}


def scene_info(stage, path: Path) -> dict[str, Any]:
    """Characters, frame range, events by join kind, patch and character count, the share of character-time in events, distinct
    opponents per character, arrivals, departures and eliminations."""
    from .usd.scene_io import read_scene_timeline

    scene = read_scene_timeline(path)
    by_join: dict[str, int] = {}
    by_patch: dict[str, int] = {}
    by_chars: dict[int, int] = {}
    for e in scene.events:
        by_join[e.join] = by_join.get(e.join, 0) + 1
        by_patch[e.patch] = by_patch.get(e.patch, 0) + 1
        by_chars[len(e.characters)] = by_chars.get(len(e.characters), 0) + 1
    return {
        "kind": "scene", "file": str(path), "fps": scene.fps,
        "start": stage.GetStartTimeCode(), "end": stage.GetEndTimeCode(), "frames": scene.frames,
        "characters": len(scene.characters), "events": len(scene.events),
        "events_by_join": by_join, "events_by_characters": dict(sorted(by_chars.items())),
        "patches_used": len(by_patch),
        "events_by_patch": dict(sorted(by_patch.items(), key=lambda kv: (-kv[1], kv[0]))),
        "interaction_share": scene.interaction_share(),
        "skating": _skating_info(stage),
        **_crowd_info(scene),
        "layers": [lay.identifier for lay in stage.GetLayerStack(includeSessionLayers=False)],
    }


def _crowd_info(scene) -> dict[str, Any]:
    """Distinct opponents per character, arrivals, departures and eliminations (times in seconds)."""
    opponents = {name: len(v) for name, v in scene.opponents().items()}
    fought = [n for n in opponents.values() if n]
    moves = scene.comings_and_goings()

    def seconds(frame: int | None) -> float | None:
        return None if frame is None else round(frame / scene.fps, 4)

    return {
        "opponents_per_character": opponents,
        "distinct_opponents_mean": sum(fought) / max(len(fought), 1),
        "arrivals": {n: seconds(f) for n, f in moves["arrivals"].items()},
        "departures": {n: seconds(f) for n, f in moves["departures"].items()},
        "eliminations": {n: {"down": seconds(v["down"]), "removed": seconds(v["removed"])}
                         for n, v in moves["eliminations"].items()},
    }


def check(path: str | Path) -> list:
    """USD's validators plus the project's invariants; returns the issues found (``Issue``: severity,
    validator, message, site; ``is_error``)."""
    from .usd.validate import check_stage

    return check_stage(Path(path))


def format_issues(issues: Sequence) -> str:
    """The issues :func:`check` found, one per line, with a summary line (``no issues`` when empty)."""
    from .usd.validate import format_issues as _format

    return _format(list(issues))


def build_patches(
    library_path: str | Path,
    patterns: str | Path | Sequence[str | Path],
    *,
    top_k: int | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
    say: Callable[[str], None] | None = None,
) -> list:
    """Find the best patches for every pattern and write the library's patches layer.

    The patterns file (or files: their patterns together) is fully validated
    against the library's labels before any search starts; on any error the library is left untouched. ``say``
    gets one line per pattern that gave fewer patches than asked, and why.
    """
    from .patches import generate_patches
    from .patches.patterns import read_pattern_files
    from .patches.strikes import pattern_shortfalls
    from .usd.library_io import read_library
    from .usd.patches_io import write_patches

    library_path = Path(library_path)
    library = read_library(library_path)
    pats = read_pattern_files(patterns, set(library.labels()))
    found = generate_patches(library, pats, top_k=top_k, workers=workers, scheduler=scheduler, progress=progress)
    if say is not None:
        for line in pattern_shortfalls(pats, found, top_k):
            say(line)
    if not found:
        raise UsdInteractError("no pattern produced a patch (all candidates broke a hard constraint)",
                               where=patterns if isinstance(patterns, (str, Path)) else None)
    write_patches(library_path, library, found)
    return found


def connect(
    library_path: str | Path,
    *,
    r_tolerance: float = 0.15,
    angle_tolerance: float = 15.0,
    progress: bool = True,
) -> dict[str, Any]:
    """Build the connectivity table of a library's patches and write (only) its connectivity layer.

    ``r_tolerance`` (m) and ``angle_tolerance`` (degrees) bound how far two
    characters' relative configuration may differ and still MATCH. Returns the
    table's analysis (entries by kind and case, dead ends, largest SCC).
    """
    from .connect import analyze, build_connectivity
    from .usd.connectivity_io import write_connectivity
    from .usd.library_io import read_library
    from .usd.patches_io import read_patches

    if not (math.isfinite(r_tolerance) and math.isfinite(angle_tolerance)) or r_tolerance < 0 or angle_tolerance < 0:
        raise UsdInteractError(f"--r-tolerance {r_tolerance:g} / --angle-tolerance {angle_tolerance:g}: tolerances "
                               "must be finite and not negative")
    library_path = Path(library_path)
    library = read_library(library_path)
    patches = read_patches(library_path)
    if not patches:
        raise UsdInteractError("library has no interaction patches (run `usdinteract patches build`)",
                               where=library_path)
    table = build_connectivity(library, patches, r_tolerance=r_tolerance, angle_tolerance_deg=angle_tolerance,
                               progress=progress)
    write_connectivity(library_path, table)
    return analyze(table)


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


def require_library_valid(path: str | Path) -> None:
    """The cheap structural checks of ``check`` (layer metadata, schema types, action graph and units):
    a one-line error naming the first problem and how many there are."""
    from .usd.library_io import open_library_stage
    from .usd.validate import layer_metadata_errors, library_errors, schema_type_errors

    stage = open_library_stage(path)
    errors = [e for fn in (layer_metadata_errors, schema_type_errors, library_errors) for e in fn(stage)]
    if errors:
        more = f" (and {len(errors) - 1} more; run `usdinteract check`)" if len(errors) > 1 else ""
        sites = [s for s in errors[0].GetSites()]
        prim = str(sites[0].GetPrim().GetPath()) if sites and sites[0].IsPrim() else None
        raise UsdInteractError(f"the library fails its checks: {errors[0].GetMessage()}{more}", where=path, prim=prim)


SCENE_BYTES_PER_CHARACTER_SECOND = 750.0  # memory of a composed Scene held whole by the composing process


@dataclass
class ComposeResult:
    """What :func:`compose` made: the scene (characters, events, composer stats) and the writer's report."""

    scene: Any
    report: Any
    retarget: Any = None  # a RetargetResult when characters were given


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
    knows each one's body beforehand (torso collisions, patch distances;
    in a tiled scene too, each tile its own characters').

    ``plant_feet`` (default) keeps the feet planted in the source fixed through
    junction blends and placement changes; False writes smaller clip files
    whose feet skate more (``write_scene(plant_feet=)``).
    """
    from .atomic import refuse_overwrite, stage_files
    from .compose.composer import default_arena
    from .compose.scoring import DEFAULT_WEIGHTS
    from .compose.tiles import DEFAULT_TILE, check_tile, compose_tiles, interaction_width, plan_tiles
    from .errors import require_memory
    from .executors import check_workers, dask_client
    from .patches.tracks import library_tracks
    from .usd.connectivity_io import read_current_connectivity
    from .usd.library_io import read_library
    from .usd.patches_io import read_patches
    from .usd.scene_io import LAYER_KINDS as SCENE_LAYERS
    from .usd.scene_io import scene_layer_path, tile_layer_paths, write_scene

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
    scene = compose_tiles(library, found, table, grid, seconds=seconds, seed=seed, tracks=tracks,
                          workers=n_workers, scheduler=scheduler, progress=progress,
                          weights=tuple(weights) if weights is not None else DEFAULT_WEIGHTS, prefer=prefer or None,
                          hero=hero, arrivals=arrivals, departures=departures, switching=switching,
                          eliminate=eliminate, remove_after=remove_after, density=density,
                          **({"body_scale": cast[2]} if cast is not None else {}))
    report = write_scene(scene, library, output, reuse=reuse, library_path=library_path, instanceable=instanceable,
                         workers=n_workers, scheduler=scheduler, plant_feet=plant_feet)
    if not assets:
        return ComposeResult(scene, report)
    from .usd.retarget_io import retarget_layers, scene_sources
    from .usd.scene_io import layer_files

    keep = {*retarget_layers(output).values(), scene_layer_path(output, "events")}
    stale = tuple(p for p in layer_files(output) if p not in keep)
    done = _retarget_sources(scene_sources(scene, library, output), assets, output, seed, hr, True, stale,
                             cast=cast, shifts=scene.meta.get("body_shifts"))
    return ComposeResult(scene, report, done)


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


def export_patch(library_path: str | Path, name: str, output: str | Path) -> Path:
    """A standalone two-character stage of one patch, playable in any USD tool."""
    from .atomic import refuse_overwrite, stage_files
    from .usd.patches_io import export_patch as _export

    refuse_overwrite([*stage_files(library_path), *library_outputs(library_path)], [output])
    return _export(Path(library_path), name, Path(output))


PREVIEW_FILES = r"(frame_\d+\.(png|exr)|preview\.gif|sheet\.png|library_\d+\.png|patches_\d+\.png)"
"""Names a preview writes in its output folder."""


def package(stage: str | Path, output: str | Path, *, folder: bool = False):
    """Package a stage (scene, library, exported patch) with every layer it needs, the library's included, into
    one ``.usdz`` (``output``) or, with ``folder=True``, a plain folder; opens from anywhere once the originals
    are gone. Returns a ``PackageReport`` (output, root inside it, files, bytes)."""
    from .usd.package import package_stage

    return package_stage(Path(stage), Path(output), folder=folder)


def preview(
    path: str | Path,
    output: str | Path,
    *,
    frames: tuple[int, int] | None = None,
    size: tuple[int, int] = (1280, 720),
    gif: bool = False,
    sheet: bool = False,
    camera: str = "auto",
    fmt: str = "png",
    library_sheets: bool = False,
    workers: int | None = None,
    progress: bool = True,
) -> list[Path]:
    """Preview frames (and optionally a GIF and a contact sheet) of any UsdSkel stage.

    With ``library_sheets`` (a library stage), instead: ``library_NN.png``, every
    action unit at its key frame, and, when the library has a patches layer,
    ``patches_NN.png``, every interaction patch at its key frame (its first
    strike's impact), both actors in their own colours. ``workers`` processes
    render a long shot (default: all CPUs for 48 frames or more).
    """
    import re

    from . import preview as pv
    from .atomic import refuse_overwrite, stage_files
    from .errors import require_memory

    output = Path(output)
    inputs = stage_files(path) if Path(path).is_file() else []
    refuse_overwrite(inputs, [output])
    clash = [p for p in inputs if p.parent == output.resolve() and re.fullmatch(PREVIEW_FILES, p.name)]
    refuse_overwrite(clash, [output / p.name for p in clash])
    w, h = size
    # float32 RGBA frame, its depth and coverage buffers, and the encoded copy, per rendering process
    require_memory(float(w) * h * 4 * 4 * 3 * max(1, workers or 1), f"--size {w}x{h}")
    if library_sheets:
        return pv.library_sheets(Path(path), output, progress=progress)
    res = pv.render_preview(Path(path), output, frames=frames, size=size, gif=gif, sheet=sheet, camera=camera,
                            fmt=fmt, workers=workers, progress=progress)
    return [*res.frames, *([res.gif] if res.gif else []), *([res.sheet] if res.sheet else [])]


def _examples_dir() -> Path:
    """The example inputs (``builtin/patterns.toml``): installed, the ``usdinteract.examples`` package data
    (mapped from the top-level ``examples/``); in a source tree, ``examples/`` itself."""
    try:
        from . import examples  # type: ignore[attr-defined]

        return Path(examples.__file__).parent
    except ImportError:
        return Path(__file__).resolve().parents[1] / "examples"


EXAMPLES = _examples_dir()


def demo(output: str | Path = "demo_out", *, characters: int = 50, seconds: float = 20.0, seed: int = 0,
         echo=print) -> dict[str, Any]:
    """The whole pipeline on the built-in library, writing stages and previews under ``output``.

    library build -> info -> check -> patches build (examples/builtin/patterns.toml and
    group_patterns.toml) -> connect ->
    compose (``characters`` x ``seconds``) -> check -> preview (library sheets, scene GIF and sheet).
    """
    import json

    def _check(path: Path) -> None:
        echo(f"== check {path}")
        issues = check(path)
        errors = [i for i in issues if i.is_error]
        if issues:
            echo(format_issues(issues))
        echo(f"{len(errors)} errors")
        if errors:
            raise UsdInteractError(f"the demo stage failed validation with {len(errors)} errors", where=path)

    out = Path(output)
    out.mkdir(parents=True, exist_ok=True)
    lib_path = out / "library" / "LIB.usda"
    echo(f"== library build --builtin -o {lib_path}")
    build_library(lib_path, builtin=True)
    data = info(lib_path)
    (out / "library_info.json").write_text(json.dumps(data, indent=2))
    echo(f"{data['units']} units, {len(data['standard_poses'])} standard poses, "
         f"{len(data['graph']['edges'])} graph edges; labels: {', '.join(data['units_by_label'])}")
    summary: dict[str, Any] = {"library": str(lib_path), "info": data}
    _check(lib_path)

    # two-character patterns and those of three and four (two on one, two against two)
    patterns = [EXAMPLES / "builtin" / "patterns.toml", EXAMPLES / "builtin" / "group_patterns.toml"]
    echo(f"== patches build {lib_path} " + " ".join(f"--patterns {p}" for p in patterns))
    found = build_patches(lib_path, patterns)
    by_chars = {k: sum(p.characters == k for p in found) for k in sorted({p.characters for p in found})}
    echo(f"{len(found)} patches from {len({p.pattern for p in found})} patterns; by characters: "
         + ", ".join(f"{n} of {k}" for k, n in by_chars.items()))

    echo(f"== connect {lib_path}")
    con = connect(lib_path)
    echo(f"{con['entries']} entries ({', '.join(f'{k} {n}' for k, n in con['by_kind'].items())}); "
         f"{len(con['dead_ends'])} dead ends; largest strongly connected component {con['largest_scc_size']}"
         f" of {con['patches']}")
    _check(lib_path)

    scene_path = out / "scene" / "SCENE.usda"
    echo(f"== compose {lib_path} -o {scene_path} --characters {characters} --seconds {seconds:g} --seed {seed}")
    res = compose(lib_path, scene_path, characters=characters, seconds=seconds, seed=seed)
    sdata = info(scene_path)
    (out / "scene_info.json").write_text(json.dumps(sdata, indent=2))
    echo(f"{sdata['characters']} characters, {sdata['events']} events, "
         f"{100 * sdata['interaction_share']:.1f} % of character-time in interactions; "
         f"{res.report.size_summary()}")
    summary["scene"] = str(scene_path)
    _check(scene_path)

    echo(f"== preview {lib_path} --library-sheets")
    sheets = preview(lib_path, out / "preview" / "library", library_sheets=True)
    echo(f"== preview {scene_path} --gif --sheet --size 640x360")
    shots = preview(scene_path, out / "preview" / "scene", size=(640, 360), gif=True, sheet=True)
    written = [*sheets, *[p for p in shots if p.suffix in (".gif",) or "sheet" in p.name]]
    for p in written:
        echo(f"wrote {p}")
    summary["previews"] = [str(p) for p in written]
    return summary


# --- retargeting onto character assets ------------------------------------------------------
@dataclass
class RetargetResult:
    """What :func:`retarget` (or ``compose(character=...)``) made: the writer's report, the per-character
    retarget (motions, strike contacts, sizes) and the characters' asset and height choices."""

    report: Any
    retargeted: Any
    assignment: Any
    heights: Any


def parse_height_range(value: str | Sequence[float] | None) -> tuple[float, float] | None:
    """``"0.92,1.08"`` or (0.92, 1.08) -> a checked (low, high) height factor range; None stays None."""
    if value is None:
        return None
    try:
        parts = [float(v) for v in (value.split(",") if isinstance(value, str) else value)]
    except (TypeError, ValueError):
        raise UsdInteractError(f"--height-range needs two numbers LOW,HIGH, got {value!r}") from None
    if len(parts) != 2 or not all(math.isfinite(v) for v in parts) or not 0.0 < parts[0] <= parts[1] <= 10.0:
        raise UsdInteractError(f"--height-range needs two numbers 0 < LOW <= HIGH (e.g. 0.92,1.08), got {value!r}")
    return parts[0], parts[1]


def _read_assets(character: Sequence[str] | str, roles: str | Path | None):
    from .usd.character_assets import read_characters

    specs = [character] if isinstance(character, str) else list(character)
    if not specs:
        raise UsdInteractError("--character: give at least one ASSET.usd[:/Prim][=WEIGHT]")
    return read_characters(specs, roles)


def _cast(library, assets, characters: int, seed: int, height_range):
    """(assignment, heights, BodyScales) of the composer's ``characters`` (by scene index) for ``assets``."""
    from .compose.spatial import BodyScales
    from .retarget import character_heights, character_sizes, choose_assets

    assignment = choose_assets(characters, seed, [a.weight for a in assets])
    heights = character_heights(characters, seed, height_range)
    source = next(iter(library.clips.values())).skeleton
    size, legs, torso = character_sizes(source, [a.skeleton for a in assets], assignment, heights)
    return assignment, heights, BodyScales.of(size, legs, torso)


def _retarget_sources(sources, assets, output: Path, seed: int, height_range, strikes: bool,
                      remove_stale: tuple[Path, ...] = (), cast=None, shifts=None) -> RetargetResult:
    from .retarget import character_heights, character_index, choose_assets
    from .retarget.scene import retarget_scene
    from .usd.retarget_io import write_retargeted_scene

    n = len(sources.characters)
    assignment = choose_assets(n, seed, [a.weight for a in assets])
    heights = character_heights(n, seed, height_range)
    index = [character_index(c.name) for c in sources.characters] if cast is not None else []
    if cast is not None and all(i is not None and i < len(cast[0]) for i in index):
        # composed with the assets: each character wears what the composer sized it for
        assignment, heights = cast[0][index], cast[1][index]
    try:
        done = retarget_scene(sources.characters, [a.skeleton for a in assets], assignment, heights, sources.fps,
                              sources.attack_units, sources.events, strikes=strikes, shifts=shifts)
    except UsdInteractError as err:
        raise UsdInteractError(err.message, where=sources.path) from None
    report = write_retargeted_scene(output, sources, assets, assignment, done, remove_stale=remove_stale)
    return RetargetResult(report, done, assignment, heights)


def retarget(
    scene: str | Path,
    output: str | Path,
    *,
    character: Sequence[str] | str,
    roles: str | Path | None = None,
    height_range: str | Sequence[float] | None = None,
    seed: int | None = None,
    strikes: bool = True,
) -> RetargetResult:
    """Rebind a composed scene's characters to character assets, in new layers at ``output``.

    ``character``: ``ASSET.usd[:/Prim][=WEIGHT]`` specs (weights share the
    crowd out), ``roles`` a role map for the assets' joints, ``height_range``
    (low, high) a uniform height factor per character, deterministic from
    ``seed`` (default the scene's). The original scene is left untouched: the
    new root sublayers its events layer by relative path and references the
    assets. ``strikes`` drives attacks onto the retargeted opponents (IK).
    """
    from .atomic import refuse_overwrite, stage_files
    from .usd.retarget_io import read_scene_sources, retarget_layers

    scene, output = Path(scene), Path(output)
    if output.suffix != ".usda":
        raise UsdInteractError("the scene root layer must be a .usda file", where=output)
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**31):
        raise UsdInteractError(f"--seed must be an integer in 0..{2**31 - 1}, got {seed!r}")
    hr = parse_height_range(height_range)
    if not scene.is_file():
        raise UsdInteractError("no such scene", where=scene)
    assets = _read_assets(character, roles)
    inputs = [*stage_files(scene), *(f for a in assets for f in stage_files(a.file))]
    refuse_overwrite(inputs, retarget_layers(output).values())
    sources = read_scene_sources(scene)
    return _retarget_sources(sources, assets, output, sources.seed or 0 if seed is None else seed, hr, strikes)
