"""The Python API: the same verbs as the CLI (``library build``, ``info``, ``check``, ``preview``, ``demo``)."""

from __future__ import annotations

from collections.abc import Sequence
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
) -> MotionLibrary:
    """Build a motion library stage at ``output`` from BVH files or the built-in fighter.

    Exactly one source: ``builtin=True``, or BVH files segmented by an
    ``annotations`` file or by the automatic segmenter (``auto=True``; its
    proposal can be written to ``write_annotations`` for a person to correct).
    """
    from .actions import build
    from .usd.library_io import write_library

    output = Path(output)
    if output.suffix not in (".usda", ".usd", ".usdc"):
        raise UsdInteractError("the library root must be a .usda/.usd file", where=output)
    if builtin:
        if bvh or annotations or auto:
            raise UsdInteractError("--builtin takes no --bvh, --annotations or --auto")
        library = build.library_from_builtin(fps=fps)
    else:
        if not bvh and annotations is None:
            raise UsdInteractError("give --builtin, or --bvh files and/or --annotations")
        if annotations is None and not auto:
            raise UsdInteractError("BVH input needs --annotations FILE or --auto to cut it into action units")
        library = build.library_from_bvh(
            [Path(p) for p in bvh], annotations=annotations, auto=auto, fps=fps, units=units, progress=progress,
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
    """What a library (or, later, a scene) stage holds."""
    from .usd.library_io import read_library

    return library_info(read_library(Path(path)))


def check(path: str | Path) -> list:
    """USD's validators plus the project's invariants; returns the issues found."""
    from .usd.validate import check_stage

    return check_stage(Path(path))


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


def export_patch(library_path: str | Path, name: str, output: str | Path) -> Path:
    """A standalone two-character stage of one patch, playable in any USD tool."""
    from .usd.patches_io import export_patch as _export

    return _export(Path(library_path), name, Path(output))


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
    progress: bool = True,
) -> list[Path]:
    """Preview frames (and optionally a GIF and a contact sheet) of any UsdSkel stage."""
    from . import preview as pv

    output = Path(output)
    output.mkdir(parents=True, exist_ok=True)
    if library_sheets:
        return pv.library_sheets(Path(path), output, progress=progress)
    res = pv.render_preview(Path(path), output, frames=frames, size=size, gif=gif, sheet=sheet, camera=camera,
                            fmt=fmt, progress=progress)
    return [*res.frames, *([res.gif] if res.gif else []), *([res.sheet] if res.sheet else [])]


EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def demo(output: str | Path = "demo_out", *, echo=print) -> dict[str, Any]:
    """The whole pipeline on the built-in library, writing stages and previews under ``output``."""
    import json

    from .usd.validate import format_issues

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

    echo(f"== check {lib_path}")
    issues = check(lib_path)
    errors = [i for i in issues if i.is_error]
    if issues:
        echo(format_issues(issues))
    echo(f"{len(errors)} errors")
    if errors:
        raise UsdInteractError(f"the demo library failed validation with {len(errors)} errors", where=lib_path)

    echo(f"== preview {lib_path} --library-sheets")
    sheets = preview(lib_path, out / "preview", library_sheets=True)
    for p in sheets:
        echo(f"wrote {p}")
    summary["sheets"] = [str(p) for p in sheets]
    return summary
