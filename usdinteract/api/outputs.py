"""``preview`` and ``package``: pictures of a stage, and a stage gathered into one folder or archive."""

from __future__ import annotations

import re
from pathlib import Path

PREVIEW_FILES = r"(frame_\d+\.(png|exr)|preview\.gif|sheet\.png|library_\d+\.png|patches_\d+\.png)"
"""Names a preview writes in its output folder."""


def package(stage: str | Path, output: str | Path, *, folder: bool = False):
    """Package a stage (scene, library, exported patch) with every layer it needs, the library's included, into
    one ``.usdz`` (``output``) or, with ``folder=True``, a plain folder; opens from anywhere once the originals
    are gone. Returns a ``PackageReport`` (output, root inside it, files, bytes)."""
    from ..usd.package import package_stage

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

    from .. import preview as pv
    from ..atomic import refuse_overwrite, stage_files
    from ..errors import require_memory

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
