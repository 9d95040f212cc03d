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
            [Path(p) for p in bvh], annotations=annotations, auto=auto, fps=fps, units=units,
            write_annotations=write_annotations, progress=progress,
        )
    output.parent.mkdir(parents=True, exist_ok=True)
    write_library(library, output)
    return library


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
