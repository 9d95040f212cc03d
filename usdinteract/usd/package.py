"""Portable scenes: every layer a stage needs, the library's included, in one ``.usdz`` or one plain folder.

USD's own dependency tools do the work: ``UsdUtils.ComputeAllDependencies``
finds every layer and asset the stage reaches (sublayers, references, value
clips and their manifests, asset attributes), ``UsdUtils.ModifyAssetPaths``
re-points each layer's asset paths at the copies, and
``UsdUtils.CreateNewUsdzPackage`` zips the folder into a ``.usdz``.

The copies keep the files' layout relative to the stage's folder: the
stage's own folder becomes the package root, files outside it (a library
referenced as ``../lib/LIB.usda``) go to a subfolder named after their
nearest common folder (``lib/LIB.usda``), and every asset path becomes a
relative ``./`` path, so the package opens from anywhere once the original
folders are gone. Outputs are written beside the target and renamed into
place, so a failure leaves nothing behind.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from pxr import Sdf, UsdUtils

from ..errors import UsdInteractError


@dataclass
class PackageReport:
    """What :func:`package_stage` wrote: the output (a .usdz file or a folder), its root layer inside it, the
    source files packaged (source path -> path inside the package), and bytes of the output and of the sources."""

    output: Path
    root: str
    files: dict[Path, str] = field(default_factory=dict)
    bytes: int = 0
    source_bytes: int = 0


def _authored_asset_paths(layer: Sdf.Layer) -> list[str]:
    """Every asset path authored in ``layer`` (composition arcs, clips, asset attributes), as written."""
    seen: list[str] = []
    copy = Sdf.Layer.CreateAnonymous(Path(layer.realPath or layer.identifier).suffix or ".usda")
    copy.TransferContent(layer)

    def record(path: str) -> str:
        seen.append(path)
        return path

    UsdUtils.ModifyAssetPaths(copy, record)
    return seen


def _missing_error(root: Path, layers: list[Sdf.Layer], unresolved: list[str]) -> UsdInteractError:
    """The first unresolved dependency, named with the layer that refers to it."""
    missing = {os.path.normpath(str(p)) for p in unresolved}
    for layer in layers:
        for p in _authored_asset_paths(layer):
            full = os.path.normpath(Sdf.ComputeAssetPathRelativeToLayer(layer, p))
            if full in missing:
                return UsdInteractError(f"cannot find layer {full} (asset path @{p}@ in {layer.realPath})",
                                        where=root)
    return UsdInteractError(f"cannot find layer {sorted(missing)[0]}", where=root)


def _layout(root: Path, files: list[Path]) -> dict[Path, str]:
    """Source file -> POSIX path inside the package (see the module notes)."""
    anchor = root.parent
    inside = {f: f.relative_to(anchor).as_posix() for f in files if f.is_relative_to(anchor)}
    outside = [f for f in files if f not in inside]
    if outside:
        common = Path(os.path.commonpath([str(f.parent) for f in outside]))
        base = common.name or "external"
        taken = {p.split("/", 1)[0] for p in inside.values()}
        name, k = base, 1
        while name in taken:
            name, k = f"{base}_{k}", k + 1
        inside.update({f: f"{name}/{f.relative_to(common).as_posix()}" for f in outside})
    return inside


def _relative(target: str, from_dir: str) -> str:
    rel = os.path.relpath(target, from_dir).replace(os.sep, "/")
    return rel if rel.startswith(".") else f"./{rel}"


@contextlib.contextmanager
def _usd_warnings_dropped():
    """USD's own warnings about the dependencies it cannot open go to the C++ stderr; while this runs they are
    dropped (the caller reports the missing layer itself, in one line)."""
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 2)
            yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def _write_folder(root: Path, folder: Path, shown: Path) -> tuple[str, dict[Path, str], int]:
    """Copy ``root`` (absolute; ``shown`` in messages) and all it depends on into the (empty) ``folder``;
    (root inside it, layout, source bytes)."""
    with _usd_warnings_dropped():
        layers, assets, unresolved = UsdUtils.ComputeAllDependencies(Sdf.AssetPath(str(root)))
    if unresolved:
        raise _missing_error(shown, layers, list(unresolved))
    by_file = {Path(layer.realPath).resolve(): layer for layer in layers}
    files = sorted(set(by_file) | {Path(a).resolve() for a in assets})
    layout = _layout(root, files)
    for f, inner in layout.items():
        dest = folder / inner
        dest.parent.mkdir(parents=True, exist_ok=True)
        layer = by_file.get(f)
        if layer is None:  # a non-layer asset (texture, audio): copied as is
            shutil.copyfile(f, dest)
            continue
        here = Path(inner).parent.as_posix()
        changed = False

        def repoint(path: str, layer=layer, here=here) -> str:
            nonlocal changed
            if not path:
                return path
            full = Path(Sdf.ComputeAssetPathRelativeToLayer(layer, path)).resolve()
            if full not in layout:
                return path
            new = _relative(layout[full], here)
            changed |= new != path
            return new

        copy = Sdf.Layer.CreateAnonymous(f.suffix)
        copy.TransferContent(layer)
        UsdUtils.ModifyAssetPaths(copy, repoint)
        if changed:
            if not copy.Export(str(dest)):
                raise UsdInteractError("cannot write the packaged layer", where=dest)
        else:  # nothing to re-point: the file's own bytes
            shutil.copyfile(f, dest)
    return layout[root.resolve()], layout, sum(f.stat().st_size for f in files)


def package_stage(root: str | Path, output: str | Path, *, folder: bool = False) -> PackageReport:
    """Package the stage ``root`` (a scene, a library, an exported patch) and every layer it needs.

    ``output`` is a ``.usdz`` file, or with ``folder=True`` a folder (absent
    or empty) that receives the stage's layers with its root layer at the
    top. A dependency that cannot be found, or an output that cannot be
    written, raises UsdInteractError naming it; nothing is left behind.
    """
    root, output = Path(root), Path(output)
    if not root.is_file():
        raise UsdInteractError("no such stage", where=root)
    if not folder and output.suffix != ".usdz":
        raise UsdInteractError("the package must be a .usdz file (or give --folder DIR)", where=output)
    if folder and output.exists() and (not output.is_dir() or any(output.iterdir())):
        raise UsdInteractError("the package folder exists and is not empty", where=output)
    parent = output.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        work = Path(tempfile.mkdtemp(prefix=f".{output.name}-", dir=parent))
    except OSError as err:
        raise UsdInteractError(f"cannot write here: {err.strerror}", where=parent) from None
    try:
        staging = work / (output.name if folder else "files")
        staging.mkdir()
        inner_root, layout, source_bytes = _write_folder(root.resolve(), staging, root)
        if folder:
            if output.exists():
                output.rmdir()
            os.replace(staging, output)
            size = sum(p.stat().st_size for p in output.rglob("*") if p.is_file())
        else:
            tmp = work / output.name
            if not UsdUtils.CreateNewUsdzPackage(Sdf.AssetPath(str(staging / inner_root)), str(tmp)):
                raise UsdInteractError("UsdUtils could not write the package", where=output)
            os.replace(tmp, output)
            size = output.stat().st_size
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return PackageReport(output=output, root=inner_root, files=layout, bytes=size, source_bytes=source_bytes)


__all__ = ["PackageReport", "package_stage"]
