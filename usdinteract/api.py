"""The Python API: the same verbs as the CLI (``library build``, ``info``, ``check``, ``patches build/export``,
``connect``, ``compose``, ``preview``, ``demo``)."""

from __future__ import annotations

from collections.abc import Sequence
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
    fps: float = 30.0,
    units: str | float = "auto",
    write_annotations: str | Path | None = None,
    progress: bool = True,
    roles: str | Path | None = None,
) -> MotionLibrary:
    """Build a motion library stage at ``output`` from BVH files or the built-in fighter.

    Exactly one source: ``builtin=True``, or BVH files segmented by an
    ``annotations`` file or by the automatic segmenter (``auto=True``; its
    proposal can be written to ``write_annotations`` for a person to correct).
    ``roles``: a TOML role map (``role = "joint name"``) overriding the joint
    roles inferred from names and topology.
    """
    from .actions import build
    from .usd.library_io import write_library

    output = Path(output)
    if output.suffix not in (".usda", ".usd", ".usdc"):
        raise UsdInteractError("the library root must be a .usda/.usd file", where=output)
    if builtin:
        if bvh or annotations or auto or roles:
            raise UsdInteractError("--builtin takes no --bvh, --annotations, --auto or --roles")
        library = build.library_from_builtin(fps=fps)
    else:
        if not bvh and annotations is None:
            raise UsdInteractError("give --builtin, or --bvh files and/or --annotations")
        if annotations is None and not auto:
            raise UsdInteractError("BVH input needs --annotations FILE or --auto to cut it into action units")
        library = build.library_from_bvh(
            [Path(p) for p in bvh], annotations=annotations, auto=auto, fps=fps, units=units, progress=progress,
            roles=roles,
        )
        if write_annotations is not None:
            _write_proposal(library, Path(write_annotations), fps)
    output.parent.mkdir(parents=True, exist_ok=True)
    write_library(library, output)
    return library


def _write_proposal(library: MotionLibrary, path: Path, fps: float) -> None:
    """The library's units as an annotation file a person can correct and feed back."""
    from .actions.annotations import write_annotations
    from .actions.segment import annotations_from_proposals

    files = {name: c.source for name, c in library.clips.items()}
    src = {name: float(c.meta.get("source_fps", fps)) for name, c in library.clips.items()}
    write_annotations(annotations_from_proposals(files, library.units, fps=fps, source_fps=src), path)


def library_info(library: MotionLibrary) -> dict[str, Any]:
    """A JSON-ready summary: clips, frames, units by label, standard poses, graph edges."""
    import networkx as nx

    g = library.graph()
    return {
        "kind": "library",
        "name": library.name,
        "fps": library.fps,
        "clips": [
            {"name": c.name, "frames": c.num_frames, "joints": c.skeleton.num_joints, "source": c.source}
            for c in library.clips.values()
        ],
        "frames": int(sum(c.num_frames for c in library.clips.values())),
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
    }


def info(path: str | Path) -> dict[str, Any]:
    """What a library stage (with its patches and connectivity) or a composed scene stage holds."""
    from pxr import Usd

    from .usd.library_io import read_library
    from .usd.names import CHARACTERS

    path = Path(path)
    stage = Usd.Stage.Open(str(path))
    if stage is not None and stage.GetPrimAtPath(CHARACTERS):
        return scene_info(stage, path)
    data = library_info(read_library(path))
    data["patches"] = _patches_info(path)
    data["connectivity"] = _connectivity_info(path)
    return data


def _patches_info(path: Path) -> dict[str, Any] | None:
    from .usd.patches_io import read_patches

    found = read_patches(path)
    if not found:
        return None
    by_pattern: dict[str, int] = {}
    for p in found:
        by_pattern[p.pattern] = by_pattern.get(p.pattern, 0) + 1
    return {"count": len(found), "by_pattern": by_pattern}


def _connectivity_info(path: Path) -> dict[str, Any] | None:
    from pxr import Usd

    from .connect import analyze
    from .usd.connectivity_io import read_connectivity
    from .usd.names import CONNECTIVITY

    stage = Usd.Stage.Open(str(path))
    if not stage.GetPrimAtPath(CONNECTIVITY):
        return None
    return analyze(read_connectivity(path))


def scene_info(stage, path: Path) -> dict[str, Any]:
    """Characters, frame range, events by join kind and patch, and the share of character-time in events."""
    from .usd.scene_io import read_scene_timeline

    scene = read_scene_timeline(path)
    by_join: dict[str, int] = {}
    by_patch: dict[str, int] = {}
    for e in scene.events:
        by_join[e.join] = by_join.get(e.join, 0) + 1
        by_patch[e.patch] = by_patch.get(e.patch, 0) + 1
    return {
        "kind": "scene", "file": str(path), "fps": scene.fps,
        "start": stage.GetStartTimeCode(), "end": stage.GetEndTimeCode(), "frames": scene.frames,
        "characters": len(scene.characters), "events": len(scene.events),
        "events_by_join": by_join, "patches_used": len(by_patch),
        "events_by_patch": dict(sorted(by_patch.items(), key=lambda kv: (-kv[1], kv[0]))),
        "interaction_share": scene.interaction_share(),
        "layers": [lay.identifier for lay in stage.GetLayerStack(includeSessionLayers=False)],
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
    patterns: str | Path,
    *,
    top_k: int | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
) -> list:
    """Find the best patches for every pattern and write the library's patches layer.

    The patterns file is fully validated against the library's labels before
    any search starts; on any error the library is left untouched.
    """
    from .patches import generate_patches, read_patterns
    from .usd.library_io import read_library
    from .usd.patches_io import write_patches

    library_path = Path(library_path)
    library = read_library(library_path)
    pats = read_patterns(patterns, set(library.labels()))
    found = generate_patches(library, pats, top_k=top_k, workers=workers, scheduler=scheduler, progress=progress)
    if not found:
        raise UsdInteractError("no pattern produced a patch (all candidates broke a hard constraint)", where=patterns)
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

    if r_tolerance < 0 or angle_tolerance < 0:
        raise UsdInteractError("tolerances must not be negative", where=library_path)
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


@dataclass
class ComposeResult:
    """What :func:`compose` made: the scene (characters, events, composer stats) and the writer's report."""

    scene: Any
    report: Any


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
):
    """Compose a scene from a library's patches and connectivity table and write it as a layered stage.

    ``prefer`` is {action: weight}, a [(time_s, {action: weight})] schedule,
    or CLI-style strings ("high_kick=2", "10:jab=1"). ``instanceable`` marks
    the characters instanceable: a smaller, faster stage in Hydra viewers,
    but Blender (and other tools that drop per-instance skeleton bindings)
    shows one static figure; by default every character is its own SkelRoot
    that every UsdSkel consumer plays. Returns the scene and the writer's
    report (layers, sizes reused against baked).
    """
    from .compose.composer import Composer, default_arena
    from .compose.scoring import DEFAULT_WEIGHTS
    from .usd.connectivity_io import read_connectivity
    from .usd.library_io import read_library
    from .usd.patches_io import read_patches
    from .usd.scene_io import write_scene

    library_path, output = Path(library_path), Path(output)
    if output.suffix != ".usda":
        raise UsdInteractError("the scene root layer must be a .usda file", where=output)
    if characters < 2:
        raise UsdInteractError(f"a scene needs at least 2 characters, got {characters}")
    if seconds <= 0:
        raise UsdInteractError(f"--seconds must be positive, got {seconds}")
    library = read_library(library_path)
    found = read_patches(library_path)
    if not found:
        raise UsdInteractError("library has no interaction patches (run `usdinteract patches build`)",
                               where=library_path)
    table = read_connectivity(library_path)
    if prefer and not isinstance(prefer, dict) and all(isinstance(p, str) for p in prefer):
        prefer = parse_preferences(list(prefer), library.labels())
    arena = tuple(float(v) for v in arena) if arena is not None else default_arena(characters)
    if len(arena) != 2 or min(arena) <= 0:
        raise UsdInteractError(f"--arena needs two positive sizes W,D in metres, got {arena}")
    comp = Composer(library, found, table, characters=characters, seconds=seconds, arena=arena, seed=seed,
                    weights=tuple(weights) if weights is not None else DEFAULT_WEIGHTS, prefer=prefer or None,
                    hero=hero)
    scene = comp.run(progress=progress)
    report = write_scene(scene, library, output, reuse=reuse, library_path=library_path, instanceable=instanceable)
    return ComposeResult(scene, report)


def export_patch(library_path: str | Path, name: str, output: str | Path) -> Path:
    """A standalone two-character stage of one patch, playable in any USD tool."""
    from .usd.patches_io import export_patch as _export

    return _export(Path(library_path), name, Path(output))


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
    from . import preview as pv

    output = Path(output)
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

    library build -> info -> check -> patches build (examples/builtin/patterns.toml) -> connect ->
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

    patterns = EXAMPLES / "builtin" / "patterns.toml"
    echo(f"== patches build {lib_path} --patterns {patterns}")
    found = build_patches(lib_path, patterns)
    echo(f"{len(found)} patches from {len({p.pattern for p in found})} patterns")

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
