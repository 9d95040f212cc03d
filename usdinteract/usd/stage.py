"""Layer metadata and Sdf-level authoring helpers shared by every layer the project writes.

Everything here works on ``Sdf.Layer`` / ``Sdf.PrimSpec`` directly: volume is
authored through Sdf (no per-value ``Usd`` calls, no change processing per
edit), and the same helpers serve the library and the scene writers. The
readers share :func:`object_name` and :func:`authored`.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np
from pxr import Ar, Sdf, Tf, Usd, Vt

from ..errors import UsdInteractError
from .names import NAME, NS
from .schema import fallback_prim_types

__all__ = ["NS", "attr", "authored", "define_prim", "object_name", "open_stage", "rel", "rel_targets", "relative_asset_path",
           "save_layer_as", "set_layer_metadata", "set_time_samples", "time_samples", "unique_names", "valid_name"]


def set_layer_metadata(
    layer: Sdf.Layer,
    fps: float,
    default_prim: str | None = None,
    start: float | None = None,
    end: float | None = None,
    root: bool = False,
    doc: str | None = None,
) -> None:
    """Author the metadata every project layer carries.

    upAxis Y, metersPerUnit 1, timeCodesPerSecond = framesPerSecond = ``fps``,
    start/end time codes where there is animation, ``defaultPrim`` and, in
    root layers, the schema's fallbackPrimTypes so tools without the plugin
    still open the stage (as Scope).
    """
    layer.timeCodesPerSecond = float(fps)
    layer.framesPerSecond = float(fps)
    if start is not None and end is not None:
        layer.startTimeCode = float(start)
        layer.endTimeCode = float(end)
    if default_prim:
        layer.defaultPrim = default_prim
    if doc:
        layer.documentation = doc
    # upAxis / metersPerUnit are UsdGeom stage metadata: pseudo-root fields.
    layer.pseudoRoot.SetInfo("upAxis", "Y")
    layer.pseudoRoot.SetInfo("metersPerUnit", 1.0)
    if root:
        fallback = {k: Vt.TokenArray(v) for k, v in fallback_prim_types().items()}
        layer.pseudoRoot.SetInfo("fallbackPrimTypes", fallback)


def valid_name(name: str) -> str:
    """A prim/property-safe identifier for ``name`` (``dataset-1_walk`` -> ``dataset_1_walk``)."""
    return Tf.MakeValidIdentifier(name) if name else "_"


def unique_names(names: Sequence[str]) -> list[str]:
    """Valid identifiers for ``names``, made unique by a numeric suffix where sanitizing collides."""
    out: list[str] = []
    seen: set[str] = set()
    for n in names:
        base = valid_name(n)
        cand, i = base, 1
        while cand in seen:
            cand = f"{base}_{i}"
            i += 1
        seen.add(cand)
        out.append(cand)
    return out


def define_prim(
    layer: Sdf.Layer, path: str | Sdf.Path, type_name: str = "", apis: Iterable[str] = ()
) -> Sdf.PrimSpec:
    """A ``def`` prim spec of ``type_name`` (ancestors created as needed), with API schemas applied."""
    path = Sdf.Path(str(path))
    spec = Sdf.CreatePrimInLayer(layer, path)
    spec.specifier = Sdf.SpecifierDef
    if type_name:
        spec.typeName = type_name
    apis = list(apis)
    if apis:
        spec.SetInfo("apiSchemas", Sdf.TokenListOp.Create(prependedItems=apis))
    return spec


def attr(
    prim: Sdf.PrimSpec,
    name: str,
    type_name: Sdf.ValueTypeName,
    value=None,
    custom: bool = False,
    uniform: bool = False,
) -> Sdf.AttributeSpec:
    """Create (or reuse) an attribute spec and set its default when ``value`` is not None."""
    spec = prim.attributes.get(name)
    if spec is None:
        variability = Sdf.VariabilityUniform if uniform else Sdf.VariabilityVarying
        spec = Sdf.AttributeSpec(prim, name, type_name, variability, declaresCustom=custom)
    if value is not None:
        spec.default = value
    return spec


def rel(prim: Sdf.PrimSpec, name: str, targets: Iterable[str | Sdf.Path], custom: bool = False) -> Sdf.RelationshipSpec:
    """A relationship spec whose explicit (ordered) targets are ``targets``."""
    spec = prim.relationships.get(name)
    if spec is None:
        spec = Sdf.RelationshipSpec(prim, name, custom=custom)
    spec.targetPathList.explicitItems = [Sdf.Path(str(t)) for t in targets]
    return spec


def rel_targets(prim: Sdf.PrimSpec, name: str) -> list[str]:
    """Explicit targets of a relationship spec, as strings ([] when absent)."""
    spec = prim.relationships.get(name)
    if spec is None:
        return []
    lst = spec.targetPathList
    items = list(lst.explicitItems) if lst.isExplicit else list(lst.prependedItems) + list(lst.appendedItems)
    return [str(p) for p in items]


def set_time_samples(layer: Sdf.Layer, attr_path: Sdf.Path, frames: Sequence, start: float = 0.0) -> None:
    """Time samples ``start``, ``start + 1``, ... for the per-frame values in ``frames``."""
    for i, v in enumerate(frames):
        layer.SetTimeSample(attr_path, start + i, v)


def time_samples(layer: Sdf.Layer, attr_path: Sdf.Path) -> tuple[np.ndarray, list]:
    """(times, values) of an attribute spec's time samples, in time order."""
    times = sorted(layer.ListTimeSamplesForPath(attr_path))
    return np.asarray(times, dtype=np.float64), [layer.QueryTimeSample(attr_path, t) for t in times]


def relative_asset_path(target: Path, anchor_dir: Path) -> str:
    """``target`` relative to ``anchor_dir`` as a ./-prefixed POSIX asset path."""
    import os

    rel_path = os.path.relpath(Path(target).resolve(), Path(anchor_dir).resolve())
    rel_path = Path(rel_path).as_posix()
    return rel_path if rel_path.startswith(".") else f"./{rel_path}"


def save_layer_as(layer: Sdf.Layer, path: Path) -> None:
    """Export ``layer`` to ``path`` (format from the extension), raising on failure."""
    if not layer.Export(str(path)):
        raise OSError(f"could not write layer {path}")


# --- reading ---------------------------------------------------------------
def authored(prim: Usd.Prim | None, name: str, default=None):
    """The authored value of attribute ``name`` on ``prim``, else ``default`` (schema fallbacks do not count)."""
    a = prim.GetAttribute(name) if prim else None
    return a.Get() if a and a.HasAuthoredValue() else default


def object_name(prim: Usd.Prim) -> str:
    """The name an object (unit, pose, patch) was written under: its authored ``usdinteract:name``, else the
    prim's name (prim names are the names made valid identifiers)."""
    a = prim.GetAttribute(NAME)
    return str(a.Get()) if a and a.HasAuthoredValue() else prim.GetName()


def tf_message(err: BaseException) -> str:
    """The first message of a pxr ``Tf.ErrorException``, without its C++ location ("Error in ... : '...'")."""
    text = str(err).strip()
    first = re.split(r"\n\s*Error in ", text)[0]
    m = re.match(r"(?:Error in )?'.*?' at line \d+ in file \S+ : '(.*)'\s*$", first, re.S)
    msg = (m.group(1) if m else first).strip()
    return " ".join(msg.split()) or type(err).__name__


def open_layers(path: str | Path) -> list[Sdf.Layer]:
    """The root layer and every layer it composes (sublayers, references, payloads), opened; a one-line error
    naming the first layer that is missing or unreadable, and the layer that lists it."""
    import os

    root = os.path.abspath(str(path))
    todo: list[tuple[str, str | None]] = [(root, None)]
    seen: set[str] = set()
    out: list[Sdf.Layer] = []
    while todo:
        ident, parent = todo.pop(0)
        if ident in seen:
            continue
        seen.add(ident)
        via = f" (listed by {parent})" if parent else ""
        # resolved through Ar so layers inside a package (SCENE.usdz[SCENE_anim.usdc]) count as present
        if parent is not None and not Ar.GetResolver().Resolve(ident):
            raise UsdInteractError(f"missing layer{via}", where=ident)
        try:
            cached = Sdf.Layer.Find(ident)
            if cached is not None and not cached.dirty:
                cached.Reload()  # rewritten on disk since this process first opened it (no-op if unchanged)
            layer = cached or Sdf.Layer.FindOrOpen(ident)
        except Tf.ErrorException as err:
            what = "cannot read it as USD" if parent is None else f"cannot read layer{via}"
            raise UsdInteractError(f"{what}: {tf_message(err)}", where=ident if parent else str(path)) from None
        if layer is None:
            raise UsdInteractError(f"cannot open layer{via}", where=ident)
        out.append(layer)
        for dep in layer.GetCompositionAssetDependencies():
            if not dep:  # an internal reference: the layer itself
                continue
            todo.append((layer.ComputeAbsolutePath(dep), ident))
    return out


def open_stage(path: str | Path, load_all: bool = True) -> Usd.Stage:
    """Open a stage file, raising a one-line UsdInteractError naming it when it is not a readable USD file.

    Interrupted writes of dead runs in its folder are finished or discarded
    first (:func:`usdinteract.atomic.recover_folder`).
    """
    from ..atomic import recover_folder

    where = str(path)
    recover_folder(Path(path).parent)
    if not Path(path).is_file():
        raise UsdInteractError("no such file", where=where)
    ext = Path(path).suffix.lstrip(".")
    if not Sdf.FileFormat.FindByExtension(ext):
        raise UsdInteractError(f"not a USD file (no USD file format reads .{ext or '<none>'} files)", where=where)
    layers = open_layers(path)  # each layer's own error (parse, truncation, wrong value type), not USD's warnings
    try:
        stage = Usd.Stage.Open(where, Usd.Stage.LoadAll if load_all else Usd.Stage.LoadNone)
    except Tf.ErrorException as err:
        raise UsdInteractError(f"cannot read it as USD: {tf_message(err)}", where=where) from None
    del layers
    if stage is None:
        raise UsdInteractError("cannot open stage", where=where)
    return stage
