"""Library verbs: ``library build`` (BVH / UsdSkel mocap or the built-in fighter into a library stage) and the checks compose needs of a library."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..actions.library import MotionLibrary
from ..errors import UsdInteractError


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
    from ..actions import build
    from ..atomic import refuse_overwrite
    from ..usd.library_io import write_library

    output = Path(output)
    if output.suffix not in (".usda", ".usd", ".usdc"):
        raise UsdInteractError("the library root must be a .usda/.usd file", where=output)
    annotated: list[Path] = []
    if annotations is not None and not builtin:
        from ..actions.annotations import read_annotations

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
    from ..usd.library_io import LAYER_KINDS, layer_path

    root = Path(root)
    return [root, *(layer_path(root, k) for k in LAYER_KINDS), root.with_name(f"{root.stem}_patches_anim.usdc")]


def _write_proposal(library: MotionLibrary, path: Path, fps: float) -> None:
    """The library's units as an annotation file a person can correct and feed back."""
    from ..actions.annotations import write_annotations
    from ..actions.segment import annotations_from_proposals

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
    from ..actions.diagnose import library_findings

    return [{"severity": f.severity, "code": f.code, "message": f.message} for f in library_findings(library)]


def require_library_valid(path: str | Path) -> None:
    """The cheap structural checks of ``check`` (layer metadata, schema types, action graph and units):
    a one-line error naming the first problem and how many there are."""
    from ..usd.library_io import open_library_stage
    from ..usd.validate import layer_metadata_errors, library_errors, schema_type_errors

    stage = open_library_stage(path)
    errors = [e for fn in (layer_metadata_errors, schema_type_errors, library_errors) for e in fn(stage)]
    if errors:
        more = f" (and {len(errors) - 1} more; run `usdinteract check`)" if len(errors) > 1 else ""
        sites = [s for s in errors[0].GetSites()]
        prim = str(sites[0].GetPrim().GetPath()) if sites and sites[0].IsPrim() else None
        raise UsdInteractError(f"the library fails its checks: {errors[0].GetMessage()}{more}", where=path, prim=prim)
