"""``patches build``, ``patches export`` and ``connect``: interaction patches and their connectivity table."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from ..errors import UsdInteractError
from .library import library_outputs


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
    from ..patches import generate_patches
    from ..patches.patterns import read_pattern_files
    from ..patches.strikes import pattern_shortfalls
    from ..usd.library_io import read_library
    from ..usd.patches_io import write_patches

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
    from ..connect import analyze, build_connectivity
    from ..usd.connectivity_io import write_connectivity
    from ..usd.library_io import read_library
    from ..usd.patches_io import read_patches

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


def export_patch(library_path: str | Path, name: str, output: str | Path) -> Path:
    """A standalone two-character stage of one patch, playable in any USD tool."""
    from ..atomic import refuse_overwrite, stage_files
    from ..usd.patches_io import export_patch as _export

    refuse_overwrite([*stage_files(library_path), *library_outputs(library_path)], [output])
    return _export(Path(library_path), name, Path(output))
